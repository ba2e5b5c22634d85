//! What the service adds to a request in process: the full router (request id, trace, metrics,
//! negotiation, the job) driven with `tower::ServiceExt::oneshot`, no sockets. `GET /healthz`
//! against a one-sample Euler `localize`, the pair the small-request ratio of BENCHMARKS.md
//! compares over HTTP.

use axum::body::Body;
use axum::http::Request;
use criterion::{Criterion, criterion_group, criterion_main};
use magtensor::config::ServeConfig;
use magtensor::startup::Application;
use tower::ServiceExt;

fn small_body() -> String {
    let mut v: serde_json::Value =
        serde_json::from_str(include_str!("../examples/localize.json")).expect("example");
    v["method"] = serde_json::json!("euler");
    v.to_string()
}

fn service(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let config = ServeConfig::with_listen("127.0.0.1:0".parse().expect("addr"));
    let app = rt.block_on(Application::build(&config)).expect("app");
    let router = app.router();
    let body = small_body();
    let mut g = c.benchmark_group("service_in_process");
    // One request through the whole router, its status checked, its answer read whole.
    let one = |req: Request<Body>, status: u16| {
        rt.block_on(async {
            let resp = router.clone().oneshot(req).await.expect("infallible");
            assert_eq!(resp.status(), status);
            axum::body::to_bytes(resp.into_body(), usize::MAX)
                .await
                .expect("body")
        })
    };
    let post = || Request::post("/v1/localize").header("content-type", "application/json");
    g.bench_function("healthz", |b| {
        b.iter(|| {
            one(
                Request::get("/healthz").body(Body::empty()).expect("req"),
                200,
            )
        })
    });
    g.bench_function("localize_one_sample_euler", |b| {
        b.iter(|| one(post().body(Body::from(body.clone())).expect("req"), 200))
    });
    // As hyper hands a body to the handler: not there at the first poll (the handler waits
    // and is polled again), then in one frame.
    g.bench_function("localize_one_sample_euler_body_late", |b| {
        b.iter(|| {
            let req = post()
                .header("content-length", body.len().to_string())
                .body(Body::new(Late::new(body.clone())))
                .expect("req");
            one(req, 200)
        })
    });
    g.bench_function("localize_no_samples_422", |b| {
        let empty = r#"{"gradiometer":{"half_baseline_m":0.5},"samples":[]}"#;
        b.iter(|| one(post().body(Body::from(empty)).expect("req"), 422))
    });
    g.finish();
}

/// A body whose one frame is not ready at the first poll.
struct Late {
    data: Option<axum::body::Bytes>,
    polled: bool,
}

impl Late {
    fn new(s: String) -> Self {
        Self {
            data: Some(s.into()),
            polled: false,
        }
    }
}

impl http_body::Body for Late {
    type Data = axum::body::Bytes;
    type Error = std::convert::Infallible;

    fn poll_frame(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        if !self.polled {
            self.polled = true;
            cx.waker().wake_by_ref();
            return std::task::Poll::Pending;
        }
        std::task::Poll::Ready(self.data.take().map(|d| Ok(http_body::Frame::data(d))))
    }
}

/// The one-sample localize's own work, without the stack: the JSON body decoded into the
/// request, and the job run with its JSON answer written (what the service adds to a request
/// besides HTTP).
fn handler_parts(c: &mut Criterion) {
    use magtensor::codec::{Format, decode, run};
    use magtensor::jobs::localize::Localize;
    let body = axum::body::Bytes::from(small_body());
    let ctx = magtensor::jobs::JobContext::new(Default::default());
    let mut g = c.benchmark_group("localize_one_sample_parts");
    g.bench_function("decode_json", |b| {
        b.iter(|| decode::<Localize>(body.clone(), Format::Json).expect("decodes"))
    });
    let req = decode::<Localize>(body.clone(), Format::Json).expect("decodes");
    // Includes a clone of the request (tens of ns), the job takes it by value.
    g.bench_function("run_json_answer", |b| {
        b.iter(|| run::<Localize>(req.clone(), Format::Json, &ctx).expect("runs"))
    });
    g.finish();
}

criterion_group!(benches, service, handler_parts);
criterion_main!(benches);
