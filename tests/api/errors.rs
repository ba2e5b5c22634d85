//! Bad input: a 4xx problem (or INVALID_ARGUMENT) naming the field, never a 500.
use crate::helpers::*;
use magtensor::codec::problem::Problem;
use magtensor::jobs::survey::Method;
use magtensor::wire::client::request;
use magtensor::wire::pb;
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
    json!({"gradiometer": {"half_baseline_m": 0.5}, "background": {"mode": "none"}, "samples": s})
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
            &json!({"gradiometer": g, "background": {"mode": "none"}, "sample_columns": c}),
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
            &json!({"gradiometer": g, "background": {"mode": "none"}, "sample_columns": cols(0)}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/sample_columns"]);
    // A non-finite value over protobuf, named by its index in its column.
    let mut req = localize_request(vec![], nominal_gradiometer(), Method::Euler, false);
    req.sample_columns = Some(magtensor::jobs::columns::SampleColumns {
        position_m: vec![1.0; 9].into(),
        heading_deg: Default::default(),
        readings_nt: vec![2.0; 36].into(),
        attitude_deg: Default::default(),
        line: Default::default(),
        time_s: Default::default(),
    });
    let mut msg = request::localize(&req);
    if let Some(pb::localize_request::Input::SampleColumns(c)) = msg.input.as_mut() {
        c.readings_nt.make_mut()[29] = f64::INFINITY;
        c.position_m.make_mut()[4] = f64::NAN;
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
            heading_deg: Some(0.0),
            attitude_deg: None,
            readings_nt: [[1.0, 2.0, 3.0]; 4],
            line: None,
            time_s: None,
        });
    }
    let mut msg = request::localize(&req);
    request::samples_mut(&mut msg)[17].readings_nt[2].y = f64::NAN;
    request::samples_mut(&mut msg)[3].heading_deg = f64::INFINITY;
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
    // Over gRPC: INVALID_ARGUMENT with the same detail, and the same pointers as
    // google.rpc.BadRequest field violations.
    let err = app.grpc().await.localize(msg).await.unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    assert!(
        err.message()
            .contains("/samples/17/readings_nt/2/1: must be a finite number"),
        "{}",
        err.message()
    );
    use tonic_types::StatusExt;
    let bad = err.get_details_bad_request().expect("a BadRequest detail");
    let fields: Vec<(&str, &str)> = bad
        .field_violations
        .iter()
        .map(|v| (v.field.as_str(), v.description.as_str()))
        .collect();
    assert_eq!(
        fields,
        vec![
            ("/samples/3/heading_deg", "must be a finite number"),
            ("/samples/17/readings_nt/2/1", "must be a finite number")
        ]
    );
    // Three readings instead of four, in protobuf.
    let mut msg = request::localize(&req);
    request::samples_mut(&mut msg)[5].readings_nt.pop();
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
        c.limits.max_body_bytes = 4096;
        c.limits.max_samples = 5;
        c.limits.max_rotations = 3;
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
    let msgs = vec![request::batch(&[])];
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
            ..Default::default()
        }),
        method: pb::Method::Euler as i32,
        background_nt: None,
        sigma_nt: None,
        max_relative_error: Some(-1.0),
        background: None,
        noise: None,
        min_p_value: Some(2.0),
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
    assert!(
        err.message().contains("/config/max_relative_error"),
        "{}",
        err.message()
    );
    assert!(
        err.message().contains("/config/min_p_value"),
        "{}",
        err.message()
    );
}

/// A raw HTTP/1.1 request with a chunked body (no Content-Length): the status and the body.
async fn chunked_post(app: &TestApp, path: &str, body: &[u8], chunk: usize) -> (u16, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(app.addr).await.unwrap();
    let mut req = format!(
        "POST {path} HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\n\
         transfer-encoding: chunked\r\nconnection: close\r\n\r\n"
    )
    .into_bytes();
    for part in body.chunks(chunk) {
        req.extend(format!("{:x}\r\n", part.len()).into_bytes());
        req.extend_from_slice(part);
        req.extend_from_slice(b"\r\n");
    }
    req.extend_from_slice(b"0\r\n\r\n");
    // The server may answer 413 and close before it has read everything.
    let _ = s.write_all(&req).await;
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out).await;
    let text = String::from_utf8_lossy(&out).to_string();
    let status = text.get(9..12).and_then(|c| c.parse().ok()).unwrap_or(0);
    (status, text)
}

#[tokio::test]
async fn a_body_in_many_chunks_is_read_whole_and_held_to_the_limit() {
    let app = spawn_with(|c| c.limits.max_body_bytes = 64 * 1024).await;
    let req = localize_request(
        samples_of(
            &app.post_json("/v1/simulate", &paper_line(0.0, 30))
                .await
                .json()
                .await
                .unwrap(),
        ),
        nominal_gradiometer(),
        Method::Euler,
        false,
    );
    let body = serde_json::to_vec(&req).unwrap();
    assert!(body.len() > 8 * 1024 && body.len() < 64 * 1024);
    let whole: Value = app
        .post_json("/v1/localize", &req)
        .await
        .json()
        .await
        .unwrap();
    // 97-byte chunks: the body arrives in many frames and is joined.
    let (status, text) = chunked_post(&app, "/v1/localize", &body, 97).await;
    assert_eq!(status, 200, "{text}");
    let answer = text.split("\r\n\r\n").nth(1).unwrap_or("");
    let got: Value = serde_json::from_str(answer).unwrap();
    assert_eq!(got, whole);
    // Over the limit with no Content-Length to refuse it by: 413 once the limit is passed.
    let big = vec![b' '; 70 * 1024];
    let (status, text) = chunked_post(&app, "/v1/localize", &big, 4096).await;
    assert_eq!(status, 413, "{text}");
    assert!(text.contains("--max-body-bytes"));
}

#[tokio::test]
async fn a_valid_body_with_anything_after_it_is_malformed() {
    let app = spawn_app().await;
    let sim = serde_json::to_vec(&paper_line(0.0, 4)).unwrap();
    let cal = serde_json::to_vec(&rotation_request(
        0.005,
        Some(paper_source()),
        magtensor::jobs::calibrate::Model::Exact,
    ))
    .unwrap();
    let loc = include_bytes!("../../examples/localize.json").to_vec();
    // A large body (over 1 MiB) goes through the parallel parse first.
    let mut big: Value = serde_json::from_slice(&loc).unwrap();
    let sample = big["samples"][0].clone();
    big["samples"] = Value::Array(vec![sample; 6000]);
    let big = serde_json::to_vec(&big).unwrap();
    assert!(big.len() > 1 << 20);
    for (path, body) in [
        ("/v1/simulate", sim),
        ("/v1/calibrate", cal),
        ("/v1/localize", loc),
        ("/v1/localize", big),
    ] {
        let ok = app.post_raw(path, "application/json", body.clone()).await;
        assert_eq!(ok.status(), 200, "{path}");
        for tail in [&b"{}"[..], b"x", b" 1", b"]"] {
            let mut bad = body.clone();
            bad.extend_from_slice(tail);
            let p = problem(app.post_raw(path, "application/json", bad).await, 400).await;
            assert!(p.detail.contains("trailing"), "{path}: {}", p.detail);
        }
    }
}

/// A blocking client that writes its whole body before it reads (as Python's urllib does)
/// reads the 413 problem: the server reads and discards the rest of a body over the limit
/// before answering, whether the body declares its length or comes in chunks.
#[tokio::test]
async fn a_client_that_writes_its_whole_body_first_reads_the_413() {
    let app = spawn_with(|c| c.limits.max_body_bytes = 1 << 20).await;
    let addr = app.addr;
    for chunked in [false, true] {
        let (wrote, status, text) = tokio::task::spawn_blocking(move || {
            use std::io::{Read, Write};
            // 32 MiB: far more than the loopback socket buffers take before the server reads.
            let body = vec![b' '; 32 << 20];
            let mut req = String::from(
                "POST /v1/localize HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\n\
                 connection: close\r\n",
            )
            .into_bytes();
            if chunked {
                req.extend_from_slice(b"transfer-encoding: chunked\r\n\r\n");
                for part in body.chunks(1 << 16) {
                    req.extend(format!("{:x}\r\n", part.len()).into_bytes());
                    req.extend_from_slice(part);
                    req.extend_from_slice(b"\r\n");
                }
                req.extend_from_slice(b"0\r\n\r\n");
            } else {
                req.extend(format!("content-length: {}\r\n\r\n", body.len()).into_bytes());
                req.extend_from_slice(&body);
            }
            let mut s = std::net::TcpStream::connect(addr).unwrap();
            let wrote = s.write_all(&req).map_err(|e| e.to_string());
            let mut out = Vec::new();
            let _ = s.read_to_end(&mut out);
            let text = String::from_utf8_lossy(&out).to_string();
            let status: u16 = text.get(9..12).and_then(|c| c.parse().ok()).unwrap_or(0);
            (wrote, status, text)
        })
        .await
        .unwrap();
        assert_eq!(wrote, Ok(()), "chunked {chunked}: the write failed");
        assert_eq!(status, 413, "chunked {chunked}: {text}");
        assert!(text.contains("--max-body-bytes"), "{text}");
    }
}

/// Finite numbers that overflow on the way are refused as outside any physical range, naming
/// the field they came from; and a whole number written as a float (JSON Schema's `integer`)
/// is taken as the count it is.
#[tokio::test]
async fn numbers_that_overflow_are_named_and_whole_floats_are_counts() {
    let app = spawn_app().await;
    let line = |start: f64, end: f64, points: Value| {
        json!({
            "gradiometer": {"half_baseline_m": 0.5},
            "source": {"position_m": [0, 0, 0], "moment_am2": [0, 0, 1e6]},
            "line": {"start_m": [start, 20, 100], "end_m": [end, 20, 100], "points": points},
            "noise": {"sigma_nt": 0.01, "seed": 7.0},
        })
    };
    let p = problem(
        app.post_json("/v1/simulate", &line(-1.7e308, 1.7e308, json!(3)))
            .await,
        422,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/line"]);
    assert!(
        p.errors[0].detail.contains("outside any physical range"),
        "{p:?}"
    );
    let ok: Value = app
        .post_json("/v1/simulate", &line(-10.0, 10.0, json!(5.0)))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(ok["samples"].as_array().map(Vec::len), Some(5));
    let p = problem(
        app.post_json("/v1/simulate", &line(-10.0, 10.0, json!(5.5)))
            .await,
        422,
    )
    .await;
    assert_eq!(pointers(&p), vec!["/line/points"]);
}

/// Every invalid field of a job's request has the job's title, whether the decoder (an unknown
/// field, a wrong type) or the job's checks (a range) found it.
#[tokio::test]
async fn one_title_per_job_for_every_invalid_field() {
    let app = spawn_app().await;
    for (job, unknown, range) in [
        (
            "localize",
            {
                let mut b = twenty_samples();
                b["colour"] = json!("red");
                b
            },
            {
                let mut b = twenty_samples();
                b["gradiometer"]["half_baseline_m"] = json!(-1.0);
                b
            },
        ),
        (
            "simulate",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "source": {"position_m": [0, 0, 0], "moment_am2": [1, 0, 0]}, "stations": [], "colour": 1}),
            json!({"gradiometer": {"half_baseline_m": -0.5}, "source": {"position_m": [0, 0, 0], "moment_am2": [1, 0, 0]}, "line": {"start_m": [-1, 0, 1], "end_m": [1, 0, 1], "points": 3}}),
        ),
        (
            "calibrate",
            json!({"gradiometer": {"half_baseline_m": 0.5}, "rotations": "many"}),
            json!({"gradiometer": {"half_baseline_m": -0.5}, "rotations": []}),
        ),
    ] {
        let want = format!("invalid {job} request");
        for body in [unknown, range] {
            let p = problem(app.post_json(&format!("/v1/{job}"), &body).await, 422).await;
            assert_eq!(p.title, want, "{body}: {}", p.detail);
        }
    }
}

/// A NaN or an Infinity in a JSON body (Python's json and numpy write them) is named as such,
/// with its line, column and field.
#[tokio::test]
async fn a_nan_in_a_json_body_is_named_with_where_it_stands() {
    let app = spawn_app().await;
    for (word, said) in [
        ("NaN", "NaN"),
        ("Infinity", "Infinity"),
        ("-Infinity", "Infinity"),
    ] {
        let mut body = twenty_samples();
        body["samples"][3]["readings_nt"][1][2] = json!(123456.5);
        let text = body.to_string().replace("123456.5", word);
        let column = text.find(word).unwrap() + 1;
        let p = problem(
            app.post_raw("/v1/localize", "application/json", text.into_bytes())
                .await,
            400,
        )
        .await;
        assert!(
            p.detail.contains(&format!("{said} at line 1 column")),
            "{word}: {}",
            p.detail
        );
        assert!(
            p.detail.contains("JSON has no NaN or Infinity"),
            "{}",
            p.detail
        );
        assert!(
            p.detail.contains("/samples/3/readings_nt/1/2"),
            "{word}: {}",
            p.detail
        );
        // The column is the word's (or the letter after its sign).
        let at = p
            .detail
            .split("column ")
            .nth(1)
            .and_then(|r| r.split(',').next())
            .and_then(|c| c.trim_end_matches(':').parse::<usize>().ok())
            .unwrap();
        assert!(at == column || at == column + 1, "{word}: {at} vs {column}");
    }
    // Not every syntax error is a NaN.
    let p = problem(
        app.post_raw(
            "/v1/localize",
            "application/json",
            b"{\"samples\": [}".to_vec(),
        )
        .await,
        400,
    )
    .await;
    assert!(!p.detail.contains("NaN"), "{}", p.detail);
}
