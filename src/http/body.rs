//! The job endpoints' bodies over HTTP: the formats in and out from `Content-Type` and
//! `Accept` (the request body is JSON, the default when no Content-Type is sent, or protobuf;
//! the answer is protobuf when `Accept` asks for it, JSON otherwise), the body read within its
//! limit and deadline once the job's hold on the memory budget is taken (before the body is
//! read when its length is declared), and the answer's chunks sent as they are. Decoding and encoding are
//! [`crate::codec`]'s, and run on the job pool with the job, not on the async runtime.

use axum::body::Bytes;
use axum::extract::{FromRequest, Request};
use axum::http::{HeaderMap, header};

use super::problem::ApiError;
use crate::codec::{Format, JSON, PROTOBUF};
use crate::jobs::job::held_by_body;
use crate::jobs::{Job, JobError, JobErrorKind};
use crate::pool::Held;

/// A request body of job `J`, not yet decoded, with the formats in and out and the job's hold
/// on the server's memory budget.
pub struct Negotiated<J> {
    pub bytes: Bytes,
    pub input: Format,
    pub output: Format,
    /// `Accept` asks for a document (a picture, GeoJSON: one of
    /// [`crate::jobs::picture::RENDERINGS`]) instead of the answer's data.
    pub rendering: Option<&'static str>,
    /// What the job holds of the budget, by its body ([`Job::HELD_PER_BODY_BYTE`]).
    pub held: Held,
    job: std::marker::PhantomData<fn() -> J>,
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

impl<J: Job> FromRequest<super::AppState> for Negotiated<J> {
    type Rejection = ApiError;

    /// The headers are read here, before the future: the future then holds only the body, not
    /// the whole request (an `async fn` keeps its arguments for its whole life, and the
    /// future is copied on its way into the router's boxes on every request).
    fn from_request(
        req: Request,
        state: &super::AppState,
    ) -> impl Future<Output = Result<Self, Self::Rejection>> + Send {
        let formats = formats(req.headers());
        let rendering = header_str(req.headers(), header::ACCEPT).and_then(|a| {
            crate::jobs::picture::RENDERINGS
                .into_iter()
                .find(|m| contains_ignore_case(a, m))
        });
        let declared = req
            .headers()
            .get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse::<u64>().ok());
        let (limit, deadline) = (state.max_body_bytes, state.body_timeout);
        let budget = state.pool.budget().clone();
        // A client that waits for `100 Continue` has not sent the body: it reads a refusal at
        // once, and nothing need be discarded.
        let drain = !req
            .headers()
            .get(header::EXPECT)
            .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"100-continue"));
        let body = req.into_body();
        async move {
            let (input, output) = formats?;
            let protobuf = input == Format::Protobuf;
            let admit = |n: u64| {
                budget
                    .hold(J::NAME, held_by_body::<J>(n, protobuf))
                    .map_err(ApiError)
            };
            // Boxed: the timer would double the size of this future, which is copied on its
            // way into the router's boxes (`http::tests`).
            let read = Box::pin(tokio::time::timeout(
                deadline,
                read_body(body, declared, limit, drain, admit),
            ));
            let (bytes, held) = match read.await {
                Ok(read) => read?,
                Err(_) => return Err(ApiError(JobError::body_timeout(deadline.as_secs_f64()))),
            };
            Ok(Self {
                bytes,
                input,
                output,
                rendering,
                held,
                job: std::marker::PhantomData,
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
/// `admit` takes the job's hold for a body of so many bytes: before the body is read when its
/// length is declared (a refusal then drains it as above), once it is read otherwise.
async fn read_body(
    mut body: axum::body::Body,
    declared: Option<u64>,
    limit: usize,
    drain: bool,
    admit: impl Fn(u64) -> Result<Held, ApiError>,
) -> Result<(Bytes, Held), ApiError> {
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
    let mut held = None;
    if let Some(n) = declared {
        match admit(n) {
            Ok(h) => held = Some(h),
            Err(e) => {
                if drain {
                    Box::pin(discard(body, n)).await;
                }
                return Err(e);
            }
        }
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
    let bytes = match joined {
        Some(buf) => buf.freeze(),
        None => first.unwrap_or_default(),
    };
    let held = match held {
        Some(h) => h,
        None => admit(bytes.len() as u64)?,
    };
    Ok((bytes, held))
}

/// A response body sent chunk by chunk, without copying them into one buffer, and with its
/// exact length known (a `Content-Length`, not chunked transfer encoding).
pub struct Chunks {
    chunks: std::collections::VecDeque<Bytes>,
    remaining: u64,
    /// The job's hold on the memory budget, given back once the answer has been sent.
    _held: Option<Held>,
}

impl Chunks {
    pub fn new(chunks: Vec<Bytes>) -> Self {
        Self::held(chunks, None)
    }

    /// The answer's chunks, keeping `held` until they are sent (or the body is dropped).
    pub fn held(chunks: Vec<Bytes>, held: Option<Held>) -> Self {
        let remaining = chunks.iter().map(|c| c.len() as u64).sum();
        // The vector's own buffer (no allocation).
        let mut chunks = std::collections::VecDeque::from(chunks);
        chunks.retain(|c| !c.is_empty());
        Self {
            chunks,
            remaining,
            _held: held,
        }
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

#[cfg(test)]
mod tests {
    use super::*;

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
