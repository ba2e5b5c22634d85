//! RFC 9457 problem details: every error the REST API gives is `application/problem+json` with
//! a status, a title, a detail and, for invalid input, a JSON pointer to each offending field.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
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

/// A job error as an HTTP response.
pub struct ApiError(pub JobError);

impl From<JobError> for ApiError {
    fn from(e: JobError) -> Self {
        Self(e)
    }
}

pub fn problem(status: StatusCode, title: &str, detail: impl Into<String>) -> Response {
    ApiError(JobError::new(JobErrorKind::Internal, title, detail)).with_status(status)
}

impl ApiError {
    fn with_status(self, status: StatusCode) -> Response {
        let body = Problem::new(self.0, status);
        let bytes = serde_json::to_vec(&body).unwrap_or_else(|_| b"{}".to_vec());
        let mut resp = (status, bytes).into_response();
        resp.headers_mut()
            .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        if status == StatusCode::REQUEST_TIMEOUT {
            // The rest of the body is still on its way: the connection cannot be reused.
            resp.headers_mut()
                .insert(header::CONNECTION, HeaderValue::from_static("close"));
        }
        if status == StatusCode::SERVICE_UNAVAILABLE {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        }
        resp
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = status_of(self.0.kind);
        self.with_status(status)
    }
}
