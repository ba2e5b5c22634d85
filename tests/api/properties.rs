//! Property tests over random gradiometers, sources, headings and offsets, away from the
//! singular configurations: simulate → localize recovers the source, simulate → calibrate
//! recovers Δh (both through the job functions every transport calls), and the three
//! transports agree (through the real server).
use crate::helpers::*;
use magtensor::jobs::calibrate::{CalibrateRequest, Model, RotationSpec, calibrate};
use magtensor::jobs::localize::{LocalizeResponse, localize};
use magtensor::jobs::simulate::{SimulateRequest, StationSpec, simulate};
use magtensor::jobs::survey::Method;
use magtensor::jobs::{DipoleSpec, GradiometerSpec, JobContext, Limits, Status};
use magtensor::wire::client::request;
use magtensor::wire::pb;
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct Scene {
    h: f64,
    offsets: [[f64; 3]; 4],
    source: DipoleSpec,
    station: [f64; 3],
    heading: f64,
}

fn scene() -> impl Strategy<Value = Scene> {
    (
        0.2..1.0f64,
        prop::array::uniform4(prop::array::uniform3(-1.0..1.0f64)),
        prop::array::uniform3(-50.0..50.0f64),
        prop::array::uniform3(-1.0..1.0f64),
        1e5..5e7f64,
        (20.0..200.0f64, 0.0..std::f64::consts::TAU, 0.2..1.0f64),
        0.0..360.0f64,
    )
        .prop_map(|(h, unit_offsets, pos, dir, m, (range, az, up), heading)| {
            let norm = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2])
                .sqrt()
                .max(1e-3);
            let moment = [m * dir[0] / norm, m * dir[1] / norm, m * dir[2] / norm];
            let horiz = range * (1.0 - up * up).sqrt();
            let station = [
                pos[0] + horiz * az.cos(),
                pos[1] + horiz * az.sin(),
                pos[2] + range * up,
            ];
            // Offsets of up to 1 % of h per axis.
            let offsets = unit_offsets.map(|o| o.map(|x| x * 0.01 * h));
            Scene {
                h,
                offsets,
                source: DipoleSpec {
                    position_m: pos,
                    moment_am2: moment,
                },
                station,
                heading,
            }
        })
}

fn ctx() -> JobContext {
    JobContext::new(Limits::default())
}

fn simulate_at(s: &Scene, stations: Vec<StationSpec>) -> SimulateRequest {
    SimulateRequest {
        gradiometer: GradiometerSpec {
            half_baseline_m: s.h,
            sensor_offsets_m: Some(s.offsets),
            sensor_gains: None,
            sensor_biases_nt: None,
            gains_frame: None,
        },
        source: Some(s.source),
        sources: None,
        line: None,
        lines: None,
        background_drift_nt_per_s: None,
        speed_m_s: None,
        method: Default::default(),
        background: None,
        window: None,
        stations: Some(stations),
        noise: None,
        background_nt: None,
        skip_estimates: false,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn simulate_then_localize_recovers_the_source(s in scene()) {
        let sim = simulate(simulate_at(&s, vec![StationSpec { position_m: s.station, heading_deg: Some(s.heading), attitude_deg: None }]), &ctx()).unwrap();
        let euler = sim.samples[0].estimate.as_ref().unwrap();
        prop_assume!(euler.status == Status::Ok && euler.diagnostics.tensor_condition_number.unwrap() < 1e4);
        let req = localize_request(samples_of(&sim), GradiometerSpec { sensor_offsets_m: Some(s.offsets), ..GradiometerSpec::nominal(s.h) }, Method::Nonlinear, false);
        let out = localize(req, &ctx()).unwrap();
        let e = &out.estimates[0];
        prop_assert_eq!(e.status, Status::Ok);
        let range = norm(&s.station, &s.source.position_m);
        let err = norm(&e.source_position_m.unwrap(), &s.source.position_m);
        prop_assert!(err < 1e-6 * range, "error {} at range {}", err, range);
    }

    #[test]
    fn simulate_then_calibrate_recovers_delta_h(s in scene(), dh in -0.01..0.01f64) {
        let mut offsets = [[0.0; 3]; 4];
        offsets[0][0] = dh * s.h;
        let stations = (0..8).map(|k| StationSpec { position_m: s.station, heading_deg: Some(s.heading + 45.0 * k as f64), attitude_deg: None }).collect();
        let mut sim_req = simulate_at(&s, stations);
        sim_req.gradiometer.sensor_offsets_m = Some(offsets);
        sim_req.skip_estimates = true;
        let sim = simulate(sim_req, &ctx()).unwrap();
        let rotations = sim.samples.iter().map(|x| RotationSpec { heading_deg: x.heading_deg, attitude_deg: x.attitude_deg, readings_nt: x.readings_nt }).collect();
        let req = CalibrateRequest {
            gradiometer: GradiometerSpec::nominal(s.h),
            position_m: Some(s.station),
            rotations,
            source: Some(s.source),
            model: Model::Exact,
            background_nt: None,
            field_nt: None,
            field_magnitude_nt: None,
            noise: None,
        };
        let out = calibrate(req, &ctx()).unwrap();
        prop_assert!((out.delta_h_m.unwrap() - dh * s.h).abs() < 1e-9, "Δh {:?} vs {}", out.delta_h_m, dh * s.h);
        prop_assert!(out.converged);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn the_three_transports_agree(s in scene(), method in prop_oneof![Just(Method::Euler), Just(Method::Nonlinear)]) {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(async {
            let app = spawn_app().await;
            let stations = (0..5).map(|k| StationSpec { position_m: [s.station[0] + 3.0 * k as f64, s.station[1], s.station[2]], heading_deg: Some(s.heading), attitude_deg: None }).collect();
            let sim = simulate(simulate_at(&s, stations), &ctx()).unwrap();
            let req = localize_request(samples_of(&sim), GradiometerSpec { sensor_offsets_m: Some(s.offsets), ..GradiometerSpec::nominal(s.h) }, method, false);
            let json: LocalizeResponse = app.post_json("/v1/localize", &req).await.json().await.unwrap();
            let proto: LocalizeResponse = app
        .post_protobuf::<_, pb::LocalizeResponse>("/v1/localize", &request::localize(&req))
        .await
        .into();
            let grpc: LocalizeResponse = app.grpc().await.localize(request::localize(&req)).await.unwrap().into_inner().into();
            assert_eq!(&json, &proto);
            assert_eq!(&json, &grpc);
        });
    }
}
