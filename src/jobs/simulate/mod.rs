//! `simulate`: readings of the real instrument (offsets included) along a line or at a list of
//! stations, optional seeded noise and background, and — by default — what Euler with the
//! nominal geometry makes of them, with its error against the truth (the paper's Fig 4b when
//! the offsets are not zero).

pub mod picture;
pub mod request;

pub use request::*;

use rayon::prelude::*;
use std::collections::HashMap;

use super::spec::{Angles, LineId, arr, v3};
use super::survey::{
    self, BackgroundSpec, Batch, MAX_LAG_S, MIN_SIGMA_NT, NoiseModelSpec, Setup, Terms, window,
};
use super::{Check, Estimate, GradiometerSpec, JobContext, JobError, Status, T_PER_NT, V3};
use crate::physics::gradiometer::{centre_field, tensor_from_readings};
use crate::physics::sensitivity::instrument_location_error;
use crate::physics::survey::{
    PlatformNoise, PositionNoise, add_noise, platform_draws, position_draws,
};
use crate::physics::{
    CrossGradiometer, Dipole, FieldModel, Noise, PhysicsError, Pose, Readings, Vec3, line_stations,
};

const TITLE: &str = "invalid simulate request";
/// Samples per parallel chunk; the deadline is checked between chunks.
const CHUNK: usize = 8192;

struct Simulation {
    gradiometer: CrossGradiometer,
    model: FieldModel,
    /// The true poses.
    stations: Vec<Pose>,
    /// Per station, whether the request gave an attitude (the answer echoes it as given).
    attitude_given: Vec<bool>,
    /// Per station, its line (`lines`).
    lines: Vec<Option<LineId>>,
    /// Per station, its time, s (with `speed_m_s`).
    times: Option<Vec<f64>>,
    /// Ḃ0, T/s, world.
    drift: Vec3,
    noise: Option<Noise>,
    platform: Option<PlatformNoise>,
    /// The reported centres' error, and the reported headings' bias (degrees).
    positions: Option<PositionNoise>,
    heading_bias_deg: f64,
    /// The readings' lag, s, and the poses where they were taken (with a lag).
    lag: f64,
    taken: Option<Vec<Pose>>,
}

/// The stations of `lines`, line by line, with each one's line id; pointers under `/lines`.
fn survey_lines(
    c: &mut Check,
    l: &LinesSpec,
    max: usize,
) -> (Vec<Pose>, Vec<Option<LineId>>, bool) {
    let start = c.finite3(|| "/lines/start_m".into(), &l.start_m);
    let end = c.finite3(|| "/lines/end_m".into(), &l.end_m);
    let angles = c.angles(&|| "/lines".into(), l.heading_deg, l.attitude_deg);
    let count = usize::try_from(l.count).unwrap_or(usize::MAX);
    let points = usize::try_from(l.points).unwrap_or(usize::MAX);
    c.count("/lines/count", count, 1, max, "lines", "--max-samples");
    c.count("/lines/points", points, 1, max, "points", "--max-samples");
    if !(l.spacing_m.is_finite() && l.spacing_m > 0.0) {
        c.fail("/lines/spacing_m", "must be a finite number > 0 (m)");
    }
    if count.saturating_mul(points) > max {
        c.fail(
            "/lines",
            format!(
                "count x points: at most {max} stations per request (limit --max-samples), \
                 got {}",
                count.saturating_mul(points)
            ),
        );
    }
    let along = end - start;
    let across = Vec3::new(-along.y, along.x, 0.0);
    if count > 1 && across.norm() == 0.0 {
        c.fail(
            "/lines",
            "start_m and end_m must differ horizontally: the lines are spaced across it",
        );
    }
    if !c.ok() {
        return (vec![], vec![], false);
    }
    let step = if count > 1 {
        across.normalize() * l.spacing_m
    } else {
        Vec3::zeros()
    };
    let mut poses = Vec::with_capacity(count * points);
    let mut ids = Vec::with_capacity(count * points);
    for j in 0..count {
        let shift = step * j as f64;
        let line = line_stations(start + shift, end + shift, points, 0.0).unwrap_or_default();
        let id = i64::try_from(j).ok().map(LineId::Number);
        ids.extend(std::iter::repeat_n(id, line.len()));
        poses.extend(line.into_iter().map(|p| angles.pose(p.centre)));
    }
    (poses, ids, matches!(angles, Angles::Attitude(_)))
}

fn validate(req: &SimulateRequest, ctx: &JobContext) -> Result<Simulation, JobError> {
    let mut c = Check::default();
    let gradiometer = c.gradiometer(|| "/gradiometer".into(), &req.gradiometer);
    let sources = match (&req.source, &req.sources) {
        (Some(s), None) => vec![c.dipole("/source", s)],
        (None, Some(list)) => {
            c.count(
                "/sources",
                list.len(),
                1,
                MAX_SOURCES,
                "sources",
                "of the service",
            );
            list.iter()
                .enumerate()
                .map(|(i, s)| c.dipole(&format!("/sources/{i}"), s))
                .collect()
        }
        _ => {
            c.fail("/source", "give exactly one of source and sources");
            c.fail("/sources", "give exactly one of sources and source");
            vec![]
        }
    };
    let background = req
        .background_nt
        .map(|b| c.finite3(|| "/background_nt".into(), &b) * T_PER_NT)
        .unwrap_or_else(Vec3::zeros);
    let max = ctx.limits.max_samples;
    let mut lines = Vec::new();
    let (stations, attitude_given): (Vec<Pose>, Vec<bool>) =
        match (&req.line, &req.lines, &req.stations) {
            (Some(l), None, None) => {
                let start = c.finite3(|| "/line/start_m".into(), &l.start_m);
                let end = c.finite3(|| "/line/end_m".into(), &l.end_m);
                let angles = c.angles(&|| "/line".into(), l.heading_deg, l.attitude_deg);
                let n = usize::try_from(l.points).unwrap_or(usize::MAX);
                c.count("/line/points", n, 1, max, "points", "--max-samples");
                let poses: Vec<Pose> = if c.ok() {
                    line_stations(start, end, n, 0.0)
                        .unwrap_or_default()
                        .into_iter()
                        .map(|p| angles.pose(p.centre))
                        .collect()
                } else {
                    vec![]
                };
                let given = matches!(angles, Angles::Attitude(_));
                let flags = vec![given; poses.len()];
                (poses, flags)
            }
            (None, Some(l), None) => {
                let (poses, ids, given) = survey_lines(&mut c, l, max);
                lines = ids;
                let flags = vec![given; poses.len()];
                (poses, flags)
            }
            (None, None, Some(s)) => {
                c.count("/stations", s.len(), 1, max, "stations", "--max-samples");
                s.iter()
                    .enumerate()
                    .map(|(i, st)| {
                        let (pose, angles) = c.pose(
                            &|| format!("/stations/{i}"),
                            &st.position_m,
                            st.heading_deg,
                            st.attitude_deg,
                        );
                        (pose, matches!(angles, Angles::Attitude(_)))
                    })
                    .unzip()
            }
            _ => {
                c.fail("/line", "give exactly one of line, lines and stations");
                (vec![], vec![])
            }
        };
    lines.resize(stations.len(), None);
    let at_least_zero = |c: &mut Check, name: &str, x: Option<f64>| {
        let x = x.unwrap_or(0.0);
        if !(x.is_finite() && x >= 0.0) {
            c.fail(format!("/noise/{name}"), "must be a finite number >= 0");
        }
        x
    };
    let (noise, platform) = match req.noise {
        Some(n) => {
            if !n.sigma_nt.is_finite() || n.sigma_nt < 0.0 {
                c.fail("/noise/sigma_nt", "must be a finite number >= 0 (nT)");
            }
            let common = at_least_zero(&mut c, "sigma_common_nt", n.sigma_common_nt);
            let attitude = at_least_zero(&mut c, "attitude_sigma_deg", n.attitude_sigma_deg);
            let platform = (common > 0.0 || attitude > 0.0).then_some(PlatformNoise {
                sigma_common: common * T_PER_NT,
                attitude_sigma: attitude.to_radians(),
                seed: n.seed,
            });
            (
                Some(Noise {
                    sigma: n.sigma_nt * T_PER_NT,
                    seed: n.seed,
                }),
                platform,
            )
        }
        None => (None, None),
    };
    let times = req.speed_m_s.and_then(|v| {
        if !(v.is_finite() && v > 0.0) {
            c.fail("/speed_m_s", "must be a finite number > 0 (m/s)");
            return None;
        }
        let mut t = 0.0;
        let mut out = Vec::with_capacity(stations.len());
        for (i, p) in stations.iter().enumerate() {
            if i > 0 {
                t += (p.centre - stations[i - 1].centre).norm() / v;
            }
            out.push(t);
        }
        Some(out)
    });
    let (positions, heading_bias_deg) = match req.noise {
        Some(n) => navigation_draws(&mut c, &n, req.speed_m_s.is_some()),
        None => (None, 0.0),
    };
    let lag = req.noise.and_then(|n| n.lag_s).unwrap_or(0.0);
    if !(lag.is_finite() && lag.abs() <= MAX_LAG_S) {
        c.fail(
            "/noise/lag_s",
            format!("must be a finite number of seconds from -{MAX_LAG_S} to {MAX_LAG_S}"),
        );
    } else if lag != 0.0 && req.speed_m_s.is_none() {
        c.fail(
            "/noise/lag_s",
            "a lag moves each sample back along its line by its speed: give speed_m_s",
        );
    }
    let taken = match &times {
        Some(t) if lag != 0.0 && lag.is_finite() => {
            let mut ids: HashMap<Option<LineId>, usize> = HashMap::new();
            let numbers: Vec<usize> = lines
                .iter()
                .map(|l| {
                    let next = ids.len();
                    *ids.entry(*l).or_insert(next)
                })
                .collect();
            match crate::physics::lag::lagged(&stations, t, &numbers, lag) {
                Ok(poses) => Some(poses),
                Err(e) => {
                    c.fail(
                        "/noise/lag_s",
                        format!("{e}: two stations of a line coincide"),
                    );
                    None
                }
            }
        }
        _ => None,
    };
    let drift = match req.background_drift_nt_per_s {
        Some(d) => {
            let d = c.finite3(|| "/background_drift_nt_per_s".into(), &d) * T_PER_NT;
            if req.speed_m_s.is_none() {
                c.fail(
                    "/background_drift_nt_per_s",
                    "a drift needs the samples' times: give speed_m_s",
                );
            }
            d
        }
        None => Vec3::zeros(),
    };
    c.finish(TITLE)?;
    let gradiometer =
        gradiometer.ok_or_else(|| JobError::field(TITLE, "/gradiometer", "invalid gradiometer"))?;
    Ok(Simulation {
        gradiometer,
        model: FieldModel {
            dipoles: sources,
            background,
        },
        stations,
        attitude_given,
        lines,
        times,
        drift,
        noise,
        platform,
        positions,
        heading_bias_deg,
        lag,
        taken,
    })
}

/// The navigation errors `n` asks to draw, validated: the positions' (σ each finite and ≥ 0;
/// the correlation finite, > 0, with `position_sigma_m` and a clock) and the heading's bias
/// (finite).
fn navigation_draws(c: &mut Check, n: &NoiseSpec, timed: bool) -> (Option<PositionNoise>, f64) {
    let sigma = n.position_sigma_m.unwrap_or([0.0; 3]);
    if !sigma.iter().all(|s| s.is_finite() && *s >= 0.0) {
        c.fail(
            "/noise/position_sigma_m",
            "must be three finite numbers >= 0 (m: east, north, up)",
        );
    }
    if let Some(tau) = n.position_correlation_s {
        if !(tau.is_finite() && tau > 0.0) {
            c.fail(
                "/noise/position_correlation_s",
                "must be a finite number > 0 (s)",
            );
        } else if n.position_sigma_m.is_none() {
            c.fail(
                "/noise/position_correlation_s",
                "is the correlation of position_sigma_m's error: give position_sigma_m too",
            );
        } else if !timed {
            c.fail(
                "/noise/position_correlation_s",
                "a correlation in time needs the samples' times: give speed_m_s",
            );
        }
    }
    let bias = n.heading_bias_deg.unwrap_or(0.0);
    if !bias.is_finite() {
        c.fail(
            "/noise/heading_bias_deg",
            "must be a finite number (degrees)",
        );
    }
    let positions = (sigma.iter().any(|s| *s > 0.0)).then_some(PositionNoise {
        sigma: Vec3::from(sigma),
        correlation: n.position_correlation_s,
        seed: n.seed,
    });
    (positions, bias)
}

/// The most sources a simulate request may give.
pub const MAX_SOURCES: usize = 1000;

/// The source nearest `centre` (m, world): the one an estimate there is judged against.
fn nearest<'a>(sources: &'a [Dipole], centre: &Vec3) -> &'a Dipole {
    let d = |s: &Dipole| (s.position - centre).norm_squared();
    sources
        .iter()
        .min_by(|a, b| d(a).total_cmp(&d(b)))
        .unwrap_or(&sources[0])
}

/// What the estimates of a simulation are made with: the nominal gradiometer (Euler assumes
/// it), the request's method and window, and its noise and background as a localize job of
/// the same samples would take them; checked as that job checks them (pointers as the
/// request's own).
fn estimate_setup(req: &SimulateRequest) -> Result<Setup, JobError> {
    let noise = req
        .noise
        .filter(|n| n.sigma_nt >= MIN_SIGMA_NT)
        .map(|n| NoiseModelSpec {
            sigma_common_nt: n.sigma_common_nt,
            attitude_sigma_deg: n.attitude_sigma_deg,
            ..NoiseModelSpec::white(n.sigma_nt)
        });
    let background = req.background.or_else(|| {
        (!req.method.is_window()).then(|| BackgroundSpec::Known {
            field_nt: req.background_nt.unwrap_or([0.0; 3]),
            sigma_nt: None,
        })
    });
    let terms = Terms {
        background,
        noise,
        ..Terms::default()
    };
    let gradiometer = GradiometerSpec::nominal(req.gradiometer.half_baseline_m);
    let setup = Setup::new(&gradiometer, req.method, &terms, "", TITLE);
    let mut c = Check::default();
    if let Ok(s) = &setup {
        window::check_spec(&mut c, &req.window, s.drift);
    }
    if req.window.is_some() && !req.method.is_window() {
        c.fail(
            "/window",
            "is the window of a window method (euler_window, window)",
        );
    }
    JobError::either(setup, c.finish(TITLE))
}

/// Estimate `e` with its error against the source nearest the true pose, and what the
/// instrument's offsets and response predict of Euler's error there.
fn judged(plan: &Simulation, pose: &Pose, mut e: Estimate) -> Estimate {
    let truth = nearest(&plan.model.dipoles, &pose.centre);
    if let (Some(p), Some(m)) = (e.source_position_m, e.moment_am2) {
        let dp = truth.position - v3(&p);
        let dm = truth.moment - v3(&m);
        e.location_error_m = Some(dp.norm());
        e.moment_error_am2 = Some(dm.norm());
        e.location_error_vector_m = Some(arr(&dp));
        e.moment_error_vector_am2 = Some(arr(&dm));
    }
    if e.source_position_m.is_some()
        && (plan.gradiometer.has_offsets() || plan.gradiometer.response().is_some())
        && let Ok(p) = instrument_location_error(&plan.gradiometer, &plan.model, pose)
    {
        e.predicted_location_error_m = Some(p.norm());
        e.predicted_location_error_vector_m = Some(arr(&p));
    }
    e.sanitized()
}

fn nt3(v: &Vec3) -> V3 {
    [v.x / T_PER_NT, v.y / T_PER_NT, v.z / T_PER_NT]
}

/// The readings of station `i` beyond the model's: the background's drift at its time (in
/// each sensor's frame, through its gain) and the platform's common-mode draw.
fn add_drift_and_common(
    plan: &Simulation,
    i: usize,
    pose: &Pose,
    common: Option<&Vec3>,
    r: &mut Readings,
) {
    let drift = plan
        .times
        .as_ref()
        .map(|t| pose.rotation().transpose() * (plan.drift * (t[i] - plan.lag)));
    for (k, reading) in r.iter_mut().enumerate() {
        if let Some(d) = drift {
            *reading += match plan.gradiometer.response() {
                Some(resp) => resp.gain(k) * d,
                None => d,
            };
        }
        if let Some(c) = common {
            *reading += c;
        }
    }
}

/// The simulate job.
pub struct Simulate;

impl super::Job for Simulate {
    type Request = SimulateRequest;
    type Answer = SimulateResponse;
    const NAME: &'static str = "simulate";
    const INVALID: &'static str = TITLE;
    const SUMMARY: &'static str =
        "Simulate survey readings (offsets, noise, background) and Euler's estimates from them.";
    const ANSWER: &'static str =
        "Simulated samples and their estimates; with Accept: image/svg+xml, their picture";
    const EXAMPLE: Option<(&'static str, &'static str)> = Some((
        "paper_line",
        include_str!("../../../examples/simulate.json"),
    ));
    const RENDERS: &'static [&'static str] = &[crate::jobs::picture::SVG];

    /// A simulation has `line` or `stations`.
    fn exclusive_fields() -> Option<serde_json::Value> {
        Some(serde_json::json!([
            {"required": ["line"],
             "properties": {"line": {"type": "object"}, "stations": {"type": "null"}}},
            {"required": ["stations"],
             "properties": {"stations": {"type": "array"}, "line": {"type": "null"}}}
        ]))
    }

    fn run(req: SimulateRequest, ctx: &super::JobContext) -> Result<SimulateResponse, JobError> {
        simulate(req, ctx)
    }

    fn is_cheap(req: &SimulateRequest) -> bool {
        Self::size(req) <= 16
    }

    /// 4,500 bytes a station: a simulation of 200,000 stations answered in JSON (337 MB)
    /// peaked at 3.9 kB a station over the server at rest.
    fn held_by_request(req: &SimulateRequest) -> usize {
        Self::size(req).saturating_mul(4_500)
    }

    /// Line points, the points of every line of `lines`, and stations (the request is not
    /// validated yet: saturating).
    fn size(req: &SimulateRequest) -> usize {
        let points = req.line.map_or(0, |l| l.points);
        let lines = req.lines.map_or(0, |l| l.count.saturating_mul(l.points));
        let stations = req.stations.as_ref().map_or(0, Vec::len);
        usize::try_from(points.saturating_add(lines))
            .unwrap_or(usize::MAX)
            .saturating_add(stations)
    }

    fn render(
        req: &SimulateRequest,
        answer: &SimulateResponse,
        media: &str,
    ) -> Option<Result<String, JobError>> {
        (media == crate::jobs::picture::SVG).then(|| picture::survey(req, answer))
    }

    /// The samples, the bulk of the answer, encoded in parallel.
    fn answer_json(answer: &SimulateResponse) -> Result<Vec<bytes::Bytes>, JobError> {
        let mut out = vec![bytes::Bytes::from_static(b"{\"samples\":[")];
        out.extend(crate::json::array_chunks(&answer.samples).map_err(JobError::encoding)?);
        let mut tail = b"]".to_vec();
        if let Some(s) = &answer.summary {
            tail.extend_from_slice(b",\"summary\":");
            serde_json::to_writer(&mut tail, s).map_err(JobError::encoding)?;
        }
        tail.push(b'}');
        out.push(bytes::Bytes::from(tail));
        Ok(out)
    }
}

/// Run a simulate job.
pub fn simulate(req: SimulateRequest, ctx: &JobContext) -> Result<SimulateResponse, JobError> {
    let req = &req;
    let plan = validate(req, ctx)?;
    let mut readings = Vec::with_capacity(plan.stations.len());
    let taken = plan.taken.as_deref().unwrap_or(&plan.stations);
    for chunk in taken.chunks(CHUNK) {
        ctx.check_deadline()?;
        let part: Result<Vec<Readings>, (usize, PhysicsError)> = chunk
            .par_iter()
            .enumerate()
            .map(|(i, p)| {
                plan.gradiometer
                    .readings(&plan.model, p)
                    .map_err(|e| (i, e))
            })
            .collect();
        match part {
            Ok(r) => readings.extend(r),
            Err((i, e)) => {
                let index = readings.len() + i;
                let pointer = if req.stations.is_some() {
                    format!("/stations/{index}/position_m")
                } else if req.lines.is_some() {
                    "/lines".to_string()
                } else {
                    "/line".to_string()
                };
                // Finite inputs whose stations or fields are not: they overflow f64.
                let why = match e {
                    PhysicsError::NonFinite { .. } => {
                        format!("station {index}: {e}: the input is outside any physical range")
                    }
                    _ => format!("station {index}: {e}"),
                };
                return Err(JobError::field(TITLE, pointer, why));
            }
        }
    }
    if let Some(noise) = plan.noise {
        add_noise(&mut readings, noise)
            .map_err(|e| JobError::field(TITLE, "/noise/sigma_nt", e.to_string()))?;
    }
    let draws = plan
        .platform
        .map(|p| platform_draws(plan.stations.len(), p));
    let shifts = plan.positions.map(|noise| {
        let clock: Vec<f64> = match &plan.times {
            Some(t) => t.clone(),
            None => (0..plan.stations.len()).map(|i| i as f64).collect(),
        };
        position_draws(&clock, noise)
    });
    let h = plan.gradiometer.half_baseline();
    let mut samples = Vec::with_capacity(readings.len());
    for (first, poses) in (0..).step_by(CHUNK).zip(plan.stations.chunks(CHUNK)) {
        ctx.check_deadline()?;
        let part: Vec<SimulatedSample> = poses
            .par_iter()
            .enumerate()
            .map(|(j, p)| {
                let i = first + j;
                let draw = draws.as_ref().map(|d| d[i]);
                let mut r = readings[i];
                add_drift_and_common(&plan, i, p, draw.as_ref().map(|d| &d.0), &mut r);
                let t = tensor_from_readings(&r, h);
                let mut turned = draw
                    .filter(|d| d.1 != Vec3::zeros())
                    .map(|d| p.turned(&d.1));
                if plan.heading_bias_deg != 0.0 {
                    let [roll, pitch, heading] = turned.unwrap_or(*p).attitude_deg();
                    let bias = plan.heading_bias_deg;
                    turned = Some(Pose::with_attitude(p.centre, [roll, pitch, heading + bias]));
                }
                let shift = shifts.as_ref().map(|s| s[i]);
                let (heading_deg, attitude_deg, true_attitude_deg) = match turned {
                    Some(reported) => (None, Some(reported.attitude_deg()), Some(p.attitude_deg())),
                    None if plan.attitude_given[i] => (None, Some(p.attitude_deg()), None),
                    None => (Some(p.heading_deg), None, None),
                };
                SimulatedSample {
                    position_m: arr(&(p.centre + shift.unwrap_or_else(Vec3::zeros))),
                    heading_deg,
                    attitude_deg,
                    true_position_m: (shift.is_some() || plan.taken.is_some())
                        .then(|| arr(&taken[i].centre)),
                    true_attitude_deg,
                    line: plan.lines[i],
                    time_s: plan.times.as_ref().map(|t| t[i]),
                    readings_nt: std::array::from_fn(|k| nt3(&r[k])),
                    tensor_nt_per_m: std::array::from_fn(|i| nt3(&t.row(i).transpose())),
                    field_nt: nt3(&centre_field(&r)),
                    estimate: None,
                }
            })
            .collect();
        let finite = |v: &V3| v.iter().all(|x| x.is_finite());
        if let Some(i) = part.iter().position(|s| {
            !(s.readings_nt.iter().all(finite)
                && s.tensor_nt_per_m.iter().all(finite)
                && finite(&s.field_nt))
        }) {
            return Err(JobError::field(
                TITLE,
                if req.sources.is_some() {
                    "/sources"
                } else {
                    "/source/moment_am2"
                },
                format!(
                    "the field overflows at station {}: the input is outside any physical range",
                    samples.len() + i
                ),
            ));
        }
        samples.extend(part);
    }
    if req.skip_estimates {
        return Ok(SimulateResponse {
            samples,
            summary: None,
        });
    }
    if plan.drift != Vec3::zeros() && req.background.is_none() && !req.method.is_window() {
        return Err(JobError::field(
            TITLE,
            "/background_drift_nt_per_s",
            "a drifting background is not one known field: give a window method \
             (euler_window, window), which estimates it, or skip_estimates",
        ));
    }
    let setup = estimate_setup(req)?;
    let batch = Batch::rows(
        samples.iter().map(SimulatedSample::sample).collect(),
        "/samples",
        0,
        TITLE,
    );
    let estimates = survey::estimates(&setup, &batch, &req.window, ctx)?;
    for ((s, e), p) in samples.iter_mut().zip(estimates).zip(&plan.stations) {
        s.estimate = Some(judged(&plan, p, e));
    }
    let errors: Vec<(f64, f64)> = samples
        .iter()
        .filter_map(|s| s.estimate.as_ref())
        .filter(|e| matches!(e.status, Status::Ok | Status::Uncertain))
        .filter_map(|e| Some((e.location_error_m?, e.moment_error_am2?)))
        .collect();
    Ok(SimulateResponse {
        samples,
        summary: Summary::from_errors(&errors),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::Job;

    /// A survey of lines counts every line's points: `examples/survey.json`'s seven lines of
    /// 61 points are 427 stations (the samples its answer holds), not cheap, and held at
    /// 4,500 bytes a station.
    #[test]
    fn a_survey_of_lines_counts_every_point_of_every_line() {
        let req: SimulateRequest =
            serde_json::from_str(include_str!("../../../examples/survey.json")).unwrap();
        assert_eq!(Simulate::size(&req), 7 * 61);
        assert!(!Simulate::is_cheap(&req));
        assert_eq!(Simulate::held_by_request(&req), 427 * 4_500);
        let answer = simulate(req, &JobContext::new(crate::jobs::Limits::default())).unwrap();
        assert_eq!(answer.samples.len(), 427);
    }
}
