//! `calibrate`: Δh (s1's outward installation error) from a rotation dataset — the readings at
//! one station at two or more headings — with a known source (model `exact` or the paper's
//! `linearized`) or, when no source is given, blind: the source is fitted with Δh.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::spec::{arr, finite, std3};
use super::{Check, DipoleSpec, GradiometerSpec, JobContext, JobError, NT, V3, schema};
use crate::physics::{
    CalibrationModel, PhysicsError, Rotation, Vec3, calibrate_blind, calibrate_known_source,
};

/// Model of the measured row 1.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    /// The dipole field at the displaced sensor's real position: unbiased.
    #[default]
    Exact,
    /// The paper's Eq 7: first order in h/|r|, biased.
    Linearized,
}

/// One attitude of the rotation dataset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RotationSpec {
    /// Degrees about world Z, the gradiometer level. Default 0. Not with `attitude_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `[roll, pitch, heading]`, degrees, as a sample's. Not with `heading_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub attitude_deg: Option<V3>,
    /// Four readings, nT, sensor frame, s1..s4.
    #[schema(value_type = schema::Vec3x4)]
    pub readings_nt: [V3; 4],
}

/// Fit Δh from a rotation dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateRequest {
    /// Only `half_baseline_m` is used: the offsets are what is being calibrated.
    pub gradiometer: GradiometerSpec,
    /// The station (centre of the gradiometer), m, world.
    #[schema(value_type = schema::Vec3)]
    pub position_m: V3,
    /// At least two headings, not all equal.
    #[schema(min_items = 2)]
    pub rotations: Vec<RotationSpec>,
    /// The known source; absent means blind calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<DipoleSpec>,
    /// Model of row 1: `exact` (default, unbiased) or `linearized` (the paper's Eq 7; needs `source`).
    #[serde(default)]
    pub model: Model,
    /// Known uniform background, nT, world (it cancels in row 1; the blind fit uses it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_nt: Option<V3>,
}

/// The source the calibration used (given) or found (blind, with standard errors).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CalibratedSource {
    /// Position, m, world.
    #[schema(value_type = schema::Vec3)]
    pub position_m: V3,
    /// Moment, A·m², world.
    #[schema(value_type = schema::Vec3)]
    pub moment_am2: V3,
    /// Standard errors of the position, m, world axes (blind only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub position_std_m: Option<V3>,
    /// Standard errors of the moment, A·m², world axes (blind only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub moment_std_am2: Option<V3>,
    /// Covariance of the position, m², world, 3 × 3 by rows (blind only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Mat3>)]
    pub position_covariance_m2: Option<super::spec::M3>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CalibrateResponse {
    /// Δh, m: s1 pushed outwards along its arm.
    pub delta_h_m: f64,
    /// Standard error of Δh, m (σ from the residuals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta_h_std_m: Option<f64>,
    /// RMS of measured minus modelled row 1, nT/m.
    pub residual_rms_nt_per_m: f64,
    /// Iterations of the fit.
    pub iterations: u32,
    /// Whether the fit converged.
    pub converged: bool,
    /// The model used.
    pub model: Model,
    /// The source used (given) or found (blind).
    pub source: CalibratedSource,
}

const TITLE: &str = "invalid calibrate request";

impl super::JobRequest for CalibrateRequest {
    const NAME: &'static str = "calibrate";

    fn is_cheap(&self) -> bool {
        self.source.is_some() && self.rotations.len() <= 64
    }

    fn size(&self) -> usize {
        self.rotations.len()
    }
}

/// Run a calibrate job.
pub fn calibrate(req: CalibrateRequest, ctx: &JobContext) -> Result<CalibrateResponse, JobError> {
    let req = &req;
    let mut c = Check::default();
    let h = c
        .half_baseline(
            || "/gradiometer/half_baseline_m".into(),
            req.gradiometer.half_baseline_m,
        )
        .unwrap_or(1.0);
    if req
        .gradiometer
        .sensor_offsets_m
        .is_some_and(|o| o.iter().flatten().any(|x| *x != 0.0))
    {
        c.fail(
            "/gradiometer/sensor_offsets_m",
            "calibrate estimates Δh of a nominal gradiometer: leave the offsets out",
        );
    }
    let centre = c.finite3(|| "/position_m".into(), &req.position_m);
    c.count(
        "/rotations",
        req.rotations.len(),
        2,
        ctx.limits.max_rotations,
        "rotations",
        "--max-rotations",
    );
    let rotations: Vec<Rotation> = req
        .rotations
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let base = || format!("/rotations/{i}");
            let pose = c.angles(&base, r.heading_deg, r.attitude_deg).pose(centre);
            Rotation {
                heading_deg: pose.heading_deg,
                roll_deg: pose.roll_deg,
                pitch_deg: pose.pitch_deg,
                readings: c.readings(|| format!("/rotations/{i}/readings_nt"), &r.readings_nt),
            }
        })
        .collect();
    let source = req.source.as_ref().map(|s| c.dipole("/source", s));
    let background = req
        .background_nt
        .map(|b| c.finite3(|| "/background_nt".into(), &b) * NT)
        .unwrap_or_else(Vec3::zeros);
    if source.is_none() && req.model == Model::Linearized {
        c.fail(
            "/model",
            "blind calibration (no source) uses the exact model; give a source to use linearized",
        );
    }
    c.finish(TITLE)?;
    ctx.check_deadline()?;
    let map = |e: PhysicsError| match e {
        PhysicsError::TooFewHeadings { .. }
        | PhysicsError::HeadingsNotDistinct
        | PhysicsError::BadStart(_) => JobError::field(TITLE, "/rotations", e.to_string()),
        PhysicsError::SensorAtSource { .. } => {
            JobError::field(TITLE, "/source/position_m", e.to_string())
        }
        other => JobError::field(TITLE, "", other.to_string()),
    };
    let (fit, calibrated) = match source {
        Some(s) => {
            let model = match req.model {
                Model::Exact => CalibrationModel::Exact,
                Model::Linearized => CalibrationModel::Linearized,
            };
            let fit = calibrate_known_source(h, &centre, &rotations, &s, model).map_err(map)?;
            let given = CalibratedSource {
                position_m: arr(&s.position),
                moment_am2: arr(&s.moment),
                position_std_m: None,
                moment_std_am2: None,
                position_covariance_m2: None,
            };
            (fit, given)
        }
        None => {
            let b = calibrate_blind(h, &centre, &rotations, &background).map_err(map)?;
            let found = CalibratedSource {
                position_m: arr(&b.source.position),
                moment_am2: arr(&b.source.moment),
                position_std_m: std3(&b.position_std),
                moment_std_am2: std3(&b.moment_std),
                position_covariance_m2: b
                    .position_covariance
                    .as_ref()
                    .map(super::spec::rows)
                    .filter(|m| m.iter().flatten().all(|x| x.is_finite())),
            };
            (b.calibration, found)
        }
    };
    let all_finite = fit.delta_h.is_finite()
        && calibrated
            .position_m
            .iter()
            .chain(calibrated.moment_am2.iter())
            .all(|x| x.is_finite());
    if !all_finite {
        return Err(JobError::field(
            TITLE,
            "/rotations",
            "the fit diverged: the dataset does not determine Δh",
        ));
    }
    Ok(CalibrateResponse {
        delta_h_m: fit.delta_h,
        delta_h_std_m: fit.delta_h_std.and_then(finite),
        residual_rms_nt_per_m: finite(fit.residual_rms / NT).unwrap_or(f64::MAX),
        iterations: u32::try_from(fit.iterations).unwrap_or(u32::MAX),
        converged: fit.converged,
        model: req.model,
        source: calibrated,
    })
}
