//! One sample's estimate, as every localize method, `simulate` and the columns report it.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::schema;
use super::spec::{V3, arr, finite};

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
            diagnostics,
            location_error_m: None,
            moment_error_am2: None,
            location_error_vector_m: None,
            moment_error_vector_am2: None,
        }
    }
}
