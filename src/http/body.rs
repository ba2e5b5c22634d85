//! Content negotiation for the job endpoints: the request body is JSON (`application/json`, the
//! default when no Content-Type is sent) or protobuf (`application/x-protobuf`), and the answer
//! is protobuf when `Accept` asks for `application/x-protobuf`, JSON otherwise. Decoding and
//! encoding run on the job pool with the job, not on the async runtime.

use axum::body::Bytes;
use axum::extract::{FromRequest, Request};
use axum::http::{HeaderMap, header};
use prost::Message;
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::problem::ApiError;
use crate::jobs::{FieldError, JobError, JobErrorKind};
use crate::wire::{FromProto, ToProto};

pub const PROTOBUF: &str = "application/x-protobuf";
pub const JSON: &str = "application/json";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Json,
    Protobuf,
}

impl Format {
    pub fn content_type(&self) -> &'static str {
        match self {
            Format::Json => JSON,
            Format::Protobuf => PROTOBUF,
        }
    }
}

/// A job request body, not yet decoded, with the formats in and out.
pub struct Negotiated {
    pub bytes: Bytes,
    pub input: Format,
    pub output: Format,
}

fn media_type(h: &HeaderMap, name: header::HeaderName) -> Option<String> {
    h.get(name)
        .and_then(|v| v.to_str().ok())
        .map(|s| s.to_ascii_lowercase())
}

impl<S: Send + Sync> FromRequest<S> for Negotiated {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let headers = req.headers();
        let input = match media_type(headers, header::CONTENT_TYPE) {
            None => Format::Json,
            Some(ct) => {
                let essence = ct.split(';').next().unwrap_or("").trim().to_string();
                match essence.as_str() {
                    JSON => Format::Json,
                    PROTOBUF | "application/protobuf" => Format::Protobuf,
                    other => {
                        return Err(ApiError(JobError::new(
                            JobErrorKind::UnsupportedMediaType,
                            "unsupported media type",
                            format!(
                                "Content-Type {other:?}: send application/json or application/x-protobuf"
                            ),
                        )));
                    }
                }
            }
        };
        let output = match media_type(headers, header::ACCEPT) {
            Some(a) if a.contains(PROTOBUF) || a.contains("application/protobuf") => {
                Format::Protobuf
            }
            _ => Format::Json,
        };
        let bytes = Bytes::from_request(req, state).await.map_err(|rejection| {
            let status = rejection.status();
            let kind = if status == axum::http::StatusCode::PAYLOAD_TOO_LARGE {
                JobErrorKind::TooLarge
            } else {
                JobErrorKind::Malformed
            };
            ApiError(JobError::new(
                kind,
                if kind == JobErrorKind::TooLarge {
                    "request body too large"
                } else {
                    "unreadable request body"
                },
                if kind == JobErrorKind::TooLarge {
                    "the body is larger than the limit --max-body-bytes".to_string()
                } else {
                    rejection.body_text()
                },
            ))
        })?;
        Ok(Self {
            bytes,
            input,
            output,
        })
    }
}

/// RFC 6901 pointer from serde_path_to_error's path; for a missing field, the field itself.
fn pointer(path: &serde_path_to_error::Path, message: &str) -> String {
    use serde_path_to_error::Segment;
    let mut p = String::new();
    for seg in path.iter() {
        match seg {
            Segment::Seq { index } => p.push_str(&format!("/{index}")),
            Segment::Map { key } => {
                p.push_str(&format!("/{}", key.replace('~', "~0").replace('/', "~1")))
            }
            Segment::Enum { variant } => p.push_str(&format!("/{variant}")),
            Segment::Unknown => {}
        }
    }
    if let Some(rest) = message.strip_prefix("missing field `")
        && let Some(field) = rest.split('`').next()
    {
        p.push('/');
        p.push_str(field);
    }
    p
}

fn json_error(e: serde_path_to_error::Error<serde_json::Error>) -> JobError {
    let inner = e.inner();
    match inner.classify() {
        serde_json::error::Category::Data => {
            let msg = inner.to_string();
            let msg = msg.split(" at line ").next().unwrap_or(&msg).to_string();
            JobError::invalid(
                "invalid request",
                vec![FieldError {
                    pointer: pointer(e.path(), &msg),
                    detail: msg,
                }],
            )
        }
        _ => JobError::malformed(format!("not valid JSON: {inner}")),
    }
}

/// A job request whose large JSON bodies may be parsed on every core (`super::json`).
pub trait ParallelJson: Sized {
    /// The request, or the body back to be parsed serially.
    fn parse_parallel(body: Bytes) -> Result<Self, Bytes> {
        Err(body)
    }
}

impl ParallelJson for crate::jobs::simulate::SimulateRequest {}
impl ParallelJson for crate::jobs::calibrate::CalibrateRequest {}

impl ParallelJson for crate::jobs::localize::LocalizeRequest {
    fn parse_parallel(body: Bytes) -> Result<Self, Bytes> {
        match super::json::parse_runs::<Self, crate::jobs::SampleSpec>(&body, "samples") {
            Some((mut req, runs)) => {
                // The body goes before the runs are joined: the peak is one copy of the samples less.
                drop(body);
                req.samples = super::json::concat(runs);
                Ok(req)
            }
            None => Err(body),
        }
    }
}

/// JSON bodies from this size are tried in parallel first.
const PARALLEL_JSON_BYTES: usize = 1 << 20;

/// Decode a body into a job request; the bytes are dropped as soon as they are read. JSON is
/// parsed the fast way (a large body on every core), and again serially with path tracking
/// only when that fails, for the pointer.
pub fn decode<T: DeserializeOwned + FromProto + ParallelJson>(
    bytes: Bytes,
    input: Format,
) -> Result<T, JobError> {
    match input {
        Format::Json => {
            let bytes = if bytes.len() >= PARALLEL_JSON_BYTES {
                match T::parse_parallel(bytes) {
                    Ok(v) => return Ok(v),
                    Err(bytes) => bytes,
                }
            } else {
                bytes
            };
            match serde_json::from_slice(&bytes) {
                Ok(v) => Ok(v),
                Err(_) => {
                    let de = &mut serde_json::Deserializer::from_slice(&bytes);
                    match serde_path_to_error::deserialize::<_, T>(de) {
                        Ok(v) => Ok(v),
                        Err(e) => Err(json_error(e)),
                    }
                }
            }
        }
        Format::Protobuf => {
            let p = T::Proto::decode(bytes.as_ref())
                .map_err(|e| JobError::malformed(format!("not a valid protobuf message: {e}")))?;
            drop(bytes);
            T::from_proto(p)
        }
    }
}

fn internal(e: serde_json::Error) -> JobError {
    JobError::new(
        JobErrorKind::Internal,
        "cannot encode the response",
        e.to_string(),
    )
}

/// Items per chunk of a parallel JSON encoding.
const JSON_CHUNK: usize = 4096;

/// `items` as the inside of a JSON array, encoded in parallel chunks (rayon: the caller is on
/// the job pool). Joined in order, the chunks are exactly serde_json's encoding of the items.
fn json_array<T: Serialize + Sync>(items: &[T]) -> Result<Vec<Bytes>, JobError> {
    use rayon::prelude::*;
    items
        .par_chunks(JSON_CHUNK)
        .enumerate()
        .map(|(i, chunk)| {
            let mut out = Vec::with_capacity(chunk.len() * 256);
            for (j, item) in chunk.iter().enumerate() {
                if i > 0 || j > 0 {
                    out.push(b',');
                }
                serde_json::to_writer(&mut out, item).map_err(internal)?;
            }
            Ok(Bytes::from(out))
        })
        .collect()
}

/// A response's JSON as chunks: the big arrays are encoded in parallel, and the answer is sent
/// chunk by chunk without being copied into one buffer.
pub trait JsonChunks: Serialize {
    fn json_chunks(&self) -> Result<Vec<Bytes>, JobError> {
        serde_json::to_vec(self)
            .map(|v| vec![Bytes::from(v)])
            .map_err(internal)
    }
}

impl JsonChunks for crate::jobs::calibrate::CalibrateResponse {}

impl JsonChunks for crate::jobs::localize::LocalizeResponse {
    fn json_chunks(&self) -> Result<Vec<Bytes>, JobError> {
        if self.estimates.is_empty() {
            return serde_json::to_vec(self)
                .map(|v| vec![Bytes::from(v)])
                .map_err(internal);
        }
        let mut out = vec![Bytes::from_static(b"{\"estimates\":[")];
        out.extend(json_array(&self.estimates)?);
        let mut tail = b"]".to_vec();
        if let Some(j) = &self.joint {
            tail.extend_from_slice(b",\"joint\":");
            serde_json::to_writer(&mut tail, j).map_err(internal)?;
        }
        tail.push(b'}');
        out.push(Bytes::from(tail));
        Ok(out)
    }
}

impl JsonChunks for crate::jobs::simulate::SimulateResponse {
    fn json_chunks(&self) -> Result<Vec<Bytes>, JobError> {
        let mut out = vec![Bytes::from_static(b"{\"samples\":[")];
        out.extend(json_array(&self.samples)?);
        let mut tail = b"]".to_vec();
        if let Some(s) = &self.summary {
            tail.extend_from_slice(b",\"summary\":");
            serde_json::to_writer(&mut tail, s).map_err(internal)?;
        }
        tail.push(b'}');
        out.push(Bytes::from(tail));
        Ok(out)
    }
}

/// Encode a job response in `output`'s format, as chunks of the body.
pub fn encode<T: JsonChunks + ToProto>(value: &T, output: Format) -> Result<Vec<Bytes>, JobError> {
    match output {
        Format::Json => value.json_chunks(),
        Format::Protobuf => Ok(vec![Bytes::from(value.to_proto().encode_to_vec())]),
    }
}
