//! Slow clients, for the reliability check's slow-client phase: `--half N` connections that each
//! send half a request line and wait, and `--trickle M` that each send a whole head announcing
//! a 100 kB body and then one byte a second. Each connection, once the server closes it, is
//! opened again at once (as a slowloris attack does) until `--seconds` have passed. Prints one
//! JSON object: for each kind, the connections opened, those the server closed and how long
//! they lived (p50, p99, max), those still open at the end, and the statuses the server
//! answered (a trickled body's 408).
//!
//! ```sh
//! cargo run --release --example slowclients -- --addr 127.0.0.1:8080 --half 2000 --trickle 20 --seconds 40
//! ```
//! It prints `slow-clients-open` on stderr once every connection of the first round is open.
//! "still open at the end" counts connections the server had not closed when `--seconds` ended.

use serde_json::json;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::Mutex;

fn arg(args: &[String], name: &str, default: &str) -> String {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_else(|| default.to_string())
}

#[derive(Default)]
struct Tally {
    /// Connections whose TCP handshake completed (the server may close them at once).
    connected: u64,
    opened: u64,
    connect_failed: u64,
    /// Seconds each connection lived until the server closed it.
    lived_s: Vec<f64>,
    still_open: u64,
    statuses: BTreeMap<String, u64>,
}

#[derive(Clone, Copy)]
enum Kind {
    Half,
    Trickle,
}

const HALF: &[u8] = b"POST /v1/localize HT";
const TRICKLE_HEAD: &[u8] = b"POST /v1/localize HTTP/1.1\r\nhost: slow\r\ncontent-type: application/json\r\ncontent-length: 100000\r\n\r\n{";

/// One connection of `kind` until the server closes it or `end` comes: `Some(seconds lived,
/// status line)` when the server closed it, `None` when it was still open at the end.
async fn one(
    addr: &str,
    kind: Kind,
    end: Instant,
    tally: &Mutex<Tally>,
) -> Result<Option<(f64, String)>, ()> {
    let mut s = TcpStream::connect(addr).await.map_err(|_| ())?;
    tally.lock().await.connected += 1;
    let opened = Instant::now();
    let head = match kind {
        Kind::Half => HALF,
        Kind::Trickle => TRICKLE_HEAD,
    };
    if s.write_all(head).await.is_err() {
        return Ok(Some((opened.elapsed().as_secs_f64(), String::new())));
    }
    let mut got = Vec::new();
    let mut buf = [0u8; 2048];
    loop {
        let left = end.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(None);
        }
        let wait = match kind {
            Kind::Half => left,
            Kind::Trickle => left.min(Duration::from_secs(1)),
        };
        match tokio::time::timeout(wait, s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => {
                let text = String::from_utf8_lossy(&got);
                let status = text.lines().next().unwrap_or_default().to_string();
                return Ok(Some((opened.elapsed().as_secs_f64(), status)));
            }
            Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
            Err(_) => {
                if matches!(kind, Kind::Trickle) && s.write_all(b" ").await.is_err() {
                    return Ok(Some((opened.elapsed().as_secs_f64(), String::new())));
                }
            }
        }
    }
}

/// Keep one connection of `kind` open until `end`, opening it again each time it is closed.
async fn keep(addr: String, kind: Kind, end: Instant, tally: Arc<Mutex<Tally>>) {
    while Instant::now() < end {
        let outcome = one(&addr, kind, end, &tally).await;
        let mut t = tally.lock().await;
        match outcome {
            Err(()) => {
                t.connect_failed += 1;
                drop(t);
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
            Ok(None) => {
                t.opened += 1;
                t.still_open += 1;
            }
            Ok(Some((lived, status))) => {
                t.opened += 1;
                t.lived_s.push(lived);
                let status = if status.is_empty() {
                    "closed without an answer".to_string()
                } else {
                    status
                };
                *t.statuses.entry(status).or_default() += 1;
            }
        }
    }
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn summary(t: &mut Tally) -> serde_json::Value {
    let closed = t.lived_s.len();
    json!({
        "opened": t.opened,
        "connect_failed": t.connect_failed,
        "closed_by_server": closed,
        "still_open_at_end": t.still_open,
        "lived_s_p50": percentile(&mut t.lived_s, 0.5),
        "lived_s_p99": percentile(&mut t.lived_s, 0.99),
        "lived_s_max": percentile(&mut t.lived_s, 1.0),
        "statuses": t.statuses,
    })
}

#[tokio::main]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    let addr = arg(&args, "--addr", "127.0.0.1:8080");
    let half: usize = arg(&args, "--half", "2000").parse().unwrap_or(2000);
    let trickle: usize = arg(&args, "--trickle", "20").parse().unwrap_or(20);
    let seconds: f64 = arg(&args, "--seconds", "40").parse().unwrap_or(40.0);
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let (halves, trickles) = (
        Arc::new(Mutex::new(Tally::default())),
        Arc::new(Mutex::new(Tally::default())),
    );
    let mut tasks = Vec::new();
    for i in 0..half + trickle {
        let (kind, tally) = if i < half {
            (Kind::Half, halves.clone())
        } else {
            (Kind::Trickle, trickles.clone())
        };
        tasks.push(tokio::spawn(keep(addr.clone(), kind, end, tally)));
        if i % 100 == 99 {
            // Let the connections of this hundred open before the next.
            tokio::task::yield_now().await;
        }
    }
    // The first round is open when every connection has been opened once (or after 5 s).
    let first_round = Instant::now();
    while first_round.elapsed() < Duration::from_secs(5) {
        let opened = halves.lock().await.connected + trickles.lock().await.connected;
        if opened >= (half + trickle) as u64 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    eprintln!("slow-clients-open");
    for t in tasks {
        let _ = t.await;
    }
    let (mut h, mut t) = (halves.lock().await, trickles.lock().await);
    println!(
        "{}",
        json!({
            "mode": "slow-clients",
            "seconds": seconds,
            "half_sent_heads": {"connections": half, "outcome": summary(&mut h)},
            "trickled_bodies": {"connections": trickle, "outcome": summary(&mut t)},
        })
    );
}
