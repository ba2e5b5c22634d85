//! Happy paths over REST, JSON and protobuf, with the numbers checked.
use crate::helpers::*;
use magtensor::jobs::calibrate::{CalibrateRequest, CalibrateResponse, Model};
use magtensor::jobs::columns::SampleColumns;
use magtensor::jobs::localize::LocalizeResponse;
use magtensor::jobs::simulate::SimulateResponse;
use magtensor::jobs::survey::Method;
use magtensor::jobs::{SampleSpec, Status};
use magtensor::wire::client::request;
use magtensor::wire::pb;
use prost::Message;

#[tokio::test]
async fn simulate_shows_the_effect_of_delta_h() {
    let app = spawn_app().await;
    let resp = app.post_json("/v1/simulate", &paper_line(0.005, 100)).await;
    assert_eq!(resp.status(), 200);
    assert_eq!(resp.headers()["content-type"], "application/json");
    let sim: SimulateResponse = resp.json().await.unwrap();
    assert_eq!(sim.samples.len(), 100);
    let s = sim.summary.unwrap();
    // Fig 4b noise-free: about 1.5 m at the ends of the line.
    assert!((1.3..1.7).contains(&s.max_location_error_m), "{s:?}");
    let first = sim.samples[0].estimate.as_ref().unwrap();
    assert_eq!(first.status, Status::Ok);
    assert!(first.location_error_m.unwrap() > 1.0);
    // Readings in nT: about 236 nT at the line's start (checked against the core directly).
    assert!(
        (sim.samples[0].field_nt[0] - 236.08).abs() < 0.01,
        "{:?}",
        sim.samples[0].field_nt
    );
}

#[tokio::test]
async fn simulate_noise_is_seeded_and_background_is_added() {
    let app = spawn_app().await;
    let mut req = paper_line(0.0, 10);
    req.noise = Some(magtensor::jobs::simulate::NoiseSpec {
        sigma_nt: 0.0001,
        seed: 9,
        ..Default::default()
    });
    req.background_nt = Some([20000.0, 0.0, 45000.0]);
    let a: SimulateResponse = app
        .post_json("/v1/simulate", &req)
        .await
        .json()
        .await
        .unwrap();
    let b: SimulateResponse = app
        .post_json("/v1/simulate", &req)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(a, b);
    assert!((a.samples[0].field_nt[2] - 45000.0).abs() < 200.0);
    // The estimate subtracts the known background: still about the finite-difference error.
    assert!(a.summary.unwrap().max_location_error_m < 0.3);
}

#[tokio::test]
async fn localize_corrects_offsets_first_order_and_exactly() {
    let app = spawn_app().await;
    let sim: SimulateResponse = app
        .post_json("/v1/simulate", &paper_line(0.005, 100))
        .await
        .json()
        .await
        .unwrap();
    let samples = samples_of(&sim);
    let euler: LocalizeResponse = app
        .post_json(
            "/v1/localize",
            &localize_request(
                samples.clone(),
                delta_h_gradiometer(0.005),
                Method::Euler,
                false,
            ),
        )
        .await
        .json()
        .await
        .unwrap();
    let max = euler
        .estimates
        .iter()
        .map(|e| norm(&e.source_position_m.unwrap(), &[0.0; 3]))
        .fold(0.0, f64::max);
    assert!(max < 0.25, "first-order corrected max {max}");
    let nonlinear: LocalizeResponse = app
        .post_json(
            "/v1/localize",
            &localize_request(
                samples.clone(),
                delta_h_gradiometer(0.005),
                Method::Nonlinear,
                true,
            ),
        )
        .await
        .json()
        .await
        .unwrap();
    for e in &nonlinear.estimates {
        assert_eq!(e.status, Status::Ok);
        assert!(norm(&e.source_position_m.unwrap(), &[0.0; 3]) < 1e-6);
        assert_eq!(e.diagnostics.converged, Some(true));
    }
    let joint = nonlinear.joint.unwrap();
    assert!(joint.converged);
    assert!(norm(&joint.source.source_position_m, &[0.0; 3]) < 1e-6);
    assert!(norm(&joint.source.moment_am2, &[4.5e7, 1e5, 1e6]) < 1.0);
}

#[tokio::test]
async fn localize_estimates_the_background_in_the_joint_fit() {
    let app = spawn_app().await;
    let mut sim_req = paper_line(0.0, 100);
    sim_req.background_nt = Some([20000.0, -3000.0, 45000.0]);
    sim_req.noise = Some(magtensor::jobs::simulate::NoiseSpec {
        sigma_nt: 0.001,
        seed: 4,
        ..Default::default()
    });
    let sim: SimulateResponse = app
        .post_json("/v1/simulate", &sim_req)
        .await
        .json()
        .await
        .unwrap();
    let mut req = localize_request(samples_of(&sim), nominal_gradiometer(), Method::Euler, true);
    req.estimate_background = true;
    let out: LocalizeResponse = app
        .post_json("/v1/localize", &req)
        .await
        .json()
        .await
        .unwrap();
    let j = out.joint.unwrap();
    assert!(
        norm(&j.background_nt, &[20000.0, -3000.0, 45000.0]) < 1e-3,
        "{:?}",
        j.background_nt
    );
    assert!(norm(&j.source.source_position_m, &[0.0; 3]) < 0.01);
    assert!(j.background_std_nt.is_some());
}

#[tokio::test]
async fn a_singular_sample_gets_its_own_status() {
    let app = spawn_app().await;
    let sim: SimulateResponse = app
        .post_json("/v1/simulate", &paper_line(0.0, 3))
        .await
        .json()
        .await
        .unwrap();
    let mut samples = samples_of(&sim);
    samples.insert(
        1,
        SampleSpec {
            position_m: [0.0, 0.0, 100.0],
            heading_deg: Some(0.0),
            attitude_deg: None,
            readings_nt: [[0.0; 3]; 4],
            line: None,
            time_s: None,
        },
    );
    let out: LocalizeResponse = app
        .post_json(
            "/v1/localize",
            &localize_request(samples, nominal_gradiometer(), Method::Nonlinear, false),
        )
        .await
        .json()
        .await
        .unwrap();
    let statuses: Vec<Status> = out.estimates.iter().map(|e| e.status).collect();
    assert_eq!(
        statuses,
        vec![Status::Ok, Status::Singular, Status::Ok, Status::Ok]
    );
    assert!(out.estimates[1].source_position_m.is_none());
}

#[tokio::test]
async fn calibrate_recovers_delta_h_exact_linearized_and_blind() {
    let app = spawn_app().await;
    let exact: CalibrateResponse = app
        .post_json(
            "/v1/calibrate",
            &rotation_request(0.005, Some(paper_source()), Model::Exact),
        )
        .await
        .json()
        .await
        .unwrap();
    assert!(
        (exact.delta_h_m.unwrap() - 0.005).abs() < 1e-9,
        "{}",
        exact.delta_h_m.unwrap()
    );
    assert!(exact.converged);
    let lin: CalibrateResponse = app
        .post_json(
            "/v1/calibrate",
            &rotation_request(0.005, Some(paper_source()), Model::Linearized),
        )
        .await
        .json()
        .await
        .unwrap();
    assert!(
        (4e-5..6e-5).contains(&(0.005 - lin.delta_h_m.unwrap())),
        "{}",
        lin.delta_h_m.unwrap()
    );
    assert_eq!(lin.model, Model::Linearized);
    let blind: CalibrateResponse = app
        .post_json(
            "/v1/calibrate",
            &rotation_request(0.005, None, Model::Exact),
        )
        .await
        .json()
        .await
        .unwrap();
    assert!((blind.delta_h_m.unwrap() - 0.005).abs() < 1e-9);
    assert!(norm(&blind.source.as_ref().unwrap().source_position_m, &[0.0; 3]) < 1e-6);
    assert!(blind.source.unwrap().position_std_m.is_some());
}

#[tokio::test]
async fn the_three_transports_give_identical_numbers() {
    let app = spawn_app().await;
    let mut sim_req = paper_line(0.003, 20);
    sim_req.noise = Some(magtensor::jobs::simulate::NoiseSpec {
        sigma_nt: 0.001,
        seed: 1,
        ..Default::default()
    });
    let sim_json: SimulateResponse = app
        .post_json("/v1/simulate", &sim_req)
        .await
        .json()
        .await
        .unwrap();
    let sim_pb: SimulateResponse = app
        .post_protobuf::<_, pb::SimulateResponse>("/v1/simulate", &request::simulate(&sim_req))
        .await
        .into();
    let mut grpc = app.grpc().await;
    let sim_grpc: SimulateResponse = grpc
        .simulate(request::simulate(&sim_req))
        .await
        .unwrap()
        .into_inner()
        .into();
    assert_eq!(sim_json, sim_pb);
    assert_eq!(sim_json, sim_grpc);

    let loc_req = localize_request(
        samples_of(&sim_json),
        delta_h_gradiometer(0.003),
        Method::Nonlinear,
        true,
    );
    let loc_json: LocalizeResponse = app
        .post_json("/v1/localize", &loc_req)
        .await
        .json()
        .await
        .unwrap();
    let loc_pb: LocalizeResponse = app
        .post_protobuf::<_, pb::LocalizeResponse>("/v1/localize", &request::localize(&loc_req))
        .await
        .into();
    let loc_grpc: LocalizeResponse = grpc
        .localize(request::localize(&loc_req))
        .await
        .unwrap()
        .into_inner()
        .into();
    assert_eq!(loc_json, loc_pb);
    assert_eq!(loc_json, loc_grpc);
    assert!(loc_json.joint.is_some());

    let cal_req = rotation_request(0.004, None, Model::Exact);
    let cal_json: CalibrateResponse = app
        .post_json("/v1/calibrate", &cal_req)
        .await
        .json()
        .await
        .unwrap();
    let cal_pb: CalibrateResponse = app
        .post_protobuf::<_, pb::CalibrateResponse>("/v1/calibrate", &request::calibrate(&cal_req))
        .await
        .into();
    let cal_grpc: CalibrateResponse = grpc
        .calibrate(request::calibrate(&cal_req))
        .await
        .unwrap()
        .into_inner()
        .into();
    assert_eq!(cal_json, cal_pb);
    assert_eq!(cal_json, cal_grpc);
    assert!((cal_json.delta_h_m.unwrap() - 0.004).abs() < 1e-9);
}

#[tokio::test]
async fn sample_columns_give_the_row_numbers_over_every_transport() {
    let app = spawn_app().await;
    let sim: SimulateResponse = app
        .post_json("/v1/simulate", &paper_line(0.003, 12))
        .await
        .json()
        .await
        .unwrap();
    let mut samples = samples_of(&sim);
    // A singular sample among them: its columns hold NaN (null in JSON) and a message.
    samples.insert(
        5,
        SampleSpec {
            position_m: [0.0, 0.0, 100.0],
            heading_deg: Some(0.0),
            attitude_deg: None,
            readings_nt: [[0.0; 3]; 4],
            line: None,
            time_s: None,
        },
    );
    for method in [Method::Euler, Method::Nonlinear] {
        let rows_req = localize_request(samples.clone(), delta_h_gradiometer(0.003), method, true);
        let rows: LocalizeResponse = app
            .post_json("/v1/localize", &rows_req)
            .await
            .json()
            .await
            .unwrap();
        let mut cols_req = rows_req.clone();
        cols_req.samples = vec![];
        cols_req.sample_columns = Some(SampleColumns::from_samples(&samples));
        let json: LocalizeResponse = app
            .post_json("/v1/localize", &cols_req)
            .await
            .json()
            .await
            .unwrap();
        let protobuf: LocalizeResponse = app
            .post_protobuf::<_, pb::LocalizeResponse>("/v1/localize", &request::localize(&cols_req))
            .await
            .into();
        let grpc: LocalizeResponse = app
            .grpc()
            .await
            .localize(request::localize(&cols_req))
            .await
            .unwrap()
            .into_inner()
            .into();
        for out in [&json, &protobuf, &grpc] {
            assert!(out.estimates.is_empty());
            let cols = out
                .estimate_columns
                .as_ref()
                .expect("columns answer columns");
            assert_columns_match_rows(cols, &rows.estimates);
            assert_eq!(out.joint, rows.joint);
            assert_eq!(cols.status[5], Status::Singular);
            assert_eq!(cols.position_std_m.is_empty(), method == Method::Euler);
        }
    }
}

/// A body over 1 MiB takes the parallel JSON parse: the numbers are protobuf's, exactly.
#[tokio::test]
async fn a_large_json_body_gives_the_protobuf_numbers() {
    let app = spawn_app().await;
    let sim: SimulateResponse = app
        .post_json("/v1/simulate", &paper_line(0.003, 6000))
        .await
        .json()
        .await
        .unwrap();
    let req = localize_request(
        samples_of(&sim),
        delta_h_gradiometer(0.003),
        Method::Euler,
        false,
    );
    assert!(serde_json::to_vec(&req).unwrap().len() > 1 << 20);
    let json: LocalizeResponse = app
        .post_json("/v1/localize", &req)
        .await
        .json()
        .await
        .unwrap();
    let protobuf: LocalizeResponse = app
        .post_protobuf::<_, pb::LocalizeResponse>("/v1/localize", &request::localize(&req))
        .await
        .into();
    assert_eq!(json.estimates.len(), 6000);
    assert_eq!(json, protobuf);
}

#[tokio::test]
async fn protobuf_in_json_out_works_too() {
    let app = spawn_app().await;
    let req = rotation_request(0.002, Some(paper_source()), Model::Exact);
    let resp = app
        .post_raw(
            "/v1/calibrate",
            "application/x-protobuf",
            request::calibrate(&req).encode_to_vec(),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let out: CalibrateResponse = resp.json().await.unwrap();
    assert!((out.delta_h_m.unwrap() - 0.002).abs() < 1e-9);
}

#[tokio::test]
async fn the_readme_examples_work() {
    let app = spawn_app().await;
    let read = |name: &str| {
        std::fs::read(format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
    };
    let r = app
        .post_raw("/v1/simulate", "application/json", read("simulate.json"))
        .await;
    assert_eq!(r.status(), 200);
    let sim: SimulateResponse = r.json().await.unwrap();
    assert!(sim.summary.unwrap().max_location_error_m > 1.3);
    let r = app
        .post_raw("/v1/localize", "application/json", read("localize.json"))
        .await;
    let loc: LocalizeResponse = r.json().await.unwrap();
    // Readings rounded to 1 pT: the nonlinear fit lands within a millimetre.
    assert!(norm(&loc.estimates[0].source_position_m.unwrap(), &[0.0; 3]) < 1e-3);
    let r = app
        .post_raw("/v1/calibrate", "application/json", read("calibrate.json"))
        .await;
    let cal: CalibrateResponse = r.json().await.unwrap();
    assert!(
        (cal.delta_h_m.unwrap() - 0.005).abs() < 1e-8,
        "{}",
        cal.delta_h_m.unwrap()
    );
    // The array example: readings rounded to 1 pT of gains 0.005·sin(3i + j + 4k) off the
    // identity and biases (40, −60, 15k) nT.
    let r = app
        .post_raw(
            "/v1/calibrate",
            "application/json",
            read("calibrate-array.json"),
        )
        .await;
    assert_eq!(r.status(), 200);
    let cal: CalibrateResponse = r.json().await.unwrap();
    let gains = cal.sensor_gains.unwrap();
    for k in 0..4 {
        for i in 0..3 {
            for j in 0..3 {
                let want = f64::from(u8::from(i == j)) + 0.005 * ((3 * i + j + 4 * k) as f64).sin();
                assert!((gains[k][i][j] - want).abs() < 1e-6);
            }
            let b = cal.sensor_biases_nt.unwrap()[k][i];
            assert!((b - [40.0, -60.0, 15.0 * k as f64][i]).abs() < 0.01, "{b}");
        }
    }
}

/// The blind fit models the raw readings with the background held, not fitted: the answer says
/// at what value. Held at the true background, Δh and the source come back; held at 0 while
/// the readings carry one, the source does not. A known-source fit (row 1, a difference) has no
/// background to hold.
#[tokio::test]
async fn a_blind_calibration_says_the_background_it_held() {
    let app = spawn_app().await;
    let b0 = [20_000.0, 1_500.0, -44_000.0];
    let mut req = rotation_request(0.005, None, Model::Exact);
    for r in &mut req.rotations {
        // A level heading θ: the sensors read Rz(θ)ᵀ B0.
        let (s, c) = r.heading_deg.unwrap().to_radians().sin_cos();
        let local = [c * b0[0] + s * b0[1], -s * b0[0] + c * b0[1], b0[2]];
        for reading in &mut r.readings_nt {
            for (x, b) in reading.iter_mut().zip(local) {
                *x += b;
            }
        }
    }
    let told = CalibrateRequest {
        background_nt: Some(b0),
        ..req.clone()
    };
    let out = calibrate(&app, &told).await;
    assert_eq!(out.background_held_nt, Some(b0));
    assert!((out.delta_h_m.unwrap() - 0.005).abs() < 1e-8, "{out:?}");
    let untold = calibrate(&app, &req).await;
    assert!(norm(&out.source.as_ref().unwrap().source_position_m, &[0.0; 3]) < 1e-6);
    assert_eq!(untold.background_held_nt, Some([0.0; 3]));
    // Held at 0, the background is taken for part of the source: it lands far from the truth,
    // and the fit does not explain the readings.
    let off = norm(
        &untold.source.as_ref().unwrap().source_position_m,
        &[0.0; 3],
    );
    assert!(
        off > 10.0,
        "a background held at 0 left the source in place: {untold:?}"
    );
    assert!(untold.residual_rms_nt_per_m.unwrap() > 1e3 * out.residual_rms_nt_per_m.unwrap());
    let known = calibrate(
        &app,
        &rotation_request(0.005, Some(paper_source()), Model::Exact),
    )
    .await;
    assert_eq!(known.background_held_nt, None);
}
