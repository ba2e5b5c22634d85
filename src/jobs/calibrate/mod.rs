//! `calibrate`: the instrument from a rotation dataset — the four sensors' readings at two or
//! more attitudes. Models `exact` and `linearized` (the paper's): Δh, s1's outward installation
//! error, at one station with a known source, or blind (no source: it is fitted with Δh).
//! Model `array`: every sensor's gain and bias in a uniform field. Model `offsets`: all four
//! sensors' offsets near a source. Model `align`: the common rotation of gains known up to one
//! (a magnitude-only array calibration's, in sensor 1's frame) from attitudes in a known field.
//! Each answer carries the gradiometer with the fit filled in.

pub mod picture;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::spec::{M3, arr, finite, rows};
use super::survey::{NoiseModelSpec, merged_noise};
use super::{
    Check, DipoleSpec, FitQuality, GainsFrame, GradiometerSpec, JobContext, JobError, SourceFit,
    T_PER_NT, V3, schema,
};
use crate::physics::align::{AlignError, align};
use crate::physics::array::{
    ArrayError, calibrate_array_known_field_under, calibrate_array_magnitude_under,
};
use crate::physics::calibration::{calibrate_blind_under, calibrate_known_source_under};
use crate::physics::noise::NoiseModel;
use crate::physics::offsets::calibrate_offsets_under;
use crate::physics::{CalibrationModel, Dipole, Mat3, PhysicsError, Rotation, Vec3};

/// What a calibration fits.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    /// Δh with the dipole field at the displaced sensor's real position: unbiased.
    #[default]
    Exact,
    /// Δh with the paper's Eq 7: first order in h/|r|, biased.
    Linearized,
    /// Every sensor's gain and bias from attitudes in a uniform field (`field_nt` or
    /// `field_magnitude_nt`), far from any source.
    Array,
    /// The offsets of all four sensors from attitudes near a source, the gradiometer's gains
    /// and biases applied.
    Offsets,
    /// The common rotation of the gains (`gains_frame` sensor_1) against the gradiometer frame
    /// the attitudes describe, from attitudes in a known uniform field `field_nt`: Wahba's
    /// problem, the gains turned by it in the answer.
    Align,
}

/// One attitude of the rotation dataset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RotationSpec {
    /// Degrees about world Z, the gradiometer level. Default 0 (for `array` with `field_nt`
    /// one of `heading_deg` and `attitude_deg` is required). Not with `attitude_deg`.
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

/// Calibrate the gradiometer from a rotation dataset: readings of all four sensors at several
/// attitudes. What is fitted depends on `model`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateRequest {
    /// `exact` and `linearized`: only `half_baseline_m` is used (Δh is what is fitted).
    /// `offsets`: the half-baseline and the sensors' gains and biases are applied, the offsets
    /// must be absent. `array`: the half-baseline is kept; any gains and biases are replaced by
    /// the fitted ones in the answer's `gradiometer`.
    pub gradiometer: GradiometerSpec,
    /// The station (centre of the gradiometer), m, world. Required except for `array`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub position_m: Option<V3>,
    /// At least two attitudes, not all equal (`array`: at least 5 with `field_nt`, 12 with
    /// `field_magnitude_nt`).
    #[schema(min_items = 2)]
    pub rotations: Vec<RotationSpec>,
    /// The known source (not for `array`); absent with `exact` or `offsets` means blind: the
    /// source is fitted too.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<DipoleSpec>,
    /// `exact` (default), `linearized` (the paper's Eq 7; needs `source`), `array`,
    /// `offsets` or `align`.
    #[serde(default)]
    pub model: Model,
    /// Known uniform background, nT, world (Δh: it cancels in row 1, the blind fit uses it;
    /// `offsets`: subtracted). Not for `array`, whose field is `field_nt`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_nt: Option<V3>,
    /// `array`, `align`: the uniform field, nT, world; every rotation then needs its attitude
    /// (a heading alone counts as level). Not with `field_magnitude_nt`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub field_nt: Option<V3>,
    /// `array`: only the magnitude |F| of the uniform field, nT, at least 10⁻⁶; the attitudes
    /// are then not needed. Not with `field_nt`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1e-6)]
    pub field_magnitude_nt: Option<f64>,
    /// The readings' noise, as in `localize` (white σ, common-mode σ_c, the attitudes' error
    /// σ_att): every model's fit is then weighted by it (generalised least squares), its
    /// standard errors propagate it and the answer has its χ². Absent: σ is estimated from the
    /// residuals. The magnitude-only `array` fit fits the attitudes, so σ_att has no term there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseModelSpec>,
}

/// The smallest `field_magnitude_nt`, nT.
pub const MIN_FIELD_MAGNITUDE_NT: f64 = 1e-6;

/// The calibration: Δh (`exact`, `linearized`), the sensors' response (`array`) or their
/// offsets (`offsets`), with the fit's diagnostics.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CalibrateResponse {
    /// Δh, m: s1 pushed outwards along its arm (`exact`, `linearized`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta_h_m: Option<f64>,
    /// Standard error of Δh, m (from `noise` when given, else σ from the residuals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta_h_std_m: Option<f64>,
    /// RMS of measured minus modelled row 1, nT/m (`exact`, `linearized`); null (NaN in
    /// protobuf) when it is not finite.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual_rms_nt_per_m: Option<f64>,
    /// Iterations of the fit.
    pub iterations: u32,
    /// Whether the fit converged.
    pub converged: bool,
    /// The model used.
    pub model: Model,
    /// The source used (given) or found (blind); absent for `array`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<SourceFit>,
    /// C_k, s1..s4, 3 × 3 by rows (`array`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Mat3x4>)]
    pub sensor_gains: Option<Box<[M3; 4]>>,
    /// Standard errors of the entries of C_k (0 where the convention fixes an entry).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Mat3x4>)]
    pub sensor_gains_std: Option<Box<[M3; 4]>>,
    /// b_k, nT, s1..s4 (`array`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3x4>)]
    pub sensor_biases_nt: Option<[V3; 4]>,
    /// Standard errors of b_k, nT.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3x4>)]
    pub sensor_biases_std_nt: Option<[V3; 4]>,
    /// δ_k, m, gradiometer frame, s1..s4 (`offsets`, when the data determine all twelve).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3x4>)]
    pub sensor_offsets_m: Option<[V3; 4]>,
    /// Standard errors of δ_k, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3x4>)]
    pub sensor_offsets_std_m: Option<[V3; 4]>,
    /// `offsets`: how many independent combinations of the twelve offset numbers the data
    /// determine (12: all of them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rank: Option<u32>,
    /// `offsets`, rank < 12: unit vectors (δ_1x, δ_1y, δ_1z, δ_2x, …, δ_4z) along which the
    /// data cannot tell the offsets apart; the offsets are then not given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub undetermined_directions: Option<Vec<[f64; 12]>>,
    /// RMS of the readings minus the fitted model, nT (`array`, `offsets`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual_rms_nt: Option<f64>,
    /// The request's gradiometer with the fit filled in (`array`: the gains and biases;
    /// `offsets`: the offsets, when determined), ready for `localize`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gradiometer: Option<GradiometerSpec>,
    /// How a rotation the data cannot see was fixed (`array` with `field_magnitude_nt`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub convention: Option<String>,
    /// The uniform background the fit held fixed, nT, world: the request's `background_nt`,
    /// or 0 without one. Present for the fits that model the raw readings (blind `exact`,
    /// `offsets`), which do not estimate a background: one they were not told of is taken for
    /// part of the source or the offsets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_held_nt: Option<V3>,
    /// The frame of the answer's gains (`array`, `align`): `gradiometer` (the attitudes'
    /// frame) or `sensor_1` (magnitude only: align before a known background is used).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains_frame: Option<GainsFrame>,
    /// `align`: the rotation Q taking gradiometer-frame coordinates to the gains' frame, as
    /// a rotation vector (axis times angle), degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub alignment_deg: Option<V3>,
    /// `align`: standard errors of the small turns about the gradiometer's x, y and z axes
    /// that Q is known to, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub alignment_std_deg: Option<V3>,
    /// With `noise`: χ² of the fit's weighted residuals, its degrees of freedom (the residuals
    /// less the parameters; `align`: 3 a rotation, less 3) and p-value.
    #[serde(flatten)]
    pub fit: FitQuality,
}

/// The convention of a magnitude-only array calibration, as the answer says it.
pub const MAGNITUDE_CONVENTION: &str = "the field's direction is not known, so the four gains \
    are determined up to one common rotation; it is fixed so that sensor 1's gain is upper \
    triangular with a positive diagonal. The rows of a gain are the directions its sensor's \
    axes sense, so the gradiometer's z axis is sensor 1's z axis, and its y–z plane holds \
    sensor 1's y axis";

const TITLE: &str = "invalid calibrate request";

/// The calibrate job.
pub struct Calibrate;

impl super::Job for Calibrate {
    type Request = CalibrateRequest;
    type Answer = CalibrateResponse;
    const NAME: &'static str = "calibrate";
    const INVALID: &'static str = TITLE;
    const SUMMARY: &'static str = "Fit Δh from a rotation dataset, with a known source or blind.";
    const ANSWER: &'static str =
        "The fitted parameters; with Accept: image/svg+xml, the residual before and after the fit";
    const EXAMPLE: Option<(&'static str, &'static str)> = Some((
        "twelve_headings_known_source",
        include_str!("../../../examples/calibrate.json"),
    ));
    const RENDERS: &'static [&'static str] = &[crate::jobs::picture::SVG];

    fn run(req: CalibrateRequest, ctx: &super::JobContext) -> Result<CalibrateResponse, JobError> {
        calibrate(req, ctx)
    }

    fn is_cheap(req: &CalibrateRequest) -> bool {
        req.source.is_some() && req.rotations.len() <= 64
    }

    fn size(req: &CalibrateRequest) -> usize {
        req.rotations.len()
    }

    fn render(
        req: &CalibrateRequest,
        answer: &CalibrateResponse,
        media: &str,
    ) -> Option<Result<String, JobError>> {
        (media == crate::jobs::picture::SVG).then(|| picture::calibration(req, answer))
    }
}

/// Run the calibration `req` asks for: each model checks what it reads, then fits.
pub fn calibrate(req: CalibrateRequest, ctx: &JobContext) -> Result<CalibrateResponse, JobError> {
    match req.model {
        Model::Exact | Model::Linearized => delta_h_model(&req, ctx),
        Model::Array => array_model(&req, ctx),
        Model::Offsets => offsets_model(&req, ctx),
        Model::Align => align_model(&req, ctx),
    }
}

/// What every model reads of a request: the half baseline h (m), the station's centre (m,
/// world) and the rotations (attitudes, readings T).
struct Dataset {
    h: f64,
    centre: Vec3,
    rotations: Vec<Rotation>,
}

/// The dataset of `req` checked into `c`; `position_m` is required unless `centre_optional`
/// (the array model, in a uniform field, has no station).
fn dataset(
    req: &CalibrateRequest,
    ctx: &JobContext,
    c: &mut Check,
    centre_optional: bool,
) -> Dataset {
    let h = c
        .half_baseline(
            || "/gradiometer/half_baseline_m".into(),
            req.gradiometer.half_baseline_m,
        )
        .unwrap_or(1.0);
    let centre = match (&req.position_m, centre_optional) {
        (Some(p), _) => c.finite3(|| "/position_m".into(), p),
        (None, true) => Vec3::zeros(),
        (None, false) => {
            c.fail("/position_m", "is required (the station of the rotations)");
            Vec3::zeros()
        }
    };
    c.count(
        "/rotations",
        req.rotations.len(),
        2,
        ctx.limits.max_rotations,
        "rotations",
        "--max-rotations",
    );
    let rotations = req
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
    Dataset {
        h,
        centre,
        rotations,
    }
}

/// Whether the request's gradiometer has a sensor offset that is not zero.
fn has_offsets(req: &CalibrateRequest) -> bool {
    req.gradiometer
        .sensor_offsets_m
        .is_some_and(|o| o.iter().flatten().any(|x| *x != 0.0))
}

/// The request's source (m, A·m², world) and background (T, world; 0 when not given).
fn source_and_background(req: &CalibrateRequest, c: &mut Check) -> (Option<Dipole>, Vec3) {
    let source = req.source.as_ref().map(|s| c.dipole("/source", s));
    let background = req
        .background_nt
        .map(|b| c.finite3(|| "/background_nt".into(), &b) * T_PER_NT)
        .unwrap_or_else(Vec3::zeros);
    (source, background)
}

/// Only models array and align take a uniform field.
fn no_uniform_field(req: &CalibrateRequest, c: &mut Check) {
    for (field, given) in [
        ("/field_nt", req.field_nt.is_some()),
        ("/field_magnitude_nt", req.field_magnitude_nt.is_some()),
    ] {
        if given {
            c.fail(
                field,
                "only models array and align (field_nt) take a uniform field",
            );
        }
    }
}

/// The request's noise model, SI.
fn noise_of(req: &CalibrateRequest, c: &mut Check) -> Option<NoiseModel> {
    crate::jobs::survey::setup::refuse_navigation(c, req.noise.as_ref(), "", "calibrations");
    merged_noise(c, req.noise, None, "")
}

/// Every rotation of `req` has its attitude (a heading alone counts as level).
fn attitudes_given(req: &CalibrateRequest, c: &mut Check) {
    for (i, r) in req.rotations.iter().enumerate() {
        if r.heading_deg.is_none() && r.attitude_deg.is_none() {
            c.fail(
                format!("/rotations/{i}"),
                "with field_nt every rotation needs its attitude: heading_deg (level) or \
                 attitude_deg",
            );
        }
    }
}

/// Models `exact` and `linearized`: Δh of a nominal gradiometer with ideal sensors, with the
/// given source or blind.
fn delta_h_model(req: &CalibrateRequest, ctx: &JobContext) -> Result<CalibrateResponse, JobError> {
    let mut c = Check::default();
    if has_offsets(req) {
        c.fail(
            "/gradiometer/sensor_offsets_m",
            "calibrate estimates Δh of a nominal gradiometer: leave the offsets out",
        );
    }
    if req.gradiometer.sensor_gains.is_some() || req.gradiometer.sensor_biases_nt.is_some() {
        c.fail(
            "/gradiometer",
            "Δh is calibrated for ideal sensors: leave sensor_gains and sensor_biases_nt out \
             (model offsets applies them)",
        );
    }
    let data = dataset(req, ctx, &mut c, false);
    let (source, background) = source_and_background(req, &mut c);
    if source.is_none() && req.model == Model::Linearized {
        c.fail(
            "/model",
            "blind calibration (no source) uses the exact model; give a source to use linearized",
        );
    }
    no_uniform_field(req, &mut c);
    let noise = noise_of(req, &mut c);
    c.finish(TITLE)?;
    ctx.check_deadline()?;
    calibrate_delta_h(req, &data, source, &background, noise.as_ref())
}

/// Model `array`: every sensor's gain and bias in a uniform field, far from any source.
fn array_model(req: &CalibrateRequest, ctx: &JobContext) -> Result<CalibrateResponse, JobError> {
    let mut c = Check::default();
    let data = dataset(req, ctx, &mut c, true);
    if req.field_nt.is_some() {
        attitudes_given(req, &mut c);
    }
    let noise = noise_of(req, &mut c);
    if req.source.is_some() {
        c.fail(
            "/source",
            "array calibration needs a uniform field, far from any source: leave it out",
        );
    }
    if req.background_nt.is_some() {
        c.fail(
            "/background_nt",
            "array calibration takes its uniform field in field_nt or field_magnitude_nt",
        );
    }
    match (&req.field_nt, req.field_magnitude_nt) {
        (Some(f), None) => {
            c.finite3(|| "/field_nt".into(), f);
        }
        (None, Some(m)) => {
            if !(m.is_finite() && m >= MIN_FIELD_MAGNITUDE_NT) {
                c.fail(
                    "/field_magnitude_nt",
                    format!("must be a finite number >= {MIN_FIELD_MAGNITUDE_NT} (nT)"),
                );
            }
        }
        _ => {
            c.fail(
                "/field_nt",
                "give exactly one of field_nt and field_magnitude_nt",
            );
            c.fail(
                "/field_magnitude_nt",
                "give exactly one of field_magnitude_nt and field_nt",
            );
        }
    }
    c.finish(TITLE)?;
    ctx.check_deadline()?;
    calibrate_array(req, &data.rotations, noise.as_ref())
}

/// Model `offsets`: all four sensors' offsets near a source, the gradiometer's response
/// applied.
fn offsets_model(req: &CalibrateRequest, ctx: &JobContext) -> Result<CalibrateResponse, JobError> {
    let mut c = Check::default();
    if has_offsets(req) {
        c.fail(
            "/gradiometer/sensor_offsets_m",
            "the offsets are what model offsets fits: leave them out",
        );
    }
    let data = dataset(req, ctx, &mut c, false);
    // The gradiometer whose response the fit applies (its offsets are what is fitted).
    let g = GradiometerSpec {
        sensor_offsets_m: None,
        ..req.gradiometer.clone()
    };
    let gradiometer = c.gradiometer(|| "/gradiometer".into(), &g);
    let (source, background) = source_and_background(req, &mut c);
    if req.gradiometer.unaligned() && req.background_nt.is_some() {
        c.fail(
            "/gradiometer/gains_frame",
            "gains in sensor 1's frame turn a known background by a rotation nobody has \
             measured: align them first (model align)",
        );
    }
    no_uniform_field(req, &mut c);
    let noise = noise_of(req, &mut c);
    c.finish(TITLE)?;
    ctx.check_deadline()?;
    let g =
        gradiometer.ok_or_else(|| JobError::field(TITLE, "/gradiometer", "invalid gradiometer"))?;
    calibrate_offsets_job(req, &g, &data, source, &background, noise.as_ref())
}

/// Model `align`: the common rotation of the gains from attitudes in a known uniform field,
/// the gradiometer's gains and biases applied.
fn align_model(req: &CalibrateRequest, ctx: &JobContext) -> Result<CalibrateResponse, JobError> {
    let mut c = Check::default();
    let data = dataset(req, ctx, &mut c, true);
    let gradiometer = c.gradiometer(|| "/gradiometer".into(), &req.gradiometer);
    attitudes_given(req, &mut c);
    let field = match (&req.field_nt, req.field_magnitude_nt) {
        (Some(f), None) => c.finite3(|| "/field_nt".into(), f) * T_PER_NT,
        (_, Some(_)) => {
            c.fail(
                "/field_magnitude_nt",
                "align needs the field's direction: give field_nt (nT, world), not its \
                 magnitude",
            );
            Vec3::zeros()
        }
        (None, None) => {
            c.fail(
                "/field_nt",
                "is required: the uniform field, nT, world, whose direction the attitudes \
                 turn",
            );
            Vec3::zeros()
        }
    };
    if req.field_nt.is_some() && field.norm() == 0.0 && c.ok() {
        c.fail("/field_nt", "must not be zero: align turns its direction");
    }
    if req.source.is_some() {
        c.fail(
            "/source",
            "align needs a uniform field, far from any source: leave it out",
        );
    }
    if req.background_nt.is_some() {
        c.fail(
            "/background_nt",
            "align takes its uniform field in field_nt",
        );
    }
    let noise = noise_of(req, &mut c);
    c.finish(TITLE)?;
    ctx.check_deadline()?;
    let g =
        gradiometer.ok_or_else(|| JobError::field(TITLE, "/gradiometer", "invalid gradiometer"))?;
    calibrate_align(req, &g, &data.rotations, &field, noise.as_ref())
}

/// A core error as the request's field it is about.
fn map_error(e: PhysicsError) -> JobError {
    match e {
        PhysicsError::TooFewHeadings { .. }
        | PhysicsError::HeadingsNotDistinct
        | PhysicsError::BadStart(_) => JobError::field(TITLE, "/rotations", e.to_string()),
        PhysicsError::SensorAtSource { .. } => {
            JobError::field(TITLE, "/source/position_m", e.to_string())
        }
        PhysicsError::InvalidSigma(_) => JobError::field(
            TITLE,
            "/noise",
            "the noise model's covariance of these readings is not a finite positive-definite \
             matrix (readings too large for σ)",
        ),
        other => JobError::field(TITLE, "", other.to_string()),
    }
}

fn calibrate_delta_h(
    req: &CalibrateRequest,
    data: &Dataset,
    source: Option<Dipole>,
    background: &Vec3,
    noise: Option<&NoiseModel>,
) -> Result<CalibrateResponse, JobError> {
    let blind = source.is_none();
    let (fit, calibrated) = match source {
        Some(s) => {
            let model = match req.model {
                Model::Linearized => CalibrationModel::Linearized,
                _ => CalibrationModel::Exact,
            };
            let fit = calibrate_known_source_under(
                data.h,
                &data.centre,
                &data.rotations,
                &s,
                model,
                noise,
            )
            .map_err(map_error)?;
            (fit, SourceFit::given(&s))
        }
        None => {
            let b = calibrate_blind_under(data.h, &data.centre, &data.rotations, background, noise)
                .map_err(map_error)?;
            let found = SourceFit::fitted(
                &b.source,
                &b.position_std,
                &b.moment_std,
                b.position_covariance.as_ref(),
            )
            .finite_covariance();
            (b.calibration, found)
        }
    };
    let all_finite = fit.delta_h.is_finite() && calibrated.is_finite();
    if !all_finite {
        return Err(JobError::field(
            TITLE,
            "/rotations",
            "the fit diverged: the dataset does not determine Δh",
        ));
    }
    Ok(CalibrateResponse {
        delta_h_m: Some(fit.delta_h),
        fit: FitQuality::of(fit.chi2),
        delta_h_std_m: fit.delta_h_std.and_then(finite),
        // A fit that diverged has no residual: NaN here, null in JSON, NaN in protobuf.
        residual_rms_nt_per_m: Some(finite(fit.residual_rms / T_PER_NT).unwrap_or(f64::NAN)),
        iterations: u32::try_from(fit.iterations).unwrap_or(u32::MAX),
        converged: fit.converged,
        model: req.model,
        // Row 1 of Eq 4 is a difference, in which a uniform background cancels; the blind fit
        // models the raw readings, with the background held.
        background_held_nt: blind.then(|| arr(&(background / T_PER_NT))),
        source: Some(calibrated),
        ..CalibrateResponse::default()
    })
}

fn nt4(v: &[Vec3; 4]) -> [V3; 4] {
    std::array::from_fn(|k| arr(&(v[k] / T_PER_NT)))
}

fn all_finite4(v: &[V3; 4]) -> bool {
    v.iter().flatten().all(|x| x.is_finite())
}

fn calibrate_array(
    req: &CalibrateRequest,
    rotations: &[Rotation],
    noise: Option<&NoiseModel>,
) -> Result<CalibrateResponse, JobError> {
    let readings: Vec<[Vec3; 4]> = rotations.iter().map(|r| r.readings).collect();
    let (fit, convention) = match (&req.field_nt, req.field_magnitude_nt) {
        (Some(f), _) => {
            let f = super::spec::v3(f) * T_PER_NT;
            let fields: Vec<Vec3> = rotations
                .iter()
                .map(|r| r.pose(Vec3::zeros()).rotation().transpose() * f)
                .collect();
            (
                calibrate_array_known_field_under(&fields, &readings, noise),
                None,
            )
        }
        (None, Some(m)) => (
            calibrate_array_magnitude_under(&readings, m * T_PER_NT, noise),
            Some(MAGNITUDE_CONVENTION.to_string()),
        ),
        (None, None) => {
            return Err(JobError::field(TITLE, "/field_nt", "is required"));
        }
    };
    let fit = fit.map_err(|e| {
        let at = match e {
            ArrayError::BadMagnitude => "/field_magnitude_nt",
            _ => "/rotations",
        };
        JobError::field(TITLE, at, e.to_string())
    })?;
    let gains: [M3; 4] = std::array::from_fn(|k| rows(&fit.gains[k]));
    let gains_std: [M3; 4] = std::array::from_fn(|k| rows(&fit.gains_std[k]));
    let biases = nt4(&fit.biases);
    let biases_std = nt4(&fit.biases_std);
    let finite_gains = gains
        .iter()
        .chain(&gains_std)
        .flatten()
        .flatten()
        .all(|x| x.is_finite());
    if !(finite_gains && all_finite4(&biases) && all_finite4(&biases_std)) {
        return Err(JobError::field(
            TITLE,
            "/rotations",
            "the fit diverged: the dataset does not determine the sensors' response",
        ));
    }
    let frame = if convention.is_some() {
        GainsFrame::Sensor1
    } else {
        GainsFrame::Gradiometer
    };
    let gradiometer = GradiometerSpec {
        sensor_gains: Some(Box::new(gains)),
        sensor_biases_nt: Some(Box::new(biases)),
        gains_frame: (frame == GainsFrame::Sensor1).then_some(frame),
        ..req.gradiometer.clone()
    };
    Ok(CalibrateResponse {
        fit: FitQuality::of(fit.chi2),
        iterations: u32::try_from(fit.iterations).unwrap_or(u32::MAX),
        converged: fit.converged,
        model: Model::Array,
        sensor_gains: Some(Box::new(gains)),
        sensor_gains_std: Some(Box::new(gains_std)),
        sensor_biases_nt: Some(biases),
        sensor_biases_std_nt: Some(biases_std),
        residual_rms_nt: finite(fit.residual_rms / T_PER_NT),
        gradiometer: Some(gradiometer),
        convention,
        gains_frame: Some(frame),
        ..CalibrateResponse::default()
    })
}

fn calibrate_offsets_job(
    req: &CalibrateRequest,
    g: &crate::physics::CrossGradiometer,
    data: &Dataset,
    source: Option<Dipole>,
    background: &Vec3,
    noise: Option<&NoiseModel>,
) -> Result<CalibrateResponse, JobError> {
    let fit = calibrate_offsets_under(
        g,
        &data.centre,
        &data.rotations,
        source.as_ref(),
        background,
        noise,
    )
    .map_err(map_error)?;
    let offsets = fit.offsets.map(|d| std::array::from_fn(|k| arr(&d[k])));
    let offsets_std = fit.offsets_std.map(|d| std::array::from_fn(|k| arr(&d[k])));
    let source_out = SourceFit::given(&fit.source);
    let finite_all = offsets.as_ref().is_none_or(all_finite4)
        && offsets_std.as_ref().is_none_or(all_finite4)
        && source_out.is_finite();
    if !finite_all {
        return Err(JobError::field(
            TITLE,
            "/rotations",
            "the fit diverged: the dataset does not determine the offsets",
        ));
    }
    Ok(CalibrateResponse {
        fit: FitQuality::of(fit.chi2),
        iterations: u32::try_from(fit.iterations).unwrap_or(u32::MAX),
        converged: fit.converged,
        model: Model::Offsets,
        background_held_nt: Some(arr(&(background / T_PER_NT))),
        source: Some(source_out),
        sensor_offsets_m: offsets,
        sensor_offsets_std_m: offsets_std,
        rank: Some(u32::try_from(fit.rank).unwrap_or(u32::MAX)),
        undetermined_directions: (!fit.undetermined.is_empty()).then_some(fit.undetermined),
        residual_rms_nt: finite(fit.residual_rms / T_PER_NT),
        gradiometer: offsets.map(|o| GradiometerSpec {
            sensor_offsets_m: Some(o),
            ..req.gradiometer.clone()
        }),
        ..CalibrateResponse::default()
    })
}

fn calibrate_align(
    req: &CalibrateRequest,
    g: &crate::physics::CrossGradiometer,
    rotations: &[Rotation],
    field: &Vec3,
    noise: Option<&NoiseModel>,
) -> Result<CalibrateResponse, JobError> {
    let fields: Vec<Vec3> = rotations
        .iter()
        .map(|r| r.pose(Vec3::zeros()).rotation().transpose() * field)
        .collect();
    let readings: Vec<[Vec3; 4]> = rotations.iter().map(|r| r.readings).collect();
    let fit = align(&fields, &readings, g.response(), noise).map_err(|e| {
        let at = match e {
            AlignError::NotFinite => "",
            _ => "/rotations",
        };
        JobError::field(TITLE, at, e.to_string())
    })?;
    // Aligned, sensor k reads C_k Q v + b_k of the gradiometer frame's field v.
    let gains: [M3; 4] = std::array::from_fn(|k| {
        let c = g.response().map_or_else(Mat3::identity, |r| *r.gain(k));
        rows(&(c * fit.rotation))
    });
    let degrees = |v: Vec3| arr(&v.map(f64::to_degrees));
    let std = fit.covariance.diagonal().map(f64::sqrt);
    Ok(CalibrateResponse {
        iterations: u32::try_from(fit.iterations).unwrap_or(u32::MAX),
        converged: true,
        model: Model::Align,
        residual_rms_nt: finite(fit.residual_rms / T_PER_NT),
        gradiometer: Some(GradiometerSpec {
            sensor_gains: Some(Box::new(gains)),
            gains_frame: None,
            ..req.gradiometer.clone()
        }),
        gains_frame: Some(GainsFrame::Gradiometer),
        alignment_deg: Some(degrees(fit.rotation_vector)),
        alignment_std_deg: Some(degrees(std)),
        fit: FitQuality::of(fit.chi2),
        ..CalibrateResponse::default()
    })
}
