//! `targets`: a survey to a target list. The survey comes as localize takes it (gradiometer,
//! samples with their `line` and `time_s`, the noise model); the answer is every target
//! detected, each with its position, depth, moment, standard errors, status and the χ² of its
//! fit, strongest first ([`crate::physics::targets::find_targets`] does the work).
//!
//! - [`request`]: the contract (request, targets, summary).
//! - [`stream`]: a survey searched as its samples are recorded (`TargetsStream`).

pub mod geojson;
pub mod object;
pub mod picture;
pub mod request;
pub mod stream;

pub use object::TargetObject;
pub use request::{
    DEFAULT_DETECT_SNR, DEFAULT_MAX_TARGETS, MAX_MAX_TARGETS, MIN_DETECT_SNR, MIN_FALSE_ALARMS_SNR,
    OwnFit, Target, TargetDiagnostics, TargetPlace, TargetStatus, TargetsRequest, TargetsResponse,
    TargetsSummary,
};

use std::collections::HashMap;
use std::sync::Arc;

use super::survey::{
    BackgroundSpec, Batch, DEFAULT_MIN_P_VALUE, DriftSpec, LagSpec, Method, NoiseModelSpec, Setup,
    Terms, sample_count,
};
use crate::jobs::site::{CRS_RULE, Crs, Site, SiteError};
use crate::jobs::spec::LineId;
use crate::jobs::{Check, FitQuality, JobContext, JobError, SourceFit, T_PER_NT};
use crate::physics::euler::FirstOrderCorrection;
use crate::physics::inversion::Navigation;
use crate::physics::lag::LagError;
use crate::physics::noise::NoiseModel;
use crate::physics::targets::alarms::AmplitudeNoise;
use crate::physics::targets::lag::{LagProblem, find_targets_lagged};
use crate::physics::targets::{self as detection, Detect, Survey};
use crate::physics::uncertainty::ReadingImages;
use crate::physics::{CrossGradiometer, Pose, Readings};

/// The title of a targets request's problems.
pub const TITLE: &str = "invalid targets request";

/// The targets job.
pub struct Targets;

impl crate::jobs::Job for Targets {
    type Request = TargetsRequest;
    type Answer = TargetsResponse;
    const NAME: &'static str = "targets";
    const INVALID: &'static str = TITLE;
    /// Measured 3.3 (JSON samples as objects), 5.0 (JSON columns) and 4.1 (protobuf columns)
    /// for surveys of 15 MB (`scripts/memory.sh`).
    const HELD_PER_BODY_BYTE: [f64; 2] = [5.0, 5.0];
    const SUMMARY: &'static str = "Make a target list of a survey: every target detected, fitted with the background, with its standard errors and the χ² of its fit, strongest first.";
    const ANSWER: &'static str = "The target list and its summary; with Accept: image/svg+xml, a plan view of the lines, the amplitude along them and each target with its 2-σ error ellipse; with Accept: application/geo+json (the request's crs not local), the targets as a GeoJSON FeatureCollection of Points";
    const RENDERS: &'static [&'static str] =
        &[crate::jobs::picture::SVG, crate::jobs::picture::GEOJSON];

    fn exclusive_fields() -> Option<serde_json::Value> {
        Some(crate::jobs::columns::samples_or_columns())
    }

    fn run(req: TargetsRequest, ctx: &JobContext) -> Result<TargetsResponse, JobError> {
        targets(req, ctx)
    }

    fn is_cheap(_req: &TargetsRequest) -> bool {
        false
    }

    fn size(req: &TargetsRequest) -> usize {
        req.len()
    }

    /// A plan view of the lines and the targets with their 2-σ ellipses, and the amplitude
    /// along each line.
    fn render(
        req: &TargetsRequest,
        answer: &TargetsResponse,
        media: &str,
    ) -> Option<Result<String, JobError>> {
        match media {
            crate::jobs::picture::SVG => Some(picture::targets(req, answer)),
            crate::jobs::picture::GEOJSON => Some(geojson::feature_collection(answer)),
            _ => None,
        }
    }

    /// The samples, the bulk of a large body, parsed on every core.
    fn parse_json_parallel(body: bytes::Bytes) -> Result<TargetsRequest, bytes::Bytes> {
        match crate::json::parse_runs::<TargetsRequest, crate::jobs::SampleSpec>(&body, "samples") {
            Some((mut req, runs)) => {
                drop(body);
                req.samples = crate::json::concat(runs);
                Ok(req)
            }
            None => Err(body),
        }
    }
}

/// What a targets job is asked, validated: the instrument, its correction, the noise model and
/// what to detect.
#[derive(Debug, Clone)]
pub struct TargetsPlan {
    pub gradiometer: CrossGradiometer,
    pub correction: FirstOrderCorrection,
    pub noise: NoiseModel,
    pub detect: Detect,
    /// A linear drift asked for explicitly (`Some(true)`), a constant one (`Some(false)`), or
    /// the default: linear when the samples have times.
    pub drift: Option<bool>,
    /// The false candidates a survey may have: when given, the threshold is the one noise
    /// alone passes this many times over the survey's samples, not `detect.snr`.
    pub false_alarms: Option<f64>,
    /// The platform's navigation errors every fit marginalises.
    pub navigation: Option<Navigation>,
    /// When the readings were taken against their stamps.
    pub lag: LagSpec,
    /// The sensors' height above the ground, m.
    pub sensor_height_m: Option<f64>,
    /// The positions' CRS.
    pub crs: Crs,
}

/// Where a survey is on the ground: the sensors' height above it and the CRS of its positions,
/// as the request gives them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SiteSpec {
    /// The sensors' height above the ground, m.
    pub sensor_height_m: Option<f64>,
    /// The positions' CRS (`None`: local).
    pub crs: Option<String>,
}

/// The request's terms (everything but the samples) validated, under `base` (`""` for a
/// request, `/config` for a stream's first message).
#[allow(clippy::too_many_arguments)]
pub fn plan(
    gradiometer: &crate::jobs::GradiometerSpec,
    background: Option<BackgroundSpec>,
    noise: Option<NoiseModelSpec>,
    sigma_nt: Option<f64>,
    detect_snr: Option<f64>,
    false_alarms: Option<f64>,
    max_targets: Option<u32>,
    min_p_value: Option<f64>,
    lag: Option<LagSpec>,
    site: SiteSpec,
    base: &str,
) -> Result<TargetsPlan, JobError> {
    let mut c = Check::default();
    if let Some(h) = site.sensor_height_m
        && !(h.is_finite() && h > 0.0)
    {
        c.fail(
            format!("{base}/sensor_height_m"),
            "must be a finite number > 0 (the sensors' height above the ground, m)",
        );
    }
    let crs = match site.crs.as_deref().map(Crs::parse) {
        None => Crs::Local,
        Some(Some(crs)) => crs,
        Some(None) => {
            c.fail(format!("{base}/crs"), CRS_RULE);
            Crs::Local
        }
    };
    let lag = lag.unwrap_or(LagSpec::None);
    if let Some((field, rule)) = lag.problem() {
        c.fail(format!("{base}/lag{field}"), rule);
    }
    let drift = match background {
        None => None,
        Some(BackgroundSpec::Estimate { drift }) => drift.map(|d| d == DriftSpec::Linear),
        Some(_) => {
            c.fail(
                format!("{base}/background"),
                "every target's window fits the uniform background (the Earth's field) with \
                 the target: give {\"mode\": \"estimate\"} (the default) or leave background out",
            );
            None
        }
    };
    let snr = detect_snr.unwrap_or(DEFAULT_DETECT_SNR);
    if !(snr.is_finite() && snr >= MIN_DETECT_SNR) {
        c.fail(
            format!("{base}/detect_snr"),
            format!(
                "must be a finite number >= {MIN_DETECT_SNR} (a ratio of amplitude to noise \
                 floor; below it the noise's own peaks crowd the list)"
            ),
        );
    }
    if let Some(f) = false_alarms {
        if detect_snr.is_some() {
            c.fail(
                format!("{base}/false_alarms"),
                "give detect_snr or false_alarms, not both: false_alarms sets the threshold",
            );
        } else if !(f.is_finite() && f > 0.0) {
            c.fail(
                format!("{base}/false_alarms"),
                "must be a finite number > 0 (the false candidates accepted over the survey)",
            );
        }
    }
    let max = max_targets.unwrap_or(DEFAULT_MAX_TARGETS);
    if !(1..=MAX_MAX_TARGETS).contains(&max) {
        c.fail(
            format!("{base}/max_targets"),
            format!("must be a whole number from 1 to {MAX_MAX_TARGETS}"),
        );
    }
    if noise.is_none() && sigma_nt.is_none() {
        c.fail(
            format!("{base}/noise"),
            "is required: the detection threshold is detect_snr times the noise floor the \
             noise model gives, and every target's chi-square is taken under it; give \
             {\"sigma_nt\": s} at least (the fluxgates' noise, nT)",
        );
    }
    let terms = Terms {
        background: Some(BackgroundSpec::Estimate { drift: None }),
        noise,
        sigma_nt,
        min_p_value,
        navigation: true,
        ..Terms::default()
    };
    let setup = Setup::new(gradiometer, Method::Window, &terms, base, TITLE);
    let setup = JobError::either(setup, c.finish(TITLE))?;
    let noise = setup
        .noise
        .ok_or_else(|| JobError::field(TITLE, format!("{base}/noise"), "is required"))?;
    Ok(TargetsPlan {
        gradiometer: setup.gradiometer,
        correction: setup.correction,
        noise,
        detect: Detect {
            snr,
            max_targets: max as usize,
            min_p_value: min_p_value.unwrap_or(DEFAULT_MIN_P_VALUE),
        },
        drift,
        false_alarms,
        navigation: setup.navigation,
        lag,
        sensor_height_m: site.sensor_height_m,
        crs,
    })
}

/// A survey read out of a batch: poses (m, world), readings (T, sensor frame), each sample's
/// line numbered 0, 1, … in the order the lines first appear, and the times when given.
#[derive(Debug, Clone, Default)]
pub struct SurveySamples {
    pub poses: Vec<Pose>,
    pub readings: Vec<Readings>,
    pub lines: Vec<usize>,
    pub times: Option<Vec<f64>>,
    /// Line ids by their number.
    ids: HashMap<Option<LineId>, usize>,
    /// The CRS the batches' positions are in…
    crs: Crs,
    /// …and the local frame the poses were converted into (made from the first batch).
    pub site: Option<Arc<Site>>,
}

impl SurveySamples {
    /// No samples yet, their positions to come in `crs`.
    pub fn in_crs(crs: Crs) -> Self {
        Self {
            crs,
            ..Self::default()
        }
    }

    /// Lines in the survey.
    pub fn line_count(&self) -> usize {
        self.ids.len()
    }

    /// Add `batch`'s samples (every number checked: a number that is not finite refuses the
    /// batch, naming it; so does a batch whose samples give `time_s` to some and not others,
    /// or not as the samples before them did).
    pub fn extend(&mut self, batch: &Batch) -> Result<(), JobError> {
        let n = batch.len();
        batch.check(0, n)?;
        let timed = (0..n)
            .filter(|&i| batch.line_and_time(i).1.is_some())
            .count();
        let want_times = if self.poses.is_empty() {
            timed != 0
        } else {
            self.times.is_some()
        };
        if timed != if want_times { n } else { 0 } {
            let odd = (0..n)
                .find(|&i| batch.line_and_time(i).1.is_some() != want_times)
                .unwrap_or(0);
            return Err(JobError::field(
                TITLE,
                batch.pointer(odd, "time_s"),
                "give time_s for every sample or for none",
            ));
        }
        if want_times && self.times.is_none() {
            self.times = Some(Vec::with_capacity(n));
        }
        let first = self.poses.len();
        self.poses.reserve(n);
        self.readings.reserve(n);
        self.lines.reserve(n);
        // The line of the sample before, for a run of samples of one line (the usual order).
        let mut last: Option<(Option<LineId>, usize)> = None;
        for i in 0..n {
            let (pose, readings) = batch.sample(i);
            let (line, time) = batch.line_and_time(i);
            let l = match &last {
                Some((id, l)) if *id == line => *l,
                _ => {
                    let next = self.ids.len();
                    let l = *self.ids.entry(line).or_insert(next);
                    last = Some((line, l));
                    l
                }
            };
            self.poses.push(pose);
            self.readings.push(readings);
            self.lines.push(l);
            if let (Some(t), Some(ts)) = (time, self.times.as_mut()) {
                ts.push(t);
            }
        }
        self.move_into_frame(batch, first)
    }

    /// The poses from `first` on (batch `batch`'s) into the local frame, the frame made from
    /// their mean when it is the first batch. A position that is not one of the CRS's refuses
    /// the batch, naming it.
    fn move_into_frame(&mut self, batch: &Batch, first: usize) -> Result<(), JobError> {
        if self.crs == Crs::Local || first == self.poses.len() {
            return Ok(());
        }
        let mut points: Vec<[f64; 3]> = self.poses[first..]
            .iter()
            .map(|p| [p.centre.x, p.centre.y, p.centre.z])
            .collect();
        let refused = |i: usize, e: SiteError| {
            JobError::field(
                TITLE,
                batch.pointer(i, "position_m"),
                format!("{e} ({})", self.crs.name()),
            )
        };
        if self.site.is_none() {
            let n = points.len() as f64;
            let mean = points.iter().fold([0.0; 3], |m, p| {
                [m[0] + p[0] / n, m[1] + p[1] / n, m[2] + p[2] / n]
            });
            self.site = Site::new(self.crs, mean)
                .map_err(|e| refused(0, e))?
                .map(Arc::new);
        }
        if let Some(site) = &self.site {
            site.to_local(&mut points).map_err(|(i, e)| refused(i, e))?;
            for (pose, p) in self.poses[first..].iter_mut().zip(points) {
                pose.centre = crate::physics::Vec3::new(p[0], p[1], p[2]);
            }
        }
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }
}

/// The target list of `samples` by `plan`, within `ctx`'s deadline.
pub fn detect(
    plan: &TargetsPlan,
    samples: &SurveySamples,
    base: &str,
    ctx: &JobContext,
) -> Result<TargetsResponse, JobError> {
    let times = match plan.drift {
        Some(true) if samples.times.is_none() => {
            return Err(JobError::field(
                TITLE,
                format!("{base}/background/drift"),
                "a linear drift is a rate in time: give every sample time_s, or drift constant",
            ));
        }
        Some(false) => None,
        _ => samples.times.as_deref(),
    };
    if plan.navigation.is_some_and(|n| n.correlation.is_some()) && samples.times.is_none() {
        return Err(JobError::field(
            TITLE,
            format!("{base}/noise/position_correlation_s"),
            "a correlation in time needs every sample's time_s",
        ));
    }
    let lag_clock = match (plan.lag, samples.times.as_deref()) {
        (LagSpec::None, _) => None,
        (_, Some(t)) => Some(t),
        (_, None) => {
            return Err(JobError::field(
                TITLE,
                format!("{base}/lag"),
                "a lag moves each sample back along its line by the line's speed: give every \
                 sample time_s",
            ));
        }
    };
    let lag_error = |e: LagError| match e {
        LagError::NotIncreasing { index } => JobError::field(
            TITLE,
            format!("{base}/samples/{index}/time_s"),
            "must increase along its line (a lag moves each sample by its line's speed)",
        ),
        LagError::NotFinite { .. } => JobError::field(
            TITLE,
            format!("{base}/lag/lag_s"),
            "must be a finite number",
        ),
    };
    let moved: Option<Vec<Pose>> = match (plan.lag, lag_clock) {
        (LagSpec::Known { lag_s }, Some(clock)) => Some(
            crate::physics::lag::lagged(&samples.poses, clock, &samples.lines, lag_s)
                .map_err(lag_error)?,
        ),
        _ => None,
    };
    let survey = Survey {
        poses: moved.as_deref().unwrap_or(&samples.poses),
        readings: &samples.readings,
        lines: &samples.lines,
        times,
        navigation: plan.navigation,
        clock: samples.times.as_deref(),
    };
    // The amplitude's noise alone: the threshold false_alarms asks for, and the false
    // candidates to expect at the threshold used.
    let images = ReadingImages::new(&plan.correction, plan.gradiometer.response());
    let alarms = AmplitudeNoise::new(&images, &plan.noise);
    let mut detect = plan.detect;
    if let Some(f) = plan.false_alarms {
        detect.snr = alarms.threshold(samples.len(), f, MIN_FALSE_ALARMS_SNR);
    }
    let expected_false_alarms = samples.len() as f64 * alarms.tail(detect.snr);
    let physics_error = |e: crate::physics::PhysicsError| match e {
        crate::physics::PhysicsError::Stopped => JobError::timeout(),
        crate::physics::PhysicsError::InvalidSigma(_) => JobError::field(
            TITLE,
            format!("{base}/noise"),
            "the noise model's covariance of these readings (or the noise floor it gives) is \
             not finite",
        ),
        e => JobError::field(TITLE, format!("{base}/samples"), e.to_string()),
    };
    let go_on = || ctx.check_deadline().is_ok();
    let (found, lag) = match plan.lag {
        LagSpec::Estimate => {
            let (found, lag) = find_targets_lagged(
                &plan.gradiometer,
                &plan.correction,
                &survey,
                &plan.noise,
                &detect,
                0.0,
                &go_on,
            )
            .map_err(|e| match e {
                LagProblem::Physics(e) => physics_error(e),
                LagProblem::Poses(e) => lag_error(e),
                e @ LagProblem::NotObservable { .. } => {
                    JobError::field(TITLE, format!("{base}/lag"), e.to_string())
                }
            })?;
            (found, lag.map(|l| (l.lag, Some(l.std))))
        }
        LagSpec::Known { .. } | LagSpec::None => (
            detection::find_targets(
                &plan.gradiometer,
                &plan.correction,
                &survey,
                &plan.noise,
                &detect,
                &go_on,
            )
            .map_err(physics_error)?,
            match plan.lag {
                LagSpec::Known { lag_s } => Some((lag_s, None)),
                _ => None,
            },
        ),
    };
    let mut list: Vec<detection::Target> = found.targets;
    list.sort_by(|a, b| b.snr.total_cmp(&a.snr));
    // Groups numbered in the order the list first meets them.
    let mut groups: Vec<usize> = Vec::new();
    let targets: Vec<Target> = list
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let group = match groups.iter().position(|&g| g == t.group.key) {
                Some(g) => g,
                None => {
                    groups.push(t.group.key);
                    groups.len() - 1
                }
            };
            target(
                k as u32 + 1,
                group as u32 + 1,
                t,
                detect.min_p_value,
                plan.sensor_height_m,
                samples.site.as_deref(),
            )
        })
        .collect();
    Ok(TargetsResponse {
        summary: TargetsSummary {
            samples: samples.len() as u64,
            lines: samples.line_count() as u64,
            candidates: found.candidates as u64,
            merged: found.merged as u64,
            targets: targets.len() as u64,
            noise_floor_nt_per_m: found.floor / T_PER_NT,
            detect_snr: detect.snr,
            expected_false_alarms,
            lag_s: lag.map(|l| l.0),
            lag_std_s: lag.and_then(|l| l.1),
            crs: samples.site.as_ref().map(|s| s.grid().name()),
            local_origin_deg: samples.site.as_ref().map(|s| s.origin_deg()),
        },
        targets,
    })
}

/// One target of the list as the contract gives it.
fn target(
    id: u32,
    group: u32,
    t: &detection::Target,
    min_p_value: f64,
    sensor_height_m: Option<f64>,
    site: Option<&Site>,
) -> Target {
    use detection::TargetStatus as S;
    let status = match t.status {
        S::Ok => TargetStatus::Ok,
        S::Uncertain => TargetStatus::Uncertain,
        S::Inconsistent => TargetStatus::Inconsistent,
        S::Unconverged => TargetStatus::Unconverged,
    };
    let message = match t.status {
        S::Ok => None,
        S::Uncertain if t.fit.position_std.iter().any(Option::is_none) => Some(
            "a standard error of the position is not determined by the window's readings"
                .to_string(),
        ),
        S::Uncertain => Some("the moment is within three standard errors of zero".to_string()),
        S::Inconsistent => Some(format!(
            "chi-square {:.1} on {} degrees of freedom over the {} samples it dominates (p = \
             {:.1e}, below min_p_value {}): its dipole and the background do not explain its \
             readings (two targets closer than their depth, a target that is not a dipole, or \
             more noise than the model says)",
            t.own.map_or(f64::NAN, |c| c.chi2),
            t.own.map_or(0, |c| c.dof),
            t.own_samples,
            t.own.and_then(|c| c.p_value()).unwrap_or(0.0),
            min_p_value
        )),
        S::Unconverged => Some(format!(
            "the fit stopped at its iteration limit ({} Jacobians) before it settled: its \
             numbers are where it stopped and its chi-square says nothing of the model (targets \
             trading their moments, one a flank of the other)",
            t.group.iterations
        )),
    };
    Target {
        id,
        status,
        source: SourceFit::fitted(
            &t.fit.source,
            &t.fit.position_std,
            &t.fit.moment_std,
            t.fit.position_covariance.as_ref(),
        ),
        depth_below_sensors_m: t.depth_m,
        object: TargetObject::of(t, sensor_height_m),
        place: site.and_then(|site| place(site, t)),
        snr: t.snr,
        model_snr: t.model_snr,
        group,
        own: OwnFit {
            fit: FitQuality::of(t.own),
            samples: t.own_samples as u64,
        },
        diagnostics: TargetDiagnostics {
            fit: FitQuality::of(t.group.chi2),
            samples: t.group.samples as u64,
            lines: t.group.lines as u64,
            iterations: u32::try_from(t.group.iterations).unwrap_or(u32::MAX),
            converged: t.group.converged,
        },
        message,
    }
}

/// Where target `t` is on the Earth, from the local frame `site`; `None` where the
/// projection fails (a target fitted far off the survey).
fn place(site: &Site, t: &detection::Target) -> Option<TargetPlace> {
    let p = t.fit.source.position;
    let horizontal = t
        .fit
        .position_covariance
        .map(|c| [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]]);
    let placed = site.place([p.x, p.y, p.z], horizontal).ok()?;
    Some(TargetPlace {
        easting_m: placed.easting_m,
        northing_m: placed.northing_m,
        easting_std_m: placed.easting_std_m,
        northing_std_m: placed.northing_std_m,
        lat_deg: placed.lat_deg,
        lon_deg: placed.lon_deg,
    })
}

/// Run a targets job.
pub fn targets(req: TargetsRequest, ctx: &JobContext) -> Result<TargetsResponse, JobError> {
    let (plan, samples) = survey(req, ctx)?;
    ctx.check_deadline()?;
    detect(&plan, &samples, "", ctx)
}

/// A targets request validated and its samples read.
pub fn survey(
    req: TargetsRequest,
    ctx: &JobContext,
) -> Result<(TargetsPlan, SurveySamples), JobError> {
    let plan = plan(
        &req.gradiometer,
        req.background,
        req.noise,
        req.sigma_nt,
        req.detect_snr,
        req.false_alarms,
        req.max_targets,
        req.min_p_value,
        req.lag,
        SiteSpec {
            sensor_height_m: req.sensor_height_m,
            crs: req.crs,
        },
        "",
    );
    let mut c = Check::default();
    sample_count(&mut c, &req.samples, req.sample_columns.as_ref(), ctx);
    let plan = JobError::either(plan, c.finish(TITLE))?;
    let batch = Batch::of(req.samples, req.sample_columns, TITLE)?;
    let mut samples = SurveySamples::in_crs(plan.crs);
    samples.extend(&batch)?;
    Ok((plan, samples))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::inversion::SourceFit as Fitted;
    use crate::physics::{Dipole, Vec3};

    /// A fit stopped at its iteration limit is `unconverged` and says so — not `inconsistent`
    /// with a message about a p-value it does not have — whatever its χ²; one that settled
    /// with a small p-value is `inconsistent` naming it.
    #[test]
    fn a_fit_stopped_at_its_limit_says_so() {
        let fit = Fitted {
            source: Dipole::new(Vec3::new(1.0, 2.0, -3.0), Vec3::new(10.0, 0.0, -10.0)),
            position_std: [Some(0.01); 3],
            moment_std: [Some(0.1); 3],
            position_covariance: None,
            moment_covariance: None,
        };
        let found = detection::Target {
            fit,
            depth_m: 3.0,
            ambient: Vec3::new(0.0, 20e-6, -45e-6),
            snr: 40.0,
            model_snr: 42.0,
            status: detection::TargetStatus::Unconverged,
            own: Some(crate::physics::noise::Chi2 {
                chi2: 1.0e9,
                dof: 1_000,
            }),
            own_samples: 100,
            group: detection::GroupQuality {
                key: 7,
                chi2: None,
                samples: 1_012,
                lines: 4,
                iterations: 12,
                converged: false,
            },
        };
        let t = target(1, 1, &found, 1e-3, None, None);
        assert_eq!(t.status, TargetStatus::Unconverged);
        assert_eq!(t.status.as_str(), "unconverged");
        let m = t.message.expect("a message");
        assert!(m.contains("iteration limit (12 Jacobians)"), "{m}");
        assert!(!m.contains("min_p_value"), "{m}");
        let settled = detection::Target {
            status: detection::TargetStatus::Inconsistent,
            ..found
        };
        let m = target(1, 1, &settled, 1e-3, None, None)
            .message
            .expect("a message");
        assert!(m.contains("below min_p_value 0.001"), "{m}");
    }
}
