//! The memory budget (`--max-inflight-bytes`): a job is admitted by the bytes it will hold —
//! its body times its job's measured hold per byte, or what its request asks for — and refused
//! at once past the budget, before its body is read where its length is declared.
use crate::helpers::*;
use magtensor::jobs::localize::LocalizeRequest;
use magtensor::jobs::survey::Method;
use magtensor::wire::client::request;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// A localize body of `n` samples by Euler (JSON).
fn localize_body(n: usize) -> Vec<u8> {
    let mut req: LocalizeRequest =
        serde_json::from_str(include_str!("../../examples/localize.json")).unwrap();
    req.method = Method::Euler;
    req.samples = vec![req.samples[0]; n];
    serde_json::to_vec(&req).unwrap()
}

/// Wait until the server has given back every hold (an answer's hold goes with its body).
async fn given_back(app: &TestApp) -> usize {
    for _ in 0..100 {
        if app.budget.held() == 0 {
            return 0;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    app.budget.held()
}

#[tokio::test]
async fn jobs_are_admitted_by_the_bytes_they_will_hold() {
    const BUDGET: usize = 4 << 20;
    let app = spawn_with(|c| c.max_inflight_bytes = Some(BUDGET)).await;
    assert_eq!(app.budget.limit(), BUDGET);
    let body = localize_body(3_000);
    let size = body.len();
    assert!((400_000..1_300_000).contains(&size), "{size}");
    // A JSON localize body holds three bytes a byte (Job::HELD_PER_BODY_BYTE): it fits.
    let ok = app
        .post_raw("/v1/localize", "application/json", body.clone())
        .await;
    assert_eq!(ok.status(), 200);
    let _ = ok.bytes().await.unwrap();
    assert_eq!(
        given_back(&app).await,
        0,
        "the hold is given back with the answer"
    );
    // While others hold all but a megabyte, the same body is refused at once, to be retried.
    let others = app.budget.hold("test", BUDGET - (1 << 20)).unwrap();
    let busy = app
        .post_raw("/v1/localize", "application/json", body.clone())
        .await;
    assert_eq!(busy.status(), 503);
    assert_eq!(busy.headers()["retry-after"], "1");
    let problem: serde_json::Value = busy.json().await.unwrap();
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains("--max-inflight-bytes"),
        "{problem}"
    );
    // Over gRPC, RESOURCE_EXHAUSTED.
    let mut client = magtensor::wire::pb::magtensor_service_client::MagtensorServiceClient::new(
        app.channel().await,
    );
    let req: LocalizeRequest = serde_json::from_slice(&body).unwrap();
    let status = client
        .localize(request::localize(&req))
        .await
        .expect_err("no room");
    assert_eq!(status.code(), tonic::Code::ResourceExhausted);
    drop(others);
    let again = app.post_raw("/v1/localize", "application/json", body).await;
    assert_eq!(again.status(), 200);
    let _ = again.bytes().await.unwrap();
    // A body whose job would hold more than the whole budget can never run: 413.
    let big = localize_body(8_000);
    assert!(3 * big.len() > BUDGET);
    let r = app.post_raw("/v1/localize", "application/json", big).await;
    assert_eq!(r.status(), 413);
    // A simulation holds by its stations, not its small body (4,500 bytes a station):
    // 2,000 stations are 9 MB.
    let mut sim = paper_line(0.0, 2_000);
    sim.skip_estimates = true;
    let r = app
        .post_raw(
            "/v1/simulate",
            "application/json",
            serde_json::to_vec(&sim).unwrap(),
        )
        .await;
    assert_eq!(r.status(), 413);
    sim.line.as_mut().unwrap().points = 500;
    let r = app
        .post_raw(
            "/v1/simulate",
            "application/json",
            serde_json::to_vec(&sim).unwrap(),
        )
        .await;
    assert_eq!(r.status(), 200);
    let _ = r.bytes().await.unwrap();
    assert_eq!(given_back(&app).await, 0);
}

/// A declared body past the budget is refused before it is sent: a client that waits for
/// `100 Continue` reads the 503 without sending a byte of its body.
#[tokio::test]
async fn a_declared_body_past_the_budget_is_refused_before_it_is_read() {
    let app = spawn_with(|c| c.max_inflight_bytes = Some(1 << 20)).await;
    let mut s = tokio::net::TcpStream::connect(app.addr).await.unwrap();
    // 400 kB of JSON hold 1.2 MB: more than the whole budget, 413 at once.
    let head = "POST /v1/localize HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\n\
                content-length: 400000\r\nexpect: 100-continue\r\n\r\n";
    s.write_all(head.as_bytes()).await.unwrap();
    let mut answer = vec![0u8; 4096];
    let n = tokio::time::timeout(Duration::from_secs(5), s.read(&mut answer))
        .await
        .expect("an answer without the body")
        .unwrap();
    let text = String::from_utf8_lossy(&answer[..n]);
    assert!(text.starts_with("HTTP/1.1 413"), "{text}");
    assert!(!text.contains("100 Continue"), "{text}");
}
