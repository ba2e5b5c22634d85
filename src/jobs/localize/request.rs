//! The localize contract: the request, its answer and the joint fit's, with their OpenAPI
//! schemas.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::jobs::columns::{EstimateColumns, SampleColumns};
use crate::jobs::{Estimate, GradiometerSpec, SampleSpec, SourceFit, V3, schema};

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
    /// Per-sample method: `euler` (default) or `nonlinear`.
    #[serde(default)]
    pub method: Method,
    /// Also fit one source to every sample together.
    #[serde(default)]
    pub joint: bool,
    /// Known uniform background, nT, world: subtracted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_nt: Option<V3>,
    /// Fit the background as three more parameters of the joint fit (needs `joint`).
    #[serde(default)]
    pub estimate_background: bool,
    /// Reading noise σ, nT, independent on each axis of each sensor. With it every estimate
    /// carries standard errors and a position covariance (Euler's by first-order propagation
    /// through Eq 4–6). Without it Euler reports none, and the nonlinear and joint fits
    /// estimate σ from their residuals (`diagnostics.sigma_dof` says from how many degrees of
    /// freedom).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1e-9)]
    pub sigma_nt: Option<f64>,
    /// An estimate whose predicted 1-σ position error √trace(`position_covariance_m2`) exceeds
    /// this fraction of its `range_m` has status `uncertain`. Default 0.1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0)]
    pub max_relative_error: Option<f64>,
}

/// The default of `max_relative_error`.
pub const DEFAULT_MAX_RELATIVE_ERROR: f64 = 0.1;

/// One source fitted to every sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JointFit {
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::ToProto;

    /// A joint fit's residual that is not finite is null in JSON, read back as NaN, and NaN in
    /// protobuf: never a large finite number that looks like a fit.
    #[test]
    fn a_residual_that_is_not_finite_is_null_in_json_and_nan_in_protobuf() {
        let text = r#"{"source_position_m":[1,2,3],"moment_am2":[4,5,6],"background_nt":[0,0,0],
            "residual_rms_nt":null,"iterations":7,"converged":false}"#;
        let fit: JointFit = serde_json::from_str(text).unwrap();
        assert!(fit.residual_rms_nt.is_nan());
        let json = serde_json::to_value(&fit).unwrap();
        assert_eq!(json["residual_rms_nt"], serde_json::Value::Null);
        let answer = LocalizeResponse {
            estimates: vec![],
            estimate_columns: None,
            joint: Some(fit),
        };
        let pb = answer.to_proto();
        assert!(pb.joint.expect("joint").residual_rms_nt.is_nan());
    }
}
