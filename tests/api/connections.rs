//! Slow and idle clients: a connection that sends half a head, says nothing, trickles its body
//! or sits idle is cut off by its deadline; past the connection cap new connections are closed
//! while the open ones are served. Driven over raw sockets, as such a client would.
use crate::helpers::{TestApp, spawn_with};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

const GET_HEALTHZ: &[u8] = b"GET /healthz HTTP/1.1\r\nhost: test\r\n\r\n";

/// Read until the peer closes (Ok(0)) or resets, at most `limit`; what was read, and whether
/// the connection ended within the limit.
async fn read_to_close(s: &mut TcpStream, limit: Duration) -> (Vec<u8>, bool) {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + limit;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, s.read(&mut buf)).await {
            Err(_) => return (out, false),
            Ok(Ok(0)) | Ok(Err(_)) => return (out, true),
            Ok(Ok(n)) => out.extend_from_slice(&buf[..n]),
        }
    }
}

/// One whole HTTP/1.1 answer to `GET /healthz` on an open connection: its status line.
async fn healthz_on(s: &mut TcpStream) -> String {
    s.write_all(GET_HEALTHZ).await.unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    // /healthz answers a small JSON object with a content-length: read until it is all in.
    while !(got.windows(4).any(|w| w == b"\r\n\r\n") && got.ends_with(b"}")) {
        let n = tokio::time::timeout(Duration::from_secs(5), s.read(&mut buf))
            .await
            .expect("an answer within 5 s")
            .unwrap();
        assert!(
            n > 0,
            "closed before answering: {:?}",
            String::from_utf8_lossy(&got)
        );
        got.extend_from_slice(&buf[..n]);
    }
    let text = String::from_utf8_lossy(&got).to_string();
    text.lines().next().unwrap_or_default().to_string()
}

async fn connect(app: &TestApp) -> TcpStream {
    TcpStream::connect(app.addr).await.unwrap()
}

#[tokio::test]
async fn a_half_sent_request_line_is_cut_after_the_header_timeout() {
    let app = spawn_with(|c| {
        c.connections.header_timeout = 0.3;
        c.connections.idle_timeout = 60.0;
    })
    .await;
    let mut slow = connect(&app).await;
    let start = Instant::now();
    slow.write_all(b"GET /healthz HT").await.unwrap();
    let (answer, closed) = read_to_close(&mut slow, Duration::from_secs(10)).await;
    let lived = start.elapsed();
    assert!(closed, "a half-sent head was held for 10 s");
    assert!(answer.is_empty(), "{:?}", String::from_utf8_lossy(&answer));
    assert!(
        lived >= Duration::from_millis(250),
        "cut after {lived:?}, before its 0.3 s were up"
    );
    // Meanwhile the server serves others.
    let mut other = connect(&app).await;
    assert_eq!(healthz_on(&mut other).await, "HTTP/1.1 200 OK");
}

#[tokio::test]
async fn a_connection_that_says_nothing_is_cut_after_the_header_timeout() {
    let app = spawn_with(|c| c.connections.header_timeout = 0.3).await;
    let mut silent = connect(&app).await;
    let start = Instant::now();
    let (_, closed) = read_to_close(&mut silent, Duration::from_secs(10)).await;
    assert!(closed, "a silent connection was held for 10 s");
    assert!(start.elapsed() >= Duration::from_millis(250));
}

/// The header clock runs only while a head is being received: a keep-alive connection waits
/// for its next request for the idle timeout, which is longer.
#[tokio::test]
async fn a_keep_alive_connection_waits_past_the_header_timeout_until_it_is_idle() {
    let app = spawn_with(|c| {
        c.connections.header_timeout = 0.2;
        c.connections.idle_timeout = 1.0;
    })
    .await;
    let mut s = connect(&app).await;
    assert_eq!(healthz_on(&mut s).await, "HTTP/1.1 200 OK");
    tokio::time::sleep(Duration::from_millis(600)).await;
    assert_eq!(
        healthz_on(&mut s).await,
        "HTTP/1.1 200 OK",
        "the connection was closed 0.6 s after its answer, within its 1 s idle timeout"
    );
    let answered = Instant::now();
    let (_, closed) = read_to_close(&mut s, Duration::from_secs(10)).await;
    let idle = answered.elapsed();
    assert!(closed, "an idle connection was held for 10 s");
    assert!(
        idle >= Duration::from_millis(900),
        "closed after {idle:?} idle, before its 1 s"
    );
}

#[tokio::test]
async fn a_trickled_body_is_answered_408_when_the_body_timeout_passes() {
    let app = spawn_with(|c| c.connections.body_timeout = 0.5).await;
    let mut s = connect(&app).await;
    s.write_all(
        b"POST /v1/localize HTTP/1.1\r\nhost: test\r\ncontent-type: application/json\r\ncontent-length: 1000\r\n\r\n{\"gradio",
    )
    .await
    .unwrap();
    let start = Instant::now();
    // One more byte every 100 ms: never the whole body.
    let mut answer = Vec::new();
    let mut buf = [0u8; 4096];
    while start.elapsed() < Duration::from_secs(10) {
        match tokio::time::timeout(Duration::from_millis(100), s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => break,
            Ok(Ok(n)) => answer.extend_from_slice(&buf[..n]),
            Err(_) => {
                if s.write_all(b" ").await.is_err() {
                    break;
                }
            }
        }
    }
    let text = String::from_utf8_lossy(&answer).to_lowercase();
    assert!(text.starts_with("http/1.1 408"), "{text}");
    assert!(text.contains("connection: close"), "{text}");
    assert!(text.contains("request body timed out"), "{text}");
    assert!(text.contains("--body-timeout"), "{text}");
    let took = start.elapsed();
    assert!(
        took >= Duration::from_millis(400) && took < Duration::from_secs(10),
        "answered after {took:?}"
    );
}

#[tokio::test]
async fn past_the_connection_cap_a_new_connection_is_closed_and_the_open_ones_are_served() {
    let app = spawn_with(|c| {
        c.connections.max_connections = Some(3);
        c.connections.header_timeout = 30.0;
        c.connections.idle_timeout = 30.0;
    })
    .await;
    // Three connections, each answered once so that the server has taken each of them.
    let mut open = Vec::new();
    for _ in 0..3 {
        let mut s = connect(&app).await;
        assert_eq!(healthz_on(&mut s).await, "HTTP/1.1 200 OK");
        open.push(s);
    }
    let mut fourth = connect(&app).await;
    let start = Instant::now();
    let _ = fourth.write_all(GET_HEALTHZ).await;
    let (answer, closed) = read_to_close(&mut fourth, Duration::from_secs(10)).await;
    assert!(
        closed && answer.is_empty(),
        "the fourth connection was served"
    );
    assert!(start.elapsed() < Duration::from_secs(5));
    // The open ones are still served.
    for s in &mut open {
        assert_eq!(healthz_on(s).await, "HTTP/1.1 200 OK");
    }
    // One closes: its slot goes to the next connection.
    drop(open.pop());
    let mut served = None;
    for _ in 0..50 {
        let mut s = connect(&app).await;
        let _ = s.write_all(GET_HEALTHZ).await;
        let (answer, _) = read_to_close(&mut s, Duration::from_millis(500)).await;
        if !answer.is_empty() {
            served = Some(String::from_utf8_lossy(&answer).to_string());
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let served = served.expect("a closed connection's slot was never given to a new one");
    assert!(served.starts_with("HTTP/1.1 200 OK"), "{served}");
}
