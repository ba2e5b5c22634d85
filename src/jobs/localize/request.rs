//! The localize contract: the request, its answer and the joint fit's, with their OpenAPI
//! schemas.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::jobs::columns::{EstimateColumns, SampleColumns};
use crate::jobs::survey::{
    BackgroundSpec, LagSpec, Method, NoiseEstimate, NoiseModelSpec, Terms, WindowSpec,
};
use crate::jobs::{
    Estimate, FitQuality, GradiometerSpec, SampleSpec, SourceFit, Status, V3, schema,
};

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
    /// When the readings were taken against their `time_s` (the window methods, without the
    /// joint fit): `{"mode": "known", "lag_s": τ}` moves each sample back along its line by
    /// the line's speed before the fits; `{"mode": "none"}` is the default. A window is one
    /// line, where a lag cannot be told from the target's position: `targets` estimates it
    /// over lines flown both ways. Needs every sample's `time_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lag: Option<LagSpec>,
}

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
    /// χ², ν and p-value of the fit under the noise model (when it is known).
    #[serde(flatten)]
    pub fit: FitQuality,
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
    /// What the job noticed of its input that its estimates cannot say — readings that hold
    /// an Earth-sized field under `background: {"mode": "none"}` (the estimates are then of a
    /// source that explains the Earth's field). Absent when there is nothing to say.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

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
            navigation: false,
            lag: self.lag,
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
            warnings: Vec::new(),
        };
        let pb = answer.to_proto();
        assert!(pb.joint.expect("joint").residual_rms_nt.is_nan());
    }
}
