//! One sample's estimate, as every localize method, `simulate` and the columns report it.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::schema;
use super::spec::{M3, V3, arr, finite, rows, std3, v3};
use crate::physics::noise::Chi2;
use crate::physics::{Dipole, Mat3, Vec3};

/// Status of one sample's estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Located, and (where an uncertainty is known) the predicted 1-σ position error is within
    /// `max_relative_error` × `range_m`.
    Ok,
    /// Located, but the predicted 1-σ position error √trace(`position_covariance_m2`) exceeds
    /// `max_relative_error` × `range_m`: the numbers are there, and not to be trusted.
    Uncertain,
    /// The tensor is singular or too ill-conditioned for Euler.
    Singular,
    /// The nonlinear fit did not converge.
    Failed,
    /// Located, but the fit's χ² under the noise model has a p-value below `min_p_value`: one
    /// dipole and a uniform background do not explain the readings (a second source, a wrong
    /// background, a non-dipolar target, or noise larger than the model says).
    Inconsistent,
}

impl Status {
    /// The name JSON gives it: "ok", "uncertain", "singular", "failed" or "inconsistent".
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Uncertain => "uncertain",
            Status::Singular => "singular",
            Status::Failed => "failed",
            Status::Inconsistent => "inconsistent",
        }
    }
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
    /// The reading noise σ behind the standard errors, nT (per axis of each sensor): the
    /// request's `sigma_nt`, or, for the nonlinear fit without it, the residuals' own
    /// √(RSS/ν).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_nt: Option<f64>,
    /// ν, the degrees of freedom of a σ estimated from the residuals (absent when σ was
    /// given). The standard errors then include Student's factor √(ν/(ν − 2)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_dof: Option<u32>,
    /// χ², ν and the p-value of a fit of the readings (`nonlinear`, `window`) under the noise
    /// model, when σ is given (absent when σ was estimated from the residuals); below
    /// `min_p_value` the estimate is `inconsistent`.
    #[serde(flatten)]
    pub fit: FitQuality,
    /// Why the status is not "ok".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
}

impl Diagnostics {
    /// A fit's χ² with ν degrees of freedom and its p-value, when χ² is known (and finite).
    pub(crate) fn set_chi2(&mut self, chi2: Option<f64>, dof: usize) {
        if let Some(chi2) = chi2 {
            self.fit = FitQuality::of(Some(Chi2 { chi2, dof }));
        }
    }
}

/// How well a fit's model explains its readings, as every answer that judges a fit gives it
/// (a sample's estimate, the joint fit, a calibration, a target): χ² = rᵀΣ⁻¹r of the weighted
/// residuals r under the noise model Σ, its degrees of freedom ν (readings less fitted
/// parameters) and the p-value 1 − F_χ²(χ²; ν). Each is absent when it is not known: no noise
/// model (σ estimated from the residuals), no degrees of freedom, a χ² that is not finite.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FitQuality {
    /// χ² = rᵀΣ⁻¹r of the fit's residuals under the noise model, dimensionless.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chi2: Option<f64>,
    /// ν = readings − fitted parameters, the degrees of freedom of `chi2`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dof: Option<u32>,
    /// 1 − F(χ²; ν), the chance of a χ² at least this large when the model is right.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p_value: Option<f64>,
}

impl FitQuality {
    /// The answer's form of a physics fit's χ²: nothing without one, no χ² (nor p-value) when
    /// it is not finite, ν saturated at u32::MAX.
    pub fn of(chi2: Option<Chi2>) -> FitQuality {
        let Some(c) = chi2 else {
            return FitQuality::default();
        };
        let Some(value) = finite(c.chi2) else {
            return FitQuality::default();
        };
        FitQuality {
            chi2: Some(value),
            dof: Some(u32::try_from(c.dof).unwrap_or(u32::MAX)),
            p_value: c.p_value().and_then(finite),
        }
    }
}

/// A source and how well it is known, world frame: the joint fit's source and a calibration's
/// (a sample's [`Estimate`] carries the same fields under the same names, each absent when it
/// has no source: [`Estimate::source`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SourceFit {
    /// Source position, m, world.
    #[schema(value_type = schema::Vec3)]
    pub source_position_m: V3,
    /// Moment, A·m², world.
    #[schema(value_type = schema::Vec3)]
    pub moment_am2: V3,
    /// Standard errors of the position, m, world axes (absent for a source that was given, or
    /// when the fit does not determine all three).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub position_std_m: Option<V3>,
    /// Standard errors of the moment, A·m², world axes (as `position_std_m`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub moment_std_am2: Option<V3>,
    /// Covariance of the position, m², world, 3 × 3 by rows (as `position_std_m`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Mat3>)]
    pub position_covariance_m2: Option<M3>,
}

impl SourceFit {
    /// A fitted `source` (m, A·m², world) with its standard errors (m; A·m²; a vector only when
    /// all three are determined) and its position covariance (m², world).
    pub(crate) fn fitted(
        source: &Dipole,
        position_std: &[Option<f64>; 3],
        moment_std: &[Option<f64>; 3],
        position_covariance: Option<&Mat3>,
    ) -> Self {
        Self {
            source_position_m: arr(&source.position),
            moment_am2: arr(&source.moment),
            position_std_m: std3(position_std),
            moment_std_am2: std3(moment_std),
            position_covariance_m2: position_covariance.map(rows),
        }
    }

    /// A source that was given: no uncertainty.
    pub(crate) fn given(source: &Dipole) -> Self {
        Self::fitted(source, &[None; 3], &[None; 3], None)
    }

    /// Whether the position and the moment are finite (a fit that diverged is not).
    pub fn is_finite(&self) -> bool {
        self.source_position_m
            .iter()
            .chain(&self.moment_am2)
            .all(|x| x.is_finite())
    }

    /// The covariance kept only when every entry is finite.
    pub(crate) fn finite_covariance(mut self) -> Self {
        self.position_covariance_m2 = self
            .position_covariance_m2
            .filter(|m| m.iter().flatten().all(|x| x.is_finite()));
        self
    }
}

/// One sample's estimate of the source. In `simulate`, also its error against the truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Estimate {
    /// `ok`; `uncertain` (located, but the predicted 1-σ position error exceeds `max_relative_error` × `range_m`); `inconsistent` (located, but the fit's χ² has a p-value below `min_p_value`: the model does not explain the readings); `singular` (Euler cannot invert the tensor); or `failed` (the nonlinear fit did not converge, or the numbers overflow).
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
    /// Standard errors of the position, m, world: Euler's by first-order propagation of the
    /// reading noise `sigma_nt` (given in the request), the nonlinear fit's from its Jacobian.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub position_std_m: Option<V3>,
    /// Standard errors of the moment, A·m², world (as `position_std_m`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub moment_std_am2: Option<V3>,
    /// Covariance of the position, m², world, 3 × 3 by rows (as `position_std_m`; its
    /// diagonal is their squares).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Mat3>)]
    pub position_covariance_m2: Option<M3>,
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
    /// |predicted_location_error_vector_m|, m (simulate only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predicted_location_error_m: Option<f64>,
    /// The location error (truth − estimate, m, world) that the gradiometer's sensor offsets
    /// and sensor response cause when Euler assumes the nominal instrument: each sensor's
    /// reading moved by its first-order change G(p_k)·δ_k (the source's gradient at the sensor)
    /// and passed through its gain and bias, then Euler run exactly (simulate only, when the
    /// gradiometer has offsets or a response).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub predicted_location_error_vector_m: Option<V3>,
    /// The window the estimate was fitted over, with its background (window methods only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<Box<WindowFit>>,
}

/// What a window method fitted besides the source: the samples it used and the background.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WindowFit {
    /// The samples of the window, along the sample's line.
    pub samples: u32,
    /// The window's first sample: its index in the job.
    pub first: u64,
    /// The uniform background at the sample's time, nT, world: the Earth's field and whatever
    /// else is uniform over the window.
    #[schema(value_type = schema::Vec3)]
    pub background_nt: V3,
    /// Its standard errors, nT, world axes (with a noise model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_std_nt: Option<V3>,
    /// Its rate of change (a linear drift), nT/s, world (per sample when the samples have no
    /// `time_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub drift_nt_per_s: Option<V3>,
    /// Standard errors of the rate, nT/s, world axes (with a noise model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub drift_std_nt_per_s: Option<V3>,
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
            && self
                .position_covariance_m2
                .is_none_or(|m| m.iter().flatten().all(|x| x.is_finite()))
            && f(&d.tensor_condition_number)
            && f(&d.sigma_nt)
            && f(&self.predicted_location_error_m)
            && v(&self.predicted_location_error_vector_m)
            && f(&d.residual_rms_nt)
            && f(&d.fit.chi2)
            && f(&d.fit.p_value)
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

    /// The estimate's source with its uncertainty, when it located one.
    pub fn source(&self) -> Option<SourceFit> {
        Some(SourceFit {
            source_position_m: self.source_position_m?,
            moment_am2: self.moment_am2?,
            position_std_m: self.position_std_m,
            moment_std_am2: self.moment_std_am2,
            position_covariance_m2: self.position_covariance_m2,
        })
    }

    /// `fit` as the estimate's source, its range from the gradiometer's `centre` (m, world).
    pub(crate) fn set_source(&mut self, fit: SourceFit, centre: &Vec3) {
        self.range_m = Some((centre - v3(&fit.source_position_m)).norm());
        self.source_position_m = Some(fit.source_position_m);
        self.moment_am2 = Some(fit.moment_am2);
        self.position_std_m = fit.position_std_m;
        self.moment_std_am2 = fit.moment_std_am2;
        self.position_covariance_m2 = fit.position_covariance_m2;
    }

    /// Euler's located source (world frame) with its readings' residual (nT), status ok.
    #[inline]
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

    /// `uncertain` for an `ok` estimate whose predicted 1-σ position error √trace(Σ) exceeds
    /// `max_relative_error` × its range (Σ its `position_covariance_m2`, m²); nothing changes
    /// for an estimate without a covariance.
    #[inline]
    pub fn judge(&mut self, max_relative_error: f64) {
        let (Status::Ok, Some(cov), Some(range)) =
            (self.status, &self.position_covariance_m2, self.range_m)
        else {
            return;
        };
        let error = (cov[0][0] + cov[1][1] + cov[2][2]).sqrt();
        let limit = max_relative_error * range;
        if error > limit {
            self.status = Status::Uncertain;
            self.diagnostics.message = Some(format!(
                "the predicted 1-sigma position error {error:.3e} m exceeds \
                 max_relative_error x range_m = {limit:.3e} m"
            ));
        }
    }

    /// `inconsistent` for a located estimate (`ok` or `uncertain`) whose fit's p-value is below
    /// `min_p_value`: the model does not explain the readings, whatever its uncertainty says.
    pub fn test_consistency(&mut self, min_p_value: f64) {
        let (Status::Ok | Status::Uncertain, Some(p)) = (self.status, self.diagnostics.fit.p_value)
        else {
            return;
        };
        if p < min_p_value {
            self.status = Status::Inconsistent;
            self.diagnostics.message = Some(format!(
                "chi2 = {:.4e} with {} degrees of freedom (p = {p:.3e} < min_p_value = \
                 {min_p_value:.1e}): one dipole and a uniform background do not explain the \
                 readings under the noise model",
                self.diagnostics.fit.chi2.unwrap_or(f64::NAN),
                self.diagnostics.fit.dof.unwrap_or(0),
            ));
        }
    }

    /// An estimate with no source: a sample Euler could not invert.
    #[inline]
    pub fn without_source(status: Status, diagnostics: Diagnostics) -> Self {
        Self {
            status,
            source_position_m: None,
            moment_am2: None,
            range_m: None,
            position_std_m: None,
            moment_std_am2: None,
            position_covariance_m2: None,
            diagnostics,
            location_error_m: None,
            moment_error_am2: None,
            location_error_vector_m: None,
            moment_error_vector_am2: None,
            predicted_location_error_m: None,
            predicted_location_error_vector_m: None,
            window: None,
        }
    }
}
