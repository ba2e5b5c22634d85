//! Bad input: a 4xx problem (or INVALID_ARGUMENT) naming the field, never a 500.
use crate::helpers::*;
use magtensor::http::problem::Problem;
use magtensor::jobs::localize::Method;
use magtensor::proto as pb;
use magtensor::wire::request;
use prost::Message;
use serde_json::{Value, json};

async fn problem(resp: reqwest::Response, status: u16) -> Problem {
    assert_eq!(resp.status().as_u16(), status);
    assert_eq!(resp.headers()["content-type"], "application/problem+json");
    let p: Problem = resp.json().await.unwrap();
    assert_eq!(p.status, status);
    p
}

fn pointers(p: &Problem) -> Vec<&str> {
    p.errors.iter().map(|e| e.pointer.as_str()).collect()
}

fn twenty_samples() -> Value {
    let s: Vec<Value> = (0..20)
        .map(|i| json!({"position_m": [i as f64, 20.0, 100.0], "heading_deg": 0, "readings_nt": [[1, 2, 3], [1, 2, 3], [1, 2, 3], [1, 2, 3]]}))
        .collect();
    json!({"gradiometer": {"half_baseline_m": 0.5}, "samples": s})
}

#[tokio::test]
async fn a_bad_reading_is_named_by_its_pointer() {
    let app = spawn_app().await;
    let mut body = twenty_samples();
    body["samples"][17]["readings_nt"][2] = json!([1.0, 2.0]);
    let p = problem(app.post_json("/v1/localize", &body).await, 422).await;
    assert_eq!(pointers(&p), vec!["/samples/17/readings_nt/2"]);
    let mut body = twenty_samples();
    body["samples"][17]["readings_nt"][2][1] = json!("x");
    let p = problem(app.post_json("/v1/localize", &body).await, 422).await;
    assert_eq!(pointers(&p), vec!["/samples/17/readings_nt/2/1"]);
}

/// Bodies of 1 MiB and more are parsed on every core; an error in one still gets its pointer.
#[tokio::test]
async fn a_large_body_names_its_bad_reading_too() {
    let app = spawn_app().await;
    let s: Vec<Value> = (0..12000)
        .map(|i| json!({"position_m": [i as f64, 20.0, 100.0], "heading_deg": 0, "readings_nt": [[1.5, 2.25, 3.125], [1.5, 2.25, 3.125], [1.5, 2.25, 3.125], [1.5, 2.25, 3.125]]}))
        .collect();
    let mut body = json!({"gradiometer": {"half_baseline_m": 0.5}, "samples": s});
    assert!(serde_json::to_vec(&body).unwrap().len() > 1 << 20);
    body["samples"][4321]["readings_nt"][2][1] = json!("x");
    let p = problem(app.post_json("/v1/localize", &body).await, 422).await;
    assert_eq!(pointers(&p), vec!["/samples/4321/readings_nt/2/1"]);
    body["samples"][4321]["readings_nt"][2][1] = json!(7.75);
    let text = body.to_string().replace("7.75", "1e400");
    let p = problem(
        app.post_raw("/v1/localize", "application/json", text.into_bytes())
            .await,
        400,
    )
    .await;
    assert!(p.detail.contains("number out of range"), "{}", p.detail);
}

#[tokio::test]
async fn bad_sample_columns_are_named_by_column_and_index() {
    let app = spawn_app().await;
    let g = json!({"half_baseline_m": 0.5});
    let cols = |n: usize| json!({"position_m": vec![1.0; 3 * n], "readings_nt": vec![2.0; 12 * n]});
    // Both forms at once.
    let mut body = twenty_samples();
    body["sample_columns"] = cols(2);
    let p = problem(app.post_json("/v1/localize", &body).await, 422).await;
    assert_eq!(pointers(&p), vec!["/sample_columns"]);
    // Lengths that disagree.
    let mut c = cols(2);
    c["readings_nt"] = json!(vec![2.0; 37]);
    c["heading_deg"] = json!([0.0]);
    let p = problem(
        app.post_json(
            "/v1/localize",
            &json!({"gradiometer": g, "sample_columns": c}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(
        pointers(&p),
        vec![
            "/sample_columns/readings_nt",
            "/sample_columns/position_m",
            "/sample_columns/heading_deg"
        ]
    );
    // No samples in either form.
    let p = problem(
        app.post_json(
            "/v1/localize",
            &json!({"gradiometer": g, "sample_columns": cols(0)}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/sample_columns"]);
    // A non-finite value over protobuf, named by its index in its column.
    let mut req = localize_request(vec![], nominal_gradiometer(), Method::Euler, false);
    req.sample_columns = Some(magtensor::jobs::columns::SampleColumns {
        position_m: vec![1.0; 9],
        heading_deg: vec![],
        readings_nt: vec![2.0; 36],
    });
    let mut msg = request::localize(&req);
    if let Some(c) = msg.sample_columns.as_mut() {
        c.readings_nt[29] = f64::INFINITY;
        c.position_m[4] = f64::NAN;
    }
    let p = problem(
        app.post_raw(
            "/v1/localize",
            "application/x-protobuf",
            msg.encode_to_vec(),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(
        pointers(&p),
        vec![
            "/sample_columns/position_m/4",
            "/sample_columns/readings_nt/29"
        ]
    );
}

#[tokio::test]
async fn non_finite_protobuf_values_are_named() {
    let app = spawn_app().await;
    let mut req = localize_request(vec![], nominal_gradiometer(), Method::Euler, false);
    for i in 0..20 {
        req.samples.push(magtensor::jobs::SampleSpec {
            position_m: [i as f64, 20.0, 100.0],
            heading_deg: 0.0,
            readings_nt: [[1.0, 2.0, 3.0]; 4],
        });
    }
    let mut msg = request::localize(&req);
    msg.samples[17].readings_nt[2].y = f64::NAN;
    msg.samples[3].heading_deg = f64::INFINITY;
    let p = problem(
        app.post_raw(
            "/v1/localize",
            "application/x-protobuf",
            msg.encode_to_vec(),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(
        pointers(&p),
        vec!["/samples/3/heading_deg", "/samples/17/readings_nt/2/1"]
    );
    // Over gRPC: INVALID_ARGUMENT with the same detail.
    let err = app.grpc().await.localize(msg).await.unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    assert!(
        err.message()
            .contains("/samples/17/readings_nt/2/1: must be a finite number"),
        "{}",
        err.message()
    );
    // Three readings instead of four, in protobuf.
    let mut msg = request::localize(&req);
    msg.samples[5].readings_nt.pop();
    let p = problem(
        app.post_raw(
            "/v1/localize",
            "application/x-protobuf",
            msg.encode_to_vec(),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/samples/5/readings_nt"]);
}

#[tokio::test]
async fn rules_are_enforced_with_pointers() {
    let app = spawn_app().await;
    let cases: Vec<(&str, Value, &str)> = vec![
        (
            "/v1/localize",
            json!({"gradiometer": {"half_baseline_m": 0.0}, "samples": []}),
            "/gradiometer/half_baseline_m",
        ),
        (
            "/v1/localize",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "samples": []}),
            "/samples",
        ),
        (
            "/v1/localize",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "samples": [], "method": "magic"}),
            "/method",
        ),
        (
            "/v1/localize",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "samples": [{"position_m": [0, 0, 1], "readings_nt": [[0,0,0],[0,0,0],[0,0,0],[0,0,0]]}], "estimate_background": true}),
            "/estimate_background",
        ),
        (
            "/v1/localize",
            json!({"gradiometer": {"half_baseline_m": 0.5, "sensor_offsets_m": [[0.6,0,0],[0,0,0],[0,0,0],[0,0,0]]}, "samples": []}),
            "/gradiometer/sensor_offsets_m/0",
        ),
        (
            "/v1/localize",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "samples": [], "headng": 3}),
            "",
        ),
        (
            "/v1/simulate",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "source": {"position_m": [0,0,0], "moment_am2": [1,0,0]}, "line": {"start_m": [0,0,10], "end_m": [1,0,10], "points": 0}}),
            "/line/points",
        ),
        (
            "/v1/simulate",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "source": {"position_m": [0,0,0], "moment_am2": [1,0,0]}, "line": {"start_m": [0,0,10], "end_m": [1,0,10], "points": u64::MAX}, "stations": [{"position_m": [0,0,10]}]}),
            "/line",
        ),
        (
            "/v1/simulate",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "source": {"position_m": [0,0,0], "moment_am2": [1,0,0]}, "stations": [{"position_m": [0,0,10]}], "noise": {"sigma_nt": -1}}),
            "/noise/sigma_nt",
        ),
        (
            "/v1/simulate",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "source": {"position_m": [0,0,0], "moment_am2": [1,0,0]}}),
            "/line",
        ),
        (
            "/v1/simulate",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "source": {"position_m": [0,0,0], "moment_am2": [1,0,0]}, "stations": [{"position_m": [0.5,0,0]}]}),
            "/stations/0/position_m",
        ),
        (
            "/v1/simulate",
            json!({"source": {"position_m": [0,0,0], "moment_am2": [1,0,0]}, "stations": []}),
            "/gradiometer",
        ),
        (
            "/v1/calibrate",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "position_m": [20,20,100], "rotations": [{"heading_deg": 0, "readings_nt": [[0,0,0],[0,0,0],[0,0,0],[0,0,0]]}]}),
            "/rotations",
        ),
        (
            "/v1/calibrate",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "position_m": [20,20,100], "rotations": [], "model": "quadratic"}),
            "/model",
        ),
        (
            "/v1/calibrate",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "position_m": [20,20,100], "rotations": [{"heading_deg": 0, "readings_nt": [[0,0,0],[0,0,0],[0,0,0],[0,0,0]]}, {"heading_deg": 90, "readings_nt": [[0,0,0],[0,0,0],[0,0,0],[0,0,0]]}]}),
            "/rotations",
        ),
    ];
    for (path, body, pointer) in cases {
        let resp = app.post_json(path, &body).await;
        assert_eq!(resp.status().as_u16(), 422, "{path} {body}");
        let p: Problem = resp.json().await.unwrap();
        assert!(
            p.errors.iter().any(|e| e.pointer == pointer
                || (pointer.is_empty() && e.detail.contains("unknown field"))),
            "{path} {body}: expected {pointer}, got {:?}",
            p.errors
        );
    }
}

#[tokio::test]
async fn malformed_bodies_are_400_and_wrong_types_415() {
    let app = spawn_app().await;
    for path in ["/v1/simulate", "/v1/localize", "/v1/calibrate"] {
        let p = problem(
            app.post_raw(path, "application/json", b"{\"gradiometer\": ".to_vec())
                .await,
            400,
        )
        .await;
        assert!(p.detail.contains("JSON"));
        problem(
            app.post_raw(path, "application/json", b"[1e999]".to_vec())
                .await,
            400,
        )
        .await;
        problem(
            app.post_raw(path, "application/x-protobuf", vec![0xff, 0xff, 0xff])
                .await,
            400,
        )
        .await;
        problem(
            app.post_raw(path, "text/plain", b"hello".to_vec()).await,
            415,
        )
        .await;
    }
    // An empty protobuf message decodes, and fails validation by name.
    let p = problem(
        app.post_raw("/v1/localize", "application/x-protobuf", vec![])
            .await,
        422,
    )
    .await;
    assert!(pointers(&p).contains(&"/gradiometer"));
}

#[tokio::test]
async fn limits_are_named() {
    let app = spawn_with(|c| {
        c.max_body_bytes = 4096;
        c.max_samples = 5;
        c.max_rotations = 3;
    })
    .await;
    let big = vec![b' '; 10_000];
    let p = problem(
        app.post_raw("/v1/localize", "application/json", big).await,
        413,
    )
    .await;
    assert!(p.detail.contains("--max-body-bytes"));
    let mut body = twenty_samples();
    body["samples"] = json!(body["samples"].as_array().unwrap()[..6].to_vec());
    let p = problem(app.post_json("/v1/localize", &body).await, 422).await;
    assert!(p.errors[0].detail.contains("--max-samples"), "{p:?}");
    let req = paper_line(0.0, 6);
    let p = problem(app.post_json("/v1/simulate", &req).await, 422).await;
    assert_eq!(pointers(&p), vec!["/line/points"]);
}

#[tokio::test]
async fn grpc_stream_errors_are_invalid_argument() {
    let app = spawn_app().await;
    let mut client = app.grpc().await;
    // Samples before any config.
    let msgs = vec![pb::LocalizeStreamRequest {
        kind: Some(pb::localize_stream_request::Kind::Samples(
            pb::SampleBatch {
                samples: vec![],
                columns: None,
            },
        )),
    }];
    let mut out = client
        .localize_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let err = out.message().await.unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    assert!(err.message().contains("first message must be a config"));
    // A bad config names its field.
    let cfg = pb::StreamConfig {
        gradiometer: Some(pb::Gradiometer {
            half_baseline_m: -1.0,
            sensor_offsets_m: vec![],
        }),
        method: "euler".into(),
        background_nt: None,
        sigma_nt: None,
    };
    let msgs = vec![pb::LocalizeStreamRequest {
        kind: Some(pb::localize_stream_request::Kind::Config(cfg)),
    }];
    let mut out = client
        .localize_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let err = out.message().await.unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    assert!(
        err.message()
            .contains("/config/gradiometer/half_baseline_m"),
        "{}",
        err.message()
    );
}
