//! The localize contract: the request, its answer and the joint fit's, with their OpenAPI
//! schemas.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::setup::Terms;
use crate::jobs::columns::{EstimateColumns, SampleColumns};
use crate::jobs::{Estimate, GradiometerSpec, SampleSpec, SourceFit, Status, V3, schema};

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
    /// Tensor Euler with a base level over a window of neighbours along the sample's line:
    /// the source position and the uniform background (with a linear drift, its rate) fitted
    /// together, then the sample's moment.
    #[serde(rename = "euler_window")]
    EulerWindow,
    /// The nonlinear fit of the source's position and moment and the uniform background (with
    /// a linear drift, its rate) to the readings of the window's samples at the sensors' real
    /// positions, started from `euler_window`, weighted by the noise model; with standard
    /// errors and, when the noise is known, χ² and its p-value.
    Window,
}

impl Method {
    /// A window method: each sample fitted with its neighbours.
    pub fn is_window(self) -> bool {
        matches!(self, Method::EulerWindow | Method::Window)
    }

    /// A fit of the readings (residuals, iterations, χ²): `nonlinear` and `window`.
    pub fn fits_readings(self) -> bool {
        matches!(self, Method::Nonlinear | Method::Window)
    }
}

/// The window of a window method: `samples` (K, the window's length in samples, at least 5)
/// or `length_m` (its length along the line, m), not both. Without it each line's window is
/// three times the median range of a first pass with 41 samples (clamped to the line).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WindowSpec {
    /// K samples, at least 5 (9 with a linear drift).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::jobs::spec::optional_whole_u32"
    )]
    #[schema(minimum = 5, maximum = 4294967295_u64)]
    pub samples: Option<u32>,
    /// The window's length along the line, m (> 0): K follows from the line's median
    /// spacing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0)]
    pub length_m: Option<f64>,
}

/// What the readings carry besides the sources' anomaly: a uniform field (the Earth's, about
/// 49,000 nT) that one sample cannot tell from a distant source. `euler` and `nonlinear` need
/// to be told; the joint fit and the window methods default to `estimate`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(
    tag = "mode",
    rename_all = "lowercase",
    deny_unknown_fields,
    try_from = "BackgroundObject"
)]
pub enum BackgroundSpec {
    /// The readings hold the anomaly only: the caller removed the background.
    None,
    /// A known uniform field, subtracted from every reading.
    Known {
        /// The field, nT, world.
        #[schema(value_type = schema::Vec3)]
        field_nt: V3,
        /// Its uncertainty, nT, per axis (≥ 0): the same error on every sensor, so it joins
        /// the common-mode term of the noise model. Absent: exact.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schema(minimum = 0.0)]
        sigma_nt: Option<f64>,
    },
    /// Fitted with the source: by a window method over each sample's window, or by the joint
    /// fit (a constant field), whose field the per-sample estimates then use.
    Estimate {
        /// How the field moves over the fit: `constant` or `linear` in time. Default: `linear`
        /// for the window methods, `constant` for the joint fit (the only one it takes).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        drift: Option<DriftSpec>,
    },
}

/// A `background` object as JSON writes it: every mode's fields, each checked against its
/// mode (serde's tagged enums let a field of another mode through on `none`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BackgroundObject {
    mode: BackgroundModeName,
    #[serde(default)]
    field_nt: Option<V3>,
    #[serde(default)]
    sigma_nt: Option<f64>,
    #[serde(default)]
    drift: Option<DriftSpec>,
}

#[derive(Deserialize)]
#[serde(rename_all = "lowercase")]
enum BackgroundModeName {
    None,
    Known,
    Estimate,
}

impl TryFrom<BackgroundObject> for BackgroundSpec {
    type Error = String;
    fn try_from(b: BackgroundObject) -> Result<Self, String> {
        let stray = |name: &str, set: bool, mode: &str| {
            if set {
                Err(format!("{name} is not a field of mode {mode}"))
            } else {
                Ok(())
            }
        };
        match b.mode {
            BackgroundModeName::None => {
                stray("field_nt", b.field_nt.is_some(), "none")?;
                stray("sigma_nt", b.sigma_nt.is_some(), "none")?;
                stray("drift", b.drift.is_some(), "none")?;
                Ok(Self::None)
            }
            BackgroundModeName::Known => {
                stray("drift", b.drift.is_some(), "known")?;
                let field_nt = b.field_nt.ok_or("mode known needs field_nt")?;
                Ok(Self::Known {
                    field_nt,
                    sigma_nt: b.sigma_nt,
                })
            }
            BackgroundModeName::Estimate => {
                stray("field_nt", b.field_nt.is_some(), "estimate")?;
                stray("sigma_nt", b.sigma_nt.is_some(), "estimate")?;
                Ok(Self::Estimate { drift: b.drift })
            }
        }
    }
}

/// How an estimated background moves over a fit.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum DriftSpec {
    /// One field for the whole fit.
    #[default]
    Constant,
    /// A field and its rate of change in time.
    Linear,
}

/// What a sample's readings' noise is made of (PHYSICS.md, "A real survey").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NoiseModelSpec {
    /// σ, nT: independent on each axis of each sensor. At least 1e-9.
    #[schema(minimum = 1e-9)]
    pub sigma_nt: f64,
    /// σ_c, nT, per axis: an error shared by the four sensors (a field the instrument moves
    /// through, a background known to σ). ≥ 0, default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 0.0)]
    pub sigma_common_nt: Option<f64>,
    /// σ_att, degrees, per axis of the gradiometer frame: the reported attitude's error (an
    /// INS's is a few hundredths of a degree), which moves every sensor's reading through the
    /// field and, by its lever arm, through the gradient. ≥ 0, default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 0.0)]
    pub attitude_sigma_deg: Option<f64>,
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
    /// Per-sample method: `euler` (default), `nonlinear`, `euler_window` or `window`.
    #[serde(default)]
    pub method: Method,
    /// The window of `euler_window` and `window`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<WindowSpec>,
    /// Also fit one source to every sample together.
    #[serde(default)]
    pub joint: bool,
    /// What the readings carry besides the anomaly: `none`, `known` or `estimate`. Required
    /// for `euler` and `nonlinear` (one sample cannot tell a uniform background from a distant
    /// source: a background left in the readings moves the answer kilometres); the joint fit
    /// and the window methods default to `estimate`, and the window methods take only it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub background: Option<BackgroundSpec>,
    /// Shorthand for `background: {"mode": "known", "field_nt": …}` (not with `background`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_nt: Option<V3>,
    /// Shorthand for `background: {"mode": "estimate"}` (not with `background` or
    /// `background_nt`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub estimate_background: bool,
    /// The readings' noise model. With it every estimate carries standard errors and a
    /// position covariance (Euler's by first-order propagation through Eq 4–6), and every fit
    /// is weighted by it. Without it Euler reports none, and the nonlinear and joint fits
    /// estimate σ from their residuals (`diagnostics.sigma_dof` says from how many degrees of
    /// freedom).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseModelSpec>,
    /// Shorthand for `noise: {"sigma_nt": σ}` (not with `noise`), nT.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1e-9)]
    pub sigma_nt: Option<f64>,
    /// An estimate whose predicted 1-σ position error √trace(`position_covariance_m2`) exceeds
    /// this fraction of its `range_m` has status `uncertain`. Default 0.1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0)]
    pub max_relative_error: Option<f64>,
    /// A fit whose χ² under the noise model has a p-value below this is `inconsistent` (the
    /// model does not explain the readings). In (0, 1); default 0.001.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0, exclusive_maximum = 1.0)]
    pub min_p_value: Option<f64>,
}

/// The default of `max_relative_error`.
pub const DEFAULT_MAX_RELATIVE_ERROR: f64 = 0.1;
/// The default of `min_p_value`.
pub const DEFAULT_MIN_P_VALUE: f64 = 1e-3;

/// One source fitted to every sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JointFit {
    /// `ok`, `inconsistent` (χ²'s p-value below `min_p_value`: one dipole and the background
    /// do not explain the samples) or `failed` (the fit did not converge).
    pub status: Status,
    /// The source with its standard errors and position covariance.
    #[serde(flatten)]
    pub source: SourceFit,
    /// The background used (given) or fitted, nT, world.
    #[schema(value_type = schema::Vec3)]
    pub background_nt: V3,
    /// Standard errors of the fitted background, nT (only when estimated).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_std_nt: Option<V3>,
    /// RMS of the readings minus the fitted model, nT; null (NaN in protobuf) when it is not
    /// finite.
    #[serde(deserialize_with = "crate::jobs::spec::nan_for_null")]
    #[schema(value_type = Option<f64>)]
    pub residual_rms_nt: f64,
    /// Levenberg–Marquardt iterations.
    pub iterations: u32,
    /// Whether the fit converged.
    pub converged: bool,
    /// The reading σ behind the standard errors, nT: `sigma_nt`, or the residuals' own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_nt: Option<f64>,
    /// ν of a σ estimated from the residuals (absent when σ was given); the standard errors
    /// then include Student's factor √(ν/(ν − 2)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_dof: Option<u32>,
    /// χ² of the fit under the noise model (when it is known).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chi2: Option<f64>,
    /// Its degrees of freedom: readings less parameters.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dof: Option<u32>,
    /// Its p-value, 1 − F(χ²; ν).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p_value: Option<f64>,
    /// Why the status is not `ok`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
}

/// The answer of a localize job: the estimates in the form the samples came in, and the joint
/// fit when it was asked for.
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
    /// Without a noise model: σ pooled over the estimates whose fits estimated it from their
    /// residuals (`nonlinear`, `window`), with its degrees of freedom. Such estimates have no
    /// χ² and no p-value; this is what the whole job says of the noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_estimate: Option<NoiseEstimate>,
}

/// σ pooled over a job's estimates: σ² = Σ ν_i s_i² / Σ ν_i over the located estimates
/// (status ok, uncertain or inconsistent) whose s_i (`diagnostics.sigma_nt`) has ν_i
/// (`diagnostics.sigma_dof`) degrees of freedom.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct NoiseEstimate {
    /// σ, nT, per axis of each sensor.
    pub sigma_nt: f64,
    /// Σ ν_i.
    pub dof: u64,
    /// How many estimates were pooled.
    pub estimates: u64,
}

/// The sums behind a [`NoiseEstimate`]. Σ ν_i s_i² is summed exactly (Shewchuk's partials,
/// as Python's `math.fsum`), so the pooled σ does not depend on how a job split its samples
/// into runs: every wire answers the same bits.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NoisePool {
    /// Non-overlapping partials whose exact sum is Σ ν_i s_i², nT².
    partials: Vec<f64>,
    dof: u64,
    estimates: u64,
}

impl NoisePool {
    /// Add `x` to the exact sum.
    fn add_exact(&mut self, mut x: f64) {
        let mut kept = 0;
        for i in 0..self.partials.len() {
            let mut y = self.partials[i];
            if x.abs() < y.abs() {
                std::mem::swap(&mut x, &mut y);
            }
            let hi = x + y;
            let lo = y - (hi - x);
            if lo != 0.0 {
                self.partials[kept] = lo;
                kept += 1;
            }
            x = hi;
        }
        self.partials.truncate(kept);
        self.partials.push(x);
    }

    /// The exact sum, rounded once (Python's `fsum`, its half-even step included).
    fn sum(&self) -> f64 {
        let p = &self.partials;
        let Some(mut n) = p.len().checked_sub(1) else {
            return 0.0;
        };
        let mut hi = p[n];
        let mut lo = 0.0;
        while n > 0 {
            let x = hi;
            n -= 1;
            let y = p[n];
            hi = x + y;
            lo = y - (hi - x);
            if lo != 0.0 {
                break;
            }
        }
        if n > 0 && ((lo < 0.0 && p[n - 1] < 0.0) || (lo > 0.0 && p[n - 1] > 0.0)) {
            let y = lo * 2.0;
            let x = hi + y;
            if y == x - hi {
                hi = x;
            }
        }
        hi
    }

    /// Pool `e`'s σ when it was estimated from residuals and the estimate is located.
    pub fn add(&mut self, e: &crate::jobs::Estimate) {
        use crate::jobs::Status;
        let located = matches!(
            e.status,
            Status::Ok | Status::Uncertain | Status::Inconsistent
        );
        if let (true, Some(s), Some(nu)) =
            (located, e.diagnostics.sigma_nt, e.diagnostics.sigma_dof)
            && s.is_finite()
            && nu > 0
        {
            self.add_exact(f64::from(nu) * s * s);
            self.dof += u64::from(nu);
            self.estimates += 1;
        }
    }

    /// Another job's (or chunk's) pooled σ into this pool.
    pub fn add_pooled(&mut self, n: &NoiseEstimate) {
        self.add_exact(n.dof as f64 * n.sigma_nt * n.sigma_nt);
        self.dof += n.dof;
        self.estimates += n.estimates;
    }

    /// Both pools together.
    pub fn merged(mut self, other: Self) -> Self {
        for x in other.partials {
            self.add_exact(x);
        }
        self.dof += other.dof;
        self.estimates += other.estimates;
        self
    }

    /// The pooled σ, when any estimate was pooled and it is finite.
    pub fn estimate(&self) -> Option<NoiseEstimate> {
        let sigma = (self.sum() / self.dof as f64).sqrt();
        (self.dof > 0 && sigma.is_finite()).then_some(NoiseEstimate {
            sigma_nt: sigma,
            dof: self.dof,
            estimates: self.estimates,
        })
    }
}

/// Smallest σ a request may give, nT (1e-18 T): below it σ² underflows in the fit.
pub const MIN_SIGMA_NT: f64 = 1e-9;

impl LocalizeRequest {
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

    /// What the request says of its readings.
    pub fn terms(&self) -> Terms {
        Terms {
            background: self.background,
            background_nt: self.background_nt,
            estimate_background: self.estimate_background,
            noise: self.noise,
            sigma_nt: self.sigma_nt,
            max_relative_error: self.max_relative_error,
            min_p_value: self.min_p_value,
            joint: self.joint,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::ToProto;

    /// A joint fit's residual that is not finite is null in JSON, read back as NaN, and NaN in
    /// protobuf: never a large finite number that looks like a fit.
    #[test]
    fn the_pooled_sum_is_exact_however_the_runs_split_it() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        // Squares over twelve orders of magnitude, where a plain sum's grouping shows.
        let xs: Vec<f64> = (0..2000)
            .map(|_| 10f64.powf(rng.random_range(-6.0..6.0)))
            .collect();
        let pooled = |run: usize| {
            xs.chunks(run)
                .map(|c| {
                    let mut p = NoisePool::default();
                    for x in c {
                        p.add_exact(*x);
                    }
                    p
                })
                .fold(NoisePool::default(), NoisePool::merged)
                .sum()
        };
        let one = pooled(xs.len());
        for run in [1, 7, 64, 333] {
            assert_eq!(pooled(run).to_bits(), one.to_bits(), "run {run}");
        }
        // Against a sum in twice the precision: the values sorted, added as (hi, lo) pairs.
        let mut sorted = xs.clone();
        sorted.sort_by(f64::total_cmp);
        let (mut hi, mut lo) = (0.0f64, 0.0f64);
        for x in sorted {
            let s = hi + x;
            lo += (hi - s) + x;
            hi = s;
        }
        assert!(
            (one - (hi + lo)).abs() <= f64::EPSILON * one,
            "{one} vs {}",
            hi + lo
        );
        let naive: f64 = xs.iter().sum();
        assert!((one - naive).abs() <= 1e-12 * one);
    }

    #[test]
    fn a_residual_that_is_not_finite_is_null_in_json_and_nan_in_protobuf() {
        let text = r#"{"status":"failed","source_position_m":[1,2,3],"moment_am2":[4,5,6],"background_nt":[0,0,0],
            "residual_rms_nt":null,"iterations":7,"converged":false}"#;
        let fit: JointFit = serde_json::from_str(text).unwrap();
        assert!(fit.residual_rms_nt.is_nan());
        let json = serde_json::to_value(&fit).unwrap();
        assert_eq!(json["residual_rms_nt"], serde_json::Value::Null);
        let answer = LocalizeResponse {
            estimates: vec![],
            estimate_columns: None,
            joint: Some(fit),
            noise_estimate: None,
        };
        let pb = answer.to_proto();
        assert!(pb.joint.expect("joint").residual_rms_nt.is_nan());
    }
}
