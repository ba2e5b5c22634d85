//! The three jobs of the service — simulate, localize, calibrate — as plain functions from a
//! request type to a response type. Each module holds its request and result types (the JSON
//! contract, with their OpenAPI schemas), their validation, the unit conversion at the edge
//! (nT ↔ T, nT/m ↔ T/m) and the call into [`crate::physics`]. REST (JSON and protobuf) and gRPC
//! all call exactly these functions; the transports only decode and encode.

pub mod calibrate;
pub mod columns;
pub mod doubles;
pub mod error;
pub mod localize;
pub mod pool;
pub mod schema;
pub mod simulate;

pub use error::{FieldError, JobError, JobErrorKind};

use serde::{Deserialize, Serialize};
use std::time::Instant;
use utoipa::ToSchema;

use crate::physics::{CrossGradiometer, Dipole, Mat3, Pose, Readings, Vec3};

/// What a transport needs to know of a job request before running it.
pub trait JobRequest {
    /// True when the job takes a few microseconds (a handful of samples by Euler, a known-source
    /// calibration): it is then run where the request was decoded instead of on the pool.
    fn is_cheap(&self) -> bool;
}

impl JobRequest for localize::LocalizeRequest {
    fn is_cheap(&self) -> bool {
        self.method == localize::Method::Euler && !self.joint && self.samples.len() <= 16
    }
}

impl JobRequest for calibrate::CalibrateRequest {
    fn is_cheap(&self) -> bool {
        self.source.is_some() && self.rotations.len() <= 64
    }
}

impl JobRequest for simulate::SimulateRequest {
    fn is_cheap(&self) -> bool {
        // Saturating: `points` comes from the request and is not validated yet.
        let points = self.line.map_or(0, |l| l.points);
        let stations = self.stations.as_ref().map_or(0, Vec::len) as u64;
        points.saturating_add(stations) <= 16
    }
}

/// A vector `[x, y, z]` at the API edge.
pub type V3 = [f64; 3];

/// nT → T.
pub const NT: f64 = 1e-9;

/// The half-baselines a request may give, m: a cross from 2 mm to 200 m across.
pub const MIN_HALF_BASELINE_M: f64 = 1e-3;
pub const MAX_HALF_BASELINE_M: f64 = 100.0;

/// Limits on the size of one job, configurable at start-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Samples of a localize job, stations or line points of a simulate job.
    pub max_samples: usize,
    /// Rotations of a calibrate job.
    pub max_rotations: usize,
    /// Samples of a joint fit (its Jacobian is 12 × samples × 9 numbers).
    pub max_joint_samples: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_samples: 1_000_000,
            max_rotations: 10_000,
            max_joint_samples: 200_000,
        }
    }
}

/// What a job may use: its limits and the instant by which it must be done.
#[derive(Debug, Clone, Copy)]
pub struct JobContext {
    pub limits: Limits,
    pub deadline: Option<Instant>,
}

impl JobContext {
    pub fn new(limits: Limits) -> Self {
        Self {
            limits,
            deadline: None,
        }
    }

    /// Fail with a timeout once the deadline has passed; jobs call this between chunks.
    pub fn check_deadline(&self) -> Result<(), JobError> {
        match self.deadline {
            Some(d) if Instant::now() >= d => Err(JobError::timeout()),
            _ => Ok(()),
        }
    }
}

/// The gradiometer: half-baseline h (m) and optional per-sensor offsets (m, gradiometer frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GradiometerSpec {
    /// h, m: s1 and s3 are 2h apart. From 0.001 to 100.
    #[schema(minimum = 0.001, maximum = 100.0, example = 0.5)]
    pub half_baseline_m: f64,
    /// δ_k, m, gradiometer frame, s1..s4; absent means all zero. Each must be shorter than h.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3x4>)]
    pub sensor_offsets_m: Option<[V3; 4]>,
}

/// A point dipole: position (m, world) and moment (A·m², world).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DipoleSpec {
    /// Position, m, world.
    #[schema(value_type = schema::Vec3)]
    pub position_m: V3,
    /// Moment, A·m², world.
    #[schema(value_type = schema::Vec3)]
    pub moment_am2: V3,
}

/// One station's raw readings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SampleSpec {
    /// Centre of the gradiometer, m, world.
    #[schema(value_type = schema::Vec3)]
    pub position_m: V3,
    /// Heading about world Z, degrees, counter-clockwise seen from +Z. Default 0.
    #[serde(default)]
    pub heading_deg: f64,
    /// Four readings, nT, sensor frame, s1..s4.
    #[schema(value_type = schema::Vec3x4)]
    pub readings_nt: [V3; 4],
}

/// Status of one sample's estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Located.
    Ok,
    /// The tensor is singular or too ill-conditioned for Euler.
    Singular,
    /// The nonlinear fit did not converge.
    Failed,
}

/// How a sample's estimate came about.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Diagnostics {
    /// 1-norm condition number of the tensor Euler inverted (absent if it is infinite).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tensor_condition_number: Option<f64>,
    /// RMS of the twelve readings minus the estimated dipole's field, nT.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual_rms_nt: Option<f64>,
    /// Levenberg–Marquardt iterations (nonlinear method).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations: Option<u32>,
    /// Whether the nonlinear fit converged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub converged: Option<bool>,
    /// Why the status is not "ok".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
}

/// One sample's estimate of the source. In `simulate`, also its error against the truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Estimate {
    /// `ok`, `singular` (Euler cannot invert the tensor) or `failed` (the nonlinear fit did not converge, or the numbers overflow).
    pub status: Status,
    /// Source position, m, world.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub source_position_m: Option<V3>,
    /// Moment, A·m², world.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub moment_am2: Option<V3>,
    /// Distance from the gradiometer's centre to the source, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_m: Option<f64>,
    /// Standard errors of the position, m (nonlinear method).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub position_std_m: Option<V3>,
    /// Standard errors of the moment, A·m² (nonlinear method).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub moment_std_am2: Option<V3>,
    /// How the estimate came about.
    pub diagnostics: Diagnostics,
    /// |truth − estimate| of the position, m (simulate only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub location_error_m: Option<f64>,
    /// |truth − estimate| of the moment, A·m² (simulate only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moment_error_am2: Option<f64>,
    /// truth − estimate, m, world (simulate only; Eq 15).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub location_error_vector_m: Option<V3>,
    /// truth − estimate, A·m², world (simulate only; Eq 16).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub moment_error_vector_am2: Option<V3>,
}

impl Estimate {
    /// Every number finite; otherwise the estimate is `failed` with no numbers (extreme input
    /// can overflow f64, and JSON has no infinity).
    pub fn sanitized(self) -> Self {
        let v = |o: &Option<V3>| o.is_none_or(|v| v.iter().all(|x| x.is_finite()));
        let f = |o: &Option<f64>| o.is_none_or(|x| x.is_finite());
        let d = &self.diagnostics;
        let ok = v(&self.source_position_m)
            && v(&self.moment_am2)
            && f(&self.range_m)
            && v(&self.position_std_m)
            && v(&self.moment_std_am2)
            && f(&d.tensor_condition_number)
            && f(&d.residual_rms_nt)
            && f(&self.location_error_m)
            && f(&self.moment_error_am2)
            && v(&self.location_error_vector_m)
            && v(&self.moment_error_vector_am2);
        if ok {
            self
        } else {
            Self::without_source(
                Status::Failed,
                Diagnostics {
                    message: Some(
                        "the numbers overflow: the input is outside any physical range".into(),
                    ),
                    ..Diagnostics::default()
                },
            )
        }
    }

    /// Euler's located source (world frame) with its readings' residual (nT), status ok.
    pub(crate) fn located(e: &crate::physics::SourceEstimate, residual_nt: Option<f64>) -> Self {
        Self {
            status: Status::Ok,
            source_position_m: Some(arr(&e.position)),
            moment_am2: Some(arr(&e.moment)),
            range_m: Some(e.range),
            diagnostics: Diagnostics {
                tensor_condition_number: finite(e.condition_number),
                residual_rms_nt: residual_nt,
                ..Diagnostics::default()
            },
            ..Self::without_source(Status::Ok, Diagnostics::default())
        }
    }

    /// An estimate with no source: a sample Euler could not invert.
    pub fn without_source(status: Status, diagnostics: Diagnostics) -> Self {
        Self {
            status,
            source_position_m: None,
            moment_am2: None,
            range_m: None,
            position_std_m: None,
            moment_std_am2: None,
            diagnostics,
            location_error_m: None,
            moment_error_am2: None,
            location_error_vector_m: None,
            moment_error_vector_am2: None,
        }
    }
}

pub(crate) fn v3(v: &V3) -> Vec3 {
    Vec3::new(v[0], v[1], v[2])
}

pub(crate) fn arr(v: &Vec3) -> V3 {
    [v.x, v.y, v.z]
}

/// Standard errors as a vector when all three are determined.
pub(crate) fn std3(s: &[Option<f64>; 3]) -> Option<V3> {
    match s {
        [Some(a), Some(b), Some(c)] => Some([*a, *b, *c]),
        _ => None,
    }
}

/// A finite number or nothing (JSON has no infinity).
pub(crate) fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Collects validation failures, each with the JSON pointer of the offending field, and stops
/// collecting after a hundred so that a bad million-sample body gives a bounded answer.
#[derive(Debug, Default)]
pub(crate) struct Check {
    errors: Vec<FieldError>,
}

const MAX_FIELD_ERRORS: usize = 100;

impl Check {
    pub(crate) fn fail(&mut self, pointer: impl Into<String>, detail: impl Into<String>) {
        if self.errors.len() < MAX_FIELD_ERRORS {
            self.errors.push(FieldError {
                pointer: pointer.into(),
                detail: detail.into(),
            });
        }
    }

    pub(crate) fn ok(&self) -> bool {
        self.errors.is_empty()
    }

    /// Every component finite; the pointer of the first bad one names its index.
    pub(crate) fn finite3(&mut self, pointer: impl Fn() -> String, v: &V3) -> Vec3 {
        for (i, x) in v.iter().enumerate() {
            if !x.is_finite() {
                self.fail(format!("{}/{i}", pointer()), "must be a finite number");
            }
        }
        v3(v)
    }

    pub(crate) fn finite(&mut self, pointer: impl Fn() -> String, x: f64) -> f64 {
        if !x.is_finite() {
            self.fail(pointer(), "must be a finite number");
        }
        x
    }

    /// Four readings (nT) into T.
    pub(crate) fn readings(&mut self, pointer: impl Fn() -> String, r: &[V3; 4]) -> Readings {
        std::array::from_fn(|k| self.finite3(|| format!("{}/{k}", pointer()), &r[k]) * NT)
    }

    /// h must lie in [`MIN_HALF_BASELINE_M`, `MAX_HALF_BASELINE_M`].
    pub(crate) fn half_baseline(&mut self, pointer: impl Fn() -> String, h: f64) -> Option<f64> {
        if h.is_finite() && (MIN_HALF_BASELINE_M..=MAX_HALF_BASELINE_M).contains(&h) {
            Some(h)
        } else {
            self.fail(
                pointer(),
                format!("must be a number from {MIN_HALF_BASELINE_M} to {MAX_HALF_BASELINE_M} (m)"),
            );
            None
        }
    }

    /// The gradiometer, pointers under `pointer()` (built only for an error).
    pub(crate) fn gradiometer(
        &mut self,
        pointer: impl Fn() -> String,
        g: &GradiometerSpec,
    ) -> Option<CrossGradiometer> {
        let h = self.half_baseline(
            || format!("{}/half_baseline_m", pointer()),
            g.half_baseline_m,
        )?;
        let offsets = match &g.sensor_offsets_m {
            None => [Vec3::zeros(); 4],
            Some(o) => std::array::from_fn(|k| {
                self.finite3(|| format!("{}/sensor_offsets_m/{k}", pointer()), &o[k])
            }),
        };
        for (k, d) in offsets.iter().enumerate() {
            if d.iter().all(|x| x.is_finite()) && d.norm() >= h {
                self.fail(
                    format!("{}/sensor_offsets_m/{k}", pointer()),
                    format!("|offset| must be smaller than half_baseline_m = {h} m"),
                );
            }
        }
        if !self.ok() {
            return None;
        }
        CrossGradiometer::new(h, offsets).ok()
    }

    pub(crate) fn dipole(&mut self, pointer: &str, d: &DipoleSpec) -> Dipole {
        Dipole::new(
            self.finite3(|| format!("{pointer}/position_m"), &d.position_m),
            self.finite3(|| format!("{pointer}/moment_am2"), &d.moment_am2),
        )
    }

    pub(crate) fn count(
        &mut self,
        pointer: &str,
        n: usize,
        min: usize,
        max: usize,
        what: &str,
        limit: &str,
    ) {
        if n < min {
            self.fail(pointer, format!("needs at least {min} {what}, got {n}"));
        } else if n > max {
            self.fail(
                pointer,
                format!("at most {max} {what} per request (limit {limit}), got {n}"),
            );
        }
    }

    pub(crate) fn finish(self, title: &str) -> Result<(), JobError> {
        if self.errors.is_empty() {
            Ok(())
        } else {
            Err(JobError::invalid(title, self.errors))
        }
    }
}

/// A validated sample: pose and readings in SI.
pub(crate) fn sample(check: &mut Check, i: usize, s: &SampleSpec, base: &str) -> (Pose, Readings) {
    let centre = check.finite3(|| format!("{base}/{i}/position_m"), &s.position_m);
    let heading = check.finite(|| format!("{base}/{i}/heading_deg"), s.heading_deg);
    let readings = check.readings(|| format!("{base}/{i}/readings_nt"), &s.readings_nt);
    (Pose::new(centre, heading), readings)
}

/// Every number of every sample finite: all `sample` checks, in one pass (on every core for
/// many samples).
pub(crate) fn all_finite(samples: &[SampleSpec]) -> bool {
    use rayon::prelude::*;
    let finite = |s: &SampleSpec| {
        s.position_m.iter().all(|x| x.is_finite())
            && s.heading_deg.is_finite()
            && s.readings_nt.iter().flatten().all(|x| x.is_finite())
    };
    if samples.len() > 4096 {
        samples.par_iter().with_min_len(4096).all(finite)
    } else {
        samples.iter().all(finite)
    }
}

/// Every number of `xs` finite: a block at a time with no early exit inside it, which the
/// compiler turns into vector instructions; blocks on every core for long slices.
pub(crate) fn all_finite_f64(xs: &[f64]) -> bool {
    use rayon::prelude::*;
    const EXP: u64 = 0x7ff0_0000_0000_0000;
    let block = |c: &[f64]| c.iter().fold(true, |ok, x| ok & (x.to_bits() & EXP != EXP));
    if xs.len() > 1 << 17 {
        xs.par_chunks(1 << 15).all(block)
    } else {
        xs.chunks(1 << 10).all(block)
    }
}

/// Every little-endian double in `b` (a whole number of them) finite, as
/// [`all_finite_f64`] checks them.
pub(crate) fn all_finite_le(b: &[u8]) -> bool {
    use rayon::prelude::*;
    const EXP: u64 = 0x7ff0_0000_0000_0000;
    let block = |c: &[u8]| {
        c.chunks_exact(8).fold(true, |ok, x| {
            let mut a = [0u8; 8];
            a.copy_from_slice(x);
            ok & (u64::from_le_bytes(a) & EXP != EXP)
        })
    };
    if b.len() > 8 << 17 {
        b.par_chunks(8 << 15).all(block)
    } else {
        b.chunks(8 << 10).all(block)
    }
}

/// A sample whose numbers are finite, in SI: centre m and heading, world; readings T.
pub(crate) fn sample_si(s: &SampleSpec) -> (Pose, Readings) {
    let readings = s.readings_nt.map(|r| v3(&r) * NT);
    (Pose::new(v3(&s.position_m), s.heading_deg), readings)
}

/// Validate samples `0..n` with `one`, on every core when there are many: that pass only keeps
/// whether each sample is valid; if one is not, a serial pass names the fields, in order.
pub(crate) fn validate_samples(
    n: usize,
    title: &str,
    one: impl Fn(&mut Check, usize) -> (Pose, Readings) + Sync,
) -> Result<Vec<(Pose, Readings)>, JobError> {
    use rayon::prelude::*;
    const PARALLEL_FROM: usize = 1024;
    if n > PARALLEL_FROM {
        let valid: Option<Vec<(Pose, Readings)>> = (0..n)
            .into_par_iter()
            .with_min_len(PARALLEL_FROM)
            .map(|i| {
                let mut c = Check::default();
                let v = one(&mut c, i);
                c.ok().then_some(v)
            })
            .collect();
        if let Some(v) = valid {
            return Ok(v);
        }
    }
    let mut c = Check::default();
    let v = (0..n).map(|i| one(&mut c, i)).collect();
    c.finish(title)?;
    Ok(v)
}

/// RMS (nT) of readings minus the field of `d` at the gradiometer's real sensor positions.
/// `d` (m, A·m²) and `background` (T) are in the world frame; the readings in the sensor frame;
/// `rot` is R = Rz(θ) of `pose`. Evaluated in the gradiometer frame: Rᵀ B_d(c + R s) = B_d′(s)
/// with d′ = (Rᵀ(p − c), Rᵀ m), the dipole field being rotation-covariant, so no sensor
/// position or field is rotated. Not finite when the numbers overflow.
pub(crate) fn reading_residual_nt(
    g: &CrossGradiometer,
    pose: &Pose,
    rot: &Mat3,
    readings: &Readings,
    d: &Dipole,
    background: &Vec3,
) -> f64 {
    let rt = rot.transpose();
    let local = Dipole::new(rt * (d.position - pose.centre), rt * d.moment);
    reading_residual_local_nt(g, readings, &local, &(rt * background))
}

/// [`reading_residual_nt`] with the dipole `local` (m from the centre, A·m²) and the background
/// `bg` (T) already in the gradiometer frame: sqrt(Σₖ |Bₖ − B_local(sₖ + δₖ) − bg|² / 12), nT.
pub(crate) fn reading_residual_local_nt(
    g: &CrossGradiometer,
    readings: &Readings,
    local: &Dipole,
    bg: &Vec3,
) -> f64 {
    let mut sum = 0.0;
    for (k, reading) in readings.iter().enumerate() {
        sum += (reading - local.field(&g.sensor_position(k)) - bg).norm_squared();
    }
    (sum * (1.0 / 12.0)).sqrt() * (1.0 / NT)
}

/// The jobs whose sizes `magtensor_job_samples` counts.
#[derive(Debug, Clone, Copy)]
pub(crate) enum JobKind {
    Simulate,
    Localize,
    Calibrate,
}

/// Record a job's size (samples, stations, rotations) in `magtensor_job_samples{job}`. The
/// handles are registered once, after the process's recorder is installed
/// (`telemetry::metrics`), so that no request pays for the registry's lookup of its key.
pub(crate) fn record_job_samples(kind: JobKind, n: usize) {
    static HANDLES: std::sync::OnceLock<[metrics::Histogram; 3]> = std::sync::OnceLock::new();
    let handles = HANDLES.get_or_init(|| {
        crate::telemetry::metrics();
        ["simulate", "localize", "calibrate"]
            .map(|job| metrics::histogram!("magtensor_job_samples", "job" => job))
    });
    handles[kind as usize].record(n as f64);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::FieldModel;

    #[test]
    fn the_block_finiteness_check_is_is_finite() {
        for n in [0usize, 1, 7, 1024, 1025, (1 << 17) + 5] {
            let mut xs: Vec<f64> = (0..n).map(|i| (i as f64).sin() * 1e300).collect();
            assert!(all_finite_f64(&xs), "{n}");
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -f64::NAN] {
                for at in [0, n / 2, n.saturating_sub(1)] {
                    if n == 0 {
                        continue;
                    }
                    let keep = xs[at];
                    xs[at] = bad;
                    assert!(!all_finite_f64(&xs), "{n} {at} {bad}");
                    xs[at] = keep;
                }
            }
            // The largest finite numbers and subnormals are finite.
            if n > 2 {
                xs[0] = f64::MAX;
                xs[1] = -f64::MIN_POSITIVE / 2.0;
                assert!(all_finite_f64(&xs));
            }
        }
    }

    #[test]
    fn the_one_pass_check_and_conversion_agree_with_the_field_by_field_ones() {
        let spec = |i: usize| SampleSpec {
            position_m: [i as f64, -2.0, 100.0 + i as f64],
            heading_deg: 13.0 * i as f64,
            readings_nt: std::array::from_fn(|k| [k as f64, i as f64 * 0.5, -3.0]),
        };
        let mut specs: Vec<SampleSpec> = (0..5000).map(spec).collect();
        assert!(all_finite(&specs) && all_finite(&specs[..3]));
        let mut c = Check::default();
        for (i, s) in specs.iter().enumerate().take(50) {
            assert_eq!(sample_si(s), sample(&mut c, i, s, "/s"));
        }
        assert!(c.ok());
        // One bad number anywhere, in the serial and in the parallel pass.
        specs[4999].readings_nt[3][2] = f64::NAN;
        assert!(!all_finite(&specs));
        specs[4999].readings_nt[3][2] = 0.0;
        specs[2].heading_deg = f64::INFINITY;
        assert!(!all_finite(&specs[..3]) && !all_finite(&specs));
    }

    /// The gradiometer-frame residual against the world-frame forward model (readings rotated
    /// into the sensor frame from world fields at world sensor positions).
    #[test]
    fn residual_matches_the_world_frame_forward_model() {
        let g = CrossGradiometer::new(
            0.5,
            [
                Vec3::new(0.004, -0.002, 0.001),
                Vec3::zeros(),
                Vec3::new(0.0, 0.003, 0.0),
                Vec3::zeros(),
            ],
        )
        .unwrap();
        let d = Dipole::new(Vec3::new(3.0, -2.0, 1.0), Vec3::new(4.5e7, 1e5, 1e6));
        let bg = Vec3::new(2e-5, -1e-5, 4e-5);
        let model = FieldModel {
            dipoles: vec![d],
            background: bg,
        };
        for heading in [0.0, 37.0, 200.0] {
            let pose = Pose::new(Vec3::new(20.0, 20.0, 100.0), heading);
            let mut r = g.readings(&model, &pose).unwrap();
            let exact = reading_residual_nt(&g, &pose, &pose.rotation(), &r, &d, &bg);
            assert!(exact < 1e-9, "{exact} nT");
            // Known misfits: the RMS of 12 components of 3, 4, 0 / 0, 0, 12 nT ... by hand.
            r[0] += Vec3::new(3.0, 4.0, 0.0) * NT;
            r[3] += Vec3::new(0.0, 0.0, 12.0) * NT;
            let rms = reading_residual_nt(&g, &pose, &pose.rotation(), &r, &d, &bg);
            let want = ((25.0 + 144.0) / 12.0f64).sqrt();
            assert!((rms - want).abs() < 1e-6, "{rms} vs {want}");
        }
    }
}
