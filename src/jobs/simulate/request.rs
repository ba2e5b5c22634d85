//! The simulate contract: the request (lines or stations, the sources, the noise to draw), each
//! simulated sample and the summary of what Euler made of them, with their OpenAPI schemas.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::jobs::spec::LineId;
use crate::jobs::survey::{BackgroundSpec, Method, WindowSpec};
use crate::jobs::{DipoleSpec, Estimate, GradiometerSpec, SampleSpec, V3, schema};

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
    #[serde(deserialize_with = "crate::jobs::spec::whole_number")]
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
    #[serde(deserialize_with = "crate::jobs::spec::whole_number")]
    #[schema(minimum = 1)]
    pub count: u64,
    /// Distance between neighbouring lines, m, > 0.
    #[schema(exclusive_minimum = 0.0)]
    pub spacing_m: f64,
    /// Stations a line, ≥ 1.
    #[serde(deserialize_with = "crate::jobs::spec::whole_number")]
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
    /// The readings' lag, s (from −10 to 10; needs `speed_m_s`): each sample's readings are
    /// those of `lag_s` seconds before its `time_s`, taken at its true centre moved back along
    /// its line's track by speed × lag (`true_position_m`; the attitude its own). Default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = -10.0, maximum = 10.0)]
    pub lag_s: Option<f64>,
    /// Seed of the ChaCha8 generator; the same seed gives the same readings. Default 0.
    #[serde(default, deserialize_with = "crate::jobs::spec::whole_number")]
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
