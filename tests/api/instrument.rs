//! The instrument as it is: a tilted gradiometer, sensors with gains and biases, several
//! sources — on every transport. References are independent routes: the ideal instrument's
//! answer, a sum of single-source fields, the request's own heading.
use crate::helpers::*;
use magtensor::jobs::columns::SampleColumns;
use magtensor::jobs::localize::LocalizeRequest;
use magtensor::jobs::simulate::{SimulateRequest, SimulateResponse, StationSpec};
use magtensor::jobs::survey::{BackgroundSpec, Method};
use magtensor::jobs::{DipoleSpec, GradiometerSpec, SampleSpec, Status};
use magtensor::wire::client::request;
use magtensor::wire::pb;
use serde_json::json;

/// Gains 0.5 % off the identity (scale, skew, misalignment), biases up to 80 nT.
fn real_gradiometer() -> GradiometerSpec {
    GradiometerSpec {
        half_baseline_m: 0.5,
        sensor_offsets_m: None,
        sensor_gains: Some(Box::new(std::array::from_fn(|k| {
            std::array::from_fn(|i| {
                std::array::from_fn(|j| {
                    f64::from(u8::from(i == j)) + 0.005 * ((3 * i + j + 4 * k) as f64).sin()
                })
            })
        }))),
        sensor_biases_nt: Some(Box::new(std::array::from_fn(|k| {
            [40.0, -80.0, 10.0 * k as f64]
        }))),
        gains_frame: None,
    }
}

/// Twelve stations of the paper's line, each tilted its own way.
fn tilted_stations() -> Vec<StationSpec> {
    (0..12)
        .map(|i| {
            let t = i as f64;
            StationSpec {
                position_m: [-150.0 + 25.0 * t, 20.0, 100.0],
                heading_deg: None,
                attitude_deg: Some([12.0 * (0.7 * t).sin(), -9.0 * (0.4 * t).cos(), 30.0 * t]),
            }
        })
        .collect()
}

fn simulate_request(g: GradiometerSpec, stations: Vec<StationSpec>) -> SimulateRequest {
    SimulateRequest {
        gradiometer: g,
        source: Some(paper_source()),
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
        background_nt: Some([2e4, -3e3, 4.5e4]),
        skip_estimates: false,
    }
}

fn with_background(mut req: LocalizeRequest) -> LocalizeRequest {
    req.background = None;
    req.background_nt = Some([2e4, -3e3, 4.5e4]);
    req
}

/// A heading alone and the attitude [0, 0, heading] are the same request, bit for bit: the
/// simulated readings and the estimates of both methods.
#[tokio::test]
async fn a_level_attitude_is_the_heading_bit_for_bit() {
    let app = spawn_app().await;
    let heading: Vec<StationSpec> = (0..6)
        .map(|i| StationSpec {
            position_m: [-100.0 + 40.0 * i as f64, 20.0, 100.0],
            heading_deg: Some(33.0 * i as f64),
            attitude_deg: None,
        })
        .collect();
    let attitude: Vec<StationSpec> = heading
        .iter()
        .map(|s| StationSpec {
            heading_deg: None,
            attitude_deg: Some([0.0, 0.0, s.heading_deg.unwrap()]),
            ..*s
        })
        .collect();
    let a = simulate(&app, &simulate_request(real_gradiometer(), heading)).await;
    let b = simulate(&app, &simulate_request(real_gradiometer(), attitude)).await;
    for (x, y) in a.samples.iter().zip(&b.samples) {
        assert_eq!(x.readings_nt, y.readings_nt);
        assert_eq!(x.estimate, y.estimate);
        // Each echoes what it was given.
        assert_eq!((x.heading_deg.is_some(), x.attitude_deg), (true, None));
        assert_eq!(y.attitude_deg, Some([0.0, 0.0, x.heading_deg.unwrap()]));
    }
    for method in [Method::Euler, Method::Nonlinear] {
        let ra = localize(
            &app,
            &with_background(localize_request(
                samples_of(&a),
                real_gradiometer(),
                method,
                false,
            )),
        )
        .await;
        let rb = localize(
            &app,
            &with_background(localize_request(
                samples_of(&b),
                real_gradiometer(),
                method,
                false,
            )),
        )
        .await;
        assert_eq!(ra.estimates, rb.estimates);
        assert!(ra.estimates.iter().all(|e| e.status == Status::Ok));
    }
}

/// Euler on tilted, gain- and bias-corrupted readings with the response known gives the
/// estimate Euler gives on the ideal instrument's readings at the same tilts (1e-9 relative);
/// ignoring the response (simulate's nominal Euler) costs metres, and simulate says so in its
/// predicted error.
#[tokio::test]
async fn euler_undoes_a_known_response_on_a_tilted_gradiometer() {
    let app = spawn_app().await;
    let real = simulate(
        &app,
        &simulate_request(real_gradiometer(), tilted_stations()),
    )
    .await;
    let ideal = simulate(
        &app,
        &simulate_request(GradiometerSpec::nominal(0.5), tilted_stations()),
    )
    .await;
    assert_ne!(real.samples[0].readings_nt, ideal.samples[0].readings_nt);
    let known = localize(
        &app,
        &with_background(localize_request(
            samples_of(&real),
            real_gradiometer(),
            Method::Euler,
            false,
        )),
    )
    .await;
    let reference = localize(
        &app,
        &with_background(localize_request(
            samples_of(&ideal),
            GradiometerSpec::nominal(0.5),
            Method::Euler,
            false,
        )),
    )
    .await;
    for (k, r) in known.estimates.iter().zip(&reference.estimates) {
        assert_eq!(k.status, Status::Ok);
        let (p, q) = (k.source_position_m.unwrap(), r.source_position_m.unwrap());
        assert!(norm(&p, &q) <= 1e-9 * r.range_m.unwrap(), "{p:?} vs {q:?}");
        let (m, n) = (k.moment_am2.unwrap(), r.moment_am2.unwrap());
        assert!(norm(&m, &n) <= 1e-9 * norm(&n, &[0.0; 3]), "{m:?} vs {n:?}");
        // Near the source, where Euler's own error is small, the answer is the source.
    }
    // The estimate simulate makes with the nominal instrument: the response ignored.
    let mut worst: f64 = 0.0;
    for s in &real.samples {
        let e = s.estimate.as_ref().unwrap();
        let actual = e.location_error_m.unwrap();
        let predicted = e.predicted_location_error_m.unwrap();
        worst = worst.max(actual);
        // The prediction is the response's effect (exact) plus the ideal instrument's own
        // finite-difference error (not predicted), which is centimetres here.
        assert!(
            (actual - predicted).abs() <= 0.05 * actual + 0.2,
            "actual {actual} m, predicted {predicted} m"
        );
    }
    assert!(worst > 5.0, "ignoring the response costs only {worst} m");
}

/// The same tilted job as rows (JSON), as columns with an `attitude_deg` column (JSON and
/// protobuf) and as a gRPC stream batch: the same numbers.
#[tokio::test]
async fn tilted_columns_and_streams_give_the_rows_numbers() {
    let app = spawn_app().await;
    let real = simulate(
        &app,
        &simulate_request(real_gradiometer(), tilted_stations()),
    )
    .await;
    let mut req = with_background(localize_request(
        samples_of(&real),
        real_gradiometer(),
        Method::Euler,
        false,
    ));
    req.sigma_nt = Some(0.01);
    let rows = localize(&app, &req).await;
    let mut cols_req = req.clone();
    let cols = SampleColumns::from_samples(&cols_req.samples);
    assert_eq!(cols.attitude_deg.len(), 3 * cols.len());
    assert!(cols.heading_deg.is_empty());
    cols_req.sample_columns = Some(cols);
    cols_req.samples.clear();
    let json = localize(&app, &cols_req).await;
    assert_columns_match_rows(json.estimate_columns.as_ref().unwrap(), &rows.estimates);
    let proto: pb::LocalizeResponse = app
        .post_protobuf("/v1/localize", &request::localize(&cols_req))
        .await;
    assert_columns_match_rows(proto.estimate_columns.as_ref().unwrap(), &rows.estimates);
    // A stream: a batch of rows, then the same as columns.
    let mut client = app.grpc().await;
    let mut cfg = request::stream_config(
        &req.gradiometer,
        Method::Euler,
        &req.background.unwrap_or(BackgroundSpec::Known {
            field_nt: req.background_nt.unwrap_or_default(),
            sigma_nt: None,
        }),
        req.sigma_nt,
    );
    if let Some(pb::localize_stream_request::Kind::Config(c)) = cfg.kind.as_mut() {
        assert_eq!(c.gradiometer.as_ref().unwrap().sensor_gains.len(), 4);
    }
    let msgs = vec![
        cfg,
        request::batch(&req.samples),
        request::column_batch(cols_req.sample_columns.clone().unwrap()),
    ];
    let mut stream = client
        .localize_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let first = stream.message().await.unwrap().unwrap();
    let streamed: Vec<_> = first
        .estimates
        .iter()
        .map(magtensor::wire::client::estimate_from_proto)
        .collect();
    assert_eq!(streamed, rows.estimates);
    let second = stream.message().await.unwrap().unwrap();
    assert_columns_match_rows(second.estimate_columns.as_ref().unwrap(), &rows.estimates);
}

/// Two sources: the readings are the sum of each source's alone (linearity, ideal sensors),
/// and each estimate is judged against the source nearer the gradiometer.
#[tokio::test]
async fn several_sources_add_and_estimates_are_judged_against_the_nearest() {
    let app = spawn_app().await;
    let a = DipoleSpec {
        position_m: [-200.0, 0.0, 0.0],
        moment_am2: [4.5e7, 1e5, 1e6],
    };
    let b = DipoleSpec {
        position_m: [200.0, 0.0, 0.0],
        moment_am2: [-1e6, 3e7, 2e6],
    };
    let stations: Vec<StationSpec> = [-200.0, -150.0, 150.0, 200.0]
        .iter()
        .map(|x| StationSpec {
            position_m: [*x, 20.0, 100.0],
            heading_deg: Some(10.0),
            attitude_deg: None,
        })
        .collect();
    let one = |s: DipoleSpec| SimulateRequest {
        gradiometer: GradiometerSpec::nominal(0.5),
        source: Some(s),
        sources: None,
        line: None,
        lines: None,
        background_drift_nt_per_s: None,
        speed_m_s: None,
        method: Default::default(),
        background: None,
        window: None,
        stations: Some(stations.clone()),
        noise: None,
        background_nt: None,
        skip_estimates: false,
    };
    let both = SimulateRequest {
        source: None,
        sources: Some(vec![a, b]),
        ..one(a)
    };
    let (ra, rb, rab) = (
        simulate(&app, &one(a)).await,
        simulate(&app, &one(b)).await,
        simulate(&app, &both).await,
    );
    for ((x, y), z) in ra.samples.iter().zip(&rb.samples).zip(&rab.samples) {
        for k in 0..4 {
            for i in 0..3 {
                let sum = x.readings_nt[k][i] + y.readings_nt[k][i];
                assert!((z.readings_nt[k][i] - sum).abs() <= 1e-12 * sum.abs().max(1.0));
            }
        }
    }
    for (s, truth) in rab.samples.iter().zip([a, a, b, b]) {
        let e = s.estimate.as_ref().unwrap();
        let p = e.source_position_m.unwrap();
        let err = e.location_error_vector_m.unwrap();
        for i in 0..3 {
            assert!((truth.position_m[i] - p[i] - err[i]).abs() < 1e-9);
        }
    }
    // Exactly one of source and sources.
    let mut bad = serde_json::to_value(&both).unwrap();
    bad["source"] = serde_json::to_value(a).unwrap();
    let resp = app.post_json("/v1/simulate", &bad).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    let at: Vec<&str> = body["errors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["pointer"].as_str().unwrap())
        .collect();
    assert_eq!(at, ["/source", "/sources"], "{body}");
    // Over protobuf, sources alone is a valid request with the same readings.
    let proto: pb::SimulateResponse = app
        .post_protobuf("/v1/simulate", &request::simulate(&both))
        .await;
    assert_eq!(
        SimulateResponse::from(proto).samples[3].readings_nt,
        rab.samples[3].readings_nt
    );
}

/// Heading and attitude both given, attitudes of the wrong shape, singular or ill-conditioned
/// gains, NaN in a gain or an attitude: a 4xx (or INVALID_ARGUMENT) that names the field.
#[tokio::test]
async fn bad_attitudes_and_responses_are_refused_by_name() {
    let app = spawn_app().await;
    let sample = json!({"position_m": [0, 0, 100], "readings_nt": [[1, 2, 3], [1, 2, 3], [1, 2, 3], [1, 2, 3]]});
    let mut both = sample.clone();
    both["heading_deg"] = json!(10);
    both["attitude_deg"] = json!([1, 2, 3]);
    let resp = app
        .post_json(
            "/v1/localize",
            &json!({"gradiometer": {"half_baseline_m": 0.5}, "background": {"mode": "none"}, "samples": [sample, both]}),
        )
        .await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(
        problem_pointers(&body),
        ["/samples/1/heading_deg", "/samples/1/attitude_deg"],
        "{body}"
    );
    // Two numbers for an attitude: the body does not fit the schema.
    let mut short = sample.clone();
    short["attitude_deg"] = json!([1, 2]);
    let resp = app
        .post_json(
            "/v1/localize",
            &json!({"gradiometer": {"half_baseline_m": 0.5}, "samples": [short]}),
        )
        .await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert!(body.to_string().contains("samples"), "{body}");
    // Gains: singular (sensor 3) and stretched 5000:1 (sensor 1).
    let mut g = serde_json::to_value(real_gradiometer()).unwrap();
    g["sensor_gains"][2] = json!([[1, 0, 0], [0, 1, 0], [1, 1, 0]]);
    g["sensor_gains"][0] = json!([[1, 0, 0], [0, 1, 0], [0, 0, 2e-4]]);
    let resp = app
        .post_json(
            "/v1/localize",
            &json!({"gradiometer": g, "background": {"mode": "none"}, "samples": [sample]}),
        )
        .await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(
        problem_pointers(&body),
        ["/gradiometer/sensor_gains/0", "/gradiometer/sensor_gains/2"],
        "{body}"
    );
    assert!(body.to_string().contains("condition number"), "{body}");
    // The same over simulate.
    let mut sim =
        serde_json::to_value(simulate_request(real_gradiometer(), tilted_stations())).unwrap();
    sim["gradiometer"]["sensor_gains"][1] = json!([[0, 0, 0], [0, 0, 0], [0, 0, 0]]);
    let resp = app.post_json("/v1/simulate", &sim).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(
        problem_pointers(&body),
        ["/gradiometer/sensor_gains/1"],
        "{body}"
    );
    // Protobuf can carry NaN: named to the element.
    let mut req = localize_request(
        vec![SampleSpec {
            position_m: [0.0, 0.0, 100.0],
            heading_deg: None,
            attitude_deg: Some([0.0, f64::NAN, 0.0]),
            readings_nt: [[1.0, 2.0, 3.0]; 4],
            line: None,
            time_s: None,
        }],
        real_gradiometer(),
        Method::Euler,
        false,
    );
    let refused = |req: &LocalizeRequest| {
        let body = prost::Message::encode_to_vec(&request::localize(req));
        let app = &app;
        async move {
            let resp = app
                .post_raw("/v1/localize", "application/x-protobuf", body)
                .await;
            assert_eq!(resp.status(), 422);
            problem_pointers(&resp.json().await.unwrap())
        }
    };
    assert_eq!(refused(&req).await, ["/samples/0/attitude_deg/1"]);
    // The gradiometer is checked first, on its own.
    if let Some(g) = req.gradiometer.sensor_gains.as_mut() {
        g[3][1][2] = f64::NAN;
    }
    assert_eq!(refused(&req).await, ["/gradiometer/sensor_gains/3/1/2"]);
    // Three gain matrices over gRPC: INVALID_ARGUMENT naming the field.
    let mut msg = request::localize(&localize_request(
        vec![],
        real_gradiometer(),
        Method::Euler,
        false,
    ));
    if let Some(g) = msg.gradiometer.as_mut() {
        g.sensor_gains.pop();
    }
    let err = app.grpc().await.localize(msg).await.unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    assert!(
        err.message().contains("/gradiometer/sensor_gains"),
        "{}",
        err.message()
    );
    // Columns with both angle columns.
    let cols = json!({
        "position_m": [0, 0, 100],
        "heading_deg": [5],
        "attitude_deg": [0, 0, 5],
        "readings_nt": [1, 2, 3, 1, 2, 3, 1, 2, 3, 1, 2, 3]
    });
    let resp = app
        .post_json(
            "/v1/localize",
            &json!({"gradiometer": {"half_baseline_m": 0.5}, "background": {"mode": "none"}, "sample_columns": cols}),
        )
        .await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(
        problem_pointers(&body),
        [
            "/sample_columns/heading_deg",
            "/sample_columns/attitude_deg"
        ],
        "{body}"
    );
}
