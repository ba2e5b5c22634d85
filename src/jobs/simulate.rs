//! `simulate`: readings of the real instrument (offsets included) along a line or at a list of
//! stations, optional seeded noise and background, and — by default — what Euler with the
//! nominal geometry makes of them, with its error against the truth (the paper's Fig 4b when
//! the offsets are not zero).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::localize::DEFAULT_MAX_RELATIVE_ERROR;
use super::spec::Angles;
use super::spec::{arr, finite, rows};
use super::{
    Check, Diagnostics, DipoleSpec, Estimate, GradiometerSpec, JobContext, JobError, NT, Status,
    V3, schema,
};
use crate::physics::euler::{FirstOrderCorrection, OffsetHandling, SourceEstimate, euler_at};
use crate::physics::gradiometer::{centre_field, tensor_from_readings};
use crate::physics::sensitivity::instrument_location_error;
use crate::physics::survey::add_noise;
use crate::physics::uncertainty::{ReadingImages, euler_covariance};
use crate::physics::{
    CrossGradiometer, Dipole, FieldModel, Noise, PhysicsError, Pose, Readings, Vec3, line_stations,
    reading_residual_rms,
};

/// A straight survey line: `points` stations evenly spaced from `start_m` to `end_m` inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LineSpec {
    /// First station, m, world.
    #[schema(value_type = schema::Vec3)]
    pub start_m: V3,
    /// Last station, m, world.
    #[schema(value_type = schema::Vec3)]
    pub end_m: V3,
    /// Number of stations, ≥ 1.
    #[serde(deserialize_with = "super::spec::whole_number")]
    #[schema(minimum = 1)]
    pub points: u64,
    /// Heading of every station, degrees, the gradiometer level. Default 0. Not with
    /// `attitude_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `[roll, pitch, heading]` of every station, degrees, as a sample's. Not with
    /// `heading_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub attitude_deg: Option<V3>,
}

/// One station: centre (m, world) and heading or attitude (degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StationSpec {
    /// Centre of the gradiometer, m, world.
    #[schema(value_type = schema::Vec3)]
    pub position_m: V3,
    /// Heading about world Z, degrees, counter-clockwise seen from +Z; the gradiometer level.
    /// Default 0. Not with `attitude_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `[roll, pitch, heading]`, degrees, as a sample's. Not with `heading_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub attitude_deg: Option<V3>,
}

/// Seeded Gaussian noise, σ per axis per sensor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NoiseSpec {
    /// σ, nT, ≥ 0.
    #[schema(minimum = 0.0, example = 0.001)]
    pub sigma_nt: f64,
    /// Seed of the ChaCha8 generator; the same seed gives the same readings. Default 0.
    #[serde(default, deserialize_with = "super::spec::whole_number")]
    #[schema(schema_with = schema::seed)]
    pub seed: u64,
}

/// Simulate a survey.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SimulateRequest {
    /// The real instrument, offsets and sensor response included (Euler's estimates assume
    /// the nominal instrument: no offsets, ideal sensors).
    pub gradiometer: GradiometerSpec,
    /// The source; give exactly one of `source` and `sources`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<DipoleSpec>,
    /// Several sources, whose fields add; each estimate's error is then against the source
    /// nearest the gradiometer's centre. Give exactly one of `source` and `sources`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(min_items = 1)]
    pub sources: Option<Vec<DipoleSpec>>,
    /// A straight line; give exactly one of `line` and `stations`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<LineSpec>,
    /// A list of stations; give exactly one of `line` and `stations`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(min_items = 1)]
    pub stations: Option<Vec<StationSpec>>,
    /// Seeded Gaussian reading noise; absent means none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseSpec>,
    /// Uniform background field added to every reading, nT, world.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub background_nt: Option<V3>,
    /// Readings only: leave out the per-sample estimates (Euler with the nominal geometry)
    /// and the summary. Default false.
    #[serde(default)]
    pub skip_estimates: bool,
}

/// One simulated station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SimulatedSample {
    /// Centre of the gradiometer, m, world.
    #[schema(value_type = schema::Vec3)]
    pub position_m: V3,
    /// Heading about world Z, degrees, as the request gave it (absent when it gave an
    /// attitude).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `[roll, pitch, heading]`, degrees, when the request gave an attitude.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub attitude_deg: Option<V3>,
    /// Readings, nT, sensor frame, s1..s4 (offsets, sensor response, noise and background
    /// included).
    #[schema(value_type = schema::Vec3x4)]
    pub readings_nt: [V3; 4],
    /// Eq 4 tensor from the readings with the nominal geometry, nT/m, gradiometer frame, rows.
    #[schema(value_type = schema::Mat3)]
    pub tensor_nt_per_m: [V3; 3],
    /// Centre field B̄ = mean of the four readings, nT, gradiometer frame.
    #[schema(value_type = schema::Vec3)]
    pub field_nt: V3,
    /// Euler with the nominal instrument (offsets and response unknown to the user),
    /// background subtracted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate: Option<Estimate>,
}

/// Max and median of the errors over the located samples (status ok or uncertain).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Summary {
    /// Largest |truth − estimate| of the position, m.
    pub max_location_error_m: f64,
    /// Median |truth − estimate| of the position, m.
    pub median_location_error_m: f64,
    /// Largest |truth − estimate| of the moment, A·m².
    pub max_moment_error_am2: f64,
    /// Median |truth − estimate| of the moment, A·m².
    pub median_moment_error_am2: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => 0.0,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

impl Summary {
    /// From (location error m, moment error A·m²) pairs; `None` when there are none.
    pub fn from_errors(errors: &[(f64, f64)]) -> Option<Self> {
        (!errors.is_empty()).then(|| Self {
            max_location_error_m: errors.iter().map(|e| e.0).fold(0.0, f64::max),
            median_location_error_m: median(errors.iter().map(|e| e.0).collect()),
            max_moment_error_am2: errors.iter().map(|e| e.1).fold(0.0, f64::max),
            median_moment_error_am2: median(errors.iter().map(|e| e.1).collect()),
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SimulateResponse {
    /// One per station, in order.
    pub samples: Vec<SimulatedSample>,
    /// Absent with `skip_estimates` or when no sample could be localised.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub summary: Option<Summary>,
}

const TITLE: &str = "invalid simulate request";
/// Samples per parallel chunk; the deadline is checked between chunks.
const CHUNK: usize = 8192;

struct Plan {
    gradiometer: CrossGradiometer,
    model: FieldModel,
    stations: Vec<Pose>,
    /// Per station, whether the request gave an attitude (the answer echoes it as given).
    attitude_given: Vec<bool>,
    noise: Option<Noise>,
    /// The unit readings' images through the nominal Eq 4 map (Euler's covariance).
    images: ReadingImages,
}

fn validate(req: &SimulateRequest, ctx: &JobContext) -> Result<Plan, JobError> {
    let mut c = Check::default();
    let gradiometer = c.gradiometer(|| "/gradiometer".into(), &req.gradiometer);
    let sources = match (&req.source, &req.sources) {
        (Some(s), None) => vec![c.dipole("/source", s)],
        (None, Some(list)) => {
            c.count(
                "/sources",
                list.len(),
                1,
                MAX_SOURCES,
                "sources",
                "of the service",
            );
            list.iter()
                .enumerate()
                .map(|(i, s)| c.dipole(&format!("/sources/{i}"), s))
                .collect()
        }
        _ => {
            c.fail("/source", "give exactly one of source and sources");
            c.fail("/sources", "give exactly one of sources and source");
            vec![]
        }
    };
    let background = req
        .background_nt
        .map(|b| c.finite3(|| "/background_nt".into(), &b) * NT)
        .unwrap_or_else(Vec3::zeros);
    let max = ctx.limits.max_samples;
    let (stations, attitude_given): (Vec<Pose>, Vec<bool>) = match (&req.line, &req.stations) {
        (Some(_), Some(_)) | (None, None) => {
            c.fail("/line", "give exactly one of line and stations");
            (vec![], vec![])
        }
        (Some(l), None) => {
            let start = c.finite3(|| "/line/start_m".into(), &l.start_m);
            let end = c.finite3(|| "/line/end_m".into(), &l.end_m);
            let angles = c.angles(&|| "/line".into(), l.heading_deg, l.attitude_deg);
            let n = usize::try_from(l.points).unwrap_or(usize::MAX);
            c.count("/line/points", n, 1, max, "points", "--max-samples");
            let poses = if c.ok() {
                line_stations(start, end, n, 0.0)
                    .unwrap_or_default()
                    .into_iter()
                    .map(|p| angles.pose(p.centre))
                    .collect()
            } else {
                vec![]
            };
            let given = matches!(angles, Angles::Attitude(_));
            let flags = vec![given; poses.len()];
            (poses, flags)
        }
        (None, Some(s)) => {
            c.count("/stations", s.len(), 1, max, "stations", "--max-samples");
            s.iter()
                .enumerate()
                .map(|(i, st)| {
                    let (pose, angles) = c.pose(
                        &|| format!("/stations/{i}"),
                        &st.position_m,
                        st.heading_deg,
                        st.attitude_deg,
                    );
                    (pose, matches!(angles, Angles::Attitude(_)))
                })
                .unzip()
        }
    };
    let noise = req.noise.map(|n| {
        if !n.sigma_nt.is_finite() || n.sigma_nt < 0.0 {
            c.fail("/noise/sigma_nt", "must be a finite number >= 0 (nT)");
        }
        Noise {
            sigma: n.sigma_nt * NT,
            seed: n.seed,
        }
    });
    c.finish(TITLE)?;
    let gradiometer =
        gradiometer.ok_or_else(|| JobError::field(TITLE, "/gradiometer", "invalid gradiometer"))?;
    Ok(Plan {
        gradiometer,
        model: FieldModel {
            dipoles: sources,
            background,
        },
        stations,
        attitude_given,
        noise,
        images: ReadingImages::new(
            &FirstOrderCorrection::new(&gradiometer.nominal_instrument())
                .map_err(|e| JobError::field(TITLE, "/gradiometer", e.to_string()))?,
            None,
        ),
    })
}

/// The most sources a simulate request may give.
pub const MAX_SOURCES: usize = 1000;

/// The source nearest `centre` (m, world): the one an estimate there is judged against.
fn nearest<'a>(sources: &'a [Dipole], centre: &Vec3) -> &'a Dipole {
    let d = |s: &Dipole| (s.position - centre).norm_squared();
    sources
        .iter()
        .min_by(|a, b| d(a).total_cmp(&d(b)))
        .unwrap_or(&sources[0])
}

fn estimate(plan: &Plan, pose: &Pose, readings: &Readings) -> Estimate {
    let nominal = plan.gradiometer.nominal_instrument();
    let truth = nearest(&plan.model.dipoles, &pose.centre);
    let rot = pose.rotation();
    match euler_at(
        &nominal,
        pose,
        &rot,
        readings,
        &plan.model.background,
        OffsetHandling::Ignore,
    ) {
        Ok((sol, bg)) => {
            let e = SourceEstimate::from_euler_rotated(&sol, pose, &rot);
            let residual = reading_residual_rms(
                &nominal,
                pose,
                &rot,
                readings,
                &Dipole::new(e.position, e.moment),
                &plan.model.background,
            ) * (1.0 / NT);
            let mut est = with_error(e, truth, finite(residual));
            // The noise's σ is known here: Euler's uncertainty under it.
            if let Some(noise) = plan.noise.filter(|n| n.sigma > 0.0) {
                let t = tensor_from_readings(readings, nominal.half_baseline());
                let b = centre_field(readings) - bg;
                if let Some(c) = euler_covariance(&plan.images, &t, &b, &sol, &rot, noise.sigma) {
                    est.position_std_m = Some(arr(&c.position_std()));
                    est.moment_std_am2 = Some(arr(&c.moment_std()));
                    est.position_covariance_m2 = Some(rows(&c.position));
                    est.diagnostics.sigma_nt = Some(noise.sigma / NT);
                    est.judge(DEFAULT_MAX_RELATIVE_ERROR);
                }
            }
            // What the offsets (to first order) and the response do to Euler on the nominal
            // instrument.
            if (plan.gradiometer.has_offsets() || plan.gradiometer.response().is_some())
                && let Ok(p) = instrument_location_error(&plan.gradiometer, &plan.model, pose)
            {
                est.predicted_location_error_m = Some(p.norm());
                est.predicted_location_error_vector_m = Some(arr(&p));
            }
            est
        }
        Err(err) => Estimate::without_source(
            Status::Singular,
            Diagnostics {
                message: Some(err.to_string()),
                ..Diagnostics::default()
            },
        ),
    }
}

fn with_error(e: SourceEstimate, truth: &Dipole, residual: Option<f64>) -> Estimate {
    let err = e.error_against(truth);
    Estimate {
        location_error_m: Some(err.location_norm()),
        moment_error_am2: Some(err.moment_norm()),
        location_error_vector_m: Some(arr(&err.location)),
        moment_error_vector_am2: Some(arr(&err.moment)),
        ..Estimate::located(&e, residual)
    }
}

fn nt3(v: &Vec3) -> V3 {
    [v.x / NT, v.y / NT, v.z / NT]
}

/// The simulate job.
pub struct Simulate;

impl super::Job for Simulate {
    type Request = SimulateRequest;
    type Answer = SimulateResponse;
    const NAME: &'static str = "simulate";
    const INVALID: &'static str = TITLE;

    fn run(req: SimulateRequest, ctx: &super::JobContext) -> Result<SimulateResponse, JobError> {
        simulate(req, ctx)
    }

    fn is_cheap(req: &SimulateRequest) -> bool {
        Self::size(req) <= 16
    }

    /// Line points and stations (the request is not validated yet: saturating).
    fn size(req: &SimulateRequest) -> usize {
        let points = req.line.map_or(0, |l| l.points);
        let stations = req.stations.as_ref().map_or(0, Vec::len);
        usize::try_from(points)
            .unwrap_or(usize::MAX)
            .saturating_add(stations)
    }

    fn picture(
        req: &SimulateRequest,
        answer: &SimulateResponse,
    ) -> Option<Result<String, JobError>> {
        Some(super::pictures::survey(req, answer))
    }

    /// The samples, the bulk of the answer, encoded in parallel.
    fn answer_json(answer: &SimulateResponse) -> Result<Vec<bytes::Bytes>, JobError> {
        let mut out = vec![bytes::Bytes::from_static(b"{\"samples\":[")];
        out.extend(crate::json::array_chunks(&answer.samples).map_err(JobError::encoding)?);
        let mut tail = b"]".to_vec();
        if let Some(s) = &answer.summary {
            tail.extend_from_slice(b",\"summary\":");
            serde_json::to_writer(&mut tail, s).map_err(JobError::encoding)?;
        }
        tail.push(b'}');
        out.push(bytes::Bytes::from(tail));
        Ok(out)
    }
}

/// Run a simulate job.
pub fn simulate(req: SimulateRequest, ctx: &JobContext) -> Result<SimulateResponse, JobError> {
    let req = &req;
    let plan = validate(req, ctx)?;
    let mut readings = Vec::with_capacity(plan.stations.len());
    for chunk in plan.stations.chunks(CHUNK) {
        ctx.check_deadline()?;
        let part: Result<Vec<Readings>, (usize, PhysicsError)> = chunk
            .par_iter()
            .enumerate()
            .map(|(i, p)| {
                plan.gradiometer
                    .readings(&plan.model, p)
                    .map_err(|e| (i, e))
            })
            .collect();
        match part {
            Ok(r) => readings.extend(r),
            Err((i, e)) => {
                let index = readings.len() + i;
                let pointer = if req.line.is_some() {
                    "/line".to_string()
                } else {
                    format!("/stations/{index}/position_m")
                };
                // Finite inputs whose stations or fields are not: they overflow f64.
                let why = match e {
                    PhysicsError::NonFinite { .. } => {
                        format!("station {index}: {e}: the input is outside any physical range")
                    }
                    _ => format!("station {index}: {e}"),
                };
                return Err(JobError::field(TITLE, pointer, why));
            }
        }
    }
    if let Some(noise) = plan.noise {
        add_noise(&mut readings, noise)
            .map_err(|e| JobError::field(TITLE, "/noise/sigma_nt", e.to_string()))?;
    }
    let h = plan.gradiometer.half_baseline();
    let mut samples = Vec::with_capacity(readings.len());
    let chunks = plan.stations.chunks(CHUNK).zip(readings.chunks(CHUNK));
    for ((poses, rs), given) in chunks.zip(plan.attitude_given.chunks(CHUNK)) {
        ctx.check_deadline()?;
        let part: Vec<SimulatedSample> = poses
            .par_iter()
            .zip(rs)
            .zip(given)
            .map(|((p, r), given)| {
                let t = tensor_from_readings(r, h);
                let (heading_deg, attitude_deg) = if *given {
                    (None, Some(p.attitude_deg()))
                } else {
                    (Some(p.heading_deg), None)
                };
                SimulatedSample {
                    position_m: arr(&p.centre),
                    heading_deg,
                    attitude_deg,
                    readings_nt: std::array::from_fn(|k| nt3(&r[k])),
                    tensor_nt_per_m: std::array::from_fn(|i| nt3(&t.row(i).transpose())),
                    field_nt: nt3(&centre_field(r)),
                    estimate: (!req.skip_estimates).then(|| estimate(&plan, p, r).sanitized()),
                }
            })
            .collect();
        let finite = |v: &V3| v.iter().all(|x| x.is_finite());
        if let Some(i) = part.iter().position(|s| {
            !(s.readings_nt.iter().all(finite)
                && s.tensor_nt_per_m.iter().all(finite)
                && finite(&s.field_nt))
        }) {
            return Err(JobError::field(
                TITLE,
                if req.sources.is_some() {
                    "/sources"
                } else {
                    "/source/moment_am2"
                },
                format!(
                    "the field overflows at station {}: the input is outside any physical range",
                    samples.len() + i
                ),
            ));
        }
        samples.extend(part);
    }
    let errors: Vec<(f64, f64)> = samples
        .iter()
        .filter_map(|s| s.estimate.as_ref())
        .filter_map(|e| Some((e.location_error_m?, e.moment_error_am2?)))
        .collect();
    Ok(SimulateResponse {
        samples,
        summary: Summary::from_errors(&errors),
    })
}
