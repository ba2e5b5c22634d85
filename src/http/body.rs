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
use crate::jobs::{FieldError, JobContext, JobError, JobErrorKind, JobRequest};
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
    /// `Accept` asks for a picture (image/svg+xml) instead of the answer's data.
    pub picture: bool,
}

fn header_str(h: &HeaderMap, name: header::HeaderName) -> Option<&str> {
    h.get(name).and_then(|v| v.to_str().ok())
}

/// `haystack` contains `needle` (lowercase ASCII), ignoring ASCII case.
fn contains_ignore_case(haystack: &str, needle: &str) -> bool {
    haystack
        .as_bytes()
        .windows(needle.len())
        .any(|w| w.eq_ignore_ascii_case(needle.as_bytes()))
}

impl FromRequest<super::AppState> for Negotiated {
    type Rejection = ApiError;

    /// The headers are read here, before the future: the future then holds only the body, not
    /// the whole request (an `async fn` keeps its arguments for its whole life, and the
    /// future is copied on its way into the router's boxes on every request).
    fn from_request(
        req: Request,
        state: &super::AppState,
    ) -> impl Future<Output = Result<Self, Self::Rejection>> + Send {
        let formats = formats(req.headers());
        let picture = header_str(req.headers(), header::ACCEPT)
            .is_some_and(|a| contains_ignore_case(a, crate::jobs::pictures::SVG));
        let declared = req
            .headers()
            .get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse::<u64>().ok());
        let (limit, deadline) = (state.max_body_bytes, state.body_timeout);
        // A client that waits for `100 Continue` has not sent the body: it reads a refusal at
        // once, and nothing need be discarded.
        let drain = !req
            .headers()
            .get(header::EXPECT)
            .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"100-continue"));
        let body = req.into_body();
        async move {
            let (input, output) = formats?;
            // Boxed: the timer would double the size of this future, which is copied on its
            // way into the router's boxes (`http::tests`).
            let read = Box::pin(tokio::time::timeout(
                deadline,
                read_body(body, declared, limit, drain),
            ));
            let bytes = match read.await {
                Ok(read) => read?,
                Err(_) => return Err(ApiError(JobError::body_timeout(deadline.as_secs_f64()))),
            };
            Ok(Self {
                bytes,
                input,
                output,
                picture,
            })
        }
    }
}

/// The body's format from `Content-Type` (JSON when absent) and the answer's from `Accept`.
fn formats(headers: &HeaderMap) -> Result<(Format, Format), ApiError> {
    let input = match header_str(headers, header::CONTENT_TYPE) {
        None => Format::Json,
        Some(ct) => {
            let essence = ct.split(';').next().unwrap_or("").trim();
            match essence {
                e if e.eq_ignore_ascii_case(JSON) => Format::Json,
                e if e.eq_ignore_ascii_case(PROTOBUF)
                    || e.eq_ignore_ascii_case("application/protobuf") =>
                {
                    Format::Protobuf
                }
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
    let output = match header_str(headers, header::ACCEPT) {
        Some(a)
            if contains_ignore_case(a, PROTOBUF)
                || contains_ignore_case(a, "application/protobuf") =>
        {
            Format::Protobuf
        }
        _ => Format::Json,
    };
    Ok((input, output))
}

/// How much more than the limit the server reads and throws away of a body over the limit
/// before it answers 413, and for how long: a client that writes its whole body before reading
/// (Python's urllib, most blocking clients) then reads the 413 instead of failing on a
/// connection closed under it. Past either bound the answer goes out and the connection
/// closes.
const DISCARD_BYTES: u64 = 64 << 20;
const DISCARD_TIME: std::time::Duration = std::time::Duration::from_secs(5);

/// Read and drop the rest of `body`, within `budget` bytes and [`DISCARD_TIME`].
async fn discard(mut body: axum::body::Body, budget: u64) {
    use http_body_util::BodyExt;
    let drain = async {
        let mut read = 0u64;
        while let Some(Ok(frame)) = body.frame().await {
            if let Ok(data) = frame.into_data() {
                read += data.len() as u64;
                if read > budget {
                    return;
                }
            }
        }
    };
    let _ = tokio::time::timeout(DISCARD_TIME, drain).await;
}

/// The body, at most `limit` bytes (`declared`: its `Content-Length`). One frame is kept as it
/// came; several are copied as they arrive into one buffer sized by the `Content-Length` (each
/// frame freed once copied: a large body is held once, not once in frames and again joined).
/// A body over the limit is refused; with `drain`, after reading the rest of it ([`discard`]).
async fn read_body(
    mut body: axum::body::Body,
    declared: Option<u64>,
    limit: usize,
    drain: bool,
) -> Result<Bytes, ApiError> {
    use http_body_util::BodyExt;
    let too_large = || ApiError(JobError::too_large());
    // A body of up to the limit and DISCARD_BYTES more is read to its end before the refusal.
    let budget = limit as u64 + DISCARD_BYTES;
    if let Some(n) = declared.filter(|n| *n > limit as u64) {
        if drain && n <= budget {
            Box::pin(discard(body, n)).await;
        }
        return Err(too_large());
    }
    let mut first: Option<Bytes> = None;
    let mut joined: Option<bytes::BytesMut> = None;
    let mut len = 0usize;
    while let Some(frame) = body.frame().await {
        let frame = frame.map_err(|e| {
            ApiError(JobError::new(
                JobErrorKind::Malformed,
                "unreadable request body",
                e.to_string(),
            ))
        })?;
        let Ok(data) = frame.into_data() else {
            continue;
        };
        len += data.len();
        if len > limit {
            if drain {
                Box::pin(discard(body, budget.saturating_sub(len as u64))).await;
            }
            return Err(too_large());
        }
        match (&mut joined, first.take()) {
            (Some(buf), _) => buf.extend_from_slice(&data),
            (None, None) => first = Some(data),
            (None, Some(one)) => {
                let capacity = declared.map_or(len, |n| n as usize).max(len);
                let mut buf = bytes::BytesMut::with_capacity(capacity);
                buf.extend_from_slice(&one);
                buf.extend_from_slice(&data);
                joined = Some(buf);
            }
        }
        if declared == Some(len as u64) {
            // All the declared bytes are in: hyper has read the body to its end, and waiting
            // for the end-of-body frame would cost another turn of the connection's task.
            break;
        }
    }
    Ok(match joined {
        Some(buf) => buf.freeze(),
        None => first.unwrap_or_default(),
    })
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
pub fn decode<T: DeserializeOwned + FromProto + ParallelJson + JobRequest>(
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
                Err(first) => {
                    // Again with the path tracked, for the pointer of a data error.
                    let de = &mut serde_json::Deserializer::from_slice(&bytes);
                    match serde_path_to_error::deserialize::<_, T>(de) {
                        Err(e) => Err(json_error(e, &bytes, T::INVALID)),
                        // Only trailing characters fail the first parse and not this one.
                        Ok(_) => Err(JobError::malformed(format!("not valid JSON: {first}"))),
                    }
                }
            }
        }
        Format::Protobuf => {
            // Decoded from the `Bytes` themselves: a packed column keeps its bytes in the body
            // instead of being copied out (proto::packed).
            let p = T::Proto::decode(bytes)
                .map_err(|e| JobError::malformed(format!("not a valid protobuf message: {e}")))?;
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
/// One chunk is encoded where the caller is: a hop to the pool costs more than a few items.
fn json_array<T: Serialize + Sync>(items: &[T]) -> Result<Vec<Bytes>, JobError> {
    use rayon::prelude::*;
    let chunk = |i: usize, chunk: &[T]| {
        let mut out = Vec::with_capacity(chunk.len() * 384);
        for (j, item) in chunk.iter().enumerate() {
            if i > 0 || j > 0 {
                out.push(b',');
            }
            serde_json::to_writer(&mut out, item).map_err(internal)?;
        }
        Ok(Bytes::from(out))
    };
    if items.len() <= JSON_CHUNK {
        return Ok(vec![chunk(0, items)?]);
    }
    items
        .par_chunks(JSON_CHUNK)
        .enumerate()
        .map(|(i, c)| chunk(i, c))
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

// Its objects form is written by `FusedJson`; what is left (columns) is a few flat arrays.
impl JsonChunks for crate::jobs::localize::LocalizeResponse {}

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

/// A job request whose JSON answer can be written while the job runs, run by run of samples,
/// instead of being built whole and encoded after (less memory, one pass over the estimates).
pub trait FusedJson: Sized {
    /// The JSON answer, or the request back when this one is built and encoded the usual way.
    #[allow(clippy::result_large_err)]
    fn fused_json(self, _ctx: &JobContext) -> Result<Result<Vec<Bytes>, JobError>, Self> {
        Err(self)
    }
}

impl FusedJson for crate::jobs::simulate::SimulateRequest {}
impl FusedJson for crate::jobs::calibrate::CalibrateRequest {}

impl FusedJson for crate::jobs::localize::LocalizeRequest {
    fn fused_json(self, ctx: &JobContext) -> Result<Result<Vec<Bytes>, JobError>, Self> {
        if self.sample_columns.is_some() {
            return Err(self);
        }
        Ok(localize_json(self, ctx, JSON_CHUNK))
    }
}

/// `localize` answered in JSON, `run` samples at a time: exactly serde_json's encoding of
/// `localize(req)`'s response (the objects form; test below).
fn localize_json(
    req: crate::jobs::localize::LocalizeRequest,
    ctx: &JobContext,
    run: usize,
) -> Result<Vec<Bytes>, JobError> {
    crate::jobs::localize::prepare(req, ctx)?.run(JsonWriter { run }, ctx)
}

/// The localize sink that writes the JSON answer as the estimates are made, a buffer a run of
/// `run` samples. The object's head goes at the start of the first run's buffer and its tail at
/// the end of the last: a small answer is one buffer, one frame of the body.
struct JsonWriter {
    run: usize,
}

const LOCALIZE_HEAD: &[u8] = b"{\"estimates\":[";

/// One run's JSON: its estimates, each after a comma but the job's first.
struct JsonRun(Vec<u8>);

impl crate::jobs::localize::RunSink for JsonRun {
    type Done = Vec<u8>;

    fn put(&mut self, i: usize, estimate: &crate::jobs::Estimate) {
        if i > 0 {
            self.0.push(b',');
        }
        super::write::estimate(&mut self.0, estimate);
    }

    fn done(self) -> Vec<u8> {
        self.0
    }
}

impl crate::jobs::localize::Sink for JsonWriter {
    type Done = Vec<u8>;
    type Run<'a> = JsonRun;
    type Output = Vec<Bytes>;

    fn run_len(&self) -> usize {
        self.run
    }

    fn runs(&mut self, n: usize, _: crate::jobs::columns::Shape) -> Vec<JsonRun> {
        let run = self.run.max(1);
        (0..n.div_ceil(run))
            .map(|k| {
                let mut buf =
                    Vec::with_capacity(run.min(n - k * run) * 384 + LOCALIZE_HEAD.len() + 2);
                if k == 0 {
                    buf.extend_from_slice(LOCALIZE_HEAD);
                }
                JsonRun(buf)
            })
            .collect()
    }

    fn finish(
        self,
        mut runs: Vec<Vec<u8>>,
        joint: Option<crate::jobs::localize::JointFit>,
    ) -> Result<Vec<Bytes>, JobError> {
        let mut tail = runs.pop().unwrap_or_else(|| LOCALIZE_HEAD.to_vec());
        tail.push(b']');
        if let Some(j) = joint {
            tail.extend_from_slice(b",\"joint\":");
            serde_json::to_writer(&mut tail, &j).map_err(internal)?;
        }
        tail.push(b'}');
        runs.push(tail);
        Ok(runs.into_iter().map(Bytes::from).collect())
    }
}

/// Run `job` on `req` and encode its answer in `output`'s format, as chunks of the body.
pub fn run<Req: FusedJson + JobRequest, Resp: JsonChunks + ToProto>(
    req: Req,
    job: fn(Req, &JobContext) -> Result<Resp, JobError>,
    output: Format,
    ctx: &JobContext,
) -> Result<Vec<Bytes>, JobError> {
    crate::telemetry::sized(req, |req| {
        let req = match output {
            Format::Json => match req.fused_json(ctx) {
                Ok(answer) => return answer,
                Err(req) => req,
            },
            Format::Protobuf => req,
        };
        encode(job(req, ctx)?, output)
    })
}

/// A response body sent chunk by chunk, without copying them into one buffer, and with its
/// exact length known (a `Content-Length`, not chunked transfer encoding).
pub struct Chunks {
    chunks: std::collections::VecDeque<Bytes>,
    remaining: u64,
}

impl Chunks {
    pub fn new(chunks: Vec<Bytes>) -> Self {
        let remaining = chunks.iter().map(|c| c.len() as u64).sum();
        // The vector's own buffer (no allocation).
        let mut chunks = std::collections::VecDeque::from(chunks);
        chunks.retain(|c| !c.is_empty());
        Self { chunks, remaining }
    }
}

impl http_body::Body for Chunks {
    type Data = Bytes;
    type Error = std::convert::Infallible;

    fn poll_frame(
        mut self: std::pin::Pin<&mut Self>,
        _: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<Result<http_body::Frame<Bytes>, Self::Error>>> {
        let next = self.chunks.pop_front();
        if let Some(c) = &next {
            self.remaining -= c.len() as u64;
        }
        std::task::Poll::Ready(next.map(|c| Ok(http_body::Frame::data(c))))
    }

    fn is_end_stream(&self) -> bool {
        self.chunks.is_empty()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        http_body::SizeHint::with_exact(self.remaining)
    }
}

/// Encode a job response in `output`'s format, as chunks of the body.
pub fn encode<T: JsonChunks + ToProto>(value: T, output: Format) -> Result<Vec<Bytes>, JobError> {
    match output {
        Format::Json => value.json_chunks(),
        Format::Protobuf => Ok(value.proto_chunks()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::localize::{LocalizeRequest, localize};
    use crate::jobs::{Limits, SampleSpec};

    fn request(n: usize, joint: bool) -> LocalizeRequest {
        let mut req: LocalizeRequest =
            serde_json::from_str(include_str!("../../examples/localize.json")).unwrap();
        let base = req.samples[0];
        req.samples = (0..n)
            .map(|i| {
                let f = 1.0 + 0.01 * i as f64;
                SampleSpec {
                    position_m: [20.0 + i as f64, 20.0, 100.0],
                    heading_deg: Some(7.0 * i as f64),
                    attitude_deg: None,
                    // Every fifth sample reads nothing: singular, with a message.
                    readings_nt: base
                        .readings_nt
                        .map(|r| r.map(|x| if i % 5 == 3 { 0.0 } else { x * f })),
                }
            })
            .collect();
        req.method = crate::jobs::localize::Method::Euler;
        req.joint = joint;
        req
    }

    #[test]
    fn the_fused_localize_json_is_serde_jsons_encoding_of_the_response() {
        let ctx = JobContext::new(Limits::default());
        for (n, run, joint) in [
            (1, 4096, false),
            (10, 3, true),
            (10, 10, false),
            (9, 4, false),
        ] {
            let req = request(n, joint);
            let expect = serde_json::to_vec(&localize(req.clone(), &ctx).unwrap()).unwrap();
            let chunks = localize_json(req, &ctx, run).unwrap();
            // One buffer per run, the object's head and tail in the first and last.
            assert_eq!(chunks.len(), n.div_ceil(run));
            let got: Vec<u8> = chunks.concat();
            assert_eq!(
                String::from_utf8(got).unwrap(),
                String::from_utf8(expect).unwrap()
            );
        }
    }

    #[test]
    fn a_rows_answer_in_chunks_is_its_protobuf_encoding() {
        let ctx = JobContext::new(Limits::default());
        for (n, joint) in [(1, false), (300, false), (40, true)] {
            let out = localize(request(n, joint), &ctx).unwrap();
            assert_eq!(out.estimates.len(), n);
            let whole = out.clone().into_proto().encode_to_vec();
            assert_eq!(out.proto_chunks().concat(), whole, "{n} {joint}");
        }
    }

    #[test]
    fn a_columns_answer_in_chunks_is_its_protobuf_encoding() {
        let ctx = JobContext::new(Limits::default());
        for joint in [false, true] {
            let mut req = request(300, joint);
            req.sample_columns = Some(crate::jobs::columns::SampleColumns::from_samples(
                &req.samples,
            ));
            req.samples = vec![];
            let out = localize(req, &ctx).unwrap();
            assert!(out.estimate_columns.is_some());
            let whole = out.clone().into_proto().encode_to_vec();
            let chunks = out.proto_chunks();
            assert!(chunks.len() > 5);
            assert_eq!(chunks.concat(), whole);
        }
    }

    #[test]
    fn chunks_carry_their_exact_length() {
        use http_body::Body;
        let body = Chunks::new(vec![
            Bytes::from_static(b"ab"),
            Bytes::new(),
            Bytes::from_static(b"cde"),
        ]);
        assert_eq!(body.size_hint().exact(), Some(5));
        assert!(!body.is_end_stream());
        assert!(Chunks::new(vec![]).is_end_stream());
    }
}
