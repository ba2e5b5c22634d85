//! The terms of a survey job — the per-sample method, the window, the background and its
//! drift, the noise model — as the contract gives them (with their OpenAPI schemas), and σ
//! pooled over a job's estimates.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::jobs::V3;
use crate::jobs::schema;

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

/// The largest lag a request may give, s.
pub const MAX_LAG_S: f64 = 10.0;

/// When a sample's readings were taken against its `time_s` (PHYSICS.md, "Navigation, lag and
/// heading"): readings stamped at t taken at t − τ, at the sample's position moved back along
/// its line's track by v τ (v from the line's positions and times; the attitude the sample's
/// own). Every sample needs `time_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(
    tag = "mode",
    rename_all = "lowercase",
    deny_unknown_fields,
    try_from = "LagObject"
)]
pub enum LagSpec {
    /// The readings were taken when they were stamped (the default).
    None,
    /// The readings were taken `lag_s` seconds before their stamp.
    Known {
        /// τ, s: from −10 to 10.
        #[schema(minimum = -10.0, maximum = 10.0)]
        lag_s: f64,
    },
    /// One lag for the whole survey, estimated with its targets (lines flown both ways make it
    /// observable; on lines flown one way it is a shift along the track that χ² does not see,
    /// and the request is refused). `targets` only: a window method's window is one line.
    Estimate,
}

/// A `lag` object as JSON writes it: every mode's fields, each checked against its mode.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LagObject {
    mode: LagModeName,
    #[serde(default)]
    lag_s: Option<f64>,
}

#[derive(Deserialize)]
#[serde(rename_all = "lowercase")]
enum LagModeName {
    None,
    Known,
    Estimate,
}

impl TryFrom<LagObject> for LagSpec {
    type Error = String;
    fn try_from(l: LagObject) -> Result<Self, String> {
        match (l.mode, l.lag_s) {
            (LagModeName::None, None) => Ok(Self::None),
            (LagModeName::Estimate, None) => Ok(Self::Estimate),
            (LagModeName::Known, Some(lag_s)) => Ok(Self::Known { lag_s }),
            (LagModeName::Known, None) => Err("mode known needs lag_s".into()),
            (_, Some(_)) => Err("lag_s is a field of mode known only".into()),
        }
    }
}

impl LagSpec {
    /// The problem with this lag, if any: (the field under `lag`, the rule).
    pub fn problem(&self) -> Option<(&'static str, String)> {
        match self {
            Self::Known { lag_s } if !(lag_s.is_finite() && lag_s.abs() <= MAX_LAG_S) => Some((
                "/lag_s",
                format!("must be a finite number of seconds from -{MAX_LAG_S} to {MAX_LAG_S}"),
            )),
            _ => None,
        }
    }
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
    /// σ of the reported positions' error, m, world [east, north, up] (a GNSS's: 0.01–0.03):
    /// each ≥ 0. `targets` and the `window` method (without `joint`) marginalise it in every
    /// fit (docs/PHYSICS.md, "Detecting targets"); the other methods and calibrate refuse it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<super::super::schema::Sigma3>)]
    pub position_sigma_m: Option<[f64; 3]>,
    /// The position error's correlation time, s (a first-order Gauss–Markov process); > 0,
    /// needs every sample's `time_s`. Absent: one offset for the whole survey.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0)]
    pub position_correlation_s: Option<f64>,
    /// σ of a heading bias constant over the survey, degrees (an INS's): ≥ 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 0.0)]
    pub heading_bias_sigma_deg: Option<f64>,
}

impl NoiseModelSpec {
    /// A noise model of white σ (nT) alone.
    pub fn white(sigma_nt: f64) -> Self {
        NoiseModelSpec {
            sigma_nt,
            sigma_common_nt: None,
            attitude_sigma_deg: None,
            position_sigma_m: None,
            position_correlation_s: None,
            heading_bias_sigma_deg: None,
        }
    }

    /// Whether it names a navigation error (position, its correlation, heading bias).
    pub fn has_navigation(&self) -> bool {
        self.position_sigma_m.is_some()
            || self.position_correlation_s.is_some()
            || self.heading_bias_sigma_deg.is_some()
    }
}

/// The default of `max_relative_error`.
pub const DEFAULT_MAX_RELATIVE_ERROR: f64 = 0.1;
/// The default of `min_p_value`.
pub const DEFAULT_MIN_P_VALUE: f64 = 1e-3;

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
