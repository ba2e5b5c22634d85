//! Samples and estimates as columns: the compact form of a bulk `localize` job. A sample is
//! sixteen numbers; as columns they are three flat arrays (packed repeated doubles in protobuf,
//! which decode at memory speed) instead of a hundred thousand small objects. A request that
//! sends `sample_columns` gets `estimate_columns` back, with the same numbers the row form
//! gives (the tests compare them).

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::spec::{LineId, V3};
use super::{Check, Estimate, SampleSpec, Status, T_PER_NT};
use crate::doubles::Doubles;
use crate::physics::{Pose, Readings, Vec3};

/// Samples as flat arrays. Sample `i` is `position_m[3i..3i+3]` (m, world),
/// `heading_deg[i]` (degrees; empty for all 0) or `attitude_deg[3i..3i+3]` (roll, pitch,
/// heading, degrees; not both columns) and `readings_nt[12i..12i+12]` (nT, sensor frame:
/// s1 x, y, z, s2 x, y, z, s3 …, s4 …).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SampleColumns {
    /// 3 per sample: x, y, z of the gradiometer's centre, m, world.
    #[schema(value_type = Vec<f64>, min_items = 3)]
    pub position_m: Doubles,
    /// 1 per sample, degrees, or empty when every heading is 0.
    #[serde(default)]
    #[schema(value_type = Vec<f64>)]
    pub heading_deg: Doubles,
    /// 3 per sample: roll, pitch, heading, degrees (as a sample's `attitude_deg`), or empty.
    /// Not with a non-empty `heading_deg`.
    #[serde(default, skip_serializing_if = "Doubles::is_empty")]
    #[schema(value_type = Vec<f64>)]
    pub attitude_deg: Doubles,
    /// 12 per sample: s1..s4, x, y, z each, nT, sensor frame.
    #[schema(value_type = Vec<f64>, min_items = 12)]
    pub readings_nt: Doubles,
    /// 1 per sample, or empty: each sample's line, a whole number (as a sample's `line`; the
    /// columns carry integer ids).
    #[serde(default, skip_serializing_if = "Doubles::is_empty")]
    #[schema(value_type = Vec<f64>)]
    pub line: Doubles,
    /// 1 per sample, or empty: each sample's time, s (as a sample's `time_s`).
    #[serde(default, skip_serializing_if = "Doubles::is_empty")]
    #[schema(value_type = Vec<f64>)]
    pub time_s: Doubles,
}

impl SampleColumns {
    /// The same samples as columns: an `attitude_deg` column when any sample has an attitude
    /// (a heading h is then [0, 0, h]), a `heading_deg` column otherwise.
    pub fn from_samples(samples: &[SampleSpec]) -> Self {
        let tilted = samples.iter().any(|s| s.attitude_deg.is_some());
        let mut position_m = Vec::with_capacity(3 * samples.len());
        let mut heading_deg = Vec::with_capacity(samples.len());
        let mut attitude_deg = Vec::new();
        let mut readings_nt = Vec::with_capacity(12 * samples.len());
        // Columns carry integer line ids: names are numbered after the largest number, in
        // order of first appearance, so that the lines stay apart.
        let mut names: Vec<LineId> = Vec::new();
        let past = samples
            .iter()
            .filter_map(|s| match s.line {
                Some(LineId::Number(n)) => Some(n),
                _ => None,
            })
            .max()
            .map_or(0, |n| n.saturating_add(1));
        let line: Vec<f64> = if samples.iter().any(|s| s.line.is_some()) {
            samples
                .iter()
                .map(|s| match s.line {
                    Some(LineId::Number(n)) => n as f64,
                    Some(name) => {
                        let k = names.iter().position(|n| *n == name).unwrap_or_else(|| {
                            names.push(name);
                            names.len() - 1
                        });
                        past.saturating_add(k as i64) as f64
                    }
                    None => 0.0,
                })
                .collect()
        } else {
            Vec::new()
        };
        let time_s: Vec<f64> = if samples.iter().any(|s| s.time_s.is_some()) {
            samples
                .iter()
                .map(|s| s.time_s.unwrap_or(f64::NAN))
                .collect()
        } else {
            Vec::new()
        };
        for s in samples {
            position_m.extend(s.position_m);
            let h = s.heading_deg.unwrap_or(0.0);
            if tilted {
                attitude_deg.extend(s.attitude_deg.unwrap_or([0.0, 0.0, h]));
            } else {
                heading_deg.push(h);
            }
            readings_nt.extend(s.readings_nt.iter().flatten());
        }
        Self {
            position_m: position_m.into(),
            heading_deg: heading_deg.into(),
            attitude_deg: attitude_deg.into(),
            readings_nt: readings_nt.into(),
            line: line.into(),
            time_s: time_s.into(),
        }
    }

    /// Sample `i`'s line and time, as a sample's (`None` where the column is empty).
    #[inline]
    pub(crate) fn line_and_time(&self, i: usize) -> (Option<LineId>, Option<f64>) {
        (
            self.line.get(i).and_then(LineId::from_f64),
            self.time_s.get(i),
        )
    }

    /// The number of samples the readings hold.
    pub fn len(&self) -> usize {
        self.readings_nt.len() / 12
    }

    pub fn is_empty(&self) -> bool {
        self.readings_nt.is_empty()
    }

    /// Check the column lengths against each other (pointers under `base`).
    pub(crate) fn check_shape(&self, c: &mut Check, base: &str) {
        let n = self.len();
        if !self.readings_nt.len().is_multiple_of(12) {
            c.fail(
                format!("{base}/readings_nt"),
                format!(
                    "must hold 12 numbers per sample, got {}",
                    self.readings_nt.len()
                ),
            );
        }
        if self.position_m.len() != 3 * n {
            c.fail(
                format!("{base}/position_m"),
                format!(
                    "must hold 3 numbers per sample ({} for {n} samples), got {}",
                    3 * n,
                    self.position_m.len()
                ),
            );
        }
        if !self.heading_deg.is_empty() && self.heading_deg.len() != n {
            c.fail(
                format!("{base}/heading_deg"),
                format!(
                    "must be empty or hold 1 number per sample ({n}), got {}",
                    self.heading_deg.len()
                ),
            );
        }
        if !self.attitude_deg.is_empty() && self.attitude_deg.len() != 3 * n {
            c.fail(
                format!("{base}/attitude_deg"),
                format!(
                    "must be empty or hold 3 numbers per sample ({} for {n} samples), got {}",
                    3 * n,
                    self.attitude_deg.len()
                ),
            );
        }
        for (name, column) in [("line", &self.line), ("time_s", &self.time_s)] {
            if !column.is_empty() && column.len() != n {
                c.fail(
                    format!("{base}/{name}"),
                    format!(
                        "must be empty or hold 1 number per sample ({n}), got {}",
                        column.len()
                    ),
                );
            }
        }
        if !self.heading_deg.is_empty() && !self.attitude_deg.is_empty() {
            c.fail(
                format!("{base}/heading_deg"),
                "give heading_deg or attitude_deg, not both",
            );
            c.fail(
                format!("{base}/attitude_deg"),
                "give attitude_deg or heading_deg, not both",
            );
        }
    }

    /// Every number finite: the one check a sample needs (shape checked first), made in one
    /// pass over the columns; a failure is then named field by field by `validate`.
    pub(crate) fn all_finite(&self) -> bool {
        [
            &self.position_m,
            &self.heading_deg,
            &self.attitude_deg,
            &self.readings_nt,
            &self.line,
            &self.time_s,
        ]
        .iter()
        .all(|c| c.all_finite())
    }

    /// Sample `i` in SI (the centre m, the attitude °, the readings T), of columns whose
    /// shape was checked.
    #[inline]
    pub(crate) fn sample_si(&self, i: usize) -> (Pose, Readings) {
        let p: [f64; 3] = self.position_m.read(3 * i);
        let r: [f64; 12] = self.readings_nt.read(12 * i);
        let readings =
            std::array::from_fn(|k| Vec3::new(r[3 * k], r[3 * k + 1], r[3 * k + 2]) * T_PER_NT);
        let centre = Vec3::new(p[0], p[1], p[2]);
        let pose = if self.attitude_deg.is_empty() {
            Pose::new(centre, self.heading_deg.get(i).unwrap_or(0.0))
        } else {
            Pose::with_attitude(centre, self.attitude_deg.read(3 * i))
        };
        (pose, readings)
    }

    /// Samples `from..to` all finite, or the error naming every non-finite number of the
    /// columns (`validate`), for columns whose shape was checked.
    pub(crate) fn check_range(
        &self,
        from: usize,
        to: usize,
        base: &str,
        title: &str,
    ) -> Result<(), super::JobError> {
        let heading_ok = (self.heading_deg.is_empty() || self.heading_deg.range_finite(from, to))
            && (self.line.is_empty() || self.line.range_finite(from, to))
            && (self.time_s.is_empty() || self.time_s.range_finite(from, to));
        let attitude_ok =
            self.attitude_deg.is_empty() || self.attitude_deg.range_finite(3 * from, 3 * to);
        if self.position_m.range_finite(3 * from, 3 * to)
            && heading_ok
            && attitude_ok
            && self.readings_nt.range_finite(12 * from, 12 * to)
        {
            return Ok(());
        }
        self.validate(base, title)
    }

    /// Fail `title` naming every non-finite number (pointers under `base`), in order; Ok when
    /// all are finite.
    pub(crate) fn validate(&self, base: &str, title: &str) -> Result<(), super::JobError> {
        if self.all_finite() {
            return Ok(());
        }
        let mut c = Check::default();
        for i in 0..self.len() {
            self.sample(&mut c, base, i);
        }
        c.finish(title)
    }

    /// Sample `i` as pose and readings in SI; every number must be finite (the pointer names
    /// the index in its column). Call after `check_shape` passed.
    pub(crate) fn sample(&self, c: &mut Check, base: &str, i: usize) -> (Pose, Readings) {
        const AXES: [&str; 3] = ["x", "y", "z"];
        const ANGLES: [&str; 3] = ["roll", "pitch", "heading"];
        let p: [f64; 3] = self.position_m.read(3 * i);
        let centre = Vec3::from_fn(|j, _| {
            c.finite_entry(
                || format!("{base}/position_m/{}", 3 * i + j),
                || format!("sample {i}, {}", AXES[j]),
                p[j],
            )
        });
        let heading = match self.heading_deg.get(i) {
            Some(h) => c.finite_entry(
                || format!("{base}/heading_deg/{i}"),
                || format!("sample {i}"),
                h,
            ),
            None => 0.0,
        };
        let attitude = (!self.attitude_deg.is_empty()).then(|| {
            let a: [f64; 3] = self.attitude_deg.read(3 * i);
            for (j, x) in a.iter().enumerate() {
                c.finite_entry(
                    || format!("{base}/attitude_deg/{}", 3 * i + j),
                    || format!("sample {i}, {}", ANGLES[j]),
                    *x,
                );
            }
            a
        });
        let r: [f64; 12] = self.readings_nt.read(12 * i);
        let readings = std::array::from_fn(|k| {
            Vec3::from_fn(|j, _| {
                let at = 12 * i + 3 * k + j;
                let what = || format!("sample {i}, sensor s{}, axis {}", k + 1, AXES[j]);
                c.finite_entry(|| format!("{base}/readings_nt/{at}"), what, r[3 * k + j]) * T_PER_NT
            })
        });
        if let Some(l) = self.line.get(i)
            && LineId::from_f64(l).is_none()
        {
            c.fail(
                format!("{base}/line/{i}"),
                "must be a whole number (a line id) of magnitude below 2^53",
            );
        }
        if let Some(t) = self.time_s.get(i) {
            c.finite_entry(|| format!("{base}/time_s/{i}"), || format!("sample {i}"), t);
        }
        let pose = match attitude {
            Some(a) => Pose::with_attitude(centre, a),
            None => Pose::new(centre, heading),
        };
        (pose, readings)
    }
}

/// Why estimate `index` is not "ok".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct IndexedMessage {
    /// Index of the sample (in a stream: counted from its first sample).
    pub index: u64,
    /// Why the estimate is not ok.
    pub message: String,
}

/// Estimates as flat arrays, one entry (or three, or nine) per sample, in order. A value a
/// sample does not have (no source for a singular sample, an infinite condition number) is
/// `null` in JSON and NaN in protobuf (and here). The standard errors, the covariance and σ are
/// given for the nonlinear method or when `sigma_nt` is given, the iterations and convergence
/// for the nonlinear method only (empty otherwise).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct EstimateColumns {
    /// 1 per sample: `ok`, `uncertain`, `inconsistent`, `singular` or `failed`.
    pub status: Vec<Status>,
    /// 3 per sample, m, world.
    #[serde(deserialize_with = "nan_for_null")]
    #[schema(value_type = Vec<Option<f64>>)]
    pub source_position_m: Vec<f64>,
    /// 3 per sample, A·m², world.
    #[serde(deserialize_with = "nan_for_null")]
    #[schema(value_type = Vec<Option<f64>>)]
    pub moment_am2: Vec<f64>,
    /// 1 per sample, m.
    #[serde(deserialize_with = "nan_for_null")]
    #[schema(value_type = Vec<Option<f64>>)]
    pub range_m: Vec<f64>,
    /// 1 per sample.
    #[serde(deserialize_with = "nan_for_null")]
    #[schema(value_type = Vec<Option<f64>>)]
    pub tensor_condition_number: Vec<f64>,
    /// 1 per sample, nT.
    #[serde(deserialize_with = "nan_for_null")]
    #[schema(value_type = Vec<Option<f64>>)]
    pub residual_rms_nt: Vec<f64>,
    /// 3 per sample, m, world (the nonlinear method, or `sigma_nt` given).
    #[serde(
        default,
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "nan_for_null"
    )]
    #[schema(value_type = Vec<Option<f64>>)]
    pub position_std_m: Vec<f64>,
    /// 3 per sample, A·m², world (as `position_std_m`).
    #[serde(
        default,
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "nan_for_null"
    )]
    #[schema(value_type = Vec<Option<f64>>)]
    pub moment_std_am2: Vec<f64>,
    /// 1 per sample (nonlinear).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub iterations: Vec<u32>,
    /// 1 per sample (nonlinear).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub converged: Vec<bool>,
    /// Only for the samples that have a message, in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub messages: Vec<IndexedMessage>,
    /// 9 per sample, m², world, the position's covariance by rows (as `position_std_m`).
    #[serde(
        default,
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "nan_for_null"
    )]
    #[schema(value_type = Vec<Option<f64>>)]
    pub position_covariance_m2: Vec<f64>,
    /// 1 per sample, nT: the σ behind the standard errors (as `position_std_m`).
    #[serde(
        default,
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "nan_for_null"
    )]
    #[schema(value_type = Vec<Option<f64>>)]
    pub sigma_nt: Vec<f64>,
    /// 1 per sample: ν of a σ estimated from residuals, 0 when σ was given (as
    /// `position_std_m`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sigma_dof: Vec<u32>,
    /// 1 per sample: the samples of its window, 0 for none (window methods).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub window_samples: Vec<u32>,
    /// 1 per sample: the index in the job of its window's first sample (window methods).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub window_first: Vec<u64>,
    /// 3 per sample, nT, world: the window's uniform background at the sample's time
    /// (window methods).
    #[serde(
        default,
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "nan_for_null"
    )]
    #[schema(value_type = Vec<Option<f64>>)]
    pub background_nt: Vec<f64>,
    /// 3 per sample, nT: its standard errors (window methods with a noise model).
    #[serde(
        default,
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "nan_for_null"
    )]
    #[schema(value_type = Vec<Option<f64>>)]
    pub background_std_nt: Vec<f64>,
    /// 3 per sample, nT/s, world: the background's drift (window methods, linear drift).
    #[serde(
        default,
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "nan_for_null"
    )]
    #[schema(value_type = Vec<Option<f64>>)]
    pub drift_nt_per_s: Vec<f64>,
    /// 3 per sample, nT/s: its standard errors (as `drift_nt_per_s`, with a noise model).
    #[serde(
        default,
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "nan_for_null"
    )]
    #[schema(value_type = Vec<Option<f64>>)]
    pub drift_std_nt_per_s: Vec<f64>,
    /// 1 per sample: χ² of the fit under the noise model, NaN (null) where there is none
    /// (`nonlinear` and `window` with a noise model).
    #[serde(
        default,
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "nan_for_null"
    )]
    #[schema(value_type = Vec<Option<f64>>)]
    pub chi2: Vec<f64>,
    /// 1 per sample: its degrees of freedom, 0 where there is none (as `chi2`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dof: Vec<u32>,
    /// 1 per sample: its p-value, NaN (null) where there is none (as `chi2`).
    #[serde(
        default,
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "nan_for_null"
    )]
    #[schema(value_type = Vec<Option<f64>>)]
    pub p_value: Vec<f64>,
}

/// Which of the optional columns an answer has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OptionalColumns {
    /// Iterations and convergence: the nonlinear method.
    pub nonlinear: bool,
    /// Standard errors, covariance and σ: the nonlinear method, or σ given.
    pub uncertainty: bool,
    /// The window and its background: a window method.
    pub window: bool,
    /// The background's drift: a window method with a linear drift.
    pub drift: bool,
    /// χ², its degrees of freedom and p-value: a fit of the readings with a noise model.
    pub consistency: bool,
}

/// JSON's `null` back into NaN (serde_json writes NaN as `null`).
fn nan_for_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let v: Vec<Option<f64>> = Deserialize::deserialize(d)?;
    Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
}

impl EstimateColumns {
    pub fn len(&self) -> usize {
        self.status.len()
    }

    pub fn is_empty(&self) -> bool {
        self.status.is_empty()
    }

    /// `n` estimates to be written through `EstimateColumns::view_mut` (every entry is
    /// overwritten there; the zeros are only a start).
    pub fn filled(n: usize, shape: OptionalColumns) -> Self {
        let per = |k: usize| if shape.nonlinear { k * n } else { 0 };
        let unc = |k: usize| if shape.uncertainty { k * n } else { 0 };
        let win = |k: usize, also: bool| if shape.window && also { k * n } else { 0 };
        let chi = |k: usize| if shape.consistency { k * n } else { 0 };
        Self {
            status: vec![Status::Ok; n],
            source_position_m: vec![0.0; 3 * n],
            moment_am2: vec![0.0; 3 * n],
            range_m: vec![0.0; n],
            tensor_condition_number: vec![0.0; n],
            residual_rms_nt: vec![0.0; n],
            position_std_m: vec![0.0; unc(3)],
            moment_std_am2: vec![0.0; unc(3)],
            iterations: vec![0; per(1)],
            converged: vec![false; per(1)],
            messages: Vec::new(),
            position_covariance_m2: vec![0.0; unc(9)],
            sigma_nt: vec![0.0; unc(1)],
            sigma_dof: vec![0; unc(1)],
            window_samples: vec![0; win(1, true)],
            window_first: vec![0; win(1, true)],
            background_nt: vec![0.0; win(3, true)],
            background_std_nt: vec![0.0; win(3, shape.uncertainty)],
            drift_nt_per_s: vec![0.0; win(3, shape.drift)],
            drift_std_nt_per_s: vec![0.0; win(3, shape.drift && shape.uncertainty)],
            chi2: vec![0.0; chi(1)],
            dof: vec![0; chi(1)],
            p_value: vec![0.0; chi(1)],
        }
    }

    /// Every column of every estimate, mutably, to be cut into runs written in parallel.
    pub(crate) fn view_mut(&mut self) -> ColumnsMut<'_> {
        ColumnsMut {
            status: &mut self.status,
            source_position_m: &mut self.source_position_m,
            moment_am2: &mut self.moment_am2,
            range_m: &mut self.range_m,
            tensor_condition_number: &mut self.tensor_condition_number,
            residual_rms_nt: &mut self.residual_rms_nt,
            position_std_m: &mut self.position_std_m,
            moment_std_am2: &mut self.moment_std_am2,
            iterations: &mut self.iterations,
            converged: &mut self.converged,
            position_covariance_m2: &mut self.position_covariance_m2,
            sigma_nt: &mut self.sigma_nt,
            sigma_dof: &mut self.sigma_dof,
            window_samples: &mut self.window_samples,
            window_first: &mut self.window_first,
            background_nt: &mut self.background_nt,
            background_std_nt: &mut self.background_std_nt,
            drift_nt_per_s: &mut self.drift_nt_per_s,
            drift_std_nt_per_s: &mut self.drift_std_nt_per_s,
            chi2: &mut self.chi2,
            dof: &mut self.dof,
            p_value: &mut self.p_value,
        }
    }

    /// Append `other`, whose estimates follow this one's.
    pub fn append(&mut self, mut other: EstimateColumns) {
        self.status.append(&mut other.status);
        self.source_position_m.append(&mut other.source_position_m);
        self.moment_am2.append(&mut other.moment_am2);
        self.range_m.append(&mut other.range_m);
        self.tensor_condition_number
            .append(&mut other.tensor_condition_number);
        self.residual_rms_nt.append(&mut other.residual_rms_nt);
        self.position_std_m.append(&mut other.position_std_m);
        self.moment_std_am2.append(&mut other.moment_std_am2);
        self.iterations.append(&mut other.iterations);
        self.converged.append(&mut other.converged);
        self.messages.append(&mut other.messages);
        self.position_covariance_m2
            .append(&mut other.position_covariance_m2);
        self.sigma_nt.append(&mut other.sigma_nt);
        self.sigma_dof.append(&mut other.sigma_dof);
        self.window_samples.append(&mut other.window_samples);
        self.window_first.append(&mut other.window_first);
        self.background_nt.append(&mut other.background_nt);
        self.background_std_nt.append(&mut other.background_std_nt);
        self.drift_nt_per_s.append(&mut other.drift_nt_per_s);
        self.drift_std_nt_per_s
            .append(&mut other.drift_std_nt_per_s);
        self.chi2.append(&mut other.chi2);
        self.dof.append(&mut other.dof);
        self.p_value.append(&mut other.p_value);
    }
}

/// Estimates `0..len()` of some columns, mutably (the optional columns empty where the answer
/// has none: [`OptionalColumns`]).
pub(crate) struct ColumnsMut<'a> {
    status: &'a mut [Status],
    source_position_m: &'a mut [f64],
    moment_am2: &'a mut [f64],
    range_m: &'a mut [f64],
    tensor_condition_number: &'a mut [f64],
    residual_rms_nt: &'a mut [f64],
    position_std_m: &'a mut [f64],
    moment_std_am2: &'a mut [f64],
    iterations: &'a mut [u32],
    converged: &'a mut [bool],
    position_covariance_m2: &'a mut [f64],
    sigma_nt: &'a mut [f64],
    sigma_dof: &'a mut [u32],
    window_samples: &'a mut [u32],
    window_first: &'a mut [u64],
    background_nt: &'a mut [f64],
    background_std_nt: &'a mut [f64],
    drift_nt_per_s: &'a mut [f64],
    drift_std_nt_per_s: &'a mut [f64],
    chi2: &'a mut [f64],
    dof: &'a mut [u32],
    p_value: &'a mut [f64],
}

/// The first `k` entries of `*v` (`per` values each), leaving the rest in `*v`; an empty
/// column stays empty.
fn front<'a, T>(v: &mut &'a mut [T], k: usize, per: usize) -> &'a mut [T] {
    if v.is_empty() {
        return &mut [];
    }
    let (a, b) = std::mem::take(v).split_at_mut(k * per);
    *v = b;
    a
}

impl<'a> ColumnsMut<'a> {
    pub(crate) fn len(&self) -> usize {
        self.status.len()
    }

    /// Estimates `0..k` as a view of their own; `self` keeps the rest.
    pub(crate) fn split_front(&mut self, k: usize) -> ColumnsMut<'a> {
        ColumnsMut {
            status: front(&mut self.status, k, 1),
            source_position_m: front(&mut self.source_position_m, k, 3),
            moment_am2: front(&mut self.moment_am2, k, 3),
            range_m: front(&mut self.range_m, k, 1),
            tensor_condition_number: front(&mut self.tensor_condition_number, k, 1),
            residual_rms_nt: front(&mut self.residual_rms_nt, k, 1),
            position_std_m: front(&mut self.position_std_m, k, 3),
            moment_std_am2: front(&mut self.moment_std_am2, k, 3),
            iterations: front(&mut self.iterations, k, 1),
            converged: front(&mut self.converged, k, 1),
            position_covariance_m2: front(&mut self.position_covariance_m2, k, 9),
            sigma_nt: front(&mut self.sigma_nt, k, 1),
            sigma_dof: front(&mut self.sigma_dof, k, 1),
            window_samples: front(&mut self.window_samples, k, 1),
            window_first: front(&mut self.window_first, k, 1),
            background_nt: front(&mut self.background_nt, k, 3),
            background_std_nt: front(&mut self.background_std_nt, k, 3),
            drift_nt_per_s: front(&mut self.drift_nt_per_s, k, 3),
            drift_std_nt_per_s: front(&mut self.drift_std_nt_per_s, k, 3),
            chi2: front(&mut self.chi2, k, 1),
            dof: front(&mut self.dof, k, 1),
            p_value: front(&mut self.p_value, k, 1),
        }
    }

    /// Write estimate `e` at `j` (absent values as NaN; the optional columns when they are
    /// there); its message, if any, is given back.
    #[inline]
    pub(crate) fn set(&mut self, j: usize, e: &Estimate) -> Option<String> {
        let nan3 = [f64::NAN; 3];
        self.status[j] = e.status;
        self.source_position_m[3 * j..3 * j + 3]
            .copy_from_slice(&e.source_position_m.unwrap_or(nan3));
        self.moment_am2[3 * j..3 * j + 3].copy_from_slice(&e.moment_am2.unwrap_or(nan3));
        self.range_m[j] = e.range_m.unwrap_or(f64::NAN);
        let d = &e.diagnostics;
        self.tensor_condition_number[j] = d.tensor_condition_number.unwrap_or(f64::NAN);
        self.residual_rms_nt[j] = d.residual_rms_nt.unwrap_or(f64::NAN);
        if !self.position_std_m.is_empty() {
            self.position_std_m[3 * j..3 * j + 3]
                .copy_from_slice(&e.position_std_m.unwrap_or(nan3));
            self.moment_std_am2[3 * j..3 * j + 3]
                .copy_from_slice(&e.moment_std_am2.unwrap_or(nan3));
            let cov = e.position_covariance_m2.unwrap_or([nan3; 3]);
            for (i, row) in cov.iter().enumerate() {
                self.position_covariance_m2[9 * j + 3 * i..9 * j + 3 * i + 3].copy_from_slice(row);
            }
            self.sigma_nt[j] = d.sigma_nt.unwrap_or(f64::NAN);
            self.sigma_dof[j] = d.sigma_dof.unwrap_or(0);
        }
        if !self.iterations.is_empty() {
            self.iterations[j] = d.iterations.unwrap_or(0);
            self.converged[j] = d.converged.unwrap_or(false);
        }
        if !self.window_samples.is_empty() {
            let w = e.window.as_deref();
            self.window_samples[j] = w.map_or(0, |w| w.samples);
            self.window_first[j] = w.map_or(0, |w| w.first);
            let put = |col: &mut [f64], v: Option<V3>| {
                if !col.is_empty() {
                    col[3 * j..3 * j + 3].copy_from_slice(&v.unwrap_or(nan3));
                }
            };
            put(self.background_nt, w.map(|w| w.background_nt));
            put(self.background_std_nt, w.and_then(|w| w.background_std_nt));
            put(self.drift_nt_per_s, w.and_then(|w| w.drift_nt_per_s));
            put(
                self.drift_std_nt_per_s,
                w.and_then(|w| w.drift_std_nt_per_s),
            );
        }
        if !self.chi2.is_empty() {
            self.chi2[j] = d.fit.chi2.unwrap_or(f64::NAN);
            self.dof[j] = d.fit.dof.unwrap_or(0);
            self.p_value[j] = d.fit.p_value.unwrap_or(f64::NAN);
        }
        d.message.clone()
    }
}

/// The `oneOf` of a request whose samples come as objects (`samples`, at least one) or as
/// columns (`sample_columns`), exactly as the jobs judge them: an absent field and `null` are
/// the same, and `samples: []` beside `sample_columns` is allowed.
pub fn samples_or_columns() -> serde_json::Value {
    serde_json::json!([
        {"required": ["sample_columns"],
         "properties": {"sample_columns": {"type": "object"}, "samples": {"maxItems": 0}}},
        {"required": ["samples"],
         "properties": {"samples": {"minItems": 1}, "sample_columns": {"type": "null"}}}
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::Diagnostics;

    fn spec(i: usize) -> SampleSpec {
        let x = i as f64;
        SampleSpec {
            position_m: [x, x + 0.5, 100.0],
            heading_deg: Some(10.0 * x),
            attitude_deg: None,
            readings_nt: std::array::from_fn(|k| [x + k as f64, -(k as f64), 2.0 * x]),
            line: None,
            time_s: None,
        }
    }

    #[test]
    fn columns_hold_the_samples_in_order_and_validate_back_to_them() {
        let specs: Vec<SampleSpec> = (0..5).map(spec).collect();
        let cols = SampleColumns::from_samples(&specs);
        assert_eq!(cols.len(), 5);
        assert_eq!(
            cols.readings_nt.get(12 * 3 + 3 * 2 + 1),
            Some(specs[3].readings_nt[2][1])
        );
        let mut c = Check::default();
        cols.check_shape(&mut c, "/c");
        let from_cols: Vec<_> = (0..5).map(|i| cols.sample(&mut c, "/c", i)).collect();
        let mut c2 = Check::default();
        let from_rows: Vec<_> = specs
            .iter()
            .enumerate()
            .map(|(i, s)| crate::jobs::check::sample(&mut c2, i, s, "/s"))
            .collect();
        assert!(c.ok() && c2.ok());
        assert_eq!(from_cols, from_rows);
    }

    #[test]
    fn the_fast_route_gives_the_checked_samples() {
        let cols = SampleColumns::from_samples(&(0..7).map(spec).collect::<Vec<_>>());
        assert!(cols.all_finite());
        assert!(cols.validate("/c", "t").is_ok());
        let mut c = Check::default();
        for i in 0..7 {
            assert_eq!(cols.sample_si(i), cols.sample(&mut c, "/c", i));
        }
        assert!(c.ok());
        let mut bad = cols.clone();
        bad.heading_deg.make_mut()[4] = f64::INFINITY;
        bad.position_m.make_mut()[20] = f64::NAN;
        assert!(!bad.all_finite());
        let e = bad.validate("/c", "t").unwrap_err();
        let at: Vec<_> = e.errors.iter().map(|f| f.pointer.as_str()).collect();
        assert_eq!(at, ["/c/heading_deg/4", "/c/position_m/20"]);
    }

    #[test]
    fn bad_columns_name_the_column_and_the_index() {
        let mut cols = SampleColumns::from_samples(&[spec(0), spec(1)]);
        cols.readings_nt.make_mut()[12 + 7] = f64::NAN;
        let mut c = Check::default();
        cols.check_shape(&mut c, "/c");
        assert!(c.ok());
        cols.sample(&mut c, "/c", 0);
        cols.sample(&mut c, "/c", 1);
        let e = c.finish("t").unwrap_err();
        assert_eq!(e.errors[0].pointer, "/c/readings_nt/19");
        // Entry 19 = 12·1 + 3·2 + 1: sample 1, the third sensor, its y axis.
        assert_eq!(
            e.errors[0].detail,
            "must be a finite number (sample 1, sensor s3, axis y)"
        );

        cols.position_m.make_mut().pop();
        cols.heading_deg.make_mut().push(0.0);
        let mut c = Check::default();
        cols.check_shape(&mut c, "/c");
        let e = c.finish("t").unwrap_err();
        let pointers: Vec<&str> = e.errors.iter().map(|f| f.pointer.as_str()).collect();
        assert_eq!(pointers, ["/c/position_m", "/c/heading_deg"]);
    }

    #[test]
    fn absent_values_are_nan_here_and_null_in_json() {
        let mut cols = EstimateColumns::filled(
            2,
            OptionalColumns {
                nonlinear: false,
                uncertainty: false,
                window: false,
                drift: false,
                consistency: false,
            },
        );
        let ok = Estimate {
            source_position_m: Some([1.0, 2.0, 3.0]),
            range_m: Some(4.0),
            ..Estimate::without_source(Status::Ok, Diagnostics::default())
        };
        let singular = Estimate::without_source(
            Status::Singular,
            Diagnostics {
                message: Some("why".into()),
                ..Diagnostics::default()
            },
        );
        let mut view = cols.view_mut();
        let mut first = view.split_front(1);
        assert_eq!((first.len(), view.len()), (1, 1));
        assert_eq!(first.set(0, &ok), None);
        assert_eq!(view.set(0, &singular).as_deref(), Some("why"));
        cols.messages.push(IndexedMessage {
            index: 1,
            message: "why".into(),
        });
        assert_eq!(cols.source_position_m[..3], [1.0, 2.0, 3.0]);
        assert!(cols.source_position_m[3..].iter().all(|x| x.is_nan()));
        let json = serde_json::to_value(&cols).unwrap();
        assert_eq!(json["range_m"], serde_json::json!([4.0, null]));
        assert_eq!(json["status"], serde_json::json!(["ok", "singular"]));
        assert_eq!(json["messages"][0]["index"], 1);
        let back: EstimateColumns = serde_json::from_value(json).unwrap();
        assert_eq!(back.range_m[0], 4.0);
        assert!(back.range_m[1].is_nan());
    }
}
