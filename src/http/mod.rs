//! The REST adapter: decode (JSON or protobuf), call a job on the pool, encode — one route
//! `POST /v1/{job}` for every job of the registry ([`crate::registry`]), its OpenAPI entry
//! made from the job's declaration ([`openapi::Jobs`]). Also health, readiness, Prometheus
//! metrics, the OpenAPI document and Swagger UI.

pub mod body;
pub mod openapi;
pub mod problem;

use axum::Router;
use axum::extract::State;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use metrics_exporter_prometheus::PrometheusHandle;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use utoipa::{OpenApi, ToSchema};
use utoipa_swagger_ui::SwaggerUi;

use openapi::{Jobs, Refine};

use crate::jobs::{Job, JobError, StreamJob};
use crate::pool::JobPool;
use crate::registry::{self, Visit};
use crate::wire::StreamProto;

/// Bodies up to this size are decoded on the I/O thread (a few microseconds).
const INLINE_BODY_BYTES: usize = 8 * 1024;
use crate::codec;
use crate::wire::{FromProto, ToProto};
use body::Negotiated;
use problem::{ApiError, Problem, problem};

/// What every handler shares, behind one reference count: a handler's copy of the state is one
/// atomic increment (the counts of shared `Arc`s are contended between the cores).
#[derive(Clone)]
pub struct AppState(Arc<Shared>);

impl AppState {
    pub fn new(shared: Shared) -> Self {
        Self(Arc::new(shared))
    }
}

impl std::ops::Deref for AppState {
    type Target = Shared;
    fn deref(&self) -> &Shared {
        &self.0
    }
}

pub struct Shared {
    pub pool: JobPool,
    pub metrics: PrometheusHandle,
    /// False once shutdown has begun.
    pub ready: Arc<AtomicBool>,
    /// Largest REST job body, bytes (`--max-body-bytes`).
    pub max_body_bytes: usize,
    /// How long a REST job body may take to arrive once its head is in (`--body-timeout`).
    pub body_timeout: std::time::Duration,
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "magtensor",
        description = "Locate magnetic dipoles with a cross-shaped tensor gradiometer and calibrate its sensor positions. Positions m (world), readings nT (sensor frame, s1..s4), gradients nT/m, moments A·m², angles degrees. Every endpoint of /v1 also takes and gives protobuf (application/x-protobuf; see proto/magtensor/v1/magtensor.proto)."
    ),
    paths(healthz, readyz, metrics_text),
    components(schemas(Problem, Health)),
    modifiers(&Jobs, &Refine)
)]
pub struct ApiDoc;

/// The OpenAPI document as pretty JSON (what `openapi/openapi.json` holds).
pub fn openapi_json() -> String {
    ApiDoc::openapi().to_pretty_json().unwrap_or_default()
}

/// Job `J` on a negotiated body: decoded, run and encoded in the format asked for (on the pool
/// unless it is small and cheap), or drawn when `Accept` asks for a picture. The job's hold on
/// the memory budget grows to what its request asks ([`Job::held_by_request`]) once decoded,
/// and is given back when the answer has been sent.
async fn run_job<J: Job>(state: &AppState, body: Negotiated<J>) -> Response
where
    J::Request: FromProto,
    J::Answer: ToProto,
{
    let Negotiated {
        bytes,
        input,
        output,
        rendering,
        mut held,
        ..
    } = body;
    if let Some(media) = rendering {
        return run_rendering::<J>(state, bytes, input, held, media).await;
    }
    let content_type = output.content_type();
    let result = if bytes.len() <= INLINE_BODY_BYTES {
        // A small body decodes in microseconds; a cheap job then runs here, others on the pool.
        // Boxed: the request is held across the await, and the future is copied on its way
        // into the router (`job_handler_futures_stay_small`).
        match codec::decode::<J>(bytes, input)
            .and_then(|req| held.grow_to(J::held_by_request(&req)).map(|()| req))
            .map(Box::new)
        {
            Err(e) => Err(e),
            Ok(req) if J::is_cheap(&req) => state
                .pool
                .run_inline(J::NAME, |ctx| codec::run::<J>(*req, output, ctx))
                .map(|chunks| (chunks, held)),
            Ok(req) => {
                state
                    .pool
                    .run(J::NAME, move |ctx| {
                        codec::run::<J>(*req, output, ctx).map(|chunks| (chunks, held))
                    })
                    .await
            }
        }
    } else {
        state
            .pool
            .run(J::NAME, move |ctx| {
                let req = codec::decode::<J>(bytes, input)?;
                held.grow_to(J::held_by_request(&req))?;
                codec::run::<J>(req, output, ctx).map(|chunks| (chunks, held))
            })
            .await
    };
    match result {
        Ok((chunks, held)) => {
            let body = axum::body::Body::new(body::Chunks::held(chunks, Some(held)));
            let mut r = (StatusCode::OK, body).into_response();
            r.headers_mut()
                .insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
            r
        }
        Err(e) => ApiError(e).into_response(),
    }
}

/// A job answered as the document `media` (a picture, GeoJSON): decoded, run and rendered on
/// the pool (drawing is not cheap); one the job does not render ([`Job::RENDERS`]) is 406 at
/// once.
async fn run_rendering<J: Job>(
    state: &AppState,
    bytes: bytes::Bytes,
    input: codec::Format,
    mut held: crate::pool::Held,
    media: &'static str,
) -> Response
where
    J::Request: FromProto,
{
    let not_acceptable = move || {
        JobError::new(
            crate::jobs::JobErrorKind::NotAcceptable,
            "not acceptable",
            format!(
                "{} answers application/json, application/x-protobuf{}, not {media}",
                J::NAME,
                J::RENDERS
                    .iter()
                    .map(|m| format!(" or {m}"))
                    .collect::<String>()
            ),
        )
    };
    if !J::RENDERS.contains(&media) {
        return ApiError(not_acceptable()).into_response();
    }
    let result = state
        .pool
        .run(J::NAME, move |ctx| {
            let req = codec::decode::<J>(bytes, input)?;
            held.grow_to(J::held_by_request(&req))?;
            let kept = req.clone();
            let answer = J::run(req, ctx)?;
            J::render(&kept, &answer, media).unwrap_or_else(|| Err(not_acceptable()))
        })
        .await;
    match result {
        Ok(document) => {
            let mut r = (StatusCode::OK, document).into_response();
            r.headers_mut()
                .insert(header::CONTENT_TYPE, HeaderValue::from_static(media));
            r
        }
        Err(e) => ApiError(e).into_response(),
    }
}

/// Job `J`'s route: `POST /v1/{J::NAME}`.
async fn job<J: Job>(State(state): State<AppState>, body: Negotiated<J>) -> Response
where
    J::Request: FromProto,
    J::Answer: ToProto,
{
    run_job::<J>(&state, body).await
}

/// Health and readiness answers.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Health {
    /// "ok", or why not.
    pub status: String,
    /// Jobs running or waiting.
    pub jobs_in_flight: usize,
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", responses((status = 200, description = "The process answers", body = Health)), tag = "ops")]
async fn healthz(State(state): State<AppState>) -> axum::Json<Health> {
    axum::Json(Health {
        status: "ok".into(),
        jobs_in_flight: state.pool.in_flight(),
    })
}

/// Readiness: the process takes traffic (it has started and is not draining). A busy server
/// is still ready: saturation is answered per job (503 + Retry-After), so that an orchestrator
/// does not pull a loaded replica out of its service exactly when it is loaded.
#[utoipa::path(
    get,
    path = "/readyz",
    responses(
        (status = 200, description = "Takes traffic", body = Health),
        (status = 503, body = Health, description = "Shutting down (draining)")
    ),
    tag = "ops"
)]
async fn readyz(State(state): State<AppState>) -> Response {
    let in_flight = state.pool.in_flight();
    let (status, why) = if state.ready.load(Ordering::Relaxed) {
        (StatusCode::OK, "ok")
    } else {
        (StatusCode::SERVICE_UNAVAILABLE, "shutting down")
    };
    (
        status,
        axum::Json(Health {
            status: why.into(),
            jobs_in_flight: in_flight,
        }),
    )
        .into_response()
}

/// Prometheus metrics: requests by route and status, latency histograms, job sizes,
/// rejected-for-load counts.
#[utoipa::path(get, path = "/metrics", responses((status = 200, description = "Prometheus text format", content_type = "text/plain", body = String)), tag = "ops")]
async fn metrics_text(State(state): State<AppState>) -> Response {
    let mut r = state.metrics.render().into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/plain; version=0.0.4"),
    );
    r
}

/// The REST routes. The job routes' body limit (`AppState::max_body_bytes`) is applied where
/// the body is read (`body::Negotiated`); gRPC has its own.
pub fn router(state: AppState) -> Router {
    struct Routes(Router<AppState>);
    impl Visit for Routes {
        fn job<J>(&mut self)
        where
            J: Job,
            J::Request: FromProto,
            J::Answer: ToProto,
        {
            let r = std::mem::take(&mut self.0);
            self.0 = r.route(&format!("/v1/{}", J::NAME), post(job::<J>));
        }
        fn stream<S: StreamJob + StreamProto>(&mut self) {}
    }
    let mut routes = Routes(Router::new());
    registry::visit(&mut routes);
    routes
        .0
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics_text))
        .merge(SwaggerUi::new("/docs").url("/openapi.json", ApiDoc::openapi()))
        .with_state(state)
}

/// 404 for anything else, as a problem.
pub async fn not_found(uri: axum::http::Uri) -> Response {
    problem(
        StatusCode::NOT_FOUND,
        "not found",
        format!("no route for {}", uri.path()),
    )
}

/// 405 for a known path with the wrong method.
pub async fn method_not_allowed() -> Response {
    problem(
        StatusCode::METHOD_NOT_ALLOWED,
        "method not allowed",
        "this path takes another method (see /openapi.json)",
    )
}

#[cfg(test)]
mod tests {
    fn future_size<A, B, F: std::future::Future>(_: fn(A, B) -> F) -> usize {
        std::mem::size_of::<F>()
    }

    fn extractor_future_size<A, F: std::future::Future>(
        _: fn(A, &'static super::AppState) -> F,
    ) -> usize {
        std::mem::size_of::<F>()
    }

    /// A job handler's future is moved (copied) several times on its way into the router's
    /// boxes on every request; the pool's future, with its timer and the request it captures,
    /// is boxed (`JobPool::run`) so that a small inline job does not copy it (1,328 bytes
    /// unboxed, 496 boxed, rustc 1.95).
    #[test]
    fn job_handler_futures_stay_small() {
        use crate::jobs::{
            calibrate::Calibrate, localize::Localize, simulate::Simulate, targets::Targets,
        };
        for (name, size) in [
            ("localize", future_size(super::job::<Localize>)),
            ("simulate", future_size(super::job::<Simulate>)),
            ("calibrate", future_size(super::job::<Calibrate>)),
            ("targets", future_size(super::job::<Targets>)),
        ] {
            assert!(size <= 768, "{name}'s handler future is {size} bytes");
        }
    }

    /// The same for the body extractor: it keeps the body, not the request (920 bytes when it
    /// kept the request, 296 now, rustc 1.95).
    #[test]
    fn the_body_extractor_future_is_small() {
        use axum::extract::FromRequest;
        let size = extractor_future_size(
            <super::body::Negotiated<crate::jobs::localize::Localize> as FromRequest<
                super::AppState,
            >>::from_request,
        );
        assert!(size <= 384, "the body extractor's future is {size} bytes");
    }
}
