//! Job errors: what went wrong, in terms a client can act on. Every transport maps them once:
//! REST to RFC 9457 problem details, gRPC to a status with the same detail.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// One offending field: an RFC 6901 JSON pointer into the request and the rule it broke.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct FieldError {
    /// e.g. `/samples/17/readings_nt/2`.
    pub pointer: String,
    /// The rule the field broke.
    pub detail: String,
}

/// The class of an error, which decides its HTTP status and gRPC code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobErrorKind {
    /// The body is not JSON or protobuf at all (400 / INVALID_ARGUMENT).
    Malformed,
    /// The body parses but breaks a rule (422 / INVALID_ARGUMENT).
    Invalid,
    /// The body is larger than the limit (413 / RESOURCE_EXHAUSTED).
    TooLarge,
    /// Content-Type not JSON or protobuf (415 / INVALID_ARGUMENT).
    UnsupportedMediaType,
    /// Accept asks for a form the route cannot give, e.g. a picture of a localize job (406).
    NotAcceptable,
    /// The server is at capacity (503 + Retry-After / RESOURCE_EXHAUSTED).
    Overloaded,
    /// The job ran past its time limit (503 / DEADLINE_EXCEEDED).
    Timeout,
    /// The request's body did not arrive within its deadline (408 / DEADLINE_EXCEEDED).
    BodyTimeout,
    /// A bug: should never be seen (500 / INTERNAL).
    Internal,
}

/// A job's failure: a title, a detail, and the offending fields.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{title}: {detail}")]
pub struct JobError {
    pub kind: JobErrorKind,
    pub title: String,
    pub detail: String,
    pub errors: Vec<FieldError>,
}

impl JobError {
    pub fn new(kind: JobErrorKind, title: impl Into<String>, detail: impl Into<String>) -> Self {
        Self {
            kind,
            title: title.into(),
            detail: detail.into(),
            errors: vec![],
        }
    }

    /// 422 with the offending fields; the detail lists them.
    pub fn invalid(title: &str, errors: Vec<FieldError>) -> Self {
        let detail = errors
            .iter()
            .map(|e| format!("{}: {}", e.pointer, e.detail))
            .collect::<Vec<_>>()
            .join("; ");
        Self {
            kind: JobErrorKind::Invalid,
            title: title.to_string(),
            detail,
            errors,
        }
    }

    /// `first`'s value when both checks passed; otherwise the error, with the field errors of
    /// both when both failed (`first`'s title and detail): every problem of a request at once.
    pub fn either<T>(
        first: Result<T, JobError>,
        more: Result<(), JobError>,
    ) -> Result<T, JobError> {
        match (first, more) {
            (Ok(v), Ok(())) => Ok(v),
            (Err(mut e), Err(more)) => {
                e.errors.extend(more.errors);
                Err(e)
            }
            (Err(e), Ok(())) | (Ok(_), Err(e)) => Err(e),
        }
    }

    /// 422 for one field.
    pub fn field(title: &str, pointer: impl Into<String>, detail: impl Into<String>) -> Self {
        Self::invalid(
            title,
            vec![FieldError {
                pointer: pointer.into(),
                detail: detail.into(),
            }],
        )
    }

    pub fn malformed(detail: impl Into<String>) -> Self {
        Self::new(JobErrorKind::Malformed, "malformed request body", detail)
    }

    /// A body (or input file) over `--max-body-bytes`.
    pub fn too_large() -> Self {
        Self::new(
            JobErrorKind::TooLarge,
            "request body too large",
            "the body is larger than the limit --max-body-bytes",
        )
    }

    /// An answer serde_json could not encode (a bug).
    pub fn encoding(e: serde_json::Error) -> Self {
        Self::new(
            JobErrorKind::Internal,
            "cannot encode the response",
            e.to_string(),
        )
    }

    pub fn timeout() -> Self {
        Self::new(
            JobErrorKind::Timeout,
            "request timed out",
            "the job ran past the per-request time limit (--request-timeout)",
        )
    }

    /// A REST body still arriving when `--body-timeout` passed.
    pub fn body_timeout(seconds: f64) -> Self {
        Self::new(
            JobErrorKind::BodyTimeout,
            "request body timed out",
            format!(
                "the body did not arrive within {seconds} s of the request's head (--body-timeout)"
            ),
        )
    }

    /// A job that the jobs admitted leave no room for (`--max-inflight-bytes`): 503, retry.
    pub fn memory_busy() -> Self {
        Self::new(
            JobErrorKind::Overloaded,
            "server at capacity",
            "the jobs running hold this server's memory budget (--max-inflight-bytes); retry \
             shortly",
        )
    }

    /// A job that would hold more than the whole memory budget: it can never be admitted.
    pub fn too_large_for_memory(bytes: usize, limit: usize) -> Self {
        Self::new(
            JobErrorKind::TooLarge,
            "request too large for this server",
            format!(
                "this request's job would hold about {} MB at once, more than this server's \
                 memory budget (--max-inflight-bytes, {} MB): send a smaller one",
                bytes.div_ceil(1_000_000),
                limit / 1_000_000
            ),
        )
    }

    pub fn overloaded() -> Self {
        Self::new(
            JobErrorKind::Overloaded,
            "server at capacity",
            "every job slot is taken (--max-jobs); retry shortly",
        )
    }
}
