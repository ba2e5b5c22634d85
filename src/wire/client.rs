//! What a client of the service needs and the server does not (behind the `client` feature,
//! which the tests, benchmarks and examples turn on): protobuf answers as the job answer types,
//! so that a client compares the transports' numbers in one type, and job requests as protobuf
//! ([`request`]).

use super::decode::Reader;
use super::{pv, pvo};
use crate::jobs::SourceFit;
use crate::jobs::calibrate::{CalibrateResponse, Model};
use crate::jobs::localize::{JointFit, LocalizeResponse};
use crate::jobs::simulate::{SimulateResponse, SimulatedSample, Summary};
use crate::jobs::spec::M3;
use crate::jobs::survey::NoiseEstimate;
use crate::jobs::targets::{
    OwnFit, Target, TargetDiagnostics, TargetObject, TargetPlace, TargetStatus, TargetsResponse,
    TargetsSummary,
};
use crate::jobs::{Diagnostics, Estimate, FitQuality, GainsFrame, GradiometerSpec, V3};
use crate::wire::pb;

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
            fit: FitQuality {
                chi2: d.chi2,
                dof: d.dof,
                p_value: d.p_value,
            },
        },
        location_error_m: e.location_error_m,
        moment_error_am2: e.moment_error_am2,
        location_error_vector_m: v(&e.location_error_vector_m),
        moment_error_vector_am2: v(&e.moment_error_vector_am2),
        position_covariance_m2: rows_from_proto(&e.position_covariance_m2),
        predicted_location_error_m: e.predicted_location_error_m,
        predicted_location_error_vector_m: v(&e.predicted_location_error_vector_m),
        window: e.window.as_ref().map(|w| {
            Box::new(crate::jobs::WindowFit {
                samples: w.samples,
                first: w.first,
                background_nt: v0(&w.background_nt),
                background_std_nt: v(&w.background_std_nt),
                drift_nt_per_s: v(&w.drift_nt_per_s),
                drift_std_nt_per_s: v(&w.drift_std_nt_per_s),
            })
        }),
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
                    true_attitude_deg: v(&s.true_attitude_deg),
                    true_position_m: v(&s.true_position_m),
                    line: crate::wire::line_of_text(&s.line),
                    time_s: s.time_s,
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
            warnings: p.warnings,
            noise_estimate: p.noise_estimate.map(|n| NoiseEstimate {
                sigma_nt: n.sigma_nt,
                dof: n.dof,
                estimates: n.estimates,
            }),
            joint: p.joint.map(|j| JointFit {
                source: SourceFit {
                    source_position_m: v0(&j.source_position_m),
                    moment_am2: v0(&j.moment_am2),
                    position_std_m: v(&j.position_std_m),
                    moment_std_am2: v(&j.moment_std_am2),
                    position_covariance_m2: rows_from_proto(&j.position_covariance_m2),
                },
                background_nt: v0(&j.background_nt),
                background_std_nt: v(&j.background_std_nt),
                residual_rms_nt: j.residual_rms_nt,
                iterations: j.iterations,
                converged: j.converged,
                sigma_nt: j.sigma_nt,
                sigma_dof: j.sigma_dof,
                status: pb::EstimateStatus::status_of(j.status),
                fit: FitQuality {
                    chi2: j.chi2,
                    dof: j.dof,
                    p_value: j.p_value,
                },
                message: j.message,
            }),
        }
    }
}

/// A protobuf target as the JSON type, and whether a stream marked it revised.
pub fn target_from_proto(t: &pb::Target) -> (Target, bool) {
    let d = t.diagnostics.unwrap_or_default();
    let own = t.own.unwrap_or_default();
    let status = match pb::TargetStatus::try_from(t.status) {
        Ok(pb::TargetStatus::Ok) => TargetStatus::Ok,
        Ok(pb::TargetStatus::Uncertain) => TargetStatus::Uncertain,
        Ok(pb::TargetStatus::Unconverged) => TargetStatus::Unconverged,
        _ => TargetStatus::Inconsistent,
    };
    let target = Target {
        id: t.id,
        status,
        source: SourceFit {
            source_position_m: v0(&t.source_position_m),
            moment_am2: v0(&t.moment_am2),
            position_std_m: v(&t.position_std_m),
            moment_std_am2: v(&t.moment_std_am2),
            position_covariance_m2: rows_from_proto(&t.position_covariance_m2),
        },
        depth_below_sensors_m: t.depth_below_sensors_m,
        object: TargetObject {
            depth_below_ground_m: t.depth_below_ground_m,
            depth_below_ground_std_m: t.depth_below_ground_std_m,
            moment_magnitude_am2: t.moment_magnitude_am2,
            moment_magnitude_std_am2: t.moment_magnitude_std_am2,
            moment_inclination_deg: t.moment_inclination_deg,
            moment_inclination_std_deg: t.moment_inclination_std_deg,
            moment_declination_deg: t.moment_declination_deg,
            moment_declination_std_deg: t.moment_declination_std_deg,
            remanence_angle_deg: t.remanence_angle_deg,
            remanence_angle_std_deg: t.remanence_angle_std_deg,
            sphere_radius_m: t.sphere_radius_m,
            sphere_radius_std_m: t.sphere_radius_std_m,
            ambient_field_nt: v0(&t.ambient_field_nt),
        },
        place: t.place.map(|p| TargetPlace {
            easting_m: p.easting_m,
            northing_m: p.northing_m,
            easting_std_m: p.easting_std_m,
            northing_std_m: p.northing_std_m,
            lat_deg: p.lat_deg,
            lon_deg: p.lon_deg,
        }),
        snr: t.snr,
        model_snr: t.model_snr,
        group: t.group,
        own: OwnFit {
            fit: FitQuality {
                chi2: own.chi2,
                dof: own.dof,
                p_value: own.p_value,
            },
            samples: own.samples,
        },
        diagnostics: TargetDiagnostics {
            fit: FitQuality {
                chi2: d.chi2.is_finite().then_some(d.chi2),
                dof: (d.chi2.is_finite()).then(|| u32::try_from(d.dof).unwrap_or(u32::MAX)),
                p_value: d.p_value,
            },
            samples: d.samples,
            lines: d.lines,
            iterations: u32::try_from(d.iterations).unwrap_or(u32::MAX),
            converged: d.converged,
        },
        message: t.message.clone(),
    };
    (target, t.revised)
}

/// A protobuf summary of a target list as the JSON type.
pub fn targets_summary_from_proto(s: &pb::TargetsSummary) -> TargetsSummary {
    TargetsSummary {
        samples: s.samples,
        lines: s.lines,
        candidates: s.candidates,
        merged: s.merged,
        targets: s.targets,
        noise_floor_nt_per_m: s.noise_floor_nt_per_m,
        detect_snr: s.detect_snr,
        expected_false_alarms: s.expected_false_alarms,
        lag_s: s.lag_s,
        lag_std_s: s.lag_std_s,
        crs: s.crs.clone(),
        local_origin_deg: s
            .local_origin_lat_deg
            .zip(s.local_origin_lon_deg)
            .map(|(a, b)| [a, b]),
    }
}

impl From<pb::TargetsResponse> for TargetsResponse {
    fn from(p: pb::TargetsResponse) -> Self {
        TargetsResponse {
            targets: p.targets.iter().map(|t| target_from_proto(t).0).collect(),
            summary: p
                .summary
                .as_ref()
                .map(targets_summary_from_proto)
                .unwrap_or(TargetsSummary {
                    samples: 0,
                    lines: 0,
                    candidates: 0,
                    merged: 0,
                    targets: 0,
                    noise_floor_nt_per_m: f64::NAN,
                    detect_snr: f64::NAN,
                    expected_false_alarms: f64::NAN,
                    lag_s: None,
                    lag_std_s: None,
                    crs: None,
                    local_origin_deg: None,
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
            Ok(pb::CalibrationModel::Align) => Model::Align,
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
            source: p.source.map(|s| SourceFit {
                source_position_m: v0(&s.position_m),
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
            background_held_nt: v(&p.background_held_nt),
            gains_frame: match pb::GainsFrame::try_from(p.gains_frame) {
                Ok(pb::GainsFrame::Gradiometer) => Some(GainsFrame::Gradiometer),
                Ok(pb::GainsFrame::Sensor1) => Some(GainsFrame::Sensor1),
                _ => None,
            },
            alignment_deg: v(&p.alignment_deg),
            alignment_std_deg: v(&p.alignment_std_deg),
            fit: FitQuality {
                chi2: p.chi2,
                dof: p.dof,
                p_value: p.p_value,
            },
        }
    }
}

/// A protobuf gradiometer as the JSON type, shapes as they are (a client's view of an answer).
fn gradiometer_from_proto(g: &pb::Gradiometer) -> GradiometerSpec {
    let mut s = Reader::default();
    s.gradiometer(&Some(g.clone()), "/gradiometer")
}

/// Job requests as protobuf, for clients of the service (tests, load generators, examples).
pub mod request {
    use super::{pv, pvo};
    use crate::jobs::calibrate::CalibrateRequest;
    use crate::jobs::columns::SampleColumns;
    use crate::jobs::localize::LocalizeRequest;
    use crate::jobs::simulate::SimulateRequest;
    use crate::jobs::survey::{BackgroundSpec, DriftSpec, LagSpec, Method, NoiseModelSpec};
    use crate::jobs::targets::TargetsRequest;
    use crate::jobs::{DipoleSpec, GradiometerSpec, SampleSpec};
    use crate::wire::pb;
    use crate::wire::pb::localize_request::Input;
    use crate::wire::pb::localize_stream_request::Kind;
    use crate::wire::pb::sample_batch::Input as BatchInput;
    use crate::wire::pb::simulate_request::Survey;

    pub fn gradiometer(g: &GradiometerSpec) -> pb::Gradiometer {
        super::super::encode::gradiometer(g)
    }

    pub fn sample(s: &SampleSpec) -> pb::Sample {
        pb::Sample {
            position_m: Some(pv(&s.position_m)),
            heading_deg: s.heading_deg.unwrap_or(0.0),
            readings_nt: s.readings_nt.iter().map(pv).collect(),
            attitude_deg: pvo(&s.attitude_deg),
            line: crate::wire::line_text(&s.line),
            time_s: s.time_s,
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
                (None, None) => r.lines.map(|l| {
                    Survey::Lines(pb::Lines {
                        start_m: Some(pv(&l.start_m)),
                        end_m: Some(pv(&l.end_m)),
                        count: l.count,
                        spacing_m: l.spacing_m,
                        points: l.points,
                        heading_deg: l.heading_deg.unwrap_or(0.0),
                        attitude_deg: pvo(&l.attitude_deg),
                    })
                }),
            },
            noise: r.noise.map(|n| pb::Noise {
                sigma_nt: n.sigma_nt,
                seed: n.seed,
                sigma_common_nt: n.sigma_common_nt,
                attitude_sigma_deg: n.attitude_sigma_deg,
                position_sigma_m: pvo(&n.position_sigma_m),
                position_correlation_s: n.position_correlation_s,
                heading_bias_deg: n.heading_bias_deg,
                lag_s: n.lag_s,
            }),
            background_nt: pvo(&r.background_nt),
            skip_estimates: r.skip_estimates,
            background_drift_nt_per_s: pvo(&r.background_drift_nt_per_s),
            speed_m_s: r.speed_m_s,
            method: pb::Method::from(r.method) as i32,
            background: r.background.as_ref().map(background),
            window: r.window.map(|w| pb::Window {
                samples: w.samples,
                length_m: w.length_m,
            }),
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
            min_p_value: r.min_p_value,
            background: r.background.as_ref().map(background),
            noise: r.noise.as_ref().map(noise),
            window: r.window.map(|w| pb::Window {
                samples: w.samples,
                length_m: w.length_m,
            }),
            lag: r.lag.as_ref().map(lag),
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
        background: &BackgroundSpec,
        sigma_nt: Option<f64>,
    ) -> pb::LocalizeStreamRequest {
        pb::LocalizeStreamRequest {
            kind: Some(Kind::Config(pb::StreamConfig {
                gradiometer: Some(gradiometer(g)),
                method: pb::Method::from(method) as i32,
                background_nt: None,
                sigma_nt,
                max_relative_error: None,
                background: Some(self::background(background)),
                noise: None,
                min_p_value: None,
            })),
        }
    }

    /// The contract's lag as its message.
    pub fn lag(l: &LagSpec) -> pb::Lag {
        match l {
            LagSpec::None => pb::Lag {
                mode: pb::LagMode::None as i32,
                lag_s: None,
            },
            LagSpec::Known { lag_s } => pb::Lag {
                mode: pb::LagMode::Known as i32,
                lag_s: Some(*lag_s),
            },
            LagSpec::Estimate => pb::Lag {
                mode: pb::LagMode::Estimate as i32,
                lag_s: None,
            },
        }
    }

    /// The contract's background as its message.
    pub fn background(b: &BackgroundSpec) -> pb::Background {
        let drift = |d: &Option<DriftSpec>| match d {
            None => pb::Drift::Unspecified,
            Some(DriftSpec::Constant) => pb::Drift::Constant,
            Some(DriftSpec::Linear) => pb::Drift::Linear,
        } as i32;
        match b {
            BackgroundSpec::None => pb::Background {
                mode: pb::BackgroundMode::None as i32,
                ..Default::default()
            },
            BackgroundSpec::Known { field_nt, sigma_nt } => pb::Background {
                mode: pb::BackgroundMode::Known as i32,
                field_nt: Some(pv(field_nt)),
                sigma_nt: *sigma_nt,
                drift: 0,
            },
            BackgroundSpec::Estimate { drift: d } => pb::Background {
                mode: pb::BackgroundMode::Estimate as i32,
                drift: drift(d),
                ..Default::default()
            },
        }
    }

    /// The contract's noise model as its message.
    pub fn noise(n: &NoiseModelSpec) -> pb::NoiseModel {
        pb::NoiseModel {
            sigma_nt: n.sigma_nt,
            sigma_common_nt: n.sigma_common_nt,
            attitude_sigma_deg: n.attitude_sigma_deg,
            position_sigma_m: pvo(&n.position_sigma_m),
            position_correlation_s: n.position_correlation_s,
            heading_bias_sigma_deg: n.heading_bias_sigma_deg,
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

    pub fn targets(r: &TargetsRequest) -> pb::TargetsRequest {
        use crate::wire::pb::targets_request::Input as TargetsInput;
        pb::TargetsRequest {
            gradiometer: Some(gradiometer(&r.gradiometer)),
            input: match &r.sample_columns {
                Some(c) => Some(TargetsInput::SampleColumns(c.clone())),
                None => Some(TargetsInput::Samples(pb::SampleList {
                    samples: r.samples.iter().map(sample).collect(),
                })),
            },
            background: r.background.as_ref().map(background),
            noise: r.noise.as_ref().map(noise),
            sigma_nt: r.sigma_nt,
            detect_snr: r.detect_snr,
            false_alarms: r.false_alarms,
            max_targets: r.max_targets,
            min_p_value: r.min_p_value,
            lag: r.lag.as_ref().map(lag),
            sensor_height_m: r.sensor_height_m,
            crs: r.crs.clone(),
        }
    }

    /// A targets stream's first message: the request's terms.
    pub fn targets_config(r: &TargetsRequest) -> pb::TargetsStreamRequest {
        use crate::wire::pb::targets_stream_request::Kind as TargetsKind;
        pb::TargetsStreamRequest {
            kind: Some(TargetsKind::Config(pb::TargetsStreamConfig {
                gradiometer: Some(gradiometer(&r.gradiometer)),
                background: r.background.as_ref().map(background),
                noise: r.noise.as_ref().map(noise),
                sigma_nt: r.sigma_nt,
                detect_snr: r.detect_snr,
                max_targets: r.max_targets,
                min_p_value: r.min_p_value,
                lag: r.lag.as_ref().map(lag),
                sensor_height_m: r.sensor_height_m,
                crs: r.crs.clone(),
            })),
        }
    }

    /// A targets stream's batch of samples as messages.
    pub fn targets_batch(samples: &[SampleSpec]) -> pb::TargetsStreamRequest {
        use crate::wire::pb::targets_stream_request::Kind as TargetsKind;
        pb::TargetsStreamRequest {
            kind: Some(TargetsKind::Batch(pb::SampleBatch {
                input: Some(BatchInput::Samples(pb::SampleList {
                    samples: samples.iter().map(sample).collect(),
                })),
            })),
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
            noise: r.noise.as_ref().map(noise),
        }
    }
}
