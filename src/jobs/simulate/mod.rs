//! `simulate`: readings of the real instrument (offsets included) along a line or at a list of
//! stations, optional seeded noise and background, and — by default — what Euler with the
//! nominal geometry makes of them, with its error against the truth (the paper's Fig 4b when
//! the offsets are not zero).

pub mod picture;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::spec::{Angles, LineId, arr, v3};
use super::survey::{
    self, BackgroundSpec, Batch, MIN_SIGMA_NT, Method, NoiseModelSpec, Setup, Terms, WindowSpec,
    window,
};
use super::{
    Check, DipoleSpec, Estimate, GradiometerSpec, JobContext, JobError, SampleSpec, Status,
    T_PER_NT, V3, schema,
};
use crate::physics::gradiometer::{centre_field, tensor_from_readings};
use crate::physics::sensitivity::instrument_location_error;
use crate::physics::survey::{
    PlatformNoise, PositionNoise, add_noise, platform_draws, position_draws,
};
use crate::physics::{
    CrossGradiometer, Dipole, FieldModel, Noise, PhysicsError, Pose, Readings, Vec3, line_stations,
};

/// A straight survey line: `points` stations evenly spaced from `start_m` to `end_m` inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LineSpec {
    /// First station, m, world.
    #[schema(value_type = schema::Vec3)]
    pub start_m: V3,
    /// Last station, m, world.
    #[schema(value_type = schema::Vec3)]
    pub end_m: V3,
    /// Number of stations, ≥ 1.
    #[serde(deserialize_with = "super::spec::whole_number")]
    #[schema(minimum = 1)]
    pub points: u64,
    /// Heading of every station, degrees, the gradiometer level. Default 0. Not with
    /// `attitude_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `[roll, pitch, heading]` of every station, degrees, as a sample's. Not with
    /// `heading_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub attitude_deg: Option<V3>,
}

/// Several parallel straight lines, flown one after another from `start_m` to `end_m`: line j
/// (0 ≤ j < `count`) is the first moved `j × spacing_m` across the line, horizontally, to its
/// left (ẑ × the line's direction), with `points` stations each.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LinesSpec {
    /// First station of line 0, m, world.
    #[schema(value_type = schema::Vec3)]
    pub start_m: V3,
    /// Last station of line 0, m, world.
    #[schema(value_type = schema::Vec3)]
    pub end_m: V3,
    /// Number of lines, ≥ 1.
    #[serde(deserialize_with = "super::spec::whole_number")]
    #[schema(minimum = 1)]
    pub count: u64,
    /// Distance between neighbouring lines, m, > 0.
    #[schema(exclusive_minimum = 0.0)]
    pub spacing_m: f64,
    /// Stations a line, ≥ 1.
    #[serde(deserialize_with = "super::spec::whole_number")]
    #[schema(minimum = 1)]
    pub points: u64,
    /// Heading of every station, degrees, the gradiometer level. Default 0. Not with
    /// `attitude_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `[roll, pitch, heading]` of every station, degrees. Not with `heading_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub attitude_deg: Option<V3>,
}

/// One station: centre (m, world) and heading or attitude (degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StationSpec {
    /// Centre of the gradiometer, m, world.
    #[schema(value_type = schema::Vec3)]
    pub position_m: V3,
    /// Heading about world Z, degrees, counter-clockwise seen from +Z; the gradiometer level.
    /// Default 0. Not with `attitude_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `[roll, pitch, heading]`, degrees, as a sample's. Not with `heading_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub attitude_deg: Option<V3>,
}

/// Seeded Gaussian noise: σ per axis per sensor, and a real platform's common-mode error and
/// attitude error.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NoiseSpec {
    /// σ, nT, ≥ 0.
    #[schema(minimum = 0.0, example = 0.001)]
    pub sigma_nt: f64,
    /// σ_c, nT, ≥ 0: one error vector per sample, N(0, σ_c²) per axis, added to all four
    /// sensors' readings. Default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 0.0)]
    pub sigma_common_nt: Option<f64>,
    /// σ_att, degrees, ≥ 0: each sample's reported attitude is the true one turned by δ,
    /// N(0, σ_att²) per axis of the gradiometer frame (R̂ = R·exp(δ×), δ× the cross-product
    /// matrix); the sample gives the reported attitude in `attitude_deg` and the truth in
    /// `true_attitude_deg`. Default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 0.0)]
    pub attitude_sigma_deg: Option<f64>,
    /// σ of the reported positions' error, m, world [east, north, up], each ≥ 0: each
    /// sample's `position_m` is its true centre (`true_position_m`) plus a first-order
    /// Gauss–Markov process on the survey's clock. Default none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Sigma3>)]
    pub position_sigma_m: Option<V3>,
    /// That process's correlation time, s (> 0; needs `speed_m_s` for the clock). Absent: one
    /// offset for the whole survey.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0)]
    pub position_correlation_s: Option<f64>,
    /// The reported heading's bias, degrees (finite): every sample's reported attitude is its
    /// true one (`true_attitude_deg`) turned about the vertical by this. Default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_bias_deg: Option<f64>,
    /// Seed of the ChaCha8 generator; the same seed gives the same readings. Default 0.
    #[serde(default, deserialize_with = "super::spec::whole_number")]
    #[schema(schema_with = schema::seed)]
    pub seed: u64,
}

/// Simulate a survey.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SimulateRequest {
    /// The real instrument, offsets and sensor response included (Euler's estimates assume
    /// the nominal instrument: no offsets, ideal sensors).
    pub gradiometer: GradiometerSpec,
    /// The source; give exactly one of `source` and `sources`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<DipoleSpec>,
    /// Several sources, whose fields add; each estimate's error is then against the source
    /// nearest the gradiometer's centre. Give exactly one of `source` and `sources`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(min_items = 1)]
    pub sources: Option<Vec<DipoleSpec>>,
    /// A straight line; give exactly one of `line`, `lines` and `stations`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<LineSpec>,
    /// Several parallel lines (a survey); each sample then has its `line`, 0, 1, …
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lines: Option<LinesSpec>,
    /// A list of stations; give exactly one of `line`, `lines` and `stations`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(min_items = 1)]
    pub stations: Option<Vec<StationSpec>>,
    /// Seeded Gaussian reading noise; absent means none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseSpec>,
    /// Uniform background field added to every reading, nT, world (at time 0, with a drift).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_nt: Option<V3>,
    /// The background's rate of change, nT/s, world: the field at a sample is
    /// `background_nt` + `time_s` × this. Needs `speed_m_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_drift_nt_per_s: Option<V3>,
    /// The platform's speed, m/s (> 0): each sample gets `time_s`, the distance travelled
    /// from the first station over the speed (between lines, the straight way from one line's
    /// end to the next one's start).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0)]
    pub speed_m_s: Option<f64>,
    /// The estimates' method, as localize's (default `euler`), on the samples as answered
    /// (reported attitudes, times, lines) with the nominal instrument and the noise model of
    /// `noise`.
    #[serde(default)]
    pub method: Method,
    /// What the estimates take the background to be, as localize's. Default: the window
    /// methods estimate it; the per-sample methods are given `background_nt` as known (a
    /// drifting background is then refused: it is not one known field).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub background: Option<BackgroundSpec>,
    /// The window of a window method, as localize's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<WindowSpec>,
    /// Readings only: leave out the per-sample estimates and the summary. Default false.
    #[serde(default)]
    pub skip_estimates: bool,
}

/// One simulated station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SimulatedSample {
    /// Centre of the gradiometer, m, world.
    #[schema(value_type = schema::Vec3)]
    pub position_m: V3,
    /// Heading about world Z, degrees, as the request gave it (absent when it gave an
    /// attitude).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `[roll, pitch, heading]`, degrees, when the request gave an attitude — or, with an
    /// attitude error (`noise.attitude_sigma_deg`), the reported attitude: the true one turned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub attitude_deg: Option<V3>,
    /// The true centre, m, world, when the reported one has an error
    /// (`noise.position_sigma_m`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub true_position_m: Option<V3>,
    /// The true `[roll, pitch, heading]`, degrees, when the reported one has an error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub true_attitude_deg: Option<V3>,
    /// The sample's line (`lines`: 0, 1, …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::LineIdSchema>)]
    pub line: Option<LineId>,
    /// The sample's time, s, from the first station (with `speed_m_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_s: Option<f64>,
    /// Readings, nT, sensor frame, s1..s4 (offsets, sensor response, noise and background
    /// included).
    #[schema(value_type = schema::Vec3x4)]
    pub readings_nt: [V3; 4],
    /// Eq 4 tensor from the readings with the nominal geometry, nT/m, gradiometer frame, rows.
    #[schema(value_type = schema::Mat3)]
    pub tensor_nt_per_m: [V3; 3],
    /// Centre field B̄ = mean of the four readings, nT, gradiometer frame.
    #[schema(value_type = schema::Vec3)]
    pub field_nt: V3,
    /// The request's method with the nominal instrument (offsets and response unknown to the
    /// user), with its error against the (nearest) true source.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate: Option<Estimate>,
}

impl SimulatedSample {
    /// The sample as a localize job takes it: centre, the reported heading or attitude,
    /// readings, line and time.
    pub fn sample(&self) -> SampleSpec {
        SampleSpec {
            position_m: self.position_m,
            heading_deg: self.heading_deg,
            attitude_deg: self.attitude_deg,
            readings_nt: self.readings_nt,
            line: self.line,
            time_s: self.time_s,
        }
    }
}

/// Max and median of the errors over the located samples (status ok or uncertain).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Summary {
    /// Largest |truth − estimate| of the position, m.
    pub max_location_error_m: f64,
    /// Median |truth − estimate| of the position, m.
    pub median_location_error_m: f64,
    /// Largest |truth − estimate| of the moment, A·m².
    pub max_moment_error_am2: f64,
    /// Median |truth − estimate| of the moment, A·m².
    pub median_moment_error_am2: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => 0.0,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

impl Summary {
    /// From (location error m, moment error A·m²) pairs; `None` when there are none.
    pub fn from_errors(errors: &[(f64, f64)]) -> Option<Self> {
        (!errors.is_empty()).then(|| Self {
            max_location_error_m: errors.iter().map(|e| e.0).fold(0.0, f64::max),
            median_location_error_m: median(errors.iter().map(|e| e.0).collect()),
            max_moment_error_am2: errors.iter().map(|e| e.1).fold(0.0, f64::max),
            median_moment_error_am2: median(errors.iter().map(|e| e.1).collect()),
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SimulateResponse {
    /// One per station, in order.
    pub samples: Vec<SimulatedSample>,
    /// Absent with `skip_estimates` or when no sample could be localised.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub summary: Option<Summary>,
}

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
        .map(|t| pose.rotation().transpose() * (plan.drift * t[i]));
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
    const DRAWS: bool = true;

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

    fn picture(
        req: &SimulateRequest,
        answer: &SimulateResponse,
    ) -> Option<Result<String, JobError>> {
        Some(picture::survey(req, answer))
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
    for chunk in plan.stations.chunks(CHUNK) {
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
                    true_position_m: shift.map(|_| arr(&p.centre)),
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
