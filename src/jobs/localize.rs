//! `localize`: raw four-sensor readings to source estimates, per sample (Euler with the
//! first-order offset correction, or the nonlinear fit at the sensors' real positions) and,
//! when asked, one joint fit of a single source to every sample, optionally with the
//! background. A sample that cannot be localised gets its own status; it does not fail the job.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::columns::{ColumnsMut, EstimateColumns, IndexedMessage, SampleColumns};
use super::{
    Check, Diagnostics, Estimate, GradiometerSpec, JobContext, JobError, NT, SampleSpec, Status,
    V3, arr, finite, reading_residual_local_nt, sample, schema, std3, validate_samples,
};
use crate::physics::euler::{
    EulerError, FirstOrderCorrection, OffsetHandling, SourceEstimate, euler_at,
};
use crate::physics::inversion::fit_sample;
use crate::physics::lanes::{BATCH, EulerLanes, EulerOut, StationLanes, run_batch};
use crate::physics::{
    BackgroundMode, CrossGradiometer, Dipole, PhysicsError, Pose, Readings, Vec3, fit_joint,
};

/// Per-sample method.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Euler deconvolution (Eq 5–6), first-order correction of known offsets.
    #[default]
    Euler,
    /// Levenberg–Marquardt fit of position and moment to the twelve readings at the sensors'
    /// real positions, started from Euler; with standard errors.
    Nonlinear,
}

/// Locate the source from raw readings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LocalizeRequest {
    /// Known `sensor_offsets_m` are corrected for: first order for `euler`, exactly for
    /// `nonlinear` and the joint fit.
    pub gradiometer: GradiometerSpec,
    /// The samples as objects, or (not both) as columns in `sample_columns`.
    #[serde(default)]
    pub samples: Vec<SampleSpec>,
    /// The samples as flat arrays, the compact form of a bulk job; the answer then comes in
    /// `estimate_columns`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_columns: Option<SampleColumns>,
    /// Per-sample method: `euler` (default) or `nonlinear`.
    #[serde(default)]
    pub method: Method,
    /// Also fit one source to every sample together.
    #[serde(default)]
    pub joint: bool,
    /// Known uniform background, nT, world: subtracted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_nt: Option<V3>,
    /// Fit the background as three more parameters of the joint fit (needs `joint`).
    #[serde(default)]
    pub estimate_background: bool,
    /// Reading noise σ, nT, for the standard errors; estimated from the residuals when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1e-9)]
    pub sigma_nt: Option<f64>,
}

/// One source fitted to every sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JointFit {
    /// Source position, m, world.
    #[schema(value_type = schema::Vec3)]
    pub source_position_m: V3,
    /// Moment, A·m², world.
    #[schema(value_type = schema::Vec3)]
    pub moment_am2: V3,
    /// Standard errors of the position, m, world axes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub position_std_m: Option<V3>,
    /// Standard errors of the moment, A·m², world axes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub moment_std_am2: Option<V3>,
    /// The background used (given) or fitted, nT, world.
    #[schema(value_type = schema::Vec3)]
    pub background_nt: V3,
    /// Standard errors of the fitted background, nT (only when estimated).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_std_nt: Option<V3>,
    /// RMS of the readings minus the fitted model, nT.
    pub residual_rms_nt: f64,
    /// Levenberg–Marquardt iterations.
    pub iterations: u32,
    /// Whether the fit converged.
    pub converged: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LocalizeResponse {
    /// One per sample, in order (for samples sent as objects).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub estimates: Vec<Estimate>,
    /// For samples sent as `sample_columns`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate_columns: Option<EstimateColumns>,
    /// Present when `joint` was asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<JointFit>,
}

const TITLE: &str = "invalid localize request";
/// Smallest σ a request may give, nT (1e-18 T): below it σ² underflows in the fit.
pub const MIN_SIGMA_NT: f64 = 1e-9;
/// Samples per run of `Setup::map_runs` for the estimates and their columns: fewer are worked
/// on in one thread.
const RUN: usize = 64;

/// A validated per-sample set-up: what a stream's first message fixes.
#[derive(Debug, Clone)]
pub struct Setup {
    pub gradiometer: CrossGradiometer,
    pub correction: FirstOrderCorrection,
    pub method: Method,
    /// T, world.
    pub background: Vec3,
    /// T.
    pub sigma: Option<f64>,
    /// The gradiometer, correction and background as Euler's lanes use them.
    lanes: EulerLanes,
}

impl Setup {
    /// Validate the gradiometer, background and σ; pointers are under `base`.
    pub fn new(
        gradiometer: &GradiometerSpec,
        method: Method,
        background_nt: Option<V3>,
        sigma_nt: Option<f64>,
        base: &str,
        title: &str,
    ) -> Result<Self, JobError> {
        let mut c = Check::default();
        let g = c.gradiometer(|| format!("{base}/gradiometer"), gradiometer);
        let background = background_nt
            .map(|b| c.finite3(|| format!("{base}/background_nt"), &b) * NT)
            .unwrap_or_else(Vec3::zeros);
        if let Some(s) = sigma_nt
            && (!s.is_finite() || s < MIN_SIGMA_NT)
        {
            c.fail(
                format!("{base}/sigma_nt"),
                format!("must be a finite number >= {MIN_SIGMA_NT} (nT)"),
            );
        }
        c.finish(title)?;
        let gradiometer = g.ok_or_else(|| {
            JobError::field(title, format!("{base}/gradiometer"), "invalid gradiometer")
        })?;
        let correction = FirstOrderCorrection::new(&gradiometer).map_err(|e| {
            JobError::field(
                title,
                format!("{base}/gradiometer/sensor_offsets_m"),
                e.to_string(),
            )
        })?;
        Ok(Self {
            lanes: EulerLanes::new(&gradiometer, &correction, &background),
            gradiometer,
            correction,
            method,
            background,
            sigma: sigma_nt.map(|s| s * NT),
        })
    }

    /// Validate a batch of samples (pointers `{base}/{i}/…`, `i` from `offset`).
    pub fn samples(
        &self,
        samples: &[SampleSpec],
        base: &str,
        offset: usize,
        title: &str,
    ) -> Result<Vec<(Pose, Readings)>, JobError> {
        validate_samples(samples.len(), title, |c, i| {
            sample(c, offset + i, &samples[i], base)
        })
    }

    /// Euler (Eq 5–6, first-order correction) and its residual for one sample: centre m and
    /// heading, world; readings T, sensor frame. The lanes' arithmetic on one lane (bit for bit
    /// what a batch of the columns path gives the sample), or, when it finds the sample
    /// unfit, the checked path, which says why.
    fn euler_row(&self, pose: &Pose, readings: &Readings) -> Result<EulerRow, EulerError> {
        let out = self.one_lane(pose, pose.sin_cos(), readings);
        if out.ok[0] {
            Ok(EulerRow::lane(&out, 0))
        } else {
            self.euler_row_checked(pose, readings)
        }
    }

    /// The lanes on one sample, with (sin θ, cos θ) of its heading.
    #[inline]
    fn one_lane(&self, pose: &Pose, sin_cos: (f64, f64), readings: &Readings) -> EulerOut<1> {
        let mut st = StationLanes::<1>::default();
        st.set(0, &pose.centre, sin_cos, readings);
        self.lanes.run(&st)
    }

    /// [`Setup::euler_row`] by `euler_at`, every check in its place: a sample the lanes found
    /// unfit (not finite, singular) gets its error, or its row when it is fit after all.
    fn euler_row_checked(&self, pose: &Pose, readings: &Readings) -> Result<EulerRow, EulerError> {
        let rot = pose.rotation();
        let (sol, bg) = euler_at(
            &self.gradiometer,
            pose,
            &rot,
            readings,
            &self.background,
            OffsetHandling::FirstOrder(&self.correction),
        )?;
        // In the gradiometer frame, where Euler's answer is: the source at −r from the centre.
        let local = Dipole::new(-sol.offset, sol.moment);
        Ok(EulerRow {
            euler: SourceEstimate::from_euler_rotated(&sol, pose, &rot),
            residual_nt: reading_residual_local_nt(&self.gradiometer, readings, &local, &bg),
        })
    }

    /// One sample's estimate.
    pub fn estimate(&self, pose: &Pose, readings: &Readings) -> Estimate {
        let row = match self.euler_row(pose, readings) {
            Ok(row) => row,
            Err(e) => return euler_failure(e),
        };
        let mut est = row.estimate();
        if self.method == Method::Nonlinear {
            self.refine(&mut est, &row, pose, readings);
        }
        est.sanitized()
    }

    /// The outcome of Euler's checked path for one sample.
    fn checked_outcome(&self, pose: &Pose, readings: &Readings) -> Outcome {
        match self.euler_row_checked(pose, readings) {
            Ok(row) if row.is_finite() => Outcome::Located(row.located()),
            Ok(row) => Outcome::Other(Box::new(row.estimate().sanitized()), false),
            Err(e) => Outcome::Other(Box::new(euler_failure(e)), e == EulerError::NonFinite),
        }
    }

    /// The outcomes of samples `from..to`, in order, each given to `visit(i, outcome)`. Euler
    /// runs [`BATCH`] samples at a time in vector lanes (the rest one lane each), a sample the
    /// lanes find unfit by the checked path; the nonlinear method sample by sample
    /// ([`Setup::estimate`]).
    pub(crate) fn outcomes(
        &self,
        from: usize,
        to: usize,
        sample: &impl Fn(usize) -> (Pose, Readings),
        mut visit: impl FnMut(usize, Outcome),
    ) {
        if self.method == Method::Nonlinear {
            for i in from..to {
                let (p, r) = sample(i);
                visit(i, Outcome::Other(Box::new(self.estimate(&p, &r)), false));
            }
            return;
        }
        let mut rotations = Rotations::default();
        let whole = from + (to - from) / BATCH * BATCH;
        if whole > from {
            // Made only for a batch: a kilobyte to set up is much of a one-sample job.
            let mut st = StationLanes::<BATCH>::default();
            let mut kept = [(Pose::new(Vec3::zeros(), 0.0), [Vec3::zeros(); 4]); BATCH];
            for first in (from..whole).step_by(BATCH) {
                for (l, k) in kept.iter_mut().enumerate() {
                    *k = sample(first + l);
                    st.set(l, &k.0.centre, rotations.of(&k.0), &k.1);
                }
                let out = run_batch(&self.lanes, &st);
                for (l, (p, r)) in kept.iter().enumerate() {
                    visit(first + l, self.lane_outcome(&out, l, p, r));
                }
            }
        }
        // The rest one lane each (a small job is one sample: no padding to a batch).
        for i in whole..to {
            let (p, r) = sample(i);
            let out = self.one_lane(&p, rotations.of(&p), &r);
            visit(i, self.lane_outcome(&out, 0, &p, &r));
        }
    }

    /// Lane `l` of `out` (station `pose`, `readings`) as an outcome.
    #[inline(always)]
    fn lane_outcome<const L: usize>(
        &self,
        out: &EulerOut<L>,
        l: usize,
        pose: &Pose,
        readings: &Readings,
    ) -> Outcome {
        if out.ok[l] {
            // What `EulerRow::lane(out, l).located()` gives, without the vectors between.
            let (position, moment) = out.source(l);
            Outcome::Located(Located {
                position,
                moment,
                range: out.range.0[l],
                condition_number: out.condition_number.0[l],
                residual_nt: finite(out.residual_rms.0[l] * (1.0 / NT)),
            })
        } else {
            self.checked_outcome(pose, readings)
        }
    }

    /// The nonlinear fit started from Euler's answer, in place of it in `est`.
    fn refine(&self, est: &mut Estimate, row: &EulerRow, pose: &Pose, readings: &Readings) {
        let start = Dipole::new(row.euler.position, row.euler.moment);
        match fit_sample(
            &self.gradiometer,
            pose,
            readings,
            &self.background,
            &start,
            self.sigma,
        ) {
            Ok(fit)
                if fit
                    .source
                    .position
                    .iter()
                    .chain(fit.source.moment.iter())
                    .all(|v| v.is_finite()) =>
            {
                est.source_position_m = Some(arr(&fit.source.position));
                est.moment_am2 = Some(arr(&fit.source.moment));
                est.range_m = Some((pose.centre - fit.source.position).norm());
                est.position_std_m = std3(&fit.position_std);
                est.moment_std_am2 = std3(&fit.moment_std);
                est.diagnostics.residual_rms_nt = finite(fit.residual_rms / NT);
                est.diagnostics.iterations =
                    Some(u32::try_from(fit.iterations).unwrap_or(u32::MAX));
                est.diagnostics.converged = Some(fit.converged);
                if !fit.converged {
                    est.status = Status::Failed;
                    est.diagnostics.message = Some("the nonlinear fit did not converge".into());
                }
            }
            Ok(_) => {
                est.status = Status::Failed;
                est.diagnostics.converged = Some(false);
                est.diagnostics.message =
                    Some("the nonlinear fit diverged; the Euler estimate is shown".into());
            }
            Err(e) => {
                est.status = Status::Failed;
                est.diagnostics.message = Some(e.to_string());
            }
        }
    }

    /// The estimates of samples `sample(0..n)`, in order.
    pub fn estimates_by(
        &self,
        n: usize,
        sample: impl Fn(usize) -> (Pose, Readings) + Sync,
        ctx: &JobContext,
    ) -> Result<Vec<Estimate>, JobError> {
        let runs = self.map_runs(n, RUN, ctx, |from, to| {
            let mut run = Vec::with_capacity(to - from);
            self.outcomes(from, to, &sample, |_, o| run.push(o.into_estimate()));
            Ok(run)
        })?;
        let mut estimates = Vec::with_capacity(n);
        for run in runs {
            estimates.extend(run);
        }
        Ok(estimates)
    }

    /// `f(from, to)` for every run `from..to` of `len` of the samples `0..n` (their outcomes
    /// are [`Setup::outcomes`]). Runs go in parallel when there are several; the results come
    /// in order. The deadline is checked before each run.
    pub fn map_runs<T: Send>(
        &self,
        n: usize,
        len: usize,
        ctx: &JobContext,
        f: impl Fn(usize, usize) -> Result<T, JobError> + Sync,
    ) -> Result<Vec<T>, JobError> {
        let len = len.max(1);
        let run = |from: usize| {
            ctx.check_deadline()?;
            f(from, (from + len).min(n))
        };
        if n <= len {
            return Ok(vec![run(0)?]);
        }
        (0..n).into_par_iter().step_by(len).map(run).collect()
    }

    /// The estimates of samples `sample(0..n)` as columns, written run by run in parallel
    /// into columns made once; messages name samples from `first`. `check(from, to)` judges
    /// the input of samples `from..to` (their finiteness); its error is the job's. Euler finds
    /// a sample's numbers not finite on its way (`EulerError::NonFinite`, which every non-finite
    /// position, heading or reading gives), so for it `check` runs only for a run in which
    /// Euler found one, after the run; for the nonlinear method, before each run.
    pub fn estimate_columns_by(
        &self,
        n: usize,
        sample: impl Fn(usize) -> (Pose, Readings) + Sync,
        check: impl Fn(usize, usize) -> Result<(), JobError> + Sync,
        first: usize,
        ctx: &JobContext,
    ) -> Result<EstimateColumns, JobError> {
        let mut out = EstimateColumns::filled(n, self.method == Method::Nonlinear);
        let mut rest = out.view_mut();
        let mut runs = Vec::with_capacity(n.div_ceil(RUN));
        while rest.len() > 0 {
            let from = n - rest.len();
            runs.push((from, rest.split_front(RUN.min(rest.len()))));
        }
        let run = |(from, mut cols): (usize, ColumnsMut<'_>)| {
            ctx.check_deadline()?;
            let to = from + cols.len();
            if self.method == Method::Nonlinear {
                check(from, to)?;
            }
            let (mut messages, mut non_finite) = (vec![], false);
            self.outcomes(from, to, &sample, |i, outcome| {
                let j = i - from;
                let message = match outcome {
                    Outcome::Located(l) => {
                        cols.set_located(
                            j,
                            l.position,
                            l.moment,
                            l.range,
                            l.condition_number,
                            l.residual_nt.unwrap_or(f64::NAN),
                        );
                        None
                    }
                    Outcome::Other(e, nf) => {
                        non_finite |= nf;
                        cols.set(j, *e)
                    }
                };
                if let Some(message) = message {
                    messages.push(IndexedMessage {
                        index: (first + i) as u64,
                        message,
                    });
                }
            });
            if non_finite {
                check(from, to)?;
            }
            Ok::<_, JobError>(messages)
        };
        let messages: Vec<Vec<IndexedMessage>> = if runs.len() > 1 {
            runs.into_par_iter().map(run).collect::<Result<_, _>>()?
        } else {
            runs.into_iter().map(run).collect::<Result<_, _>>()?
        };
        out.messages = messages.concat();
        Ok(out)
    }
}

/// sin θ and cos θ (`Pose::sin_cos`) of the last heading asked for: a survey line keeps its
/// heading, and sin/cos is the dearest part of a pose. The same heading, bit for bit, gives the
/// same pair.
#[derive(Default)]
struct Rotations {
    last: Option<(u64, (f64, f64))>,
}

impl Rotations {
    fn of(&mut self, pose: &Pose) -> (f64, f64) {
        let bits = pose.heading_deg.to_bits();
        if self.last.is_some_and(|(b, _)| b != bits) {
            self.last = None;
        }
        self.last.get_or_insert_with(|| (bits, pose.sin_cos())).1
    }
}

/// Euler's answer for one sample (world frame) and the RMS of its readings' residual, nT (not
/// finite when the numbers overflow).
struct EulerRow {
    euler: SourceEstimate,
    residual_nt: f64,
}

impl EulerRow {
    /// Position, moment and range all finite: what a reported source needs.
    fn is_finite(&self) -> bool {
        let e = &self.euler;
        e.position
            .iter()
            .chain(e.moment.iter())
            .all(|x| x.is_finite())
            && e.range.is_finite()
    }

    fn estimate(&self) -> Estimate {
        Estimate::located(&self.euler, finite(self.residual_nt))
    }

    /// The located estimate of a row whose numbers are finite ([`EulerRow::is_finite`]).
    fn located(&self) -> Located {
        let e = &self.euler;
        Located {
            position: arr(&e.position),
            moment: arr(&e.moment),
            range: e.range,
            condition_number: e.condition_number,
            residual_nt: finite(self.residual_nt),
        }
    }

    /// Lane `l` of the lanes' answer.
    fn lane<const L: usize>(out: &EulerOut<L>, l: usize) -> Self {
        let (position, moment) = out.source(l);
        Self {
            euler: SourceEstimate {
                position: position.into(),
                moment: moment.into(),
                range: out.range.0[l],
                condition_number: out.condition_number.0[l],
            },
            residual_nt: out.residual_rms.0[l] * (1.0 / NT),
        }
    }
}

/// A located Euler estimate (the columns and the JSON writer take it without an [`Estimate`]):
/// position m and moment A·m², world; range m; condition number; residual nT (`None` when it
/// is not finite). Every number but the residual is finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Located {
    pub position: V3,
    pub moment: V3,
    pub range: f64,
    pub condition_number: f64,
    pub residual_nt: Option<f64>,
}

/// One sample's outcome.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Outcome {
    Located(Located),
    /// Any other estimate (boxed: rare for Euler), and whether Euler found a number of the
    /// sample not finite.
    Other(Box<Estimate>, bool),
}

impl Outcome {
    /// The estimate, as [`Setup::estimate`] gives it.
    pub(crate) fn into_estimate(self) -> Estimate {
        match self {
            Outcome::Located(l) => Estimate::located(
                &SourceEstimate {
                    position: l.position.into(),
                    moment: l.moment.into(),
                    range: l.range,
                    condition_number: l.condition_number,
                },
                l.residual_nt,
            ),
            Outcome::Other(e, _) => *e,
        }
    }
}

/// The estimate of a sample Euler could not invert.
fn euler_failure(e: EulerError) -> Estimate {
    let (status, condition) = match e {
        EulerError::Singular { condition_number } => (Status::Singular, finite(condition_number)),
        EulerError::NonFinite => (Status::Failed, None),
    };
    Estimate::without_source(
        status,
        Diagnostics {
            tensor_condition_number: condition,
            message: Some(e.to_string()),
            ..Diagnostics::default()
        },
    )
}

/// The samples of a validated job, as they came.
enum Input {
    Rows(Vec<SampleSpec>),
    Columns(SampleColumns),
}

/// A validated localize job: what is left is the work on its samples, which are read from the
/// request as they are needed (in SI) rather than copied out first.
pub struct Prepared {
    pub setup: Setup,
    input: Input,
    joint: bool,
    estimate_background: bool,
}

impl Prepared {
    pub fn len(&self) -> usize {
        match &self.input {
            Input::Rows(r) => r.len(),
            Input::Columns(c) => c.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The samples came as columns (the answer then goes as columns).
    pub fn is_columnar(&self) -> bool {
        matches!(self.input, Input::Columns(_))
    }

    /// Sample `i`: centre m and heading, world; readings T, sensor frame.
    #[inline]
    pub fn sample(&self, i: usize) -> (Pose, Readings) {
        match &self.input {
            Input::Rows(r) => super::sample_si(&r[i]),
            Input::Columns(c) => c.sample_si(i),
        }
    }

    /// The joint fit, when asked for.
    pub fn joint(&self, ctx: &JobContext) -> Result<Option<JointFit>, JobError> {
        if !self.joint {
            return Ok(None);
        }
        ctx.check_deadline()?;
        let samples: Vec<(Pose, Readings)> = (0..self.len()).map(|i| self.sample(i)).collect();
        joint_fit(&self.setup, &samples, self.estimate_background).map(Some)
    }
}

/// Validate a localize request (taken by value so that its samples are freed once validated).
pub fn prepare(req: LocalizeRequest, ctx: &JobContext) -> Result<Prepared, JobError> {
    let setup = Setup::new(
        &req.gradiometer,
        req.method,
        req.background_nt,
        req.sigma_nt,
        "",
        TITLE,
    )?;
    let mut c = Check::default();
    let (n, pointer) = match &req.sample_columns {
        Some(cols) => {
            if !req.samples.is_empty() {
                c.fail(
                    "/sample_columns",
                    "give samples or sample_columns, not both",
                );
            }
            cols.check_shape(&mut c, "/sample_columns");
            (cols.len(), "/sample_columns")
        }
        None => (req.samples.len(), "/samples"),
    };
    c.count(
        pointer,
        n,
        1,
        ctx.limits.max_samples,
        "samples",
        "--max-samples",
    );
    if req.estimate_background && !req.joint {
        c.fail(
            "/estimate_background",
            "needs joint = true: the background is a parameter of the joint fit",
        );
    }
    if req.joint && n > ctx.limits.max_joint_samples {
        c.fail(
            pointer,
            format!(
                "a joint fit takes at most {} samples (limit --max-joint-samples), got {n}",
                ctx.limits.max_joint_samples,
            ),
        );
    }
    c.finish(TITLE)?;
    let (joint, estimate_background) = (req.joint, req.estimate_background);
    super::record_job_samples(super::JobKind::Localize, n);
    // Every number finite is all a sample needs: checked in one pass, and when a number is not,
    // a field-by-field pass names it. The samples are then read straight into the estimates.
    let input = match req.sample_columns {
        // Checked run by run as the estimates read them (`localize`).
        Some(cols) => Input::Columns(cols),
        None => {
            if !super::all_finite(&req.samples) {
                setup.samples(&req.samples, "/samples", 0, TITLE)?;
            }
            Input::Rows(req.samples)
        }
    };
    Ok(Prepared {
        setup,
        input,
        joint,
        estimate_background,
    })
}

/// Run a localize job.
pub fn localize(req: LocalizeRequest, ctx: &JobContext) -> Result<LocalizeResponse, JobError> {
    let job = prepare(req, ctx)?;
    let (n, by) = (job.len(), |i| job.sample(i));
    let (estimates, estimate_columns) = match &job.input {
        Input::Columns(cols) => {
            let check = |from, to| cols.check_range(from, to, "/sample_columns", TITLE);
            let columns = job.setup.estimate_columns_by(n, by, check, 0, ctx)?;
            (Vec::new(), Some(columns))
        }
        Input::Rows(_) => (job.setup.estimates_by(n, by, ctx)?, None),
    };
    Ok(LocalizeResponse {
        estimates,
        estimate_columns,
        joint: job.joint(ctx)?,
    })
}

fn joint_fit(
    setup: &Setup,
    samples: &[(Pose, Readings)],
    estimate_background: bool,
) -> Result<JointFit, JobError> {
    let (poses, readings): (Vec<Pose>, Vec<Readings>) = samples.iter().copied().unzip();
    let mode = if estimate_background {
        BackgroundMode::Estimate {
            initial: setup.background,
        }
    } else {
        BackgroundMode::Known(setup.background)
    };
    let fit = fit_joint(
        &setup.gradiometer,
        &poses,
        &readings,
        mode,
        None,
        setup.sigma,
    )
    .map_err(|e| match e {
        PhysicsError::BadStart(why) => JobError::field(
            TITLE,
            "/samples",
            format!("the joint fit cannot start: {why}"),
        ),
        other => JobError::field(TITLE, "/samples", other.to_string()),
    })?;
    let finite3 = |v: &Vec3| v.iter().all(|x| x.is_finite());
    if !finite3(&fit.source.position) || !finite3(&fit.source.moment) || !finite3(&fit.background) {
        return Err(JobError::field(
            TITLE,
            "/samples",
            "the joint fit diverged: the samples do not determine one dipole",
        ));
    }
    let nt = |v: &Vec3| [v.x / NT, v.y / NT, v.z / NT];
    Ok(JointFit {
        source_position_m: arr(&fit.source.position),
        moment_am2: arr(&fit.source.moment),
        position_std_m: std3(&fit.position_std),
        moment_std_am2: std3(&fit.moment_std),
        background_nt: nt(&fit.background),
        background_std_nt: fit
            .background_std
            .as_ref()
            .and_then(std3)
            .map(|s| [s[0] / NT, s[1] / NT, s[2] / NT]),
        residual_rms_nt: finite(fit.residual_rms / NT).unwrap_or(f64::MAX),
        iterations: u32::try_from(fit.iterations).unwrap_or(u32::MAX),
        converged: fit.converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::Limits;

    /// The residual taken in the gradiometer frame from Euler's own answer is the one of the
    /// world-frame estimate, rotated back (`reading_residual_nt`), to rounding.
    #[test]
    fn the_residual_in_the_gradiometer_frame_is_the_world_frames() {
        let base: LocalizeRequest =
            serde_json::from_str(include_str!("../../examples/localize.json")).unwrap();
        let r0 = base.samples[0];
        let setup = Setup::new(
            &base.gradiometer,
            Method::Euler,
            Some([30.0, -20.0, 45.0]),
            None,
            "",
            "t",
        )
        .unwrap();
        for i in 0..50 {
            let spec = SampleSpec {
                position_m: [i as f64 - 25.0, 20.0, 100.0],
                heading_deg: 37.0 * i as f64,
                readings_nt: r0
                    .readings_nt
                    .map(|r| r.map(|x| x * (1.0 + 0.02 * i as f64))),
            };
            let (p, r) = super::super::sample_si(&spec);
            let row = setup.euler_row(&p, &r).unwrap();
            let e = &row.euler;
            let world = super::super::reading_residual_nt(
                &setup.gradiometer,
                &p,
                &p.rotation(),
                &r,
                &Dipole::new(e.position, e.moment),
                &setup.background,
            );
            assert!(row.residual_nt > 0.0);
            assert!(
                (row.residual_nt - world).abs() <= 1e-9 * world.max(1e-3),
                "{i}: {} vs {world}",
                row.residual_nt
            );
        }
    }

    /// Columns written straight (a located Euler estimate) are the columns of the estimates
    /// written one by one through `Estimate`: located and singular samples, Euler and
    /// nonlinear.
    #[test]
    fn the_columns_fast_path_writes_what_the_estimates_say() {
        let base: LocalizeRequest =
            serde_json::from_str(include_str!("../../examples/localize.json")).unwrap();
        let r0 = base.samples[0];
        let samples: Vec<(Pose, Readings)> = (0..200)
            .map(|i| {
                let f = match i % 7 {
                    3 => 0.0,   // nothing read: singular
                    5 => 1e300, // the determinant overflows: singular too
                    _ => 1.0 + 0.01 * i as f64,
                };
                let spec = SampleSpec {
                    position_m: [i as f64, 20.0, 100.0],
                    // Runs of three equal headings: the rotation is kept, then changed.
                    heading_deg: 11.0 * (i / 3) as f64,
                    readings_nt: r0.readings_nt.map(|r| r.map(|x| x * f)),
                };
                super::super::sample_si(&spec)
            })
            .collect();
        let ctx = JobContext::new(Limits::default());
        for method in [Method::Euler, Method::Nonlinear] {
            let setup = Setup::new(&base.gradiometer, method, None, None, "", "t").unwrap();
            let by = |i: usize| samples[i];
            let fast = setup
                .estimate_columns_by(200, by, |_, _| Ok(()), 10, &ctx)
                .unwrap();
            let mut slow = EstimateColumns::filled(200, method == Method::Nonlinear);
            let mut view = slow.view_mut();
            let mut messages = vec![];
            for (i, (p, r)) in samples.iter().enumerate() {
                if let Some(message) = view.set(i, setup.estimate(p, r)) {
                    messages.push(IndexedMessage {
                        index: 10 + i as u64,
                        message,
                    });
                }
            }
            slow.messages = messages;
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(fast.status, slow.status);
            assert_eq!(bits(&fast.source_position_m), bits(&slow.source_position_m));
            assert_eq!(bits(&fast.moment_am2), bits(&slow.moment_am2));
            assert_eq!(bits(&fast.range_m), bits(&slow.range_m));
            assert_eq!(
                bits(&fast.tensor_condition_number),
                bits(&slow.tensor_condition_number)
            );
            assert_eq!(bits(&fast.residual_rms_nt), bits(&slow.residual_rms_nt));
            assert_eq!(bits(&fast.position_std_m), bits(&slow.position_std_m));
            assert_eq!(fast.iterations, slow.iterations);
            assert_eq!(fast.messages, slow.messages);
            // Both kinds are there, and every singular sample has its message.
            let count = |s: Status| fast.status.iter().filter(|x| **x == s).count();
            assert!(count(Status::Ok) > 100, "{method:?}");
            assert_eq!(count(Status::Singular), 29 + 28, "{method:?}");
            assert!(fast.messages.len() >= 29 + 28);
        }
    }

    /// A number of the columns that is not finite fails the job naming it, wherever it is
    /// (first sample, a run in the middle, the last sample; each column), for both methods;
    /// Euler meets it on its way, the nonlinear method's runs are checked before they start.
    #[test]
    fn a_non_finite_column_number_fails_the_job_naming_it() {
        let mut base: LocalizeRequest =
            serde_json::from_str(include_str!("../../examples/localize.json")).unwrap();
        let n = 300;
        let specs: Vec<SampleSpec> = (0..n)
            .map(|i| SampleSpec {
                position_m: [i as f64 - 150.0, 20.0, 100.0],
                heading_deg: 5.0,
                ..base.samples[0]
            })
            .collect();
        base.sample_columns = Some(SampleColumns::from_samples(&specs));
        base.samples.clear();
        let ctx = JobContext::new(Limits::default());
        for method in [Method::Euler, Method::Nonlinear] {
            let mut ok = base.clone();
            ok.method = method;
            let out = localize(ok, &ctx).unwrap();
            assert_eq!(out.estimate_columns.map(|c| c.len()), Some(n));
            for (column, index) in [
                ("position_m", 0),
                ("heading_deg", 130),
                ("readings_nt", 12 * (n - 1) + 11),
                ("readings_nt", 12 * 77 + 4),
            ] {
                for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    let mut req = base.clone();
                    req.method = method;
                    if let Some(cols) = req.sample_columns.as_mut() {
                        let c = match column {
                            "position_m" => &mut cols.position_m,
                            "heading_deg" => &mut cols.heading_deg,
                            _ => &mut cols.readings_nt,
                        };
                        c.make_mut()[index] = bad;
                    }
                    let e = localize(req, &ctx).unwrap_err();
                    let at: Vec<&str> = e.errors.iter().map(|f| f.pointer.as_str()).collect();
                    assert_eq!(
                        at,
                        [format!("/sample_columns/{column}/{index}")],
                        "{method:?} {bad}"
                    );
                }
            }
        }
    }

    /// The kept sin and cos are the pose's own, bit for bit, and follow a change of heading.
    #[test]
    fn the_kept_rotation_is_the_poses() {
        let mut kept = Rotations::default();
        for h in [0.0, 0.0, -0.0, 30.0, 30.0, 1e-300, f64::NAN, 30.0] {
            let pose = Pose::new(Vec3::zeros(), h);
            let (s, c) = pose.sin_cos();
            let (ks, kc) = kept.of(&pose);
            assert_eq!(
                (ks.to_bits(), kc.to_bits()),
                (s.to_bits(), c.to_bits()),
                "{h}"
            );
        }
    }
}
