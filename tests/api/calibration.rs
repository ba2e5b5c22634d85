//! Calibrating the real instrument through the service: the sensors' gains and biases in a
//! uniform field (known, or only its magnitude), then the offsets of all four sensors near a
//! source, each answer's `gradiometer` fed to the next job. Readings of the uniform field are
//! built here from quaternions (an independent route to the rotations); those near the source
//! come from `simulate`.
use crate::helpers::*;
use magtensor::jobs::calibrate::{CalibrateRequest, CalibrateResponse, Model, RotationSpec};
use magtensor::jobs::localize::LocalizeResponse;
use magtensor::jobs::simulate::{SimulateRequest, SimulateResponse, StationSpec};
use magtensor::jobs::survey::{BackgroundSpec, Method, NoiseModelSpec};
use magtensor::jobs::{GainsFrame, GradiometerSpec, Status};
use magtensor::wire::client::request;
use magtensor::wire::pb;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde_json::json;

type M3 = [[f64; 3]; 3];

/// The true response: gains 0.5 % off the identity, biases up to 60 nT.
fn true_gains() -> [M3; 4] {
    std::array::from_fn(|k| {
        std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                f64::from(u8::from(i == j)) + 0.005 * ((3 * i + j + 4 * k) as f64).sin()
            })
        })
    })
}

fn true_biases() -> [[f64; 3]; 4] {
    std::array::from_fn(|k| [40.0, -60.0, 15.0 * k as f64])
}

fn field_nt() -> [f64; 3] {
    [2.0e4, -3.0e3, 4.5e4]
}

fn m3(m: &M3) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| m[i][j])
}

/// Readings C_k q⁻¹ F + b_k + N(0, σ) at attitudes [roll, pitch, heading] (nT).
fn uniform_rotations(attitudes: &[[f64; 3]], sigma_nt: f64, seed: u64) -> Vec<RotationSpec> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma_nt.max(1e-300)).unwrap();
    let f = Vector3::from(field_nt());
    attitudes
        .iter()
        .map(|a| {
            let [roll, pitch, heading] = a.map(f64::to_radians);
            let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading)
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll);
            let v = q.inverse() * f;
            RotationSpec {
                heading_deg: None,
                attitude_deg: Some(*a),
                readings_nt: std::array::from_fn(|k| {
                    let r = m3(&true_gains()[k]) * v + Vector3::from(true_biases()[k]);
                    std::array::from_fn(|i| {
                        r[i] + if sigma_nt > 0.0 {
                            noise.sample(&mut rng)
                        } else {
                            0.0
                        }
                    })
                }),
            }
        })
        .collect()
}

/// `req` answers `out` over REST protobuf and over gRPC too.
async fn assert_the_same_over_protobuf_and_grpc(
    app: &TestApp,
    req: &CalibrateRequest,
    out: &CalibrateResponse,
) {
    let pb_out: CalibrateResponse = app
        .post_protobuf::<_, pb::CalibrateResponse>("/v1/calibrate", &request::calibrate(req))
        .await
        .into();
    assert_eq!(&pb_out, out);
    let grpc_out: CalibrateResponse = app
        .grpc()
        .await
        .calibrate(request::calibrate(req))
        .await
        .unwrap()
        .into_inner()
        .into();
    assert_eq!(&grpc_out, out);
}

fn tilted_attitudes(n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            [
                rng.random_range(-60.0..60.0),
                rng.random_range(-60.0..60.0),
                rng.random_range(-180.0..180.0),
            ]
        })
        .collect()
}

fn array_request(rotations: Vec<RotationSpec>) -> CalibrateRequest {
    CalibrateRequest {
        gradiometer: GradiometerSpec::nominal(0.5),
        position_m: None,
        rotations,
        source: None,
        model: Model::Array,
        background_nt: None,
        field_nt: Some(field_nt()),
        field_magnitude_nt: None,
        noise: None,
    }
}

/// Known field, 24 attitudes within ±60° of tilt, σ = 0.1 nT: gains within 5×10⁻⁵, biases
/// within 0.5 nT, the same answer over protobuf and gRPC; the answer's gradiometer carries
/// them.
#[tokio::test]
async fn array_calibration_with_the_field_known_recovers_every_gain_and_bias() {
    let app = spawn_app().await;
    let req = array_request(uniform_rotations(&tilted_attitudes(24, 1), 0.1, 2));
    let out = calibrate(&app, &req).await;
    assert_eq!(out.model, Model::Array);
    assert!(out.converged && out.delta_h_m.is_none() && out.source.is_none());
    let (gains, biases) = (
        out.sensor_gains.as_ref().unwrap(),
        out.sensor_biases_nt.unwrap(),
    );
    let std = out.sensor_gains_std.as_ref().unwrap();
    for k in 0..4 {
        for i in 0..3 {
            for j in 0..3 {
                let e = (gains[k][i][j] - true_gains()[k][i][j]).abs();
                assert!(e < 5e-5, "C{k}[{i}][{j}] off by {e}");
                assert!(std[k][i][j] > 0.0 && std[k][i][j] < 5e-5);
            }
            let e = (biases[k][i] - true_biases()[k][i]).abs();
            assert!(e < 0.5, "b{k}[{i}] off by {e} nT");
        }
    }
    let rms = out.residual_rms_nt.unwrap();
    assert!((0.07..0.13).contains(&rms), "residual {rms} nT");
    let g = out.gradiometer.as_ref().unwrap();
    assert_eq!(g.sensor_gains.as_deref(), Some(gains.as_ref()));
    assert_the_same_over_protobuf_and_grpc(&app, &req, &out).await;
    assert!(out.fit.chi2.is_none() && out.gains_frame == Some(GainsFrame::Gradiometer));
    // With the noise model: generalised least squares, χ² with 12·24 − 48 degrees of freedom,
    // the same over protobuf.
    let weighted = CalibrateRequest {
        noise: Some(NoiseModelSpec {
            sigma_nt: 0.1,
            sigma_common_nt: None,
            attitude_sigma_deg: None,
            position_sigma_m: None,
            position_correlation_s: None,
            heading_bias_sigma_deg: None,
        }),
        ..req
    };
    let w = calibrate(&app, &weighted).await;
    assert_eq!(w.fit.dof, Some(240));
    let p = w.fit.p_value.unwrap();
    assert!(p > 1e-3 && p < 1.0, "p = {p}");
    let std = w.sensor_gains_std.as_ref().unwrap();
    assert!(std[1][2][0] > 0.0 && std[1][2][0] < 5e-5);
    let pb_w: CalibrateResponse = app
        .post_protobuf::<_, pb::CalibrateResponse>("/v1/calibrate", &request::calibrate(&weighted))
        .await
        .into();
    assert_eq!(pb_w, w);
}

/// The magnitude-only array calibration of 60 attitudes over every orientation, σ = 0.1 nT;
/// the attitudes are not needed, and none are sent.
fn magnitude_request() -> CalibrateRequest {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let attitudes: Vec<[f64; 3]> = (0..60)
        .map(|_| {
            [
                rng.random_range(-180.0..180.0),
                rng.random_range(-1.0..1.0f64).asin().to_degrees(),
                rng.random_range(-180.0..180.0),
            ]
        })
        .collect();
    let mut rotations = uniform_rotations(&attitudes, 0.1, 6);
    for r in &mut rotations {
        r.attitude_deg = None;
    }
    let f = field_nt();
    CalibrateRequest {
        field_nt: None,
        field_magnitude_nt: Some((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()),
        ..array_request(rotations)
    }
}

/// Magnitude only, 60 attitudes over every orientation, σ = 0.1 nT: C_kC_kᵀ and C_jC_1⁻¹
/// within 2×10⁻⁴, biases within 2 nT, the convention said in the answer.
#[tokio::test]
async fn array_calibration_from_the_magnitude_alone_recovers_the_response() {
    let app = spawn_app().await;
    let req = magnitude_request();
    let out = calibrate(&app, &req).await;
    assert!(out.converged);
    assert!(
        out.convention
            .as_deref()
            .unwrap()
            .contains("upper triangular")
    );
    let gains = out.sensor_gains.as_ref().unwrap();
    let c1_inv = m3(&gains[0]).try_inverse().unwrap();
    let t1_inv = m3(&true_gains()[0]).try_inverse().unwrap();
    for k in 0..4 {
        let (c, t) = (m3(&gains[k]), m3(&true_gains()[k]));
        let cct = (c * c.transpose() - t * t.transpose()).abs().max();
        assert!(cct < 2e-4, "C{k}C{k}ᵀ off by {cct}");
        let rel = (c * c1_inv - t * t1_inv).abs().max();
        assert!(rel < 2e-4, "C{k}C1⁻¹ off by {rel}");
        let b = out.sensor_biases_nt.unwrap()[k];
        for i in 0..3 {
            assert!((b[i] - true_biases()[k][i]).abs() < 2.0, "b{k} {b:?}");
        }
    }
}

/// The real gradiometer near the paper's source: offsets on all four sensors, the response
/// above, 12 tilted attitudes at (20, 20, 100) m, 1 pT of noise.
fn offsets_gradiometer() -> GradiometerSpec {
    GradiometerSpec {
        half_baseline_m: 0.5,
        sensor_offsets_m: Some([
            [0.005, 0.001, -0.002],
            [-0.001, 0.003, 0.0005],
            [0.002, -0.0015, 0.001],
            [0.0, -0.004, 0.002],
        ]),
        sensor_gains: Some(Box::new(true_gains())),
        sensor_biases_nt: Some(Box::new(true_biases())),
        gains_frame: None,
    }
}

fn offsets_dataset(stations: Vec<StationSpec>) -> SimulateRequest {
    let mut req = paper_line(0.0, 1);
    req.gradiometer = offsets_gradiometer();
    req.line = None;
    req.stations = Some(stations);
    req.noise = Some(magtensor::jobs::simulate::NoiseSpec {
        sigma_nt: 0.001,
        seed: 3,
        ..Default::default()
    });
    req.background_nt = Some(field_nt());
    req.skip_estimates = true;
    req
}

fn twelve_tilts() -> Vec<StationSpec> {
    (0..12)
        .map(|i| {
            let t = i as f64;
            StationSpec {
                position_m: [20.0, 20.0, 100.0],
                heading_deg: None,
                attitude_deg: Some([25.0 * (0.9 * t).sin(), 20.0 * (1.3 * t).cos(), 30.0 * t]),
            }
        })
        .collect()
}

/// Offsets of all four sensors within 5×10⁻⁵ m, rank 12; the answer's gradiometer, pasted
/// into localize, makes the nonlinear fit exact on a tilted line; blind, the dilation of the
/// cross is reported undetermined and no offsets are invented.
#[tokio::test]
async fn the_offsets_of_every_sensor_come_back_and_feed_localize() {
    let app = spawn_app().await;
    let resp = app
        .post_json("/v1/simulate", &offsets_dataset(twelve_tilts()))
        .await;
    assert_eq!(resp.status(), 200);
    let sim: SimulateResponse = resp.json().await.unwrap();
    let mut nominal = offsets_gradiometer();
    nominal.sensor_offsets_m = None;
    let req = CalibrateRequest {
        gradiometer: nominal,
        position_m: Some([20.0, 20.0, 100.0]),
        rotations: sim
            .samples
            .iter()
            .map(|s| RotationSpec {
                heading_deg: s.heading_deg,
                attitude_deg: s.attitude_deg,
                readings_nt: s.readings_nt,
            })
            .collect(),
        source: Some(paper_source()),
        model: Model::Offsets,
        background_nt: Some(field_nt()),
        field_nt: None,
        field_magnitude_nt: None,
        noise: None,
    };
    let out = calibrate(&app, &req).await;
    assert_eq!(out.rank, Some(12));
    assert!(out.undetermined_directions.is_none());
    let d = out.sensor_offsets_m.unwrap();
    let want = offsets_gradiometer().sensor_offsets_m.unwrap();
    for k in 0..4 {
        for i in 0..3 {
            let e = (d[k][i] - want[k][i]).abs();
            assert!(e < 5e-5, "δ{k}[{i}] off by {e} m");
        }
    }
    let pb_out: CalibrateResponse = app
        .post_protobuf::<_, pb::CalibrateResponse>("/v1/calibrate", &request::calibrate(&req))
        .await
        .into();
    assert_eq!(pb_out, out);
    // The calibrated gradiometer localises a tilted survey of the real instrument.
    let line: Vec<StationSpec> = (0..8)
        .map(|i| StationSpec {
            position_m: [-80.0 + 20.0 * i as f64, 20.0, 100.0],
            heading_deg: None,
            attitude_deg: Some([5.0 * i as f64, -3.0, 10.0 * i as f64]),
        })
        .collect();
    let mut survey = offsets_dataset(line);
    survey.noise = None;
    let sim: SimulateResponse = app
        .post_json("/v1/simulate", &survey)
        .await
        .json()
        .await
        .unwrap();
    let mut loc = localize_request(
        samples_of(&sim),
        out.gradiometer.clone().unwrap(),
        Method::Nonlinear,
        false,
    );
    loc.background = None;
    loc.background_nt = Some(field_nt());
    let est: LocalizeResponse = app
        .post_json("/v1/localize", &loc)
        .await
        .json()
        .await
        .unwrap();
    for e in &est.estimates {
        assert_eq!(e.status, Status::Ok);
        let err = norm(&e.source_position_m.unwrap(), &[0.0; 3]);
        assert!(err < 0.01, "{err} m");
    }
    // Blind: no source.
    let blind = CalibrateRequest {
        source: None,
        ..req
    };
    let out = calibrate(&app, &blind).await;
    assert_eq!(out.rank, Some(11));
    assert!(out.sensor_offsets_m.is_none() && out.gradiometer.is_none());
    let dirs = out.undetermined_directions.unwrap();
    assert_eq!(dirs.len(), 1);
    let s = dirs[0][0].signum();
    assert!((s * dirs[0][0] - 0.5).abs() < 0.01 && (s * dirs[0][10] + 0.5).abs() < 0.01);
}

/// Too level, too few, a source where none may be, both fields, a rotation without its
/// attitude: 422s that say what is missing.
#[tokio::test]
async fn calibrations_the_data_cannot_support_are_refused() {
    let app = spawn_app().await;
    let refuse = |body: serde_json::Value| {
        let app = &app;
        async move {
            let resp = app.post_json("/v1/calibrate", &body).await;
            assert_eq!(resp.status(), 422);
            let body: serde_json::Value = resp.json().await.unwrap();
            (problem_pointers(&body), body.to_string())
        }
    };
    // Level turns: the vertical gain cannot be told from the vertical bias.
    let level: Vec<[f64; 3]> = (0..12).map(|i| [0.0, 0.0, 30.0 * i as f64]).collect();
    let req = array_request(uniform_rotations(&level, 0.1, 1));
    let (at, text) = refuse(serde_json::to_value(&req).unwrap()).await;
    assert_eq!(at, ["/rotations"]);
    assert!(text.contains("tilt the gradiometer"), "{text}");
    // The same with the magnitude only.
    let mut mag = req.clone();
    mag.field_nt = None;
    mag.field_magnitude_nt = Some(5e4);
    let (at, text) = refuse(serde_json::to_value(&mag).unwrap()).await;
    assert_eq!(at, ["/rotations"]);
    assert!(text.contains("two axes"), "{text}");
    // Four attitudes for sixteen unknowns a sensor.
    let few = array_request(uniform_rotations(&tilted_attitudes(4, 3), 0.1, 1));
    let (at, text) = refuse(serde_json::to_value(&few).unwrap()).await;
    assert_eq!(at, ["/rotations"]);
    assert!(text.contains("at least 5"), "{text}");
    // A source, both fields, a rotation with no attitude.
    let mut bad = serde_json::to_value(array_request(uniform_rotations(
        &tilted_attitudes(8, 4),
        0.1,
        1,
    )))
    .unwrap();
    bad["source"] = json!({"position_m": [0, 0, 0], "moment_am2": [1, 0, 0]});
    bad["field_magnitude_nt"] = json!(5e4);
    bad["rotations"][3]
        .as_object_mut()
        .unwrap()
        .remove("attitude_deg");
    let (at, _) = refuse(bad).await;
    assert_eq!(
        at,
        [
            "/rotations/3",
            "/source",
            "/field_nt",
            "/field_magnitude_nt"
        ]
    );
    // Offsets need the station, and their own offsets left out.
    let mut off = serde_json::to_value(array_request(uniform_rotations(
        &tilted_attitudes(8, 4),
        0.1,
        1,
    )))
    .unwrap();
    off["model"] = json!("offsets");
    off.as_object_mut().unwrap().remove("field_nt");
    off["gradiometer"]["sensor_offsets_m"] =
        json!([[0.001, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]);
    let (at, _) = refuse(off).await;
    assert_eq!(at, ["/gradiometer/sensor_offsets_m", "/position_m"]);
}

/// The magnitude-only calibration's gains are in sensor 1's frame, and the answer says so;
/// localize refuses them with a known background (the leak would be hundreds of nT here);
/// `align`, from 20 tilted attitudes in the known field, turns them into the gradiometer frame:
/// the true gains within 10⁻⁵, the rotation's standard errors against its error from the
/// truth, the same answer over protobuf and gRPC; the aligned gradiometer then localises a
/// survey with the Earth's field in it to centimetres, where the unaligned gains, their frame
/// left unsaid, miss by metres.
#[tokio::test]
async fn a_magnitude_calibration_is_aligned_before_a_known_background_is_used() {
    let app = spawn_app().await;
    let req = magnitude_request();
    let mag = calibrate(&app, &req).await;
    assert_eq!(mag.gains_frame, Some(GainsFrame::Sensor1));
    let unaligned = mag.gradiometer.clone().unwrap();
    assert_eq!(unaligned.gains_frame, Some(GainsFrame::Sensor1));

    // A survey of the true instrument in the Earth's field, tilted stations near the source.
    let line: Vec<StationSpec> = (0..8)
        .map(|i| StationSpec {
            position_m: [-80.0 + 20.0 * i as f64, 20.0, 100.0],
            heading_deg: None,
            attitude_deg: Some([5.0 * i as f64, -3.0, 10.0 * i as f64]),
        })
        .collect();
    let mut survey = offsets_dataset(line);
    survey.gradiometer.sensor_offsets_m = None;
    survey.noise = None;
    let sim = simulate(&app, &survey).await;
    let known = |g: GradiometerSpec| {
        let mut loc = localize_request(samples_of(&sim), g, Method::Nonlinear, false);
        loc.background = None;
        loc.background_nt = Some(field_nt());
        loc
    };
    let resp = app
        .post_json("/v1/localize", &known(unaligned.clone()))
        .await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(problem_pointers(&body), ["/gradiometer/gains_frame"]);
    assert!(body.to_string().contains("model align"), "{body}");
    // Estimating the background does not help: the leak turns with the heading, so a window
    // method and a target list refuse the same gains.
    let mut window = known(unaligned.clone());
    window.method = Method::Window;
    window.background_nt = None;
    window.background = Some(BackgroundSpec::Estimate { drift: None });
    let resp = app.post_json("/v1/localize", &window).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert!(
        problem_pointers(&body).contains(&"/gradiometer/gains_frame".to_string()),
        "{body}"
    );
    let list = magtensor::jobs::targets::TargetsRequest {
        gradiometer: unaligned.clone(),
        samples: samples_of(&sim),
        sample_columns: None,
        background: None,
        noise: None,
        sigma_nt: Some(0.1),
        detect_snr: None,
        false_alarms: None,
        max_targets: None,
        min_p_value: None,
        lag: None,
        sensor_height_m: None,
        crs: None,
    };
    let resp = app.post_json("/v1/targets", &list).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(problem_pointers(&body), ["/gradiometer/gains_frame"]);

    // Align from 20 tilted attitudes with the field known.
    let align_req = CalibrateRequest {
        gradiometer: unaligned.clone(),
        model: Model::Align,
        noise: Some(NoiseModelSpec {
            sigma_nt: 0.1,
            sigma_common_nt: None,
            attitude_sigma_deg: None,
            position_sigma_m: None,
            position_correlation_s: None,
            heading_bias_sigma_deg: None,
        }),
        ..array_request(uniform_rotations(&tilted_attitudes(20, 8), 0.1, 9))
    };
    let out = calibrate(&app, &align_req).await;
    assert_eq!(out.model, Model::Align);
    assert_eq!(out.gains_frame, Some(GainsFrame::Gradiometer));
    assert_eq!(out.fit.dof, Some(57));
    let g = out.gradiometer.clone().unwrap();
    assert_eq!(g.gains_frame, None);
    let aligned = g.sensor_gains.as_deref().unwrap();
    for (k, (c, t)) in aligned.iter().zip(true_gains()).enumerate() {
        let e = (m3(c) - m3(&t)).abs().max();
        assert!(e < 1e-5, "aligned C{k} off by {e}");
    }
    // The truth's rotation: Q = C_1⁻¹ C_1,true, the magnitude fit's sensor-1 gain undone.
    let q = m3(&mag.sensor_gains.as_ref().unwrap()[0])
        .try_inverse()
        .unwrap()
        * m3(&true_gains()[0]);
    let q = nalgebra::Rotation3::from_matrix(&q);
    let found =
        nalgebra::Rotation3::new(Vector3::from(out.alignment_deg.unwrap()).map(f64::to_radians));
    let std = out.alignment_std_deg.unwrap();
    let e = (q.inverse() * found).scaled_axis().map(f64::to_degrees);
    assert!(
        q.angle().to_degrees() > 0.1,
        "the convention turned by {q:?}"
    );
    for i in 0..3 {
        assert!(std[i] > 0.0 && std[i] < 1e-4, "std {std:?}");
        assert!(e[i].abs() < 5.0 * std[i] + 1e-6, "error {e:?} std {std:?}");
    }
    assert_the_same_over_protobuf_and_grpc(&app, &align_req, &out).await;

    // Aligned: centimetres; the same gains with their frame left unsaid: metres.
    let error = |est: LocalizeResponse| {
        est.estimates
            .iter()
            .map(|e| norm(&e.source_position_m.unwrap(), &[0.0; 3]))
            .fold(0.0, f64::max)
    };
    let est: LocalizeResponse = app
        .post_json("/v1/localize", &known(g))
        .await
        .json()
        .await
        .unwrap();
    let good = error(est);
    let mut unsaid = unaligned;
    unsaid.gains_frame = None;
    let est: LocalizeResponse = app
        .post_json("/v1/localize", &known(unsaid))
        .await
        .json()
        .await
        .unwrap();
    let bad = error(est);
    assert!(
        good < 0.5 && bad > 10.0 * good,
        "aligned {good} m, unaligned {bad} m"
    );

    // Align refuses what cannot give a rotation.
    let refuse = |body: serde_json::Value| {
        let app = &app;
        async move {
            let resp = app.post_json("/v1/calibrate", &body).await;
            assert_eq!(resp.status(), 422);
            let body: serde_json::Value = resp.json().await.unwrap();
            (problem_pointers(&body), body.to_string())
        }
    };
    let mut bad = serde_json::to_value(&align_req).unwrap();
    bad.as_object_mut().unwrap().remove("field_nt");
    bad["rotations"][2]
        .as_object_mut()
        .unwrap()
        .remove("attitude_deg");
    bad["background_nt"] = json!([0, 0, 0]);
    let (at, _) = refuse(bad).await;
    assert_eq!(at, ["/rotations/2", "/field_nt", "/background_nt"]);
    let mut same = align_req.clone();
    for r in &mut same.rotations {
        r.attitude_deg = Some([10.0, 0.0, 0.0]);
    }
    let (at, text) = refuse(serde_json::to_value(&same).unwrap()).await;
    assert_eq!(at, ["/rotations"]);
    assert!(text.contains("not along the field"), "{text}");
}
