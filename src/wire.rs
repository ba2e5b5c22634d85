//! Protobuf ↔ job types. Both protobuf transports (REST with `application/x-protobuf`, and
//! gRPC) decode into the same job request types the JSON API uses, so one definition of each
//! job drives every transport. Shape errors a protobuf message can have and JSON cannot (a
//! missing vector, three readings instead of four, an unknown method name) are reported with
//! the JSON pointer of the field, as JSON's would be.

use crate::jobs::calibrate::{
    CalibrateRequest, CalibrateResponse, CalibratedSource, Model, RotationSpec,
};
use crate::jobs::columns::SampleColumns;
use crate::jobs::localize::{JointFit, LocalizeRequest, LocalizeResponse, Method};
use crate::jobs::simulate::{
    LineSpec, NoiseSpec, SimulateRequest, SimulateResponse, SimulatedSample, StationSpec, Summary,
};
use crate::jobs::{
    Diagnostics, DipoleSpec, Estimate, FieldError, GradiometerSpec, JobError, SampleSpec, Status,
    V3,
};
use crate::proto as pb;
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
            return GradiometerSpec {
                half_baseline_m: 0.0,
                sensor_offsets_m: None,
            };
        };
        let sensor_offsets_m = if g.sensor_offsets_m.is_empty() {
            None
        } else {
            Some(self.four(&g.sensor_offsets_m, || {
                format!("{pointer}/sensor_offsets_m")
            }))
        };
        GradiometerSpec {
            half_baseline_m: g.half_baseline_m,
            sensor_offsets_m,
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
            .map(|(i, s)| SampleSpec {
                position_m: self.vec(&s.position_m, || format!("{base}/{i}/position_m")),
                heading_deg: s.heading_deg,
                readings_nt: self.four(&s.readings_nt, || format!("{base}/{i}/readings_nt")),
            })
            .collect()
    }

    fn finish<T>(self, title: &str, value: T) -> Result<T, JobError> {
        if self.errors.is_empty() {
            Ok(value)
        } else {
            Err(JobError::invalid(title, self.errors))
        }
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

impl FromProto for SimulateRequest {
    type Proto = pb::SimulateRequest;
    fn from_proto(p: pb::SimulateRequest) -> Result<Self, JobError> {
        let mut s = Shape::default();
        let gradiometer = s.gradiometer(&p.gradiometer, "/gradiometer");
        let source = s.dipole(&p.source, "/source");
        if source.is_none() {
            s.fail("/source".into(), "is required");
        }
        let line = p.line.as_ref().map(|l| LineSpec {
            start_m: s.vec(&l.start_m, || "/line/start_m".into()),
            end_m: s.vec(&l.end_m, || "/line/end_m".into()),
            points: l.points,
            heading_deg: l.heading_deg,
        });
        let stations = (!p.stations.is_empty()).then(|| {
            p.stations
                .iter()
                .enumerate()
                .map(|(i, st)| StationSpec {
                    position_m: s.vec(&st.position_m, || format!("/stations/{i}/position_m")),
                    heading_deg: st.heading_deg,
                })
                .collect()
        });
        let req = SimulateRequest {
            gradiometer,
            source: source.unwrap_or(DipoleSpec {
                position_m: [0.0; 3],
                moment_am2: [0.0; 3],
            }),
            line,
            stations,
            noise: p.noise.map(|n| NoiseSpec {
                sigma_nt: n.sigma_nt,
                seed: n.seed,
            }),
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
            localize: p.localize.unwrap_or(true),
        };
        s.finish("invalid simulate request", req)
    }
}

impl FromProto for LocalizeRequest {
    type Proto = pb::LocalizeRequest;
    fn from_proto(p: pb::LocalizeRequest) -> Result<Self, JobError> {
        let mut s = Shape::default();
        let gradiometer = s.gradiometer(&p.gradiometer, "/gradiometer");
        let samples = s.samples(&p.samples, "/samples");
        let method = Method::parse(&p.method).unwrap_or_else(|| {
            s.fail("/method".into(), "must be \"euler\" or \"nonlinear\"");
            Method::Euler
        });
        let req = LocalizeRequest {
            gradiometer,
            samples,
            sample_columns: p.sample_columns.map(sample_columns),
            method,
            joint: p.joint,
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
            estimate_background: p.estimate_background,
            sigma_nt: p.sigma_nt,
        };
        s.finish("invalid localize request", req)
    }
}

impl FromProto for CalibrateRequest {
    type Proto = pb::CalibrateRequest;
    fn from_proto(p: pb::CalibrateRequest) -> Result<Self, JobError> {
        let mut s = Shape::default();
        let gradiometer = s.gradiometer(&p.gradiometer, "/gradiometer");
        let position_m = s.vec(&p.position_m, || "/position_m".into());
        let rotations = p
            .rotations
            .iter()
            .enumerate()
            .map(|(i, r)| RotationSpec {
                heading_deg: r.heading_deg,
                readings_nt: s.four(&r.readings_nt, || format!("/rotations/{i}/readings_nt")),
            })
            .collect();
        let source = s.dipole(&p.source, "/source");
        let model = Model::parse(&p.model).unwrap_or_else(|| {
            s.fail("/model".into(), "must be \"exact\" or \"linearized\"");
            Model::Exact
        });
        let req = CalibrateRequest {
            gradiometer,
            position_m,
            rotations,
            source,
            model,
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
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
}

impl FromProto for StreamConfigSpec {
    type Proto = pb::StreamConfig;
    fn from_proto(p: pb::StreamConfig) -> Result<Self, JobError> {
        let mut s = Shape::default();
        let gradiometer = s.gradiometer(&p.gradiometer, "/config/gradiometer");
        let method = Method::parse(&p.method).unwrap_or_else(|| {
            s.fail(
                "/config/method".into(),
                "must be \"euler\" or \"nonlinear\"",
            );
            Method::Euler
        });
        let cfg = StreamConfigSpec {
            gradiometer,
            method,
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
            sigma_nt: p.sigma_nt,
        };
        s.finish("invalid stream config", cfg)
    }
}

/// A stream's batch of samples; pointers are `/samples/{index in the stream}/…`.
pub fn stream_samples(
    batch: &pb::SampleBatch,
    first_index: usize,
) -> Result<Vec<SampleSpec>, JobError> {
    let mut s = Shape::default();
    let out = batch
        .samples
        .iter()
        .enumerate()
        .map(|(i, smp)| {
            let i = first_index + i;
            SampleSpec {
                position_m: s.vec(&smp.position_m, || format!("/samples/{i}/position_m")),
                heading_deg: smp.heading_deg,
                readings_nt: s.four(&smp.readings_nt, || format!("/samples/{i}/readings_nt")),
            }
        })
        .collect();
    s.finish("invalid stream samples", out)
}

/// Columns move over as they are: protobuf's packed doubles are the same arrays.
pub fn sample_columns(c: pb::SampleColumns) -> SampleColumns {
    SampleColumns {
        position_m: c.position_m,
        heading_deg: c.heading_deg,
        readings_nt: c.readings_nt,
    }
}

impl ToProto for Estimate {
    type Proto = pb::Estimate;
    fn to_proto(&self) -> pb::Estimate {
        let d = &self.diagnostics;
        pb::Estimate {
            status: self.status.as_str().to_string(),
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
            }),
            location_error_m: self.location_error_m,
            moment_error_am2: self.moment_error_am2,
            location_error_vector_m: pvo(&self.location_error_vector_m),
            moment_error_vector_am2: pvo(&self.moment_error_vector_am2),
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
                    heading_deg: s.heading_deg,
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
    /// so the bytes are `encode_to_vec`'s (test in tests/api).
    fn proto_chunks(mut self) -> Vec<bytes::Bytes> {
        let Some(columns) = self.estimate_columns.take() else {
            return vec![bytes::Bytes::from(self.into_proto().encode_to_vec())];
        };
        let mut out = vec![bytes::Bytes::from(self.to_proto().encode_to_vec())];
        columns.into_field_chunks(3, &mut out);
        out
    }
}

impl ToProto for CalibrateResponse {
    type Proto = pb::CalibrateResponse;
    fn to_proto(&self) -> pb::CalibrateResponse {
        pb::CalibrateResponse {
            delta_h_m: self.delta_h_m,
            delta_h_std_m: self.delta_h_std_m,
            residual_rms_nt_per_m: self.residual_rms_nt_per_m,
            iterations: self.iterations,
            converged: self.converged,
            model: self.model.as_str().to_string(),
            source: Some(pb::CalibratedSource {
                position_m: Some(pv(&self.source.position_m)),
                moment_am2: Some(pv(&self.source.moment_am2)),
                position_std_m: pvo(&self.source.position_std_m),
                moment_std_am2: pvo(&self.source.moment_std_am2),
            }),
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
        status: match e.status.as_str() {
            "ok" => Status::Ok,
            "singular" => Status::Singular,
            _ => Status::Failed,
        },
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
        },
        location_error_m: e.location_error_m,
        moment_error_am2: e.moment_error_am2,
        location_error_vector_m: v(&e.location_error_vector_m),
        moment_error_vector_am2: v(&e.moment_error_vector_am2),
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
                    heading_deg: s.heading_deg,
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
            }),
        }
    }
}

impl From<pb::CalibrateResponse> for CalibrateResponse {
    fn from(p: pb::CalibrateResponse) -> Self {
        let s = p.source.unwrap_or_default();
        CalibrateResponse {
            delta_h_m: p.delta_h_m,
            delta_h_std_m: p.delta_h_std_m,
            residual_rms_nt_per_m: p.residual_rms_nt_per_m,
            iterations: p.iterations,
            converged: p.converged,
            model: Model::parse(&p.model).unwrap_or_default(),
            source: CalibratedSource {
                position_m: v0(&s.position_m),
                moment_am2: v0(&s.moment_am2),
                position_std_m: v(&s.position_std_m),
                moment_std_am2: v(&s.moment_std_am2),
            },
        }
    }
}

/// Job requests as protobuf, for clients of the service (tests, load generators, examples).
pub mod request {
    use super::*;

    pub fn gradiometer(g: &GradiometerSpec) -> pb::Gradiometer {
        pb::Gradiometer {
            half_baseline_m: g.half_baseline_m,
            sensor_offsets_m: g
                .sensor_offsets_m
                .map(|o| o.iter().map(pv).collect())
                .unwrap_or_default(),
        }
    }

    pub fn sample(s: &SampleSpec) -> pb::Sample {
        pb::Sample {
            position_m: Some(pv(&s.position_m)),
            heading_deg: s.heading_deg,
            readings_nt: s.readings_nt.iter().map(pv).collect(),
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
            source: Some(dipole(&r.source)),
            line: r.line.map(|l| pb::Line {
                start_m: Some(pv(&l.start_m)),
                end_m: Some(pv(&l.end_m)),
                points: l.points,
                heading_deg: l.heading_deg,
            }),
            stations: r
                .stations
                .iter()
                .flatten()
                .map(|s| pb::Station {
                    position_m: Some(pv(&s.position_m)),
                    heading_deg: s.heading_deg,
                })
                .collect(),
            noise: r.noise.map(|n| pb::Noise {
                sigma_nt: n.sigma_nt,
                seed: n.seed,
            }),
            background_nt: pvo(&r.background_nt),
            localize: Some(r.localize),
        }
    }

    pub fn sample_columns(c: &SampleColumns) -> pb::SampleColumns {
        pb::SampleColumns {
            position_m: c.position_m.clone(),
            heading_deg: c.heading_deg.clone(),
            readings_nt: c.readings_nt.clone(),
        }
    }

    pub fn localize(r: &LocalizeRequest) -> pb::LocalizeRequest {
        pb::LocalizeRequest {
            gradiometer: Some(gradiometer(&r.gradiometer)),
            samples: r.samples.iter().map(sample).collect(),
            sample_columns: r.sample_columns.as_ref().map(sample_columns),
            method: r.method.as_str().to_string(),
            joint: r.joint,
            background_nt: pvo(&r.background_nt),
            estimate_background: r.estimate_background,
            sigma_nt: r.sigma_nt,
        }
    }

    pub fn calibrate(r: &CalibrateRequest) -> pb::CalibrateRequest {
        pb::CalibrateRequest {
            gradiometer: Some(gradiometer(&r.gradiometer)),
            position_m: Some(pv(&r.position_m)),
            rotations: r
                .rotations
                .iter()
                .map(|x| pb::Rotation {
                    heading_deg: x.heading_deg,
                    readings_nt: x.readings_nt.iter().map(pv).collect(),
                })
                .collect(),
            source: r.source.as_ref().map(dipole),
            model: r.model.as_str().to_string(),
            background_nt: pvo(&r.background_nt),
        }
    }
}
