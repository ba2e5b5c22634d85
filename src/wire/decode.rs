//! Protobuf requests into job requests. A message's shape errors, which JSON cannot have (a
//! missing vector, three readings for four, an unknown enum number), are refused with the JSON
//! pointer of the field, as JSON's would be.

use super::{FromProto, angles};
use crate::jobs::calibrate::{CalibrateRequest, Model, RotationSpec};
use crate::jobs::check::Check;
use crate::jobs::localize::{LocalizeRequest, stream};
use crate::jobs::simulate::{LineSpec, LinesSpec, NoiseSpec, SimulateRequest, StationSpec};
use crate::jobs::spec::LineId;
use crate::jobs::survey::stream::{BATCH_TITLE, CONFIG_TITLE, Message, SampleBatch};
use crate::jobs::survey::{
    BackgroundSpec, DriftSpec, LagSpec, Method, NoiseModelSpec, Terms, WindowSpec,
};
use crate::jobs::targets::TargetsRequest;
use crate::jobs::targets::stream as targets_stream;
use crate::jobs::{DipoleSpec, GainsFrame, GradiometerSpec, JobError, SampleSpec, V3};
use crate::wire::pb;
use crate::wire::pb::localize_request::Input;
use crate::wire::pb::localize_stream_request::Kind;
use crate::wire::pb::sample_batch::Input as BatchInput;
use crate::wire::pb::simulate_request::Survey;
use crate::wire::pb::targets_request::Input as TargetsInput;

/// Reads a protobuf message into a job request, collecting what JSON could not have got wrong
/// (a missing vector, three readings for four, an unknown enum number) in the jobs' [`Check`],
/// with the JSON pointer of each field.
#[derive(Default)]
pub(crate) struct Reader {
    check: Check,
}

impl Reader {
    fn fail(&mut self, pointer: String, detail: &str) {
        self.check.fail(pointer, detail);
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

    pub(crate) fn gradiometer(
        &mut self,
        g: &Option<pb::Gradiometer>,
        pointer: &str,
    ) -> GradiometerSpec {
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
            gains_frame: match pb::GainsFrame::try_from(g.gains_frame) {
                Ok(pb::GainsFrame::Unspecified) => None,
                Ok(pb::GainsFrame::Gradiometer) => Some(GainsFrame::Gradiometer),
                Ok(pb::GainsFrame::Sensor1) => Some(GainsFrame::Sensor1),
                Err(_) => {
                    self.fail(
                        format!("{pointer}/gains_frame"),
                        "must be GAINS_FRAME_GRADIOMETER or GAINS_FRAME_SENSOR_1 (or unset)",
                    );
                    None
                }
            },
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
                    line: self.line(&s.line, || format!("{base}/{i}/line")),
                    time_s: s.time_s,
                }
            })
            .collect()
    }

    /// A sample's line: empty for none, an integer's decimal for that number, else a name.
    fn line(&mut self, text: &str, pointer: impl FnOnce() -> String) -> Option<LineId> {
        let line = super::line_of_text(text);
        if line.is_none() && !text.is_empty() {
            self.fail(pointer(), "a line's name has at most 31 bytes");
        }
        line
    }

    /// The method's wire number; unspecified is Euler, the default.
    fn method(&mut self, number: i32, pointer: &str) -> Method {
        match pb::Method::try_from(number) {
            Ok(pb::Method::Unspecified | pb::Method::Euler) => Method::Euler,
            Ok(pb::Method::Nonlinear) => Method::Nonlinear,
            Ok(pb::Method::EulerWindow) => Method::EulerWindow,
            Ok(pb::Method::Window) => Method::Window,
            Err(_) => {
                self.fail(
                    pointer.to_string(),
                    "must be METHOD_EULER, METHOD_NONLINEAR, METHOD_EULER_WINDOW or METHOD_WINDOW (or unset)",
                );
                Method::Euler
            }
        }
    }

    /// A `Lag` message as the contract's, pointers under `pointer`.
    fn lag(&mut self, l: &Option<pb::Lag>, pointer: &str) -> Option<LagSpec> {
        let l = l.as_ref()?;
        let mode = pb::LagMode::try_from(l.mode);
        match (mode, l.lag_s) {
            (Ok(pb::LagMode::None), None) => Some(LagSpec::None),
            (Ok(pb::LagMode::Estimate), None) => Some(LagSpec::Estimate),
            (Ok(pb::LagMode::Known), Some(lag_s)) => Some(LagSpec::Known { lag_s }),
            (Ok(pb::LagMode::Known), None) => {
                self.fail(
                    format!("{pointer}/lag_s"),
                    "is required with LAG_MODE_KNOWN",
                );
                None
            }
            (Ok(pb::LagMode::None | pb::LagMode::Estimate), Some(_)) => {
                self.fail(
                    format!("{pointer}/lag_s"),
                    "is a field of LAG_MODE_KNOWN only",
                );
                None
            }
            (Ok(pb::LagMode::Unspecified) | Err(_), _) => {
                self.fail(
                    format!("{pointer}/mode"),
                    "must be LAG_MODE_NONE, LAG_MODE_KNOWN or LAG_MODE_ESTIMATE",
                );
                None
            }
        }
    }

    /// A `Background` message as the contract's, pointers under `pointer`.
    fn background(&mut self, b: &Option<pb::Background>, pointer: &str) -> Option<BackgroundSpec> {
        let b = b.as_ref()?;
        let field = b.field_nt.as_ref().map(|v| [v.x, v.y, v.z]);
        let drift = match pb::Drift::try_from(b.drift) {
            Ok(pb::Drift::Unspecified) => None,
            Ok(pb::Drift::Constant) => Some(DriftSpec::Constant),
            Ok(pb::Drift::Linear) => Some(DriftSpec::Linear),
            Err(_) => {
                self.fail(
                    format!("{pointer}/drift"),
                    "must be DRIFT_CONSTANT or DRIFT_LINEAR (or unset)",
                );
                None
            }
        };
        let stray = |s: &mut Self, name: &str, set: bool, mode: &str| {
            if set {
                s.fail(
                    format!("{pointer}/{name}"),
                    &format!("is not a field of mode {mode}"),
                );
            }
        };
        match pb::BackgroundMode::try_from(b.mode) {
            Ok(pb::BackgroundMode::None) => {
                stray(self, "field_nt", field.is_some(), "none");
                stray(self, "sigma_nt", b.sigma_nt.is_some(), "none");
                stray(self, "drift", drift.is_some(), "none");
                Some(BackgroundSpec::None)
            }
            Ok(pb::BackgroundMode::Known) => {
                stray(self, "drift", drift.is_some(), "known");
                let Some(field_nt) = field else {
                    self.fail(format!("{pointer}/field_nt"), "is required with mode known");
                    return None;
                };
                Some(BackgroundSpec::Known {
                    field_nt,
                    sigma_nt: b.sigma_nt,
                })
            }
            Ok(pb::BackgroundMode::Estimate) => {
                stray(self, "field_nt", field.is_some(), "estimate");
                stray(self, "sigma_nt", b.sigma_nt.is_some(), "estimate");
                Some(BackgroundSpec::Estimate { drift })
            }
            Ok(pb::BackgroundMode::Unspecified) | Err(_) => {
                self.fail(
                    format!("{pointer}/mode"),
                    "must be BACKGROUND_MODE_NONE, _KNOWN or _ESTIMATE",
                );
                None
            }
        }
    }

    fn finish<T>(self, title: &str, value: T) -> Result<T, JobError> {
        self.check.finish(title).map(|()| value)
    }
}

impl FromProto for SimulateRequest {
    type Proto = pb::SimulateRequest;
    fn from_proto(p: pb::SimulateRequest) -> Result<Self, JobError> {
        let mut s = Reader::default();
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
            Some(Survey::Lines(_)) | None => (None, None),
        };
        let lines = match &p.survey {
            Some(Survey::Lines(l)) => {
                let (heading_deg, attitude_deg) = angles(l.heading_deg, &l.attitude_deg);
                Some(LinesSpec {
                    start_m: s.vec(&l.start_m, || "/lines/start_m".into()),
                    end_m: s.vec(&l.end_m, || "/lines/end_m".into()),
                    count: l.count,
                    spacing_m: l.spacing_m,
                    points: l.points,
                    heading_deg,
                    attitude_deg,
                })
            }
            _ => None,
        };
        let method = s.method(p.method, "/method");
        let req = SimulateRequest {
            gradiometer,
            source,
            sources: (!sources.is_empty()).then_some(sources),
            line,
            lines,
            stations,
            noise: p.noise.map(|n| NoiseSpec {
                sigma_nt: n.sigma_nt,
                seed: n.seed,
                sigma_common_nt: n.sigma_common_nt,
                attitude_sigma_deg: n.attitude_sigma_deg,
                position_sigma_m: n.position_sigma_m.map(|v| [v.x, v.y, v.z]),
                position_correlation_s: n.position_correlation_s,
                heading_bias_deg: n.heading_bias_deg,
                lag_s: n.lag_s,
            }),
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
            background_drift_nt_per_s: p.background_drift_nt_per_s.map(|b| [b.x, b.y, b.z]),
            speed_m_s: p.speed_m_s,
            method,
            background: s.background(&p.background, "/background"),
            window: p.window.map(|w| WindowSpec {
                samples: w.samples,
                length_m: w.length_m,
            }),
            skip_estimates: p.skip_estimates,
        };
        s.finish("invalid simulate request", req)
    }
}

impl FromProto for LocalizeRequest {
    type Proto = pb::LocalizeRequest;
    fn from_proto(p: pb::LocalizeRequest) -> Result<Self, JobError> {
        let mut s = Reader::default();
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
            window: p.window.map(|w| WindowSpec {
                samples: w.samples,
                length_m: w.length_m,
            }),
            joint: p.joint,
            background: s.background(&p.background, "/background"),
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
            estimate_background: p.estimate_background,
            noise: p.noise.as_ref().map(noise_model),
            sigma_nt: p.sigma_nt,
            max_relative_error: p.max_relative_error,
            min_p_value: p.min_p_value,
            lag: s.lag(&p.lag, "/lag"),
        };
        s.finish("invalid localize request", req)
    }
}

impl FromProto for TargetsRequest {
    type Proto = pb::TargetsRequest;
    fn from_proto(p: pb::TargetsRequest) -> Result<Self, JobError> {
        let mut s = Reader::default();
        let gradiometer = s.gradiometer(&p.gradiometer, "/gradiometer");
        let (samples, sample_columns) = match p.input {
            Some(TargetsInput::Samples(list)) => (s.samples(&list.samples, "/samples"), None),
            Some(TargetsInput::SampleColumns(cols)) => (Vec::new(), Some(cols)),
            None => (Vec::new(), None),
        };
        let req = TargetsRequest {
            gradiometer,
            samples,
            sample_columns,
            background: s.background(&p.background, "/background"),
            noise: p.noise.as_ref().map(noise_model),
            sigma_nt: p.sigma_nt,
            detect_snr: p.detect_snr,
            false_alarms: p.false_alarms,
            max_targets: p.max_targets,
            min_p_value: p.min_p_value,
            lag: s.lag(&p.lag, "/lag"),
            sensor_height_m: p.sensor_height_m,
            crs: p.crs,
        };
        s.finish("invalid targets request", req)
    }
}

impl FromProto for CalibrateRequest {
    type Proto = pb::CalibrateRequest;
    fn from_proto(p: pb::CalibrateRequest) -> Result<Self, JobError> {
        let mut s = Reader::default();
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
            Ok(pb::CalibrationModel::Align) => Model::Align,
            Err(_) => {
                s.fail(
                    "/model".into(),
                    "must be CALIBRATION_MODEL_EXACT, _LINEARIZED, _ARRAY, _OFFSETS or _ALIGN \
                     (or unset)",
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
            noise: p.noise.as_ref().map(noise_model),
        };
        s.finish("invalid calibrate request", req)
    }
}

/// A stream's message as the localize stream takes it. `first` is the stream's index of the
/// message's first sample, which its pointers count from (`/samples/{index in the stream}/…`).
pub fn stream_message(m: pb::LocalizeStreamRequest, first: usize) -> Message<stream::StreamConfig> {
    match m.kind {
        Some(Kind::Config(c)) => Message::Config(stream_config(c)),
        Some(Kind::Batch(b)) => {
            let (len, samples) = stream_batch(b, first);
            Message::Batch { len, samples }
        }
        None => Message::Empty,
    }
}

/// A targets stream's message as the targets stream takes it (`first` as in
/// [`stream_message`]).
pub fn targets_stream_message(
    m: pb::TargetsStreamRequest,
    first: usize,
) -> Message<targets_stream::StreamConfig> {
    use crate::wire::pb::targets_stream_request::Kind as TargetsKind;
    match m.kind {
        Some(TargetsKind::Config(p)) => {
            let mut s = Reader::default();
            let cfg = targets_stream::StreamConfig {
                gradiometer: s.gradiometer(&p.gradiometer, "/config/gradiometer"),
                background: s.background(&p.background, "/config/background"),
                noise: p.noise.as_ref().map(noise_model),
                sigma_nt: p.sigma_nt,
                detect_snr: p.detect_snr,
                max_targets: p.max_targets,
                min_p_value: p.min_p_value,
                lag: s.lag(&p.lag, "/config/lag"),
                sensor_height_m: p.sensor_height_m,
                crs: p.crs,
            };
            Message::Config(s.finish(targets_stream::CONFIG_TITLE, cfg))
        }
        Some(TargetsKind::Batch(b)) => {
            let (len, samples) = stream_batch(b, first);
            Message::Batch { len, samples }
        }
        None => Message::Empty,
    }
}

/// A stream's batch: its length (which counts in the stream's indices, readable or not) and
/// its samples.
fn stream_batch(b: pb::SampleBatch, first: usize) -> (usize, Result<SampleBatch, JobError>) {
    match b.input {
        Some(BatchInput::Columns(cols)) => (cols.len(), Ok(SampleBatch::Columns(cols))),
        Some(BatchInput::Samples(list)) => (
            list.samples.len(),
            stream_samples(&list.samples, first).map(SampleBatch::Rows),
        ),
        None => (
            0,
            Err(JobError::field(
                BATCH_TITLE,
                "/samples",
                "a batch needs samples or columns",
            )),
        ),
    }
}

/// A `NoiseModel` message as the contract's.
fn noise_model(n: &pb::NoiseModel) -> NoiseModelSpec {
    NoiseModelSpec {
        sigma_nt: n.sigma_nt,
        sigma_common_nt: n.sigma_common_nt,
        attitude_sigma_deg: n.attitude_sigma_deg,
        position_sigma_m: n.position_sigma_m.as_ref().map(|v| [v.x, v.y, v.z]),
        position_correlation_s: n.position_correlation_s,
        heading_bias_sigma_deg: n.heading_bias_sigma_deg,
    }
}

/// The first message of a stream: gradiometer, method, background, σ.
fn stream_config(p: pb::StreamConfig) -> Result<stream::StreamConfig, JobError> {
    let mut s = Reader::default();
    let gradiometer = s.gradiometer(&p.gradiometer, "/config/gradiometer");
    let method = s.method(p.method, "/config/method");
    let cfg = stream::StreamConfig {
        gradiometer,
        method,
        terms: Terms {
            background: s.background(&p.background, "/config/background"),
            background_nt: p.background_nt.map(|b| [b.x, b.y, b.z]),
            noise: p.noise.as_ref().map(noise_model),
            sigma_nt: p.sigma_nt,
            max_relative_error: p.max_relative_error,
            min_p_value: p.min_p_value,
            ..Terms::default()
        },
    };
    s.finish(CONFIG_TITLE, cfg)
}

/// A stream's batch of samples as messages; pointers are `/samples/{index in the stream}/…`.
fn stream_samples(samples: &[pb::Sample], first_index: usize) -> Result<Vec<SampleSpec>, JobError> {
    let mut s = Reader::default();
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
                line: s.line(&smp.line, || format!("/samples/{i}/line")),
                time_s: smp.time_s,
            }
        })
        .collect();
    s.finish(BATCH_TITLE, out)
}
