//! Protobuf ↔ job types. Both protobuf transports (REST with `application/x-protobuf`, and
//! gRPC) decode into the same job request types the JSON API uses, so one definition of each
//! job drives every transport. Shape errors a protobuf message can have and JSON cannot (a
//! missing vector, three readings instead of four, an unknown method name) are reported with
//! the JSON pointer of the field, as JSON's would be.

use crate::jobs::calibrate::{
    CalibrateRequest, CalibrateResponse, CalibratedSource, Model, RotationSpec,
};
use crate::jobs::localize::{JointFit, LocalizeRequest, LocalizeResponse, Method};
use crate::jobs::simulate::{
    LineSpec, NoiseSpec, SimulateRequest, SimulateResponse, SimulatedSample, StationSpec, Summary,
};
use crate::jobs::spec::M3;
use crate::jobs::{
    Diagnostics, DipoleSpec, Estimate, FieldError, GradiometerSpec, JobError, SampleSpec, V3,
};
use crate::proto as pb;
use crate::proto::localize_request::Input;
use crate::proto::simulate_request::Survey;
use prost::Message;

/// A job request that can come as protobuf.
pub trait FromProto: Sized {
    type Proto: prost::Message + Default;
    fn from_proto(p: Self::Proto) -> Result<Self, JobError>;
}

/// A job response that can go out as protobuf.
pub trait ToProto {
    type Proto: prost::Message;
    fn to_proto(&self) -> Self::Proto;
    /// The same, consuming `self`: what an answer with large columns overrides to move them
    /// instead of copying them.
    fn into_proto(self) -> Self::Proto
    where
        Self: Sized,
    {
        self.to_proto()
    }

    /// The protobuf encoding as chunks of a body (one, unless an answer hands large columns
    /// over without copying them).
    fn proto_chunks(self) -> Vec<bytes::Bytes>
    where
        Self: Sized,
    {
        vec![bytes::Bytes::from(self.into_proto().encode_to_vec())]
    }
}

/// Collects protobuf shape errors with their pointers.
#[derive(Default)]
struct Shape {
    errors: Vec<FieldError>,
}

impl Shape {
    fn fail(&mut self, pointer: String, detail: &str) {
        if self.errors.len() < 100 {
            self.errors.push(FieldError {
                pointer,
                detail: detail.to_string(),
            });
        }
    }

    fn vec(&mut self, v: &Option<pb::Vec3>, pointer: impl FnOnce() -> String) -> V3 {
        match v {
            Some(v) => [v.x, v.y, v.z],
            None => {
                self.fail(pointer(), "is required");
                [0.0; 3]
            }
        }
    }

    fn four(&mut self, v: &[pb::Vec3], pointer: impl FnOnce() -> String) -> [V3; 4] {
        if v.len() != 4 {
            self.fail(pointer(), "must hold exactly four vectors, s1..s4");
            return [[0.0; 3]; 4];
        }
        std::array::from_fn(|k| [v[k].x, v[k].y, v[k].z])
    }

    fn gradiometer(&mut self, g: &Option<pb::Gradiometer>, pointer: &str) -> GradiometerSpec {
        let Some(g) = g else {
            self.fail(pointer.to_string(), "is required");
            return GradiometerSpec::nominal(0.0);
        };
        let sensor_offsets_m = if g.sensor_offsets_m.is_empty() {
            None
        } else {
            Some(self.four(&g.sensor_offsets_m, || {
                format!("{pointer}/sensor_offsets_m")
            }))
        };
        let sensor_gains = if g.sensor_gains.is_empty() {
            None
        } else if g.sensor_gains.len() != 4 {
            self.fail(
                format!("{pointer}/sensor_gains"),
                "must hold exactly four matrices, s1..s4",
            );
            None
        } else {
            Some(std::array::from_fn(|k| {
                let rows = &g.sensor_gains[k].rows;
                if rows.len() != 3 {
                    self.fail(
                        format!("{pointer}/sensor_gains/{k}"),
                        "must hold exactly three rows",
                    );
                    return [[0.0; 3]; 3];
                }
                std::array::from_fn(|i| [rows[i].x, rows[i].y, rows[i].z])
            }))
        };
        let sensor_biases_nt = if g.sensor_biases_nt.is_empty() {
            None
        } else {
            Some(self.four(&g.sensor_biases_nt, || {
                format!("{pointer}/sensor_biases_nt")
            }))
        };
        GradiometerSpec {
            half_baseline_m: g.half_baseline_m,
            sensor_offsets_m,
            sensor_gains: sensor_gains.map(Box::new),
            sensor_biases_nt: sensor_biases_nt.map(Box::new),
        }
    }

    fn dipole(&mut self, d: &Option<pb::Dipole>, pointer: &str) -> Option<DipoleSpec> {
        d.as_ref().map(|d| DipoleSpec {
            position_m: self.vec(&d.position_m, || format!("{pointer}/position_m")),
            moment_am2: self.vec(&d.moment_am2, || format!("{pointer}/moment_am2")),
        })
    }

    fn samples(&mut self, s: &[pb::Sample], base: &str) -> Vec<SampleSpec> {
        s.iter()
            .enumerate()
            .map(|(i, s)| {
                let (heading_deg, attitude_deg) = angles(s.heading_deg, &s.attitude_deg);
                SampleSpec {
                    position_m: self.vec(&s.position_m, || format!("{base}/{i}/position_m")),
                    heading_deg,
                    attitude_deg,
                    readings_nt: self.four(&s.readings_nt, || format!("{base}/{i}/readings_nt")),
                }
            })
            .collect()
    }

    /// The method's wire number; unspecified is Euler, the default.
    fn method(&mut self, number: i32, pointer: &str) -> Method {
        match pb::Method::try_from(number) {
            Ok(pb::Method::Unspecified | pb::Method::Euler) => Method::Euler,
            Ok(pb::Method::Nonlinear) => Method::Nonlinear,
            Err(_) => {
                self.fail(
                    pointer.to_string(),
                    "must be METHOD_EULER or METHOD_NONLINEAR (or unset)",
                );
                Method::Euler
            }
        }
    }

    fn finish<T>(self, title: &str, value: T) -> Result<T, JobError> {
        if self.errors.is_empty() {
            Ok(value)
        } else {
            Err(JobError::invalid(title, self.errors))
        }
    }
}

/// A message's heading and attitude as the JSON fields: proto3 cannot tell a heading of 0 from
/// none, so with an attitude set a zero heading counts as absent (and a non-zero one as given
/// twice, which validation refuses).
fn angles(heading_deg: f64, attitude: &Option<pb::Vec3>) -> (Option<f64>, Option<V3>) {
    match attitude {
        Some(a) => (
            (heading_deg != 0.0).then_some(heading_deg),
            Some([a.x, a.y, a.z]),
        ),
        None => (Some(heading_deg), None),
    }
}

fn pv(v: &V3) -> pb::Vec3 {
    pb::Vec3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

fn pvo(v: &Option<V3>) -> Option<pb::Vec3> {
    v.as_ref().map(pv)
}

/// A job error's field violations as the wire's problem (a refused stream batch).
pub fn problem(e: &JobError) -> pb::Problem {
    pb::Problem {
        title: e.title.clone(),
        detail: e.detail.clone(),
        field_violations: e
            .errors
            .iter()
            .map(|f| pb::FieldViolation {
                pointer: f.pointer.clone(),
                detail: f.detail.clone(),
            })
            .collect(),
    }
}

impl FromProto for SimulateRequest {
    type Proto = pb::SimulateRequest;
    fn from_proto(p: pb::SimulateRequest) -> Result<Self, JobError> {
        let mut s = Shape::default();
        let gradiometer = s.gradiometer(&p.gradiometer, "/gradiometer");
        let source = s.dipole(&p.source, "/source");
        let sources: Vec<DipoleSpec> = p
            .sources
            .iter()
            .enumerate()
            .filter_map(|(i, d)| s.dipole(&Some(*d), &format!("/sources/{i}")))
            .collect();
        let (line, stations) = match &p.survey {
            Some(Survey::Line(l)) => {
                let (heading_deg, attitude_deg) = angles(l.heading_deg, &l.attitude_deg);
                let line = LineSpec {
                    start_m: s.vec(&l.start_m, || "/line/start_m".into()),
                    end_m: s.vec(&l.end_m, || "/line/end_m".into()),
                    points: l.points,
                    heading_deg,
                    attitude_deg,
                };
                (Some(line), None)
            }
            Some(Survey::Stations(list)) => {
                let stations = list
                    .stations
                    .iter()
                    .enumerate()
                    .map(|(i, st)| {
                        let (heading_deg, attitude_deg) = angles(st.heading_deg, &st.attitude_deg);
                        StationSpec {
                            position_m: s
                                .vec(&st.position_m, || format!("/stations/{i}/position_m")),
                            heading_deg,
                            attitude_deg,
                        }
                    })
                    .collect();
                (None, Some(stations))
            }
            None => (None, None),
        };
        let req = SimulateRequest {
            gradiometer,
            source,
            sources: (!sources.is_empty()).then_some(sources),
            line,
            stations,
            noise: p.noise.map(|n| NoiseSpec {
                sigma_nt: n.sigma_nt,
                seed: n.seed,
            }),
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
            skip_estimates: p.skip_estimates,
        };
        s.finish("invalid simulate request", req)
    }
}

impl FromProto for LocalizeRequest {
    type Proto = pb::LocalizeRequest;
    fn from_proto(p: pb::LocalizeRequest) -> Result<Self, JobError> {
        let mut s = Shape::default();
        let gradiometer = s.gradiometer(&p.gradiometer, "/gradiometer");
        let method = s.method(p.method, "/method");
        let (samples, sample_columns) = match p.input {
            Some(Input::Samples(list)) => (s.samples(&list.samples, "/samples"), None),
            Some(Input::SampleColumns(cols)) => (Vec::new(), Some(cols)),
            None => (Vec::new(), None),
        };
        let req = LocalizeRequest {
            gradiometer,
            samples,
            sample_columns,
            method,
            joint: p.joint,
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
            estimate_background: p.estimate_background,
            sigma_nt: p.sigma_nt,
            max_relative_error: p.max_relative_error,
        };
        s.finish("invalid localize request", req)
    }
}

impl FromProto for CalibrateRequest {
    type Proto = pb::CalibrateRequest;
    fn from_proto(p: pb::CalibrateRequest) -> Result<Self, JobError> {
        let mut s = Shape::default();
        let gradiometer = s.gradiometer(&p.gradiometer, "/gradiometer");
        let position_m = p.position_m.map(|v| [v.x, v.y, v.z]);
        let rotations = p
            .rotations
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let (heading_deg, attitude_deg) = angles(r.heading_deg, &r.attitude_deg);
                RotationSpec {
                    heading_deg,
                    attitude_deg,
                    readings_nt: s.four(&r.readings_nt, || format!("/rotations/{i}/readings_nt")),
                }
            })
            .collect();
        let source = s.dipole(&p.source, "/source");
        let model = match pb::CalibrationModel::try_from(p.model) {
            Ok(pb::CalibrationModel::Unspecified | pb::CalibrationModel::Exact) => Model::Exact,
            Ok(pb::CalibrationModel::Linearized) => Model::Linearized,
            Ok(pb::CalibrationModel::Array) => Model::Array,
            Ok(pb::CalibrationModel::Offsets) => Model::Offsets,
            Err(_) => {
                s.fail(
                    "/model".into(),
                    "must be CALIBRATION_MODEL_EXACT, _LINEARIZED, _ARRAY or _OFFSETS (or unset)",
                );
                Model::Exact
            }
        };
        let req = CalibrateRequest {
            gradiometer,
            position_m,
            rotations,
            source,
            model,
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
            field_nt: p.field_nt.map(|b| [b.x, b.y, b.z]),
            field_magnitude_nt: p.field_magnitude_nt,
        };
        s.finish("invalid calibrate request", req)
    }
}

/// The first message of a stream: gradiometer, method, background, σ.
pub struct StreamConfigSpec {
    pub gradiometer: GradiometerSpec,
    pub method: Method,
    pub background_nt: Option<V3>,
    pub sigma_nt: Option<f64>,
    pub max_relative_error: Option<f64>,
}

impl FromProto for StreamConfigSpec {
    type Proto = pb::StreamConfig;
    fn from_proto(p: pb::StreamConfig) -> Result<Self, JobError> {
        let mut s = Shape::default();
        let gradiometer = s.gradiometer(&p.gradiometer, "/config/gradiometer");
        let method = s.method(p.method, "/config/method");
        let cfg = StreamConfigSpec {
            gradiometer,
            method,
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
            sigma_nt: p.sigma_nt,
            max_relative_error: p.max_relative_error,
        };
        s.finish("invalid stream config", cfg)
    }
}

/// A stream's batch of samples as messages; pointers are `/samples/{index in the stream}/…`.
pub fn stream_samples(
    samples: &[pb::Sample],
    first_index: usize,
) -> Result<Vec<SampleSpec>, JobError> {
    let mut s = Shape::default();
    let out = samples
        .iter()
        .enumerate()
        .map(|(i, smp)| {
            let i = first_index + i;
            let (heading_deg, attitude_deg) = angles(smp.heading_deg, &smp.attitude_deg);
            SampleSpec {
                position_m: s.vec(&smp.position_m, || format!("/samples/{i}/position_m")),
                heading_deg,
                attitude_deg,
                readings_nt: s.four(&smp.readings_nt, || format!("/samples/{i}/readings_nt")),
            }
        })
        .collect();
    s.finish("invalid stream samples", out)
}

impl ToProto for Estimate {
    type Proto = pb::Estimate;
    fn to_proto(&self) -> pb::Estimate {
        let d = &self.diagnostics;
        pb::Estimate {
            status: pb::EstimateStatus::from(self.status) as i32,
            source_position_m: pvo(&self.source_position_m),
            moment_am2: pvo(&self.moment_am2),
            range_m: self.range_m,
            position_std_m: pvo(&self.position_std_m),
            moment_std_am2: pvo(&self.moment_std_am2),
            diagnostics: Some(pb::Diagnostics {
                tensor_condition_number: d.tensor_condition_number,
                residual_rms_nt: d.residual_rms_nt,
                iterations: d.iterations,
                converged: d.converged,
                message: d.message.clone(),
                sigma_nt: d.sigma_nt,
                sigma_dof: d.sigma_dof,
            }),
            location_error_m: self.location_error_m,
            moment_error_am2: self.moment_error_am2,
            location_error_vector_m: pvo(&self.location_error_vector_m),
            moment_error_vector_am2: pvo(&self.moment_error_vector_am2),
            position_covariance_m2: self
                .position_covariance_m2
                .iter()
                .flatten()
                .map(pv)
                .collect(),
            predicted_location_error_m: self.predicted_location_error_m,
            predicted_location_error_vector_m: pvo(&self.predicted_location_error_vector_m),
        }
    }
}

impl ToProto for SimulateResponse {
    type Proto = pb::SimulateResponse;
    fn to_proto(&self) -> pb::SimulateResponse {
        pb::SimulateResponse {
            samples: self
                .samples
                .iter()
                .map(|s| pb::SimulatedSample {
                    position_m: Some(pv(&s.position_m)),
                    heading_deg: s.heading_deg.unwrap_or(0.0),
                    attitude_deg: pvo(&s.attitude_deg),
                    readings_nt: s.readings_nt.iter().map(pv).collect(),
                    tensor_nt_per_m: s.tensor_nt_per_m.iter().map(pv).collect(),
                    field_nt: Some(pv(&s.field_nt)),
                    estimate: s.estimate.as_ref().map(ToProto::to_proto),
                })
                .collect(),
            summary: self.summary.map(|s| pb::Summary {
                max_location_error_m: s.max_location_error_m,
                median_location_error_m: s.median_location_error_m,
                max_moment_error_am2: s.max_moment_error_am2,
                median_moment_error_am2: s.median_moment_error_am2,
            }),
        }
    }
}

impl ToProto for LocalizeResponse {
    type Proto = pb::LocalizeResponse;
    fn to_proto(&self) -> pb::LocalizeResponse {
        pb::LocalizeResponse {
            estimates: self.estimates.iter().map(ToProto::to_proto).collect(),
            estimate_columns: self.estimate_columns.clone(),
            joint: self.joint.as_ref().map(|j| pb::JointFit {
                source_position_m: Some(pv(&j.source_position_m)),
                moment_am2: Some(pv(&j.moment_am2)),
                position_std_m: pvo(&j.position_std_m),
                moment_std_am2: pvo(&j.moment_std_am2),
                background_nt: Some(pv(&j.background_nt)),
                background_std_nt: pvo(&j.background_std_nt),
                residual_rms_nt: j.residual_rms_nt,
                iterations: j.iterations,
                converged: j.converged,
                position_covariance_m2: j.position_covariance_m2.iter().flatten().map(pv).collect(),
                sigma_nt: j.sigma_nt,
                sigma_dof: j.sigma_dof,
            }),
        }
    }

    fn into_proto(mut self) -> pb::LocalizeResponse {
        let columns = self.estimate_columns.take();
        pb::LocalizeResponse {
            estimate_columns: columns,
            ..self.to_proto()
        }
    }

    /// Fields 1 and 2 encoded, then the columns (field 3) as they are: prost's field order,
    /// so the bytes are `encode_to_vec`'s (tests in `http::body`). Estimates sent as messages
    /// are encoded one by one as they are made, never collected into a second Vec.
    fn proto_chunks(mut self) -> Vec<bytes::Bytes> {
        let Some(columns) = self.estimate_columns.take() else {
            let mut buf = Vec::with_capacity(self.estimates.len() * 160 + 256);
            for e in &self.estimates {
                prost::encoding::message::encode(1, &e.to_proto(), &mut buf);
            }
            let joint = LocalizeResponse {
                estimates: Vec::new(),
                estimate_columns: None,
                joint: self.joint.take(),
            };
            if let Some(j) = joint.to_proto().joint {
                prost::encoding::message::encode(2, &j, &mut buf);
            }
            return vec![bytes::Bytes::from(buf)];
        };
        let mut out = vec![bytes::Bytes::from(self.to_proto().encode_to_vec())];
        columns.into_field_chunks(3, &mut out);
        out
    }
}

fn matrices(m: &Option<Box<[M3; 4]>>) -> Vec<pb::Matrix3> {
    m.iter()
        .flat_map(|m| m.iter())
        .map(|c| pb::Matrix3 {
            rows: c.iter().map(pv).collect(),
        })
        .collect()
}

fn vectors(v: &Option<[V3; 4]>) -> Vec<pb::Vec3> {
    v.iter().flatten().map(pv).collect()
}

impl ToProto for CalibrateResponse {
    type Proto = pb::CalibrateResponse;
    fn to_proto(&self) -> pb::CalibrateResponse {
        pb::CalibrateResponse {
            delta_h_m: self.delta_h_m.unwrap_or(0.0),
            delta_h_std_m: self.delta_h_std_m,
            residual_rms_nt_per_m: self.residual_rms_nt_per_m.unwrap_or(0.0),
            iterations: self.iterations,
            converged: self.converged,
            model: pb::CalibrationModel::from(self.model) as i32,
            source: self.source.as_ref().map(|s| pb::CalibratedSource {
                position_m: Some(pv(&s.position_m)),
                moment_am2: Some(pv(&s.moment_am2)),
                position_std_m: pvo(&s.position_std_m),
                moment_std_am2: pvo(&s.moment_std_am2),
                position_covariance_m2: s.position_covariance_m2.iter().flatten().map(pv).collect(),
            }),
            sensor_gains: matrices(&self.sensor_gains),
            sensor_gains_std: matrices(&self.sensor_gains_std),
            sensor_biases_nt: vectors(&self.sensor_biases_nt),
            sensor_biases_std_nt: vectors(&self.sensor_biases_std_nt),
            sensor_offsets_m: vectors(&self.sensor_offsets_m),
            sensor_offsets_std_m: vectors(&self.sensor_offsets_std_m),
            rank: self.rank,
            undetermined_directions: self
                .undetermined_directions
                .iter()
                .flatten()
                .map(|d| pb::OffsetDirection {
                    components: d.to_vec(),
                })
                .collect(),
            residual_rms_nt: self.residual_rms_nt,
            gradiometer: self.gradiometer.as_ref().map(request::gradiometer),
            convention: self.convention.clone(),
        }
    }
}

// The reverse direction, protobuf responses into job response types, lets a client (the
// tests, the load generator) compare the transports' numbers in one type.

fn v(p: &Option<pb::Vec3>) -> Option<V3> {
    p.as_ref().map(|p| [p.x, p.y, p.z])
}

fn v0(p: &Option<pb::Vec3>) -> V3 {
    v(p).unwrap_or([0.0; 3])
}

/// A protobuf estimate as the JSON type.
pub fn estimate_from_proto(e: &pb::Estimate) -> Estimate {
    let d = e.diagnostics.clone().unwrap_or_default();
    Estimate {
        status: pb::EstimateStatus::status_of(e.status),
        source_position_m: v(&e.source_position_m),
        moment_am2: v(&e.moment_am2),
        range_m: e.range_m,
        position_std_m: v(&e.position_std_m),
        moment_std_am2: v(&e.moment_std_am2),
        diagnostics: Diagnostics {
            tensor_condition_number: d.tensor_condition_number,
            residual_rms_nt: d.residual_rms_nt,
            iterations: d.iterations,
            converged: d.converged,
            message: d.message,
            sigma_nt: d.sigma_nt,
            sigma_dof: d.sigma_dof,
        },
        location_error_m: e.location_error_m,
        moment_error_am2: e.moment_error_am2,
        location_error_vector_m: v(&e.location_error_vector_m),
        moment_error_vector_am2: v(&e.moment_error_vector_am2),
        position_covariance_m2: rows_from_proto(&e.position_covariance_m2),
        predicted_location_error_m: e.predicted_location_error_m,
        predicted_location_error_vector_m: v(&e.predicted_location_error_vector_m),
    }
}

fn four(v: &[pb::Vec3]) -> [V3; 4] {
    std::array::from_fn(|k| v.get(k).map(|p| [p.x, p.y, p.z]).unwrap_or([0.0; 3]))
}

impl From<pb::SimulateResponse> for SimulateResponse {
    fn from(p: pb::SimulateResponse) -> Self {
        SimulateResponse {
            samples: p
                .samples
                .iter()
                .map(|s| SimulatedSample {
                    position_m: v0(&s.position_m),
                    heading_deg: s.attitude_deg.is_none().then_some(s.heading_deg),
                    attitude_deg: v(&s.attitude_deg),
                    readings_nt: four(&s.readings_nt),
                    tensor_nt_per_m: std::array::from_fn(|i| {
                        s.tensor_nt_per_m
                            .get(i)
                            .map(|p| [p.x, p.y, p.z])
                            .unwrap_or([0.0; 3])
                    }),
                    field_nt: v0(&s.field_nt),
                    estimate: s.estimate.as_ref().map(estimate_from_proto),
                })
                .collect(),
            summary: p.summary.map(|s| Summary {
                max_location_error_m: s.max_location_error_m,
                median_location_error_m: s.median_location_error_m,
                max_moment_error_am2: s.max_moment_error_am2,
                median_moment_error_am2: s.median_moment_error_am2,
            }),
        }
    }
}

impl From<pb::LocalizeResponse> for LocalizeResponse {
    fn from(p: pb::LocalizeResponse) -> Self {
        LocalizeResponse {
            estimates: p.estimates.iter().map(estimate_from_proto).collect(),
            estimate_columns: p.estimate_columns,
            joint: p.joint.map(|j| JointFit {
                source_position_m: v0(&j.source_position_m),
                moment_am2: v0(&j.moment_am2),
                position_std_m: v(&j.position_std_m),
                moment_std_am2: v(&j.moment_std_am2),
                background_nt: v0(&j.background_nt),
                background_std_nt: v(&j.background_std_nt),
                residual_rms_nt: j.residual_rms_nt,
                iterations: j.iterations,
                converged: j.converged,
                position_covariance_m2: rows_from_proto(&j.position_covariance_m2),
                sigma_nt: j.sigma_nt,
                sigma_dof: j.sigma_dof,
            }),
        }
    }
}

/// Three rows as a matrix (absent unless there are exactly three).
fn rows_from_proto(r: &[pb::Vec3]) -> Option<crate::jobs::spec::M3> {
    (r.len() == 3).then(|| std::array::from_fn(|i| [r[i].x, r[i].y, r[i].z]))
}

fn matrices_from_proto(m: &[pb::Matrix3]) -> Option<Box<[M3; 4]>> {
    (m.len() == 4).then(|| {
        Box::new(std::array::from_fn(|k| {
            rows_from_proto(&m[k].rows).unwrap_or([[f64::NAN; 3]; 3])
        }))
    })
}

fn four_from_proto(v: &[pb::Vec3]) -> Option<[V3; 4]> {
    (v.len() == 4).then(|| four(v))
}

impl From<pb::CalibrateResponse> for CalibrateResponse {
    fn from(p: pb::CalibrateResponse) -> Self {
        let model = match pb::CalibrationModel::try_from(p.model) {
            Ok(pb::CalibrationModel::Linearized) => Model::Linearized,
            Ok(pb::CalibrationModel::Array) => Model::Array,
            Ok(pb::CalibrationModel::Offsets) => Model::Offsets,
            _ => Model::Exact,
        };
        let delta_h = matches!(model, Model::Exact | Model::Linearized);
        CalibrateResponse {
            delta_h_m: delta_h.then_some(p.delta_h_m),
            delta_h_std_m: p.delta_h_std_m,
            residual_rms_nt_per_m: delta_h.then_some(p.residual_rms_nt_per_m),
            iterations: p.iterations,
            converged: p.converged,
            model,
            source: p.source.map(|s| CalibratedSource {
                position_m: v0(&s.position_m),
                moment_am2: v0(&s.moment_am2),
                position_std_m: v(&s.position_std_m),
                moment_std_am2: v(&s.moment_std_am2),
                position_covariance_m2: rows_from_proto(&s.position_covariance_m2),
            }),
            sensor_gains: matrices_from_proto(&p.sensor_gains),
            sensor_gains_std: matrices_from_proto(&p.sensor_gains_std),
            sensor_biases_nt: four_from_proto(&p.sensor_biases_nt),
            sensor_biases_std_nt: four_from_proto(&p.sensor_biases_std_nt),
            sensor_offsets_m: four_from_proto(&p.sensor_offsets_m),
            sensor_offsets_std_m: four_from_proto(&p.sensor_offsets_std_m),
            rank: p.rank,
            undetermined_directions: (!p.undetermined_directions.is_empty()).then(|| {
                p.undetermined_directions
                    .iter()
                    .map(|d| {
                        std::array::from_fn(|j| d.components.get(j).copied().unwrap_or(f64::NAN))
                    })
                    .collect()
            }),
            residual_rms_nt: p.residual_rms_nt,
            gradiometer: p.gradiometer.as_ref().map(gradiometer_from_proto),
            convention: p.convention,
        }
    }
}

/// A protobuf gradiometer as the JSON type, shapes as they are (a client's view of an answer).
fn gradiometer_from_proto(g: &pb::Gradiometer) -> GradiometerSpec {
    let mut s = Shape::default();
    s.gradiometer(&Some(g.clone()), "/gradiometer")
}

/// Job requests as protobuf, for clients of the service (tests, load generators, examples).
pub mod request {
    use super::*;
    use crate::jobs::columns::SampleColumns;
    use crate::proto::localize_stream_request::Kind;
    use crate::proto::sample_batch::Input as BatchInput;

    pub fn gradiometer(g: &GradiometerSpec) -> pb::Gradiometer {
        pb::Gradiometer {
            half_baseline_m: g.half_baseline_m,
            sensor_offsets_m: g
                .sensor_offsets_m
                .map(|o| o.iter().map(pv).collect())
                .unwrap_or_default(),
            sensor_gains: g
                .sensor_gains
                .as_deref()
                .map(|c| {
                    c.iter()
                        .map(|m| pb::Matrix3 {
                            rows: m.iter().map(pv).collect(),
                        })
                        .collect()
                })
                .unwrap_or_default(),
            sensor_biases_nt: g
                .sensor_biases_nt
                .as_deref()
                .map(|b| b.iter().map(pv).collect())
                .unwrap_or_default(),
        }
    }

    pub fn sample(s: &SampleSpec) -> pb::Sample {
        pb::Sample {
            position_m: Some(pv(&s.position_m)),
            heading_deg: s.heading_deg.unwrap_or(0.0),
            readings_nt: s.readings_nt.iter().map(pv).collect(),
            attitude_deg: pvo(&s.attitude_deg),
        }
    }

    fn dipole(d: &DipoleSpec) -> pb::Dipole {
        pb::Dipole {
            position_m: Some(pv(&d.position_m)),
            moment_am2: Some(pv(&d.moment_am2)),
        }
    }

    pub fn simulate(r: &SimulateRequest) -> pb::SimulateRequest {
        pb::SimulateRequest {
            gradiometer: Some(gradiometer(&r.gradiometer)),
            source: r.source.as_ref().map(dipole),
            sources: r.sources.iter().flatten().map(dipole).collect(),
            survey: match (&r.line, &r.stations) {
                (Some(l), _) => Some(Survey::Line(pb::Line {
                    start_m: Some(pv(&l.start_m)),
                    end_m: Some(pv(&l.end_m)),
                    points: l.points,
                    heading_deg: l.heading_deg.unwrap_or(0.0),
                    attitude_deg: pvo(&l.attitude_deg),
                })),
                (None, Some(st)) => Some(Survey::Stations(pb::StationList {
                    stations: st
                        .iter()
                        .map(|s| pb::Station {
                            position_m: Some(pv(&s.position_m)),
                            heading_deg: s.heading_deg.unwrap_or(0.0),
                            attitude_deg: pvo(&s.attitude_deg),
                        })
                        .collect(),
                })),
                (None, None) => None,
            },
            noise: r.noise.map(|n| pb::Noise {
                sigma_nt: n.sigma_nt,
                seed: n.seed,
            }),
            background_nt: pvo(&r.background_nt),
            skip_estimates: r.skip_estimates,
        }
    }

    pub fn localize(r: &LocalizeRequest) -> pb::LocalizeRequest {
        pb::LocalizeRequest {
            gradiometer: Some(gradiometer(&r.gradiometer)),
            input: match &r.sample_columns {
                Some(c) => Some(Input::SampleColumns(c.clone())),
                None => Some(Input::Samples(pb::SampleList {
                    samples: r.samples.iter().map(sample).collect(),
                })),
            },
            method: pb::Method::from(r.method) as i32,
            joint: r.joint,
            background_nt: pvo(&r.background_nt),
            estimate_background: r.estimate_background,
            sigma_nt: r.sigma_nt,
            max_relative_error: r.max_relative_error,
        }
    }

    /// A stream's batch of samples as messages.
    pub fn batch(samples: &[SampleSpec]) -> pb::LocalizeStreamRequest {
        pb::LocalizeStreamRequest {
            kind: Some(Kind::Batch(pb::SampleBatch {
                input: Some(BatchInput::Samples(pb::SampleList {
                    samples: samples.iter().map(sample).collect(),
                })),
            })),
        }
    }

    /// A stream's batch of samples as columns.
    pub fn column_batch(columns: SampleColumns) -> pb::LocalizeStreamRequest {
        pb::LocalizeStreamRequest {
            kind: Some(Kind::Batch(pb::SampleBatch {
                input: Some(BatchInput::Columns(columns)),
            })),
        }
    }

    /// A stream's first message (the default `max_relative_error`).
    pub fn stream_config(
        g: &GradiometerSpec,
        method: Method,
        background_nt: Option<V3>,
        sigma_nt: Option<f64>,
    ) -> pb::LocalizeStreamRequest {
        pb::LocalizeStreamRequest {
            kind: Some(Kind::Config(pb::StreamConfig {
                gradiometer: Some(gradiometer(g)),
                method: pb::Method::from(method) as i32,
                background_nt: pvo(&background_nt),
                sigma_nt,
                max_relative_error: None,
            })),
        }
    }

    /// The samples of a localize request sent as messages (empty for columns).
    pub fn samples_mut(r: &mut pb::LocalizeRequest) -> &mut Vec<pb::Sample> {
        if !matches!(r.input, Some(Input::Samples(_))) {
            r.input = Some(Input::Samples(pb::SampleList::default()));
        }
        match &mut r.input {
            Some(Input::Samples(list)) => &mut list.samples,
            _ => unreachable!("set just above"),
        }
    }

    pub fn calibrate(r: &CalibrateRequest) -> pb::CalibrateRequest {
        pb::CalibrateRequest {
            gradiometer: Some(gradiometer(&r.gradiometer)),
            position_m: pvo(&r.position_m),
            rotations: r
                .rotations
                .iter()
                .map(|x| pb::Rotation {
                    heading_deg: x.heading_deg.unwrap_or(0.0),
                    readings_nt: x.readings_nt.iter().map(pv).collect(),
                    attitude_deg: pvo(&x.attitude_deg),
                })
                .collect(),
            source: r.source.as_ref().map(dipole),
            model: pb::CalibrationModel::from(r.model) as i32,
            background_nt: pvo(&r.background_nt),
            field_nt: pvo(&r.field_nt),
            field_magnitude_nt: r.field_magnitude_nt,
        }
    }
}
