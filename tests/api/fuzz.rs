//! Inputs nobody planned for: arbitrary bytes, truncated and mutated valid bodies (JSON and
//! protobuf) into each endpoint. Never a 5xx, never a hang: a 4xx problem+json, or a 200 when
//! the mutation happens to leave a valid request. Over gRPC the same messages into each unary
//! method: INVALID_ARGUMENT with a message, or OK.
use crate::helpers::*;
use magtensor::jobs::calibrate::Model;
use magtensor::jobs::survey::Method;
use magtensor::wire::client::request;
use prost::Message;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

async fn check(app: &TestApp, path: &str, content_type: &str, body: Vec<u8>, what: &str) {
    let resp = app.post_raw(path, content_type, body).await;
    let status = resp.status().as_u16();
    assert!(
        status == 200 || (400..500).contains(&status),
        "{what} into {path} ({content_type}): {status}"
    );
    if status != 200 {
        assert_eq!(
            resp.headers()["content-type"],
            "application/problem+json",
            "{what} into {path}"
        );
        let p: serde_json::Value = resp.json().await.unwrap();
        assert_eq!(p["status"].as_u64(), Some(status as u64));
        assert!(p["title"].is_string() && p["detail"].is_string());
    }
}

fn valid_bodies() -> Vec<(&'static str, Vec<u8>, Vec<u8>)> {
    let sim = paper_line(0.005, 4);
    let loc = localize_request(
        vec![magtensor::jobs::SampleSpec {
            position_m: [20.0, 20.0, 100.0],
            heading_deg: Some(10.0),
            attitude_deg: None,
            readings_nt: [
                [-3480.0, 495.0, 2434.0],
                [-3504.0, 497.0, 2379.0],
                [-3545.0, 478.0, 2345.0],
                [-3522.0, 476.0, 2401.0],
            ],
            line: None,
            time_s: None,
        }],
        delta_h_gradiometer(0.002),
        Method::Nonlinear,
        true,
    );
    let loc = magtensor::jobs::localize::LocalizeRequest {
        background: Some(magtensor::jobs::survey::BackgroundSpec::None),
        ..loc
    };
    // The columns form too: its packed doubles have a hand-written decoder.
    let mut cols = loc.clone();
    let three = [cols.samples[0]; 3];
    cols.sample_columns = Some(magtensor::jobs::columns::SampleColumns::from_samples(
        &three,
    ));
    cols.samples.clear();
    cols.joint = false;
    let mut cal = rotation_request(0.005, Some(paper_source()), Model::Exact);
    cal.rotations.truncate(3);
    vec![
        (
            "/v1/simulate",
            serde_json::to_vec(&sim).unwrap(),
            request::simulate(&sim).encode_to_vec(),
        ),
        (
            "/v1/localize",
            serde_json::to_vec(&loc).unwrap(),
            request::localize(&loc).encode_to_vec(),
        ),
        (
            "/v1/localize",
            serde_json::to_vec(&cols).unwrap(),
            request::localize(&cols).encode_to_vec(),
        ),
        (
            "/v1/calibrate",
            serde_json::to_vec(&cal).unwrap(),
            request::calibrate(&cal).encode_to_vec(),
        ),
    ]
}

#[tokio::test]
async fn arbitrary_bytes_never_break_an_endpoint() {
    let app = spawn_app().await;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for (path, _, _) in valid_bodies() {
        for i in 0..150 {
            let n = rng.random_range(0..600);
            let body: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            let ct = if i % 2 == 0 {
                "application/json"
            } else {
                "application/x-protobuf"
            };
            check(&app, path, ct, body, "random bytes").await;
        }
    }
}

#[tokio::test]
async fn truncated_and_mutated_bodies_never_break_an_endpoint() {
    let app = spawn_app().await;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for (path, json, pb) in valid_bodies() {
        for (ct, body) in [("application/json", json), ("application/x-protobuf", pb)] {
            // The valid body itself is accepted.
            let ok = app.post_raw(path, ct, body.clone()).await;
            assert_eq!(ok.status(), 200, "{path} {ct}");
            for _ in 0..100 {
                let cut = rng.random_range(0..body.len());
                check(&app, path, ct, body[..cut].to_vec(), "truncated").await;
                let mut m = body.clone();
                for _ in 0..rng.random_range(1..6) {
                    let at = rng.random_range(0..m.len());
                    m[at] = match rng.random_range(0..4) {
                        0 => rng.random(),
                        1 => b'9',
                        2 => b'-',
                        _ => m[at] ^ (1 << rng.random_range(0..8)),
                    };
                }
                check(&app, path, ct, m, "mutated").await;
            }
        }
    }
}

/// Bytes sent as a gRPC message as they are, and the answer's message bytes kept as they are.
#[derive(Clone, Default)]
struct RawCodec;

impl tonic::codec::Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawCodec;
    type Decoder = RawCodec;
    fn encoder(&mut self) -> Self::Encoder {
        RawCodec
    }
    fn decoder(&mut self) -> Self::Decoder {
        RawCodec
    }
}

impl tonic::codec::Encoder for RawCodec {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn encode(
        &mut self,
        item: Vec<u8>,
        dst: &mut tonic::codec::EncodeBuf<'_>,
    ) -> Result<(), tonic::Status> {
        use bytes::BufMut;
        dst.put_slice(&item);
        Ok(())
    }
}

impl tonic::codec::Decoder for RawCodec {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn decode(
        &mut self,
        src: &mut tonic::codec::DecodeBuf<'_>,
    ) -> Result<Option<Vec<u8>>, tonic::Status> {
        use bytes::Buf;
        Ok(Some(src.copy_to_bytes(src.remaining()).to_vec()))
    }
}

/// One unary gRPC call with `body` as the message: OK, or INVALID_ARGUMENT with a message.
async fn check_grpc(app: &TestApp, method: &str, body: Vec<u8>, what: &str) -> tonic::Code {
    let mut grpc = tonic::client::Grpc::new(app.channel().await);
    grpc.ready().await.expect("ready");
    let path = format!("/magtensor.v1.MagtensorService/{method}")
        .parse()
        .expect("path");
    let code = match grpc.unary(tonic::Request::new(body), path, RawCodec).await {
        Ok(_) => tonic::Code::Ok,
        Err(s) => {
            assert!(!s.message().is_empty(), "{what} into {method}: no message");
            s.code()
        }
    };
    assert!(
        matches!(code, tonic::Code::Ok | tonic::Code::InvalidArgument),
        "{what} into {method}: {code:?}"
    );
    code
}

#[tokio::test]
async fn arbitrary_truncated_and_mutated_grpc_messages_are_invalid_arguments() {
    let app = spawn_app().await;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let methods = ["Simulate", "Localize", "Localize", "Calibrate"];
    for (method, (_, _, pb)) in methods.into_iter().zip(valid_bodies()) {
        assert_eq!(
            check_grpc(&app, method, pb.clone(), "the valid message").await,
            tonic::Code::Ok
        );
        // Not protobuf at all: a field of wire type 7, which does not exist.
        assert_eq!(
            check_grpc(&app, method, vec![0x0f, 0xff, 0xff], "wire type 7").await,
            tonic::Code::InvalidArgument
        );
        for _ in 0..60 {
            let n = rng.random_range(0..400);
            let body: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            check_grpc(&app, method, body, "random bytes").await;
            let cut = rng.random_range(0..pb.len());
            check_grpc(&app, method, pb[..cut].to_vec(), "truncated").await;
            let mut m = pb.clone();
            for _ in 0..rng.random_range(1..6) {
                let at = rng.random_range(0..m.len());
                m[at] ^= 1 << rng.random_range(0..8);
            }
            check_grpc(&app, method, m, "mutated").await;
        }
    }
}
