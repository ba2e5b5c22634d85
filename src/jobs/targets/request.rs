//! The targets contract: the request (a survey as localize takes it, and what to detect), the
//! target list and its summary, with their OpenAPI schemas.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::object::TargetObject;
use crate::jobs::columns::SampleColumns;
use crate::jobs::survey::{BackgroundSpec, LagSpec, NoiseModelSpec};
use crate::jobs::{FitQuality, GradiometerSpec, SampleSpec, SourceFit};

/// The default of `detect_snr`.
pub const DEFAULT_DETECT_SNR: f64 = 6.0;
/// The lowest `detect_snr` a request may ask for: below it the noise's own peaks crowd the
/// list (a survey of 10⁶ samples has about 10 above 4.5 by chance alone).
pub const MIN_DETECT_SNR: f64 = 3.0;
/// The lowest threshold `false_alarms` may set: below it every noise excursion of a line is a
/// peak, and the peaks, not the samples, become what noise makes.
pub const MIN_FALSE_ALARMS_SNR: f64 = 2.0;
/// The default of `max_targets`.
pub const DEFAULT_MAX_TARGETS: u32 = 1000;
/// The most `max_targets` may be.
pub const MAX_MAX_TARGETS: u32 = 10_000;

/// Make a target list of a survey: every target's position, depth and moment, how far to
/// trust each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TargetsRequest {
    /// The instrument; known offsets and a sensor response are corrected for.
    pub gradiometer: GradiometerSpec,
    /// The survey's samples as objects, each with its `line` (and `time_s` when a drift is
    /// fitted), the samples of a line in the order they were recorded; or (not both) as
    /// `sample_columns`. Without `line` the samples are one line.
    #[serde(default)]
    pub samples: Vec<SampleSpec>,
    /// The samples as flat arrays, the compact form of a large survey.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_columns: Option<SampleColumns>,
    /// Every target's window fits the uniform background (the Earth's field) with it: only
    /// `{"mode": "estimate"}` is taken, and it is the default. Its `drift` is `linear` by
    /// default when the samples have `time_s` (the field's rate fitted too), and `constant`
    /// otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub background: Option<BackgroundSpec>,
    /// The readings' noise model. Required (here or as `sigma_nt`): the detection threshold
    /// is `detect_snr` times the noise floor it gives, and every target's χ² is taken under
    /// it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseModelSpec>,
    /// Shorthand for `noise: {"sigma_nt": σ}` (not with `noise`), nT.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1e-9)]
    pub sigma_nt: Option<f64>,
    /// The signal-to-noise ratio (the tensor's amplitude over its noise floor) a peak must
    /// reach to be a candidate. At least 3; default 6. Noise alone passes it rarely, far more
    /// rarely than a Gaussian z would say (the amplitude is a weighted sum of χ²(1)
    /// variables): on the ideal cross under white noise 1.3×10⁻¹⁵ of the samples pass 4.5 and
    /// 4×10⁻²⁷ pass 6; `summary.expected_false_alarms` gives the survey's own figure. Not with
    /// `false_alarms`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 3.0)]
    pub detect_snr: Option<f64>,
    /// The false candidates accepted over the survey (> 0): the threshold is then the ratio
    /// that noise alone passes this many times over the survey's samples, at least 2 (the
    /// summary's `detect_snr`), instead of `detect_snr`. Not with `detect_snr`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0)]
    pub false_alarms: Option<f64>,
    /// The most targets the list holds (the strongest are kept). 1 to 10,000; default 1,000.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::jobs::spec::optional_whole_u32"
    )]
    #[schema(minimum = 1, maximum = 10000)]
    pub max_targets: Option<u32>,
    /// A target whose fit's χ² has a p-value below this is `inconsistent`. In (0, 1); default
    /// 0.001.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0, exclusive_maximum = 1.0)]
    pub min_p_value: Option<f64>,
    /// When the readings were taken against their `time_s`: `{"mode": "none"}` (the default),
    /// `{"mode": "known", "lag_s": τ}`, or `{"mode": "estimate"}` (one lag for the survey,
    /// estimated with its targets: `summary.lag_s` and `lag_std_s`, and each target's position
    /// error takes the lag's share). Needs every sample's `time_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lag: Option<LagSpec>,
    /// The sensors' height above the ground, m (> 0; the platform's, constant over the
    /// survey): each target's `depth_below_ground_m` is then its depth below the sensors less
    /// this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0)]
    pub sensor_height_m: Option<f64>,
    /// The coordinate reference system of the samples' positions: `"local"` (the default: the
    /// request's own metres, x east, y north, z up), `"EPSG:4326"` (positions [latitude°,
    /// longitude°, height m] on WGS 84) or a WGS 84 UTM zone, `"EPSG:32601"`–`"EPSG:32660"`
    /// (north) or `"EPSG:32701"`–`"EPSG:32760"` (south) (positions [easting, northing,
    /// height] m). The fits work in the survey's local frame (east, north, up, true north and
    /// true metres at its centre): attitudes are taken in it (an INS's heading is from true
    /// north, not grid north), `source_position_m` is in it, and each target also gets its
    /// grid coordinates and latitude and longitude.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(pattern = "^(local|EPSG:4326|EPSG:32[67](0[1-9]|[1-5][0-9]|60))$")]
    pub crs: Option<String>,
}

impl TargetsRequest {
    /// The number of samples, in whichever form they came (shape unchecked).
    pub fn len(&self) -> usize {
        match &self.sample_columns {
            Some(c) => c.len(),
            None => self.samples.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// How far to trust a target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum TargetStatus {
    /// The fit explains its window (χ²'s p-value at least `min_p_value`) and the moment stands
    /// out of its error.
    Ok,
    /// The moment is within three standard errors of zero, or a position's standard error is
    /// not determined: a target, located loosely.
    Uncertain,
    /// One dipole each and the background do not explain the window's readings (χ²'s p-value
    /// below `min_p_value`): two targets closer than their depth, a target that is not a
    /// dipole, or noise larger than the model says.
    Inconsistent,
    /// The fit stopped at its iteration limit before it settled (targets trading their
    /// moments along a flat valley of χ², one a flank of the other): its numbers are where it
    /// stopped, and its χ² says nothing of the model.
    Unconverged,
}

impl TargetStatus {
    /// The name JSON gives it.
    pub fn as_str(self) -> &'static str {
        match self {
            TargetStatus::Ok => "ok",
            TargetStatus::Uncertain => "uncertain",
            TargetStatus::Inconsistent => "inconsistent",
            TargetStatus::Unconverged => "unconverged",
        }
    }
}

/// How the fit a target was part of went: its group's (the targets whose windows overlap,
/// fitted together, one dipole each and the background shared), over every sample of the
/// group's window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TargetDiagnostics {
    /// χ², ν (readings less parameters) and p-value of the group's fit under the noise model.
    #[serde(flatten)]
    pub fit: FitQuality,
    /// Samples in the group's window.
    pub samples: u64,
    /// Lines those samples came from.
    pub lines: u64,
    /// Jacobians the fit made.
    pub iterations: u32,
    /// Whether it settled before its iteration limit (`unconverged` targets: no).
    pub converged: bool,
}

/// A target's own fit quality: over the samples of its group's window that it dominates (where
/// its fitted dipole's gradient is the strongest of the group's), χ² of their weighted
/// residuals and its share of the group's degrees of freedom — its readings less its six
/// parameters less the shared background's (and drift's) in proportion to its samples. Its
/// p-value is what `inconsistent` is judged by: a target that its own samples contradict is
/// marked, its neighbours in the group are not.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct OwnFit {
    /// χ², ν and p-value over the samples it dominates.
    #[serde(flatten)]
    pub fit: FitQuality,
    /// The samples it dominates.
    pub samples: u64,
}

/// One target of the list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Target {
    /// 1, 2, …: the list's order, strongest first (by `snr`).
    pub id: u32,
    /// `ok`, `uncertain` or `inconsistent`.
    pub status: TargetStatus,
    /// The fitted dipole with its standard errors and position covariance (m, A·m², world).
    #[serde(flatten)]
    pub source: SourceFit,
    /// Depth below the mean sensor height of its window, m (positive down).
    pub depth_below_sensors_m: f64,
    /// What the object is: depth below the ground, the moment's size and direction, its angle
    /// to the ambient field, an equivalent sphere.
    #[serde(flatten)]
    pub object: TargetObject,
    /// The highest signal-to-noise ratio (amplitude over the noise floor) of the peaks it was
    /// found from.
    pub snr: f64,
    /// The highest signal-to-noise ratio its fitted dipole alone gives at a sample of its
    /// window.
    pub model_snr: f64,
    /// Where it is on the Earth (the request's `crs` not local).
    #[serde(flatten, default, skip_serializing_if = "Option::is_none")]
    pub place: Option<TargetPlace>,
    /// Its group: targets fitted together (their windows overlap) share a number, 1, 2, … in
    /// the order the list first meets them.
    pub group: u32,
    /// Its own fit quality, over the samples it dominates.
    pub own: OwnFit,
    /// Its group's fit.
    pub diagnostics: TargetDiagnostics,
    /// Why the status is not `ok`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
}

/// Where a target is on the Earth: its grid coordinates in `summary.crs` with their standard
/// errors (the local frame's horizontal covariance turned by the grid's convergence and scaled
/// by its scale factor there), and its latitude and longitude on WGS 84.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TargetPlace {
    /// Easting in `summary.crs`, m.
    pub easting_m: f64,
    /// Northing in `summary.crs`, m.
    pub northing_m: f64,
    /// The easting's standard error, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub easting_std_m: Option<f64>,
    /// The northing's standard error, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub northing_std_m: Option<f64>,
    /// Latitude, degrees (WGS 84).
    pub lat_deg: f64,
    /// Longitude, degrees (WGS 84).
    pub lon_deg: f64,
}

/// What the list was made from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TargetsSummary {
    /// Samples in the survey.
    pub samples: u64,
    /// Lines in the survey.
    pub lines: u64,
    /// Candidates the searches found (peaks gathered across lines), over every round.
    pub candidates: u64,
    /// Candidates that the fits showed to be part of another target (the same source found
    /// twice, a flank of a stronger anomaly), and went into it.
    pub merged: u64,
    /// Targets in the list.
    pub targets: u64,
    /// The noise floor of the amplitude, nT/m: what noise alone gives, √E‖δT‖²_F.
    pub noise_floor_nt_per_m: f64,
    /// The detection ratio used (`detect_snr`, or the one `false_alarms` asked for).
    pub detect_snr: f64,
    /// The samples that noise alone is expected to take past that ratio over this survey: its
    /// samples times the chance that one sample's noise passes it (the amplitude's
    /// distribution under the noise model, PHYSICS.md "Detecting targets"). It bounds the
    /// false candidates — a peak must also stand out of its line by its prominence — and the
    /// false targets, since a candidate whose own fitted dipole does not reach the threshold
    /// is dropped.
    pub expected_false_alarms: f64,
    /// The lag the positions were moved by, s (`lag` known or estimated).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lag_s: Option<f64>,
    /// Its standard error, s (`lag` estimated): from the curvature of the targets' χ² in the
    /// lag. Both are absent when an estimated lag had no targets to be seen in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lag_std_s: Option<f64>,
    /// The CRS of the targets' `easting_m` and `northing_m` (the request's `crs` not local):
    /// the request's, or for `EPSG:4326` the WGS 84 UTM zone of the survey's centre.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crs: Option<String>,
    /// The local frame's origin (the survey's centre), [latitude, longitude], degrees on WGS 84:
    /// `source_position_m` is east, north and up of it, m (heights as given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub local_origin_deg: Option<[f64; 2]>,
}

/// The target list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TargetsResponse {
    /// The targets, strongest first.
    pub targets: Vec<Target>,
    /// What the list was made from.
    pub summary: TargetsSummary,
}
