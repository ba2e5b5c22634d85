//! The bytes of a job: a request body decoded into the job's request (JSON, a large body parsed
//! on every core; or protobuf), and its answer encoded as chunks of a body (JSON, the big
//! arrays in parallel and the localize objects written while the job runs; or protobuf). The
//! REST adapter and the batch command line both use it; neither knows the other.

pub mod problem;

use bytes::Bytes;
use prost::Message;

use crate::jobs::{FieldError, Job, JobContext, JobError};
use crate::wire::{FromProto, ToProto};

pub const PROTOBUF: &str = "application/x-protobuf";
pub const JSON: &str = "application/json";

/// How a body is encoded.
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

/// A body that serde could not read as `T`: an invalid field (422, with its pointer and the
/// job's title), or not JSON at all (400). A NaN or an Infinity, which JSON does not have, is
/// named as such, with where it stands.
fn json_error(
    e: serde_path_to_error::Error<serde_json::Error>,
    bytes: &[u8],
    title: &str,
) -> JobError {
    let inner = e.inner();
    match inner.classify() {
        serde_json::error::Category::Data => {
            let msg = inner.to_string();
            let msg = msg.split(" at line ").next().unwrap_or(&msg).to_string();
            JobError::invalid(
                title,
                vec![FieldError {
                    pointer: pointer(e.path(), &msg),
                    detail: msg,
                }],
            )
        }
        _ => {
            let at = pointer(e.path(), "");
            let field = if at.is_empty() {
                String::new()
            } else {
                format!(", in {at}")
            };
            match non_finite_at(bytes, inner.line(), inner.column()) {
                Some(word) => JobError::malformed(format!(
                    "not valid JSON: {word} at line {} column {}{field}: JSON has no NaN or \
                     Infinity; send a finite number, or null where a value may be absent",
                    inner.line(),
                    inner.column()
                )),
                None => JobError::malformed(format!("not valid JSON: {inner}")),
            }
        }
    }
}

/// The NaN or Infinity (as Python's json, JavaScript and numpy write them) at or just before
/// `line`:`column` (1-based, as serde_json counts) of `bytes`, if one stands there.
fn non_finite_at(bytes: &[u8], line: usize, column: usize) -> Option<&'static str> {
    let start = if line <= 1 {
        0
    } else {
        memchr::memchr_iter(b'\n', bytes).nth(line - 2)? + 1
    };
    let at = start + column.checked_sub(1)?;
    // serde_json stops on the first byte it cannot take: the word's first letter, or the
    // letter after a sign.
    for from in [at, at.saturating_sub(1), at.saturating_sub(2)] {
        let rest = bytes.get(from..)?;
        for word in [
            "-Infinity",
            "+Infinity",
            "Infinity",
            "-inf",
            "inf",
            "NaN",
            "nan",
        ] {
            if rest.len() >= word.len() && rest[..word.len()].eq_ignore_ascii_case(word.as_bytes())
            {
                return Some(if word.contains("nan") || word == "NaN" {
                    "NaN"
                } else {
                    "Infinity"
                });
            }
        }
    }
    None
}

/// JSON bodies from this size are tried in parallel first.
const PARALLEL_JSON_BYTES: usize = 1 << 20;

/// Decode a body into a job request; the bytes are dropped as soon as they are read. JSON is
/// parsed the fast way (a large body on every core), and again serially with path tracking
/// only when that fails, for the pointer.
pub fn decode<J: Job>(bytes: Bytes, input: Format) -> Result<J::Request, JobError>
where
    J::Request: FromProto,
{
    match input {
        Format::Json => {
            let bytes = if bytes.len() >= PARALLEL_JSON_BYTES {
                match J::parse_json_parallel(bytes) {
                    Ok(v) => return Ok(v),
                    Err(bytes) => bytes,
                }
            } else {
                bytes
            };
            match serde_json::from_slice(&bytes) {
                Ok(v) => Ok(v),
                Err(first) => {
                    // Again with the path tracked, for the pointer of a data error.
                    let de = &mut serde_json::Deserializer::from_slice(&bytes);
                    match serde_path_to_error::deserialize::<_, J::Request>(de) {
                        Err(e) => Err(json_error(e, &bytes, J::INVALID)),
                        // Only trailing characters fail the first parse and not this one.
                        Ok(_) => Err(JobError::malformed(format!("not valid JSON: {first}"))),
                    }
                }
            }
        }
        Format::Protobuf => {
            // Decoded from the `Bytes` themselves: a packed column keeps its bytes in the body
            // instead of being copied out (`wire::packed`).
            let p = <J::Request as FromProto>::Proto::decode(bytes)
                .map_err(|e| JobError::malformed(format!("not a valid protobuf message: {e}")))?;
            J::Request::from_proto(p)
        }
    }
}

/// Run job `J` on `req` and encode its answer in `output`'s format, as chunks of the body.
pub fn run<J: Job>(
    req: J::Request,
    output: Format,
    ctx: &JobContext,
) -> Result<Vec<Bytes>, JobError>
where
    J::Answer: ToProto,
{
    crate::telemetry::run_counted::<J, _>(req, |req| {
        let req = match output {
            Format::Json => match J::run_json(req, ctx) {
                Ok(answer) => return answer,
                Err(req) => req,
            },
            Format::Protobuf => req,
        };
        encode::<J>(J::run(req, ctx)?, output)
    })
}

/// Run job `J` on `req` into its answer, its size recorded as [`run`] records it: the road
/// of an answer that is written in another form (the command line's CSV).
pub fn answer<J: Job>(req: J::Request, ctx: &JobContext) -> Result<J::Answer, JobError> {
    crate::telemetry::run_counted::<J, _>(req, |req| J::run(req, ctx))
}

/// Encode job `J`'s answer in `output`'s format, as chunks of the body.
pub fn encode<J: Job>(answer: J::Answer, output: Format) -> Result<Vec<Bytes>, JobError>
where
    J::Answer: ToProto,
{
    match output {
        Format::Json => J::answer_json(&answer),
        Format::Protobuf => Ok(answer.proto_chunks()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::Limits;
    use crate::jobs::localize::json::answer_tests::request;
    use crate::jobs::localize::localize;
    use prost::Message;

    #[test]
    fn a_rows_answer_in_chunks_is_its_protobuf_encoding() {
        let ctx = JobContext::new(Limits::default());
        for (n, joint, nonlinear) in [
            (1, false, false),
            (300, false, false),
            (40, true, false),
            (30, false, true),
        ] {
            let mut req = request(n, joint);
            if nonlinear {
                // σ from the residuals: the answer has the pooled σ, field 4, last.
                req.method = crate::jobs::survey::Method::Nonlinear;
            }
            let out = localize(req, &ctx).unwrap();
            assert_eq!(out.estimates.len(), n);
            assert_eq!(out.noise_estimate.is_some(), nonlinear);
            let whole = out.clone().into_proto().encode_to_vec();
            assert_eq!(out.proto_chunks().concat(), whole, "{n} {joint}");
        }
    }

    #[test]
    fn a_columns_answer_in_chunks_is_its_protobuf_encoding() {
        let ctx = JobContext::new(Limits::default());
        for (joint, nonlinear) in [(false, false), (true, false), (false, true)] {
            let mut req = request(300, joint);
            if nonlinear {
                req.method = crate::jobs::survey::Method::Nonlinear;
            }
            req.sample_columns = Some(crate::jobs::columns::SampleColumns::from_samples(
                &req.samples,
            ));
            req.samples = vec![];
            let out = localize(req, &ctx).unwrap();
            assert!(out.estimate_columns.is_some());
            assert_eq!(out.noise_estimate.is_some(), nonlinear);
            let whole = out.clone().into_proto().encode_to_vec();
            let chunks = out.proto_chunks();
            assert!(chunks.len() > 5);
            assert_eq!(chunks.concat(), whole);
        }
    }
}
