//! Operations: health, readiness, metrics, docs, request ids, the OpenAPI file, load shedding,
//! time limits and graceful shutdown.
use crate::helpers::*;
use magtensor::codec::problem::Problem;
use magtensor::jobs::survey::Method;
use std::time::Duration;

#[tokio::test]
async fn health_readiness_metrics_and_docs() {
    let app = spawn_app().await;
    let r = app.http.get(app.url("/healthz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let r = app.http.get(app.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let _ = app.post_json("/v1/simulate", &paper_line(0.0, 2)).await;
    let m = metrics_text(&app).await;
    assert!(
        m.contains("magtensor_http_requests_total{route=\"/v1/simulate\",status=\"200\"}"),
        "{m}"
    );
    assert!(m.contains("magtensor_http_request_duration_seconds_bucket"));
    assert!(m.contains("magtensor_job_samples_bucket{job=\"simulate\""));
    let docs = app.http.get(app.url("/docs/")).send().await.unwrap();
    assert_eq!(docs.status(), 200);
    assert!(docs.text().await.unwrap().contains("swagger"));
    let spec: serde_json::Value = app
        .http
        .get(app.url("/openapi.json"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(spec["paths"]["/v1/localize"]["post"].is_object());
    let nf = app.http.get(app.url("/nowhere")).send().await.unwrap();
    assert_eq!(nf.status(), 404);
    assert_eq!(nf.headers()["content-type"], "application/problem+json");
    let wrong = app.http.get(app.url("/v1/localize")).send().await.unwrap();
    assert_eq!(wrong.status(), 405);
}

#[tokio::test]
async fn request_ids_are_kept_or_made() {
    let app = spawn_app().await;
    let r = app
        .http
        .get(app.url("/healthz"))
        .header("x-request-id", "abc-123")
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["x-request-id"], "abc-123");
    let r = app.http.get(app.url("/healthz")).send().await.unwrap();
    assert_eq!(r.headers()["x-request-id"].len(), 36);
}

#[test]
fn committed_openapi_matches_the_code() {
    let committed =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json"))
            .unwrap();
    let generated = magtensor::http::openapi_json();
    assert!(
        committed.trim() == generated.trim(),
        "openapi/openapi.json is stale: run `cargo run --release -- openapi > openapi/openapi.json`"
    );
}

/// A job that keeps a worker busy for a while: nonlinear fits of many samples.
async fn slow_request(app: &TestApp, samples: usize) -> magtensor::jobs::localize::LocalizeRequest {
    let base = app.line_samples(0.005, 100).await;
    let many = (0..samples).map(|i| base[i % base.len()]).collect();
    localize_request(many, delta_h_gradiometer(0.005), Method::Nonlinear, false)
}

async fn wait_for_in_flight(app: &TestApp, n: usize) {
    for _ in 0..2000 {
        let h: serde_json::Value = app
            .http
            .get(app.url("/healthz"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if h["jobs_in_flight"].as_u64() == Some(n as u64) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    panic!("never saw {n} jobs in flight");
}

#[tokio::test]
async fn a_full_pool_sheds_at_once_with_retry_after() {
    let app = spawn_with(|c| {
        c.max_jobs = 1;
        c.workers = 1;
    })
    .await;
    let req = slow_request(&app, 40_000).await;
    let busy = {
        let (http, url, req) = (app.http.clone(), app.url("/v1/localize"), req.clone());
        tokio::spawn(async move { http.post(url).json(&req).send().await.unwrap().status() })
    };
    wait_for_in_flight(&app, 1).await;
    let r = app
        .post_json(
            "/v1/calibrate",
            &rotation_request(
                0.005,
                Some(paper_source()),
                magtensor::jobs::calibrate::Model::Exact,
            ),
        )
        .await;
    assert_eq!(r.status(), 503);
    assert_eq!(r.headers()["retry-after"], "1");
    let p: Problem = r.json().await.unwrap();
    assert!(p.detail.contains("--max-jobs"));
    // Busy is not unready: the replica stays in its service.
    let ready = app.http.get(app.url("/readyz")).send().await.unwrap();
    assert_eq!(ready.status(), 200);
    let grpc = app
        .grpc()
        .await
        .calibrate(magtensor::wire::client::request::calibrate(
            &rotation_request(0.005, None, magtensor::jobs::calibrate::Model::Exact),
        ))
        .await;
    assert_eq!(grpc.unwrap_err().code(), tonic::Code::ResourceExhausted);
    assert_eq!(busy.await.unwrap(), 200);
    let m = metrics_text(&app).await;
    assert!(m.contains("magtensor_jobs_rejected_total"), "{m}");
    // Served normally again.
    let r = app.post_json("/v1/simulate", &paper_line(0.0, 2)).await;
    assert_eq!(r.status(), 200);
}

#[tokio::test]
async fn a_job_past_its_time_limit_is_stopped() {
    let app = spawn_with(|c| {
        c.request_timeout = 0.02;
        c.workers = 1;
    })
    .await;
    let req = slow_request(&app, 200_000).await;
    let r = app.post_json("/v1/localize", &req).await;
    assert_eq!(r.status(), 503);
    let p: Problem = r.json().await.unwrap();
    assert_eq!(p.title, "request timed out");
}

#[tokio::test]
async fn shutdown_lets_an_in_flight_request_finish() {
    let mut app = spawn_with(|c| c.workers = 1).await;
    let req = slow_request(&app, 20_000).await;
    let inflight = {
        let (http, url) = (app.http.clone(), app.url("/v1/localize"));
        tokio::spawn(async move {
            let r = http.post(url).json(&req).send().await.unwrap();
            (
                r.status(),
                r.json::<magtensor::jobs::localize::LocalizeResponse>()
                    .await
                    .unwrap()
                    .estimates
                    .len(),
            )
        })
    };
    wait_for_in_flight(&app, 1).await;
    app.shutdown();
    let (status, n) = inflight.await.unwrap();
    assert_eq!(status, 200);
    assert_eq!(n, 20_000);
    let server = app.server.take().unwrap();
    server.await.unwrap().unwrap();
    // And the port no longer answers.
    assert!(app.http.get(app.url("/healthz")).send().await.is_err());
}

#[tokio::test]
async fn the_idle_hook_runs_once_after_jobs_and_not_before() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let calls = Arc::new(AtomicUsize::new(0));
    let config = magtensor::config::ServeConfig::with_listen("127.0.0.1:0".parse().unwrap());
    let seen = calls.clone();
    let app = magtensor::startup::Application::build(&config)
        .await
        .unwrap()
        .on_idle(move || {
            seen.fetch_add(1, Ordering::SeqCst);
        });
    let addr = app.local_addr().unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(app.run_until(async move {
        let _ = rx.await;
    }));
    // The upkeep task ticks at once and then every 5 s: nothing has run yet.
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(calls.load(Ordering::SeqCst), 0);
    let r = reqwest::Client::new()
        .post(format!("http://{addr}/v1/simulate"))
        .json(&paper_line(0.005, 8))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    // The next tick sees a job since the last look and none running: one call; later ticks,
    // with no new job, none.
    tokio::time::sleep(Duration::from_millis(10_500)).await;
    assert_eq!(calls.load(Ordering::SeqCst), 1);
    let _ = tx.send(());
    let _ = server.await;
}

/// With `--shutdown-delay`, SIGTERM makes `/readyz` 503 at once while requests are still
/// served; once the delay is over the port closes.
#[tokio::test]
async fn the_shutdown_delay_serves_while_not_ready_then_closes() {
    let mut app = spawn_with(|c| c.shutdown_delay = 1.5).await;
    assert_eq!(
        app.http
            .get(app.url("/readyz"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    app.shutdown();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let ready = app.http.get(app.url("/readyz")).send().await.unwrap();
    assert_eq!(ready.status(), 503);
    let h: serde_json::Value = ready.json().await.unwrap();
    assert_eq!(h["status"], "shutting down");
    // A new connection is still accepted and a job still runs.
    let fresh = reqwest::Client::new();
    let r = fresh
        .post(app.url("/v1/simulate"))
        .json(&paper_line(0.0, 2))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let server = app.server.take().unwrap();
    tokio::time::timeout(Duration::from_secs(5), server)
        .await
        .expect("the server stops after the delay")
        .unwrap()
        .unwrap();
    assert!(
        reqwest::Client::new()
            .get(app.url("/healthz"))
            .send()
            .await
            .is_err()
    );
}

/// A gRPC call is counted once, in `magtensor_grpc_requests_total` with its gRPC status, and
/// not also as an HTTP request with status 200.
#[tokio::test]
async fn grpc_calls_are_counted_once_with_their_status() {
    let app = spawn_app().await;
    let mut bad = magtensor::wire::client::request::localize(&localize_request(
        vec![],
        nominal_gradiometer(),
        Method::Euler,
        false,
    ));
    bad.method = 77;
    let before = metric(
        &app,
        "magtensor_grpc_requests_total{method=\"Localize\",code=\"InvalidArgument\"}",
    )
    .await;
    let err = app.grpc().await.localize(bad).await.unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    let after = metric(
        &app,
        "magtensor_grpc_requests_total{method=\"Localize\",code=\"InvalidArgument\"}",
    )
    .await;
    assert_eq!(after - before, 1.0);
    let text = metrics_text(&app).await;
    assert!(!text.contains("route=\"/magtensor.v1"), "{text}");
}

/// The value of one series in `/metrics` (0 when absent).
async fn metric(app: &TestApp, series: &str) -> f64 {
    let text = metrics_text(app).await;
    text.lines()
        .find_map(|l| l.strip_prefix(series))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0.0)
}

/// Every property of every schema in the OpenAPI document has a description (the units and
/// frames live there), the protobuf bodies are binary strings, the examples are the bodies in
/// `examples/`, and a 503 declares its Retry-After.
#[test]
fn the_openapi_document_describes_every_property() {
    let doc: serde_json::Value = serde_json::from_str(&magtensor::http::openapi_json()).unwrap();
    let schemas = doc["components"]["schemas"].as_object().unwrap();
    let mut missing = vec![];
    let mut total = 0;
    for (name, schema) in schemas {
        for (field, p) in schema["properties"].as_object().into_iter().flatten() {
            total += 1;
            if p["description"].as_str().is_none_or(str::is_empty) {
                missing.push(format!("{name}.{field}"));
            }
        }
    }
    assert!(total > 100, "{total} properties");
    assert!(missing.is_empty(), "no description: {missing:?}");
    assert_eq!(schemas["Protobuf"]["type"], "string");
    assert_eq!(schemas["Protobuf"]["format"], "binary");
    for (path, file) in [
        ("/v1/simulate", "simulate.json"),
        ("/v1/localize", "localize.json"),
        ("/v1/calibrate", "calibrate.json"),
    ] {
        let op = &doc["paths"][path]["post"];
        let examples = op["requestBody"]["content"]["application/json"]["examples"]
            .as_object()
            .unwrap();
        let want: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(format!("{}/examples/{file}", env!("CARGO_MANIFEST_DIR")))
                .unwrap(),
        )
        .unwrap();
        assert_eq!(examples.values().next().unwrap()["value"], want, "{path}");
        assert!(op["responses"]["503"]["headers"]["Retry-After"].is_object());
        assert!(op["responses"]["200"]["headers"]["x-request-id"].is_object());
        assert_eq!(
            op["requestBody"]["content"]["application/x-protobuf"]["schema"]["$ref"],
            "#/components/schemas/Protobuf"
        );
    }
}

/// `magtensor health` exits 0 against a live server, 1 against a closed port and against a
/// server whose /healthz is not 200 (a stand-in that answers 503), naming why.
#[tokio::test]
async fn the_health_command_exits_by_the_healthz_answer() {
    use std::io::{Read, Write};
    let app = spawn_app().await;
    let bin = env!("CARGO_BIN_EXE_magtensor");
    let run = |addr: String| {
        tokio::task::spawn_blocking(move || {
            std::process::Command::new(bin)
                .args(["health", "--addr", &addr, "--timeout", "2"])
                .output()
                .unwrap()
        })
    };
    let ok = run(app.addr.to_string()).await.unwrap();
    assert!(ok.status.success(), "{ok:?}");
    // --grpc asks grpc.health.v1: the server, our service, and a service it does not have.
    let grpc = |addr: String, service: &'static str| {
        tokio::task::spawn_blocking(move || {
            std::process::Command::new(bin)
                .args(["health", "--grpc", "--addr", &addr, "--timeout", "2"])
                .args(["--service", service])
                .output()
                .unwrap()
        })
    };
    for service in ["", "magtensor.v1.MagtensorService"] {
        let out = grpc(app.addr.to_string(), service).await.unwrap();
        assert!(out.status.success(), "{service:?}: {out:?}");
    }
    let out = grpc(app.addr.to_string(), "no.such.Service").await.unwrap();
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("NotFound"),
        "{out:?}"
    );
    // A closed port.
    let closed = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = closed.local_addr().unwrap().to_string();
    drop(closed);
    let out = run(addr).await.unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unhealthy"));
    // A server that is up but not healthy.
    let sick = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = sick.local_addr().unwrap().to_string();
    let stand_in = std::thread::spawn(move || {
        let (mut s, _) = sick.accept().unwrap();
        let mut buf = [0u8; 512];
        let _ = s.read(&mut buf).unwrap();
        s.write_all(b"HTTP/1.1 503 Service Unavailable\r\ncontent-length: 0\r\n\r\n")
            .unwrap();
    });
    let out = run(addr).await.unwrap();
    stand_in.join().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("503"),
        "{out:?}"
    );
}
