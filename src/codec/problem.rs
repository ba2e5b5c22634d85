//! RFC 9457 problem details: how every refusal reads, whoever carries it — the REST API's
//! `application/problem+json` answers and the batch command line's stderr — with a status, a
//! title, a detail and, for invalid input, a JSON pointer to each offending field.

use http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::jobs::{FieldError, JobError, JobErrorKind};

/// An RFC 9457 problem.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Problem {
    /// Always `about:blank`: the status and title say it all.
    #[serde(rename = "type")]
    pub kind: String,
    /// A short summary of the problem type, e.g. "invalid localize request".
    pub title: String,
    /// The HTTP status code.
    pub status: u16,
    /// What went wrong with this request: every violation in one line.
    pub detail: String,
    /// The offending fields, for invalid input.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<FieldError>,
}

impl Problem {
    /// A job error as the problem answered with `status`.
    pub fn new(e: JobError, status: StatusCode) -> Self {
        Self {
            kind: "about:blank".into(),
            title: e.title,
            status: status.as_u16(),
            detail: e.detail,
            errors: e.errors,
        }
    }
}

pub const PROBLEM_JSON: &str = "application/problem+json";

pub fn status_of(kind: JobErrorKind) -> StatusCode {
    match kind {
        JobErrorKind::Malformed => StatusCode::BAD_REQUEST,
        JobErrorKind::Invalid => StatusCode::UNPROCESSABLE_ENTITY,
        JobErrorKind::TooLarge => StatusCode::PAYLOAD_TOO_LARGE,
        JobErrorKind::UnsupportedMediaType => StatusCode::UNSUPPORTED_MEDIA_TYPE,
        JobErrorKind::NotAcceptable => StatusCode::NOT_ACCEPTABLE,
        JobErrorKind::Overloaded | JobErrorKind::Timeout => StatusCode::SERVICE_UNAVAILABLE,
        JobErrorKind::BodyTimeout => StatusCode::REQUEST_TIMEOUT,
        JobErrorKind::Internal => StatusCode::INTERNAL_SERVER_ERROR,
    }
}
