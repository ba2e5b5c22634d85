//! The project's own load generator, for what `oha` cannot do: gRPC (unary and the stream), bulk
//! jobs in three encodings against serde_json's parse-only rate, and mixed traffic for soak and
//! overload runs. Loopback only; every mode is bounded in count or time and stops by itself.
//!
//! ```sh
//! cargo run --release --example loadgen -- bulk   --addr 127.0.0.1:8080 --samples 100000 --reps 5
//! cargo run --release --example loadgen -- stream --addr 127.0.0.1:8080 --samples 2000000 --batch 1000 [--columns]
//! cargo run --release --example loadgen -- mixed  --addr 127.0.0.1:8080 --seconds 60 --concurrency 8 [--client-retries 1]
//! cargo run --release --example loadgen -- small  --addr 127.0.0.1:8080 --seconds 4 --concurrency 16 --rounds 6
//! cargo run --release --example loadgen -- inflight --addr 127.0.0.1:8080 --requests 16
//! cargo run --release --example loadgen -- stages --samples 100000        # in process, no HTTP
//! cargo run --release --example loadgen -- columns-job --samples 100000 --reps 20   # one thread
//! cargo run --release --example loadgen -- targets --addr 127.0.0.1:8080 --lines 100 --points 10000 --targets 50 --reps 3
//! cargo run --release --example loadgen -- targets-job --lines 100 --points 10000 --targets 50   # in process
//! ```
//! `targets` times whole targets jobs over REST with protobuf columns on a survey of `--lines`
//! lines 2 m apart, `--points` samples 0.1 m apart each, over `--targets` dipoles 2–8 m down
//! at least 20 m apart, with the Earth's field drifting and white, common-mode and attitude
//! noise; `targets-job` runs the same job in the process (for profiling). `--both-ways` flies
//! every other line west, `--navigation` adds GNSS and heading errors to the noise model
//! (2, 2, 3 cm, τ 20 s, 0.05°) and `--estimate-lag` asks for the lag.
//! `dense-job --side-m 50 --per-ha 160 --reps 3` runs the targets job in the process on a dense
//! UXO site (`targets::dense_survey`: lines 1 m apart flown both ways, small objects just
//! below the ground) and says how many of its detectable objects the list found (`--misses`:
//! which were not, and the targets not `ok`, on stderr).
//! `bulk` takes `--only-json`, `--only-columns` (protobuf over REST) or `--only-grpc-columns` to
//! time one form alone (for profiling it). Every bulk form sends a body encoded once and reads
//! the answer as it arrives without decoding it (gRPC: a framed message over tonic's channel,
//! the answer's frames counted and its `grpc-status` checked), so that the forms compare the
//! server and not the client's decoding on the cores they share.
//! `mixed --client-retries N` sends a job again, up to N times, when its connection broke before
//! the whole answer came (a transport error, not an HTTP status or a gRPC status the server
//! chose), as a client of a stateless service does; the answer counts the retries apart.
//! Each prints one JSON object with its figures.

mod targets;

use magtensor::jobs::calibrate::{CalibrateRequest, Model, RotationSpec};
use magtensor::jobs::columns::SampleColumns;
use magtensor::jobs::localize::LocalizeRequest;
use magtensor::jobs::simulate::{LineSpec, SimulateRequest};
use magtensor::jobs::survey::{BackgroundSpec, Method};
use magtensor::jobs::{DipoleSpec, GradiometerSpec, SampleSpec};
use magtensor::physics::{
    CrossGradiometer, Dipole, FieldModel, Noise, Vec3, line_stations, simulate,
};
use magtensor::wire::client::request;
use magtensor::wire::pb;
use magtensor::wire::pb::magtensor_service_client::MagtensorServiceClient;
use prost::Message;
use serde_json::json;
use std::sync::Arc;
use std::time::{Duration, Instant};
use targets::{dense_bench, targets_bench, targets_body, targets_survey};
use tokio::sync::Mutex;

fn arg(args: &[String], name: &str, default: &str) -> String {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_else(|| default.to_string())
}

/// `n` noise-free-plus-1-pT samples along the paper's line, Δh = 5 mm.
fn samples(n: usize) -> Vec<SampleSpec> {
    let g = CrossGradiometer::with_delta_h(0.5, 0.005).expect("gradiometer");
    let src = FieldModel::single(Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6)));
    let st = line_stations(
        Vec3::new(-300.0, 20.0, 100.0),
        Vec3::new(300.0, 20.0, 100.0),
        n,
        0.0,
    )
    .expect("line");
    let r = simulate(
        &g,
        &src,
        &st,
        Some(Noise {
            sigma: 1e-12,
            seed: 1,
        }),
    )
    .expect("simulate");
    st.iter()
        .zip(r)
        .map(|(p, r)| SampleSpec {
            position_m: [p.centre.x, p.centre.y, p.centre.z],
            heading_deg: Some(p.heading_deg),
            attitude_deg: None,
            readings_nt: std::array::from_fn(|k| [r[k].x * 1e9, r[k].y * 1e9, r[k].z * 1e9]),
            line: None,
            time_s: None,
        })
        .collect()
}

fn gradiometer() -> GradiometerSpec {
    GradiometerSpec {
        half_baseline_m: 0.5,
        sensor_offsets_m: Some([[0.005, 0.0, 0.0], [0.0; 3], [0.0; 3], [0.0; 3]]),
        sensor_gains: None,
        sensor_biases_nt: None,
        gains_frame: None,
    }
}

fn localize_req(s: Vec<SampleSpec>, method: Method) -> LocalizeRequest {
    LocalizeRequest {
        gradiometer: gradiometer(),
        samples: s,
        sample_columns: None,
        method,
        window: None,
        joint: false,
        background: Some(BackgroundSpec::None),
        background_nt: None,
        estimate_background: false,
        noise: None,
        sigma_nt: None,
        max_relative_error: None,
        min_p_value: None,
        lag: None,
    }
}

fn calibrate_req() -> CalibrateRequest {
    let s = samples(1)[0];
    let rotations = (0..12)
        .map(|k| RotationSpec {
            heading_deg: Some(30.0 * k as f64),
            attitude_deg: None,
            readings_nt: s.readings_nt,
        })
        .collect();
    CalibrateRequest {
        gradiometer: GradiometerSpec {
            half_baseline_m: 0.5,
            sensor_offsets_m: None,
            sensor_gains: None,
            sensor_biases_nt: None,
            gains_frame: None,
        },
        position_m: Some(s.position_m),
        rotations,
        source: Some(DipoleSpec {
            position_m: [0.0; 3],
            moment_am2: [4.5e7, 1e5, 1e6],
        }),
        model: Model::Exact,
        background_nt: None,
        field_nt: None,
        field_magnitude_nt: None,
        noise: None,
    }
}

fn simulate_req() -> SimulateRequest {
    SimulateRequest {
        gradiometer: gradiometer(),
        source: Some(DipoleSpec {
            position_m: [0.0; 3],
            moment_am2: [4.5e7, 1e5, 1e6],
        }),
        sources: None,
        line: Some(LineSpec {
            start_m: [-300.0, 20.0, 100.0],
            end_m: [300.0, 20.0, 100.0],
            points: 20,
            heading_deg: None,
            attitude_deg: None,
        }),
        lines: None,
        stations: None,
        noise: None,
        background_nt: None,
        background_drift_nt_per_s: None,
        speed_m_s: None,
        method: Default::default(),
        background: None,
        window: None,
        skip_estimates: false,
    }
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 - 1.0) * p).round() as usize]
}

async fn grpc(addr: &str) -> MagtensorServiceClient<tonic::transport::Channel> {
    MagtensorServiceClient::connect(format!("http://{addr}"))
        .await
        .expect("gRPC connect")
        .max_decoding_message_size(usize::MAX)
        .max_encoding_message_size(usize::MAX)
}

/// The same request with its samples as columns.
fn as_columns(req: &LocalizeRequest) -> LocalizeRequest {
    let mut cols = req.clone();
    cols.sample_columns = Some(SampleColumns::from_samples(&req.samples));
    cols.samples = vec![];
    cols
}

/// Read a whole answer, chunk by chunk as it arrives (a client that parses as it reads needs
/// no copy of it in one buffer): its length.
async fn drain(mut r: reqwest::Response) -> usize {
    let mut len = 0;
    while let Some(c) = r.chunk().await.expect("body") {
        len += c.len();
    }
    len
}

/// A message in gRPC's framing (uncompressed flag, length, bytes): what a client sends.
fn grpc_frame(message: &[u8]) -> axum::body::Bytes {
    let mut b = Vec::with_capacity(5 + message.len());
    b.push(0);
    b.extend_from_slice(&(message.len() as u32).to_be_bytes());
    b.extend_from_slice(message);
    b.into()
}

/// One unary `Localize` over `channel` with an encoded, framed message, its answer read frame
/// by frame as it arrives and not decoded — as the REST client treats its bodies, so that the
/// forms compare the server, not the client's decoding on the cores they share. The call must
/// end with grpc-status 0; the answer's length (framing included) is returned.
async fn grpc_raw(
    channel: &tonic::transport::Channel,
    addr: &str,
    framed: axum::body::Bytes,
) -> usize {
    use http_body_util::BodyExt;
    use tower::{Service, ServiceExt};
    let req = axum::http::Request::post(format!(
        "http://{addr}/magtensor.v1.MagtensorService/Localize"
    ))
    .header("content-type", "application/grpc")
    .header("te", "trailers")
    .body(tonic::body::Body::new(http_body_util::Full::new(framed)))
    .expect("request");
    let mut ch = channel.clone();
    let resp = ch
        .ready()
        .await
        .expect("ready")
        .call(req)
        .await
        .expect("call");
    assert_eq!(resp.status(), 200);
    let mut body = resp.into_body();
    let (mut len, mut status) = (0, None);
    while let Some(frame) = body.frame().await {
        let frame = frame.expect("frame");
        if let Some(d) = frame.data_ref() {
            len += d.len();
        } else if let Some(t) = frame.trailers_ref() {
            status = t.get("grpc-status").map(|v| v.as_bytes().to_vec());
        }
    }
    assert_eq!(status.as_deref(), Some(&b"0"[..]), "gRPC status");
    len
}

async fn bulk(
    addr: &str,
    n: usize,
    reps: usize,
    only_json: bool,
    only_columns: bool,
    only_grpc_columns: bool,
) {
    let req = localize_req(samples(n), Method::Euler);
    let cols_req = as_columns(&req);
    // Bytes: a repetition's clone is a reference count, not a 31 MB copy in the timing.
    let json_body = axum::body::Bytes::from(serde_json::to_vec(&req).expect("json"));
    let pb_body = axum::body::Bytes::from(request::localize(&req).encode_to_vec());
    let pb_cols_body = axum::body::Bytes::from(request::localize(&cols_req).encode_to_vec());
    let (grpc_body, grpc_cols_body) = (grpc_frame(&pb_body), grpc_frame(&pb_cols_body));
    let channel = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
        .expect("endpoint")
        .connect()
        .await
        .expect("gRPC connect");
    let http = reqwest::Client::new();
    let url = format!("http://{addr}/v1/localize");
    let rest = |body: axum::body::Bytes, protobuf: bool| {
        let (http, url) = (http.clone(), url.clone());
        async move {
            let ct = if protobuf {
                "application/x-protobuf"
            } else {
                "application/json"
            };
            let t = Instant::now();
            let r = http
                .post(&url)
                .header("content-type", ct)
                .header("accept", ct)
                .body(body)
                .send()
                .await
                .expect("send");
            assert_eq!(r.status(), 200);
            let len = drain(r).await;
            (t.elapsed().as_secs_f64(), len)
        }
    };
    // Each repetition times every form in turn, so that the machine's drift (its speed moves by
    // tens of percent over minutes) falls on all of them alike; every rate is n over the
    // median of the repetitions, and every ratio the median of the repetitions' ratios.
    let (mut parse, mut json, mut pb, mut pb_cols, mut g, mut g_cols) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut json_len, mut pb_len, mut pb_cols_len, mut g_cols_len) = (0, 0, 0, 0);
    for _ in 0..reps {
        if only_columns {
            pb_cols.push(rest(pb_cols_body.clone(), true).await.0);
            continue;
        }
        if only_grpc_columns {
            let t = Instant::now();
            g_cols_len = grpc_raw(&channel, addr, grpc_cols_body.clone()).await;
            g_cols.push(t.elapsed().as_secs_f64());
            continue;
        }
        // Parse-only: serde_json alone into the request type, on one thread.
        let t = Instant::now();
        let r: LocalizeRequest = serde_json::from_slice(&json_body).expect("parse");
        parse.push(t.elapsed().as_secs_f64());
        assert_eq!(r.samples.len(), n);
        drop(r);
        let (secs, len) = rest(json_body.clone(), false).await;
        json.push(secs);
        json_len = len;
        if only_json {
            continue;
        }
        let (secs, len) = rest(pb_body.clone(), true).await;
        pb.push(secs);
        pb_len = len;
        let (secs, len) = rest(pb_cols_body.clone(), true).await;
        pb_cols.push(secs);
        pb_cols_len = len;
        let t = Instant::now();
        let len = grpc_raw(&channel, addr, grpc_body.clone()).await;
        g.push(t.elapsed().as_secs_f64());
        // The same message as the protobuf REST answer, in gRPC's framing.
        assert_eq!(len, 5 + pb_len, "gRPC answer against REST's");
        let t = Instant::now();
        g_cols_len = grpc_raw(&channel, addr, grpc_cols_body.clone()).await;
        g_cols.push(t.elapsed().as_secs_f64());
        assert_eq!(
            g_cols_len,
            5 + pb_cols_len,
            "gRPC columns answer against REST's"
        );
    }
    let rate = |secs: &[f64]| n as f64 / percentile(&mut secs.to_vec(), 0.5);
    // Median over the repetitions of (rate of `a`) / (rate of `b`) = b's time / a's time.
    let ratio = |a: &[f64], b: &[f64]| {
        let mut r: Vec<f64> = a.iter().zip(b).map(|(x, y)| y / x).collect();
        percentile(&mut r, 0.5)
    };
    if only_grpc_columns {
        // Only the columns job over gRPC (for profiling that path).
        println!(
            "{}",
            json!({"mode": "bulk-grpc-columns", "samples": n, "reps": reps, "grpc_columns_response_bytes": g_cols_len, "grpc_columns_samples_per_s": rate(&g_cols)})
        );
        return;
    }
    if only_columns {
        // Only the protobuf columns job over REST (for profiling that path).
        println!(
            "{}",
            json!({"mode": "bulk-protobuf-columns", "samples": n, "reps": reps, "protobuf_rest_columns_samples_per_s": rate(&pb_cols)})
        );
        return;
    }
    if only_json {
        println!(
            "{}",
            json!({"mode": "bulk-json", "samples": n, "reps": reps, "json_body_bytes": json_body.len(), "json_end_to_end_samples_per_s": rate(&json)})
        );
        return;
    }
    println!(
        "{}",
        json!({
            "mode": "bulk", "samples": n, "reps": reps,
            "json_body_bytes": json_body.len(), "protobuf_body_bytes": pb_body.len(),
            "protobuf_columns_body_bytes": pb_cols_body.len(),
            "json_response_bytes": json_len, "protobuf_response_bytes": pb_len,
            "protobuf_columns_response_bytes": pb_cols_len,
            "parse_only_samples_per_s": rate(&parse),
            "json_end_to_end_samples_per_s": rate(&json),
            "protobuf_rest_samples_per_s": rate(&pb),
            "protobuf_rest_columns_samples_per_s": rate(&pb_cols),
            "grpc_samples_per_s": rate(&g),
            "grpc_columns_samples_per_s": rate(&g_cols),
            "json_over_parse_only": ratio(&json, &parse),
            "protobuf_over_json": ratio(&pb, &json),
            "protobuf_columns_over_json": ratio(&pb_cols, &json),
            "grpc_over_json": ratio(&g, &json),
            "grpc_columns_over_json": ratio(&g_cols, &json),
        })
    );
}

async fn stream(addr: &str, n: usize, batch: usize, columns: bool) {
    let base = samples(1000);
    let msgs: Vec<pb::LocalizeStreamRequest> = (0..n.div_ceil(batch))
        .map(|b| {
            let start = b * batch;
            let len = batch.min(n - start);
            let specs: Vec<SampleSpec> =
                (start..start + len).map(|i| base[i % base.len()]).collect();
            if columns {
                request::column_batch(SampleColumns::from_samples(&specs))
            } else {
                request::batch(&specs)
            }
        })
        .collect();
    let config = request::stream_config(&gradiometer(), Method::Euler, &BackgroundSpec::None, None);
    let mut client = grpc(addr).await;
    let t = Instant::now();
    let outbound = tokio_stream::iter(std::iter::once(config).chain(msgs));
    let mut inbound = client
        .localize_stream(outbound)
        .await
        .expect("stream")
        .into_inner();
    let mut got = 0usize;
    let mut ok = 0usize;
    while let Some(r) = inbound.message().await.expect("message") {
        got += r.estimates.len();
        ok += r
            .estimates
            .iter()
            .filter(|e| e.status == pb::EstimateStatus::Ok as i32)
            .count();
        if let Some(c) = r.estimate_columns {
            got += c.status.len();
            ok += c
                .status
                .iter()
                .filter(|s| **s == magtensor::jobs::Status::Ok)
                .count();
        }
    }
    let secs = t.elapsed().as_secs_f64();
    assert_eq!(got, n);
    println!(
        "{}",
        json!({"mode": "stream", "form": if columns { "columns" } else { "rows" }, "samples": n, "batch": batch, "seconds": secs, "samples_per_s": n as f64 / secs, "ok": ok})
    );
}

#[derive(Default)]
struct Tally {
    by_outcome: std::collections::BTreeMap<String, u64>,
    ok_latency: Vec<f64>,
    shed_latency: Vec<f64>,
    errors: u64,
    /// Transport errors that were followed by a retry, by message.
    retried: std::collections::BTreeMap<String, u64>,
}

/// Mixed traffic over every endpoint, REST (JSON and protobuf) and gRPC, from `concurrency`
/// workers for `seconds`. Counts outcomes; 503 / RESOURCE_EXHAUSTED are deliberate shedding.
/// A job whose connection broke (an `Err`) is sent again up to `client_retries` times; the
/// outcomes count each job once, by its last attempt.
async fn mixed(addr: &str, seconds: f64, concurrency: usize, client_retries: usize) {
    let http = reqwest::Client::new();
    let small = localize_req(samples(1), Method::Euler);
    let medium = localize_req(samples(200), Method::Nonlinear);
    let sim = simulate_req();
    let cal = calibrate_req();
    let bodies = Arc::new((
        serde_json::to_vec(&small).expect("json"),
        request::localize(&medium).encode_to_vec(),
        serde_json::to_vec(&sim).expect("json"),
        serde_json::to_vec(&cal).expect("json"),
        request::localize(&small),
        request::calibrate(&cal),
    ));
    let tally = Arc::new(Mutex::new(Tally::default()));
    let stop = Instant::now() + Duration::from_secs_f64(seconds);
    let mut workers = vec![];
    for w in 0..concurrency {
        let (http, bodies, tally, addr) = (
            http.clone(),
            bodies.clone(),
            tally.clone(),
            addr.to_string(),
        );
        workers.push(tokio::spawn(async move {
            let mut client = grpc(&addr).await;
            let mut i = w;
            while Instant::now() < stop {
                let t = Instant::now();
                let mut attempt = 0;
                let outcome = loop {
                    let outcome: Result<String, String> = match i % 6 {
                        0 => {
                            rest(
                                &http,
                                &addr,
                                "/v1/localize",
                                "application/json",
                                bodies.0.clone(),
                            )
                            .await
                        }
                        1 => {
                            rest(
                                &http,
                                &addr,
                                "/v1/localize",
                                "application/x-protobuf",
                                bodies.1.clone(),
                            )
                            .await
                        }
                        2 => {
                            rest(
                                &http,
                                &addr,
                                "/v1/simulate",
                                "application/json",
                                bodies.2.clone(),
                            )
                            .await
                        }
                        3 => {
                            rest(
                                &http,
                                &addr,
                                "/v1/calibrate",
                                "application/json",
                                bodies.3.clone(),
                            )
                            .await
                        }
                        4 => code(client.localize(bodies.4.clone()).await.map(|_| ())),
                        _ => code(client.calibrate(bodies.5.clone()).await.map(|_| ())),
                    };
                    match outcome {
                        Err(e) if attempt < client_retries => {
                            attempt += 1;
                            *tally.lock().await.retried.entry(e).or_default() += 1;
                        }
                        done => break done,
                    }
                };
                let ms = t.elapsed().as_secs_f64() * 1e3;
                let mut tl = tally.lock().await;
                match outcome {
                    Ok(o) => {
                        if o == "503" || o == "ResourceExhausted" {
                            tl.shed_latency.push(ms);
                        } else if o == "200" || o == "Ok" {
                            tl.ok_latency.push(ms);
                        }
                        *tl.by_outcome.entry(o).or_default() += 1;
                    }
                    Err(e) => {
                        tl.errors += 1;
                        *tl.by_outcome.entry(format!("error: {e}")).or_default() += 1;
                    }
                }
                i += 1;
            }
        }));
    }
    for w in workers {
        let _ = w.await;
    }
    let mut t = tally.lock().await;
    let total: u64 = t.by_outcome.values().sum();
    let ok = t.ok_latency.len();
    let shed = t.shed_latency.len();
    let (p50, p99) = (
        percentile(&mut t.ok_latency, 0.5),
        percentile(&mut t.ok_latency, 0.99),
    );
    let shed_p99 = percentile(&mut t.shed_latency, 0.99);
    println!(
        "{}",
        json!({
            "mode": "mixed", "seconds": seconds, "concurrency": concurrency, "requests": total,
            "requests_per_s": total as f64 / seconds, "ok": ok, "shed": shed, "errors": t.errors,
            "outcomes": t.by_outcome, "ok_p50_ms": p50, "ok_p99_ms": p99, "shed_p99_ms": shed_p99,
            "client_retries": t.retried.values().sum::<u64>(), "retried_errors": t.retried,
        })
    );
}

async fn rest(
    http: &reqwest::Client,
    addr: &str,
    path: &str,
    ct: &str,
    body: Vec<u8>,
) -> Result<String, String> {
    let r = http
        .post(format!("http://{addr}{path}"))
        .header("content-type", ct)
        .body(body)
        .send()
        .await
        .map_err(|e| e.to_string())?;
    let status = r.status().as_u16();
    r.bytes().await.map_err(|e| e.to_string())?;
    Ok(status.to_string())
}

fn code(r: Result<(), tonic::Status>) -> Result<String, String> {
    match r {
        Ok(()) => Ok("Ok".into()),
        Err(s) if s.code() == tonic::Code::Unavailable || s.code() == tonic::Code::Unknown => {
            Err(s.to_string())
        }
        Err(s) => Ok(format!("{:?}", s.code())),
    }
}

/// `requests` slow requests at once, for the shutdown check: prints how many came back 200.
/// The caller sends SIGTERM to the server once `inflight-started` is printed.
async fn inflight(addr: &str, requests: usize) {
    let http = reqwest::Client::new();
    let body = Arc::new(
        serde_json::to_vec(&localize_req(samples(20_000), Method::Nonlinear)).expect("json"),
    );
    let mut tasks = vec![];
    for _ in 0..requests {
        let (http, body, addr) = (http.clone(), body.clone(), addr.to_string());
        tasks.push(tokio::spawn(async move {
            rest(
                &http,
                &addr,
                "/v1/localize",
                "application/json",
                body.to_vec(),
            )
            .await
        }));
    }
    // Give every request time to reach the server before the caller signals it.
    tokio::time::sleep(Duration::from_millis(300)).await;
    eprintln!("inflight-started");
    let mut outcomes = std::collections::BTreeMap::<String, u64>::new();
    for t in tasks {
        let o = match t.await {
            Ok(Ok(s)) => s,
            Ok(Err(e)) => format!("error: {e}"),
            Err(e) => format!("panic: {e}"),
        };
        *outcomes.entry(o).or_default() += 1;
    }
    let ok = outcomes.get("200").copied().unwrap_or(0);
    println!(
        "{}",
        json!({"mode": "inflight", "requests": requests, "ok": ok, "lost": requests as u64 - ok, "outcomes": outcomes})
    );
}

/// Small requests: `concurrency` keep-alive HTTP/1.1 connections posting a one-sample Euler
/// localize, and the same connections on `GET /healthz`, `seconds` each, in `rounds` rounds
/// whose order alternates (the machine's speed drifts). The ratio localize / healthz of each
/// round and their median: what a request's job costs over the HTTP it rides on. A load
/// generator for machines without oha; its own CPU is part of what both sides measure.
async fn small(addr: &str, seconds: f64, concurrency: usize, rounds: usize) {
    let body = axum::body::Bytes::from(
        serde_json::to_vec(&localize_req(samples(1), Method::Euler)).expect("json"),
    );
    let run = |localize: bool| {
        let body = body.clone();
        async move {
            let stop = Instant::now() + Duration::from_secs_f64(seconds);
            let mut workers = vec![];
            for _ in 0..concurrency {
                let body = body.clone();
                let url = if localize {
                    format!("http://{addr}/v1/localize")
                } else {
                    format!("http://{addr}/healthz")
                };
                workers.push(tokio::spawn(async move {
                    let http = reqwest::Client::builder()
                        .pool_max_idle_per_host(1)
                        .build()
                        .expect("client");
                    let mut n = 0u64;
                    while Instant::now() < stop {
                        let r = if localize {
                            http.post(&url)
                                .header("content-type", "application/json")
                                .body(body.clone())
                                .send()
                                .await
                        } else {
                            http.get(&url).send().await
                        };
                        match r {
                            Ok(r) if r.status() == 200 => {
                                drain(r).await;
                                n += 1;
                            }
                            Ok(r) => panic!("status {}", r.status()),
                            Err(e) => panic!("{e}"),
                        }
                    }
                    n
                }));
            }
            let mut total = 0;
            for w in workers {
                total += w.await.expect("worker");
            }
            total as f64 / seconds
        }
    };
    let mut ratios = vec![];
    let mut rates = vec![];
    for round in 0..rounds {
        let (localize, healthz) = if round % 2 == 0 {
            let l = run(true).await;
            (l, run(false).await)
        } else {
            let h = run(false).await;
            (run(true).await, h)
        };
        ratios.push(localize / healthz);
        rates.push((localize, healthz));
    }
    let mut sorted = ratios.clone();
    let median = percentile(&mut sorted, 0.5);
    println!(
        "{}",
        json!({"mode": "small", "concurrency": concurrency, "seconds": seconds,
               "localize_over_healthz": median, "rounds": ratios,
               "rates_rps": rates.iter().map(|(l, h)| json!({"localize": l, "healthz": h})).collect::<Vec<_>>()})
    );
}

#[tokio::main]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).cloned().unwrap_or_default();
    let addr = arg(&args, "--addr", "127.0.0.1:8080");
    match mode.as_str() {
        "bulk" => {
            bulk(
                &addr,
                arg(&args, "--samples", "100000").parse().unwrap_or(100_000),
                arg(&args, "--reps", "5").parse().unwrap_or(5),
                args.iter().any(|a| a == "--only-json"),
                args.iter().any(|a| a == "--only-columns"),
                args.iter().any(|a| a == "--only-grpc-columns"),
            )
            .await
        }
        "stream" => {
            stream(
                &addr,
                arg(&args, "--samples", "2000000")
                    .parse()
                    .unwrap_or(2_000_000),
                arg(&args, "--batch", "1000").parse().unwrap_or(1000),
                args.iter().any(|a| a == "--columns"),
            )
            .await
        }
        "mixed" => {
            mixed(
                &addr,
                arg(&args, "--seconds", "10").parse().unwrap_or(10.0),
                arg(&args, "--concurrency", "8").parse().unwrap_or(8),
                arg(&args, "--client-retries", "0").parse().unwrap_or(0),
            )
            .await
        }
        "small" => {
            small(
                &addr,
                arg(&args, "--seconds", "4").parse().unwrap_or(4.0),
                arg(&args, "--concurrency", "16").parse().unwrap_or(16),
                arg(&args, "--rounds", "6").parse().unwrap_or(6),
            )
            .await
        }
        "stages" => stages(arg(&args, "--samples", "100000").parse().unwrap_or(100_000)),
        "columns-job" => columns_job(
            arg(&args, "--samples", "100000").parse().unwrap_or(100_000),
            arg(&args, "--reps", "20").parse().unwrap_or(20),
        ),
        "dense-job" => dense_bench(
            arg(&args, "--side-m", "50").parse().unwrap_or(50.0),
            arg(&args, "--per-ha", "160").parse().unwrap_or(160.0),
            arg(&args, "--reps", "3").parse().unwrap_or(3),
        ),
        "targets" | "targets-job" => {
            let flag = |name: &str| args.iter().any(|a| a == name);
            let mut req = targets_survey(
                arg(&args, "--lines", "100").parse().unwrap_or(100),
                arg(&args, "--points", "10000").parse().unwrap_or(10_000),
                arg(&args, "--targets", "50").parse().unwrap_or(50),
                flag("--both-ways"),
            );
            if flag("--navigation")
                && let Some(n) = req.noise.as_mut()
            {
                n.position_sigma_m = Some([0.02, 0.02, 0.03]);
                n.position_correlation_s = Some(20.0);
                n.heading_bias_sigma_deg = Some(0.05);
            }
            if flag("--estimate-lag") {
                req.lag = Some(magtensor::jobs::survey::LagSpec::Estimate);
            }
            let reps = arg(&args, "--reps", "3").parse().unwrap_or(3);
            targets_bench(&addr, req, reps, mode == "targets-job").await
        }
        "inflight" => inflight(&addr, arg(&args, "--requests", "16").parse().unwrap_or(16)).await,
        "body" if arg(&args, "--job", "localize") == "targets" => targets_body(
            targets_survey(
                arg(&args, "--lines", "10").parse().unwrap_or(10),
                arg(&args, "--points", "4000").parse().unwrap_or(4000),
                arg(&args, "--targets", "5").parse().unwrap_or(5),
                false,
            ),
            &arg(&args, "--format", "json"),
            &arg(&args, "--out", "body.bin"),
        ),
        "body" => body(
            arg(&args, "--samples", "100000").parse().unwrap_or(100_000),
            &arg(&args, "--format", "json"),
            &arg(&args, "--out", "body.bin"),
        ),
        _ => {
            eprintln!(
                "usage: loadgen bulk|stream|small|mixed|inflight|stages|columns-job|targets|targets-job|body --addr HOST:PORT [options]"
            );
            std::process::exit(2);
        }
    }
}

/// Write the bulk job's body to `out`, for other clients (curl, oha): `format` is json,
/// json-columns, protobuf or protobuf-columns.
fn body(n: usize, format: &str, out: &str) {
    let req = localize_req(samples(n), Method::Euler);
    let bytes = match format {
        "json" => serde_json::to_vec(&req).expect("json"),
        "json-columns" => serde_json::to_vec(&as_columns(&req)).expect("json"),
        "protobuf" => request::localize(&req).encode_to_vec(),
        "protobuf-columns" => request::localize(&as_columns(&req)).encode_to_vec(),
        _ => {
            eprintln!("--format json|json-columns|protobuf|protobuf-columns");
            std::process::exit(2);
        }
    };
    std::fs::write(out, &bytes).expect("write the body");
}

/// The protobuf columns job alone, in process on one thread (a pool of one): nanoseconds of CPU
/// per sample, the minimum and the median of `reps` runs. What to profile the per-sample path with.
pub fn columns_job(n: usize, reps: usize) {
    use magtensor::jobs::{JobContext, Limits};
    let req = as_columns(&localize_req(samples(n), Method::Euler));
    let body = axum::body::Bytes::from(request::localize(&req).encode_to_vec());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let mut ns: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let msg = pb::LocalizeRequest::decode(body.clone()).expect("decode");
            let req =
                <LocalizeRequest as magtensor::wire::FromProto>::from_proto(msg).expect("from");
            let t = Instant::now();
            let out = pool.install(|| {
                magtensor::jobs::localize::localize(req, &JobContext::new(Limits::default()))
            });
            let dt = t.elapsed().as_secs_f64();
            assert!(
                out.expect("job")
                    .estimate_columns
                    .is_some_and(|c| c.len() == n)
            );
            dt / n as f64 * 1e9
        })
        .collect();
    ns.sort_by(f64::total_cmp);
    println!(
        "{}",
        json!({"mode": "columns-job", "samples": n, "reps": ns.len(), "ns_per_sample_min": ns[0], "ns_per_sample_median": ns[ns.len() / 2]})
    );
}

/// In-process stage timings of one bulk job (no HTTP): decode, job, encode.
pub fn stages(n: usize) {
    use magtensor::jobs::{JobContext, Limits};
    let req = localize_req(samples(n), Method::Euler);
    let body = serde_json::to_vec(&req).expect("json");
    let t = Instant::now();
    let parsed: LocalizeRequest = serde_json::from_slice(&body).expect("parse");
    let parse = t.elapsed().as_secs_f64();
    let t = Instant::now();
    // The server's own decoder: a body of 1 MiB or more parsed on every core.
    let split: LocalizeRequest = magtensor::codec::decode::<magtensor::jobs::localize::Localize>(
        bytes::Bytes::from(body.clone()),
        magtensor::codec::Format::Json,
    )
    .expect("parallel parse");
    let parse_parallel = t.elapsed().as_secs_f64();
    assert_eq!(split, parsed);
    let t = Instant::now();
    let de = &mut serde_json::Deserializer::from_slice(&body);
    let _parsed2: LocalizeRequest = serde_path_to_error::deserialize(de).expect("parse");
    let parse_path = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let out =
        magtensor::jobs::localize::localize(parsed.clone(), &JobContext::new(Limits::default()))
            .expect("job");
    let job = t.elapsed().as_secs_f64();
    let setup = magtensor::jobs::survey::Setup::new(
        &parsed.gradiometer,
        parsed.method,
        &parsed.terms(),
        "",
        "x",
    )
    .expect("setup");
    let batch = magtensor::jobs::survey::Batch::rows(parsed.samples.clone(), "/samples", 0, "x");
    let t = Instant::now();
    batch.check(0, batch.len()).expect("samples");
    let validated: Vec<_> = (0..batch.len()).map(|i| batch.sample(i)).collect();
    let validate = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let ests: Vec<_> = validated
        .iter()
        .map(|(p, r)| setup.estimate(p, r))
        .collect();
    let estimate_serial = t.elapsed().as_secs_f64();
    drop(ests);
    let t = Instant::now();
    let mut acc = 0.0;
    for (p, r) in &validated {
        if let Ok(e) = magtensor::physics::localize_euler(
            &setup.gradiometer,
            p,
            r,
            &Vec3::zeros(),
            magtensor::physics::euler::OffsetHandling::FirstOrder(&setup.correction),
        ) {
            acc += e.range;
        }
    }
    let euler_only = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let enc = serde_json::to_vec(&out).expect("enc");
    let encode = t.elapsed().as_secs_f64();
    // The protobuf columns path, in process: decode, job, encode.
    let cols_req = as_columns(&parsed);
    // As the server has it: `Bytes`, so that packed columns stay in the body (no copy).
    let pb_body = axum::body::Bytes::from(request::localize(&cols_req).encode_to_vec());
    let reps = 5;
    let (mut pb_decode, mut pb_job, mut pb_encode) = (0.0, 0.0, 0.0);
    for _ in 0..reps {
        let t = Instant::now();
        let msg = pb::LocalizeRequest::decode(pb_body.clone()).expect("decode");
        let req = <LocalizeRequest as magtensor::wire::FromProto>::from_proto(msg).expect("from");
        pb_decode += t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        let out = magtensor::jobs::localize::localize(req, &JobContext::new(Limits::default()))
            .expect("job");
        pb_job += t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        // As the server answers: the columns handed over as chunks of the body.
        let chunks = magtensor::wire::ToProto::proto_chunks(out);
        pb_encode += t.elapsed().as_secs_f64() / reps as f64;
        assert!(chunks.iter().map(|c| c.len()).sum::<usize>() > n);
    }
    println!(
        "{}",
        json!({"mode": "stages", "samples": n, "parse_s": parse, "parse_parallel_s": parse_parallel, "parse_path_to_error_s": parse_path, "job_s": job, "encode_s": encode, "validate_s": validate, "estimate_serial_s": estimate_serial, "euler_only_s": euler_only, "checksum": acc, "response_bytes": enc.len(), "protobuf_columns_decode_s": pb_decode, "protobuf_columns_job_s": pb_job, "protobuf_columns_encode_s": pb_encode})
    );
}
