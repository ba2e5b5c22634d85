//! Job answers into protobuf answers. A value a JSON answer leaves out is the proto3 default
//! (0, empty) unless the field is `optional`; a number that is not finite is NaN.

use super::{ToProto, pv, pvo};
use crate::jobs::calibrate::CalibrateResponse;
use crate::jobs::localize::LocalizeResponse;
use crate::jobs::simulate::SimulateResponse;
use crate::jobs::spec::M3;
use crate::jobs::survey::NoiseEstimate;
use crate::jobs::targets::{Target, TargetsResponse, TargetsSummary};
use crate::jobs::{Estimate, GradiometerSpec, V3};
use crate::wire::pb;
use prost::Message;

/// A gradiometer as its message (a calibrate answer's fitted instrument).
pub(crate) fn gradiometer(g: &GradiometerSpec) -> pb::Gradiometer {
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
        gains_frame: pb::GainsFrame::from(g.gains_frame) as i32,
    }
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
                chi2: d.fit.chi2,
                dof: d.fit.dof,
                p_value: d.fit.p_value,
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
            window: self.window.as_ref().map(|w| pb::WindowFit {
                samples: w.samples,
                first: w.first,
                background_nt: Some(pv(&w.background_nt)),
                background_std_nt: pvo(&w.background_std_nt),
                drift_nt_per_s: pvo(&w.drift_nt_per_s),
                drift_std_nt_per_s: pvo(&w.drift_std_nt_per_s),
            }),
        }
    }
}

/// A target as its message (`revised`: a stream sent it before).
pub(crate) fn target(t: &Target, revised: bool) -> pb::Target {
    let d = &t.diagnostics;
    let o = &t.object;
    pb::Target {
        id: t.id,
        status: pb::TargetStatus::from(t.status) as i32,
        source_position_m: Some(pv(&t.source.source_position_m)),
        moment_am2: Some(pv(&t.source.moment_am2)),
        position_std_m: pvo(&t.source.position_std_m),
        moment_std_am2: pvo(&t.source.moment_std_am2),
        position_covariance_m2: t
            .source
            .position_covariance_m2
            .iter()
            .flatten()
            .map(pv)
            .collect(),
        depth_below_sensors_m: t.depth_below_sensors_m,
        depth_below_ground_m: o.depth_below_ground_m,
        depth_below_ground_std_m: o.depth_below_ground_std_m,
        moment_magnitude_am2: o.moment_magnitude_am2,
        moment_magnitude_std_am2: o.moment_magnitude_std_am2,
        moment_inclination_deg: o.moment_inclination_deg,
        moment_inclination_std_deg: o.moment_inclination_std_deg,
        moment_declination_deg: o.moment_declination_deg,
        moment_declination_std_deg: o.moment_declination_std_deg,
        remanence_angle_deg: o.remanence_angle_deg,
        remanence_angle_std_deg: o.remanence_angle_std_deg,
        sphere_radius_m: o.sphere_radius_m,
        sphere_radius_std_m: o.sphere_radius_std_m,
        ambient_field_nt: Some(pv(&o.ambient_field_nt)),
        place: t.place.map(|p| pb::TargetPlace {
            easting_m: p.easting_m,
            northing_m: p.northing_m,
            easting_std_m: p.easting_std_m,
            northing_std_m: p.northing_std_m,
            lat_deg: p.lat_deg,
            lon_deg: p.lon_deg,
        }),
        snr: t.snr,
        model_snr: t.model_snr,
        diagnostics: Some(pb::TargetDiagnostics {
            chi2: d.fit.chi2.unwrap_or(f64::NAN),
            dof: d.fit.dof.map_or(0, u64::from),
            p_value: d.fit.p_value,
            samples: d.samples,
            lines: d.lines,
            iterations: u64::from(d.iterations),
            converged: d.converged,
        }),
        message: t.message.clone(),
        revised,
        group: t.group,
        own: Some(pb::OwnFit {
            chi2: t.own.fit.chi2,
            dof: t.own.fit.dof,
            p_value: t.own.fit.p_value,
            samples: t.own.samples,
        }),
    }
}

/// A target list's summary as its message.
pub(crate) fn targets_summary(s: &TargetsSummary) -> pb::TargetsSummary {
    pb::TargetsSummary {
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
        local_origin_lat_deg: s.local_origin_deg.map(|o| o[0]),
        local_origin_lon_deg: s.local_origin_deg.map(|o| o[1]),
    }
}

impl ToProto for TargetsResponse {
    type Proto = pb::TargetsResponse;
    fn to_proto(&self) -> pb::TargetsResponse {
        pb::TargetsResponse {
            targets: self.targets.iter().map(|t| target(t, false)).collect(),
            summary: Some(targets_summary(&self.summary)),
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
                    true_attitude_deg: pvo(&s.true_attitude_deg),
                    true_position_m: pvo(&s.true_position_m),
                    line: super::line_text(&s.line),
                    time_s: s.time_s,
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
                source_position_m: Some(pv(&j.source.source_position_m)),
                moment_am2: Some(pv(&j.source.moment_am2)),
                position_std_m: pvo(&j.source.position_std_m),
                moment_std_am2: pvo(&j.source.moment_std_am2),
                background_nt: Some(pv(&j.background_nt)),
                background_std_nt: pvo(&j.background_std_nt),
                residual_rms_nt: j.residual_rms_nt,
                iterations: j.iterations,
                converged: j.converged,
                position_covariance_m2: (j.source.position_covariance_m2.iter().flatten())
                    .map(pv)
                    .collect(),
                sigma_nt: j.sigma_nt,
                sigma_dof: j.sigma_dof,
                status: pb::EstimateStatus::from(j.status) as i32,
                chi2: j.fit.chi2,
                dof: j.fit.dof,
                p_value: j.fit.p_value,
                message: j.message.clone(),
            }),
            noise_estimate: self.noise_estimate.as_ref().map(noise_estimate),
            warnings: self.warnings.clone(),
        }
    }

    fn into_proto(mut self) -> pb::LocalizeResponse {
        let columns = self.estimate_columns.take();
        pb::LocalizeResponse {
            estimate_columns: columns,
            ..self.to_proto()
        }
    }

    /// Fields 1 and 2 encoded, then the columns (field 3) as they are, then fields 4 and 5:
    /// prost's field order, so the bytes are `encode_to_vec`'s (tests in `http::body`).
    /// Estimates sent as messages are encoded one by one as they are made, never collected into
    /// a second Vec.
    fn proto_chunks(mut self) -> Vec<bytes::Bytes> {
        let warnings = std::mem::take(&mut self.warnings);
        let noise = self.noise_estimate.take();
        let pooled = (noise.is_some() || !warnings.is_empty()).then(|| {
            let mut buf = Vec::with_capacity(32);
            if let Some(n) = &noise {
                prost::encoding::message::encode(4, &noise_estimate(n), &mut buf);
            }
            prost::encoding::string::encode_repeated(5, &warnings, &mut buf);
            bytes::Bytes::from(buf)
        });
        let Some(columns) = self.estimate_columns.take() else {
            let mut buf = Vec::with_capacity(self.estimates.len() * 160 + 256);
            for e in &self.estimates {
                prost::encoding::message::encode(1, &e.to_proto(), &mut buf);
            }
            let joint = LocalizeResponse {
                estimates: Vec::new(),
                estimate_columns: None,
                joint: self.joint.take(),
                noise_estimate: None,
                warnings: Vec::new(),
            };
            if let Some(j) = joint.to_proto().joint {
                prost::encoding::message::encode(2, &j, &mut buf);
            }
            return std::iter::once(bytes::Bytes::from(buf))
                .chain(pooled)
                .collect();
        };
        let mut out = vec![bytes::Bytes::from(self.to_proto().encode_to_vec())];
        columns.into_field_chunks(3, &mut out);
        out.extend(pooled);
        out
    }
}

/// A pooled σ as its message.
pub(crate) fn noise_estimate(n: &NoiseEstimate) -> pb::NoiseEstimate {
    pb::NoiseEstimate {
        sigma_nt: n.sigma_nt,
        dof: n.dof,
        estimates: n.estimates,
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
                position_m: Some(pv(&s.source_position_m)),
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
            gradiometer: self.gradiometer.as_ref().map(gradiometer),
            convention: self.convention.clone(),
            background_held_nt: pvo(&self.background_held_nt),
            gains_frame: pb::GainsFrame::from(self.gains_frame) as i32,
            alignment_deg: pvo(&self.alignment_deg),
            alignment_std_deg: pvo(&self.alignment_std_deg),
            chi2: self.fit.chi2,
            dof: self.fit.dof,
            p_value: self.fit.p_value,
        }
    }
}
