//! RFC 9457 problem details: every error the REST API gives is `application/problem+json` with
//! a status, a title, a detail and, for invalid input, a JSON pointer to each offending field.

pub use crate::codec::problem::{PROBLEM_JSON, Problem, status_of};
use crate::jobs::{JobError, JobErrorKind};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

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
