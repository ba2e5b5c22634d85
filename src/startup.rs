//! Building and running the server: one listener, REST and gRPC on it together (HTTP/1.1 and
//! h2c), with request ids, traces, metrics and graceful shutdown. `Application::build` binds
//! the port (0 picks a free one, as the tests do) before anything is served.

use axum::Router;
use axum::extract::{MatchedPath, Request};
use axum::http::HeaderName;
use axum::middleware::Next;
use axum::response::Response;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tokio::net::TcpListener;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::{DefaultOnResponse, TraceLayer};

use crate::config::ServeConfig;
use crate::grpc::Service as GrpcService;
use crate::http::{self, AppState};
use crate::pool::JobPool;
use crate::wire::pb as proto;

pub struct Application {
    listener: TcpListener,
    router: Router,
    state: AppState,
    on_idle: IdleHook,
    /// How long the server keeps serving, not ready, between the signal and closing.
    shutdown_delay: Duration,
    rules: ConnectionRules,
}

/// What to run once the pool has gone idle after work (see `Application::on_idle`).
type IdleHook = Arc<std::sync::OnceLock<Box<dyn Fn() + Send + Sync>>>;

/// How often the upkeep task runs: Prometheus upkeep, and the idle hook when due.
const UPKEEP_EVERY: std::time::Duration = std::time::Duration::from_secs(5);
/// The idle hook also runs this often on a pool that is never idle.
const IDLE_HOOK_AT_LEAST_EVERY: std::time::Duration = std::time::Duration::from_secs(60);

const REQUEST_ID: HeaderName = HeaderName::from_static("x-request-id");

/// `magtensor_http_requests_total{route, status}` and the request duration, for REST. gRPC calls
/// are left to the gRPC service, which counts each once with its gRPC status (an HTTP status
/// says nothing of a gRPC call's outcome: it is 200 whatever the call's status).
async fn track(req: Request, next: Next) -> Response {
    let is_grpc = req
        .headers()
        .get(axum::http::header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes().starts_with(b"application/grpc"));
    if is_grpc {
        return next.run(req).await;
    }
    let start = Instant::now();
    let route = if let Some(m) = req.extensions().get::<MatchedPath>() {
        m.as_str().to_string()
    } else {
        "unmatched".to_string()
    };
    let resp = next.run(req).await;
    let status = resp.status().as_u16().to_string();
    metrics::counter!("magtensor_http_requests_total", "route" => route.clone(), "status" => status).increment(1);
    metrics::histogram!("magtensor_http_request_duration_seconds", "route" => route)
        .record(start.elapsed().as_secs_f64());
    resp
}

impl Application {
    pub async fn build(config: &ServeConfig) -> Result<Self, String> {
        config.validate()?;
        let pool = JobPool::new(
            config.workers,
            config.max_jobs,
            config.timeout(),
            config.limits(),
            crate::pool::Budget::new(config.inflight_bytes()),
        )
        .map_err(|e| format!("cannot start the job pool: {e}"))?;
        let state = AppState::new(http::Shared {
            pool: pool.clone(),
            metrics: crate::telemetry::metrics(),
            ready: Arc::new(AtomicBool::new(true)),
            max_body_bytes: config.limits.max_body_bytes,
            body_timeout: config.connections.body_timeout(),
        });

        let (health_reporter, health) = tonic_health::server::health_reporter();
        health_reporter.set_serving::<GrpcService>().await;
        let reflection_v1 = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1()
            .map_err(|e| format!("reflection: {e}"))?;
        let reflection_v1alpha = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1alpha()
            .map_err(|e| format!("reflection: {e}"))?;
        let grpc = GrpcService::new(pool, config.limits.max_body_bytes);
        let grpc_router = tonic::service::Routes::new(grpc)
            .add_service(health)
            .add_service(reflection_v1)
            .add_service(reflection_v1alpha)
            .prepare()
            .into_axum_router();

        // Merge first (both sides' fallbacks would clash), then set ours.
        let router = http::router(state.clone())
            .merge(grpc_router)
            .fallback(http::not_found)
            .method_not_allowed_fallback(http::method_not_allowed)
            .layer(CatchPanicLayer::custom(|_: Box<dyn std::any::Any + Send>| {
                tracing::error!("handler panicked");
                http::problem::problem(
                    axum::http::StatusCode::INTERNAL_SERVER_ERROR,
                    "internal error",
                    "the request failed unexpectedly",
                )
            }))
            .layer(axum::middleware::from_fn(track))
            .layer(PropagateRequestIdLayer::new(REQUEST_ID))
            .layer(
                TraceLayer::new_for_http()
                    .make_span_with(|req: &Request| {
                        let id = req.headers().get(REQUEST_ID).and_then(|v| v.to_str().ok()).unwrap_or("-");
                        tracing::info_span!("request", method = %req.method(), path = %req.uri().path(), request_id = %id)
                    })
                    .on_response(DefaultOnResponse::new().level(tracing::Level::INFO)),
            )
            .layer(SetRequestIdLayer::new(REQUEST_ID, MakeRequestUuid));

        // The Prometheus recorder keeps histogram samples until upkeep folds them into buckets:
        // without it, memory grows with every request between scrapes.
        let handle = state.metrics.clone();
        let on_idle: IdleHook = Arc::default();
        let (hook, pool) = (on_idle.clone(), state.pool.clone());
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(UPKEEP_EVERY);
            let mut seen = pool.admitted();
            let mut last = Instant::now();
            loop {
                tick.tick().await;
                handle.run_upkeep();
                // Jobs were admitted since the last call, and none is running now or the pool
                // has been busy for a minute.
                let admitted = pool.admitted();
                if admitted != seen
                    && (pool.in_flight() == 0 || last.elapsed() >= IDLE_HOOK_AT_LEAST_EVERY)
                    && let Some(f) = hook.get()
                {
                    seen = admitted;
                    last = Instant::now();
                    f();
                }
            }
        });

        let listener = TcpListener::bind(config.listen)
            .await
            .map_err(|e| format!("cannot listen on {}: {e}", config.listen))?;
        Ok(Self {
            listener,
            router,
            state,
            on_idle,
            shutdown_delay: Duration::from_secs_f64(config.shutdown_delay),
            rules: ConnectionRules::new(&config.connections),
        })
    }

    /// Run `f` on the upkeep task (every 5 s) when jobs have run since its last call and none
    /// is running now, or, on a pool never idle, once a minute: the binary returns the
    /// allocator's free pages to the system there. Only the first hook set is kept.
    pub fn on_idle(self, f: impl Fn() + Send + Sync + 'static) -> Self {
        let _ = self.on_idle.set(Box::new(f));
        self
    }

    /// The whole stack (layers, REST and gRPC), to be driven in process (the service benchmark).
    pub fn router(&self) -> Router {
        self.router.clone()
    }

    /// The bytes the server's jobs may hold at once, and what they hold now.
    pub fn budget(&self) -> crate::pool::Budget {
        self.state.pool.budget().clone()
    }

    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// Serve until `shutdown` completes, then stop accepting, finish in-flight requests and
    /// return.
    pub async fn run_until(
        self,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> std::io::Result<()> {
        let (ready, delay) = (self.state.ready.clone(), self.shutdown_delay);
        let signal = async move {
            shutdown.await;
            ready.store(false, Ordering::Relaxed);
            if !delay.is_zero() {
                tracing::info!(
                    seconds = delay.as_secs_f64(),
                    "shutting down: not ready, serving until the delay is over"
                );
                tokio::time::sleep(delay).await;
            }
            tracing::info!("shutting down: finishing in-flight requests");
        };
        serve(self.listener, self.router, self.rules, signal).await;
        Ok(())
    }
}

/// HTTP/2 flow-control windows: a bulk job's message (tens of MB) flows without waiting for a
/// window update every megabyte (hyper's server default).
const H2_STREAM_WINDOW: u32 = 8 << 20;
const H2_CONNECTION_WINDOW: u32 = 16 << 20;
/// Largest HTTP/2 frame a client may send: fewer frames (and turns of the connection) per MB.
const H2_MAX_FRAME: u32 = 1 << 20;
/// What a connection buffers of an answer before the socket takes it.
const H2_SEND_BUFFER: usize = 4 << 20;

/// How each connection is served: its clocks, the HTTP/2 limits, and the cap on how many are
/// open ([`crate::config::ConnectionConfig`]).
struct ConnectionRules {
    header_timeout: Duration,
    idle_timeout: Duration,
    h2_max_streams: u32,
    h2_keepalive: Option<Duration>,
    limit: crate::connection::ConnectionLimit,
}

impl ConnectionRules {
    fn new(config: &crate::config::ConnectionConfig) -> Self {
        let files = crate::connection::raise_open_file_limit();
        let default = crate::connection::default_max_connections(files);
        let max = config.max_connections.unwrap_or(default);
        if let Some(files) = files
            && max as u64 > files.saturating_sub(crate::connection::RESERVED_FILES)
        {
            tracing::warn!(
                max_connections = max,
                open_file_limit = files,
                "--max-connections is above what the open-file limit leaves for connections"
            );
        }
        Self {
            header_timeout: config.header_timeout(),
            idle_timeout: config.idle_timeout(),
            h2_max_streams: config.h2_max_streams,
            h2_keepalive: config.h2_keepalive(),
            limit: crate::connection::ConnectionLimit::new(max),
        }
    }
}

/// axum's `serve` with graceful shutdown, plus what it does not set: TCP_NODELAY (an answer's
/// last segment and HTTP/2's small frames go out at once instead of waiting for the peer's
/// delayed ACK), HTTP/2 windows and frames sized for bulk messages, and the connection rules
/// (header and idle timeouts, a cap on open connections, HTTP/2 streams and keep-alive pings).
/// On `signal`: stop accepting, let every connection finish its in-flight requests, then
/// return.
async fn serve(
    listener: TcpListener,
    router: Router,
    rules: ConnectionRules,
    signal: impl Future<Output = ()>,
) {
    use crate::connection::{ConnectionState, Verdict, Watched, track_request};
    use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
    use hyper_util::server::conn::auto::Builder;
    use hyper_util::service::TowerToHyperService;

    let mut builder = Builder::new(TokioExecutor::new());
    // hyper's HTTP/1 header timeout would also run between keep-alive requests: the
    // connection's own watchdog times heads instead.
    builder.http1().header_read_timeout(None);
    builder
        .http2()
        .timer(TokioTimer::new())
        .enable_connect_protocol()
        .initial_stream_window_size(H2_STREAM_WINDOW)
        .initial_connection_window_size(H2_CONNECTION_WINDOW)
        .max_frame_size(H2_MAX_FRAME)
        .max_send_buf_size(H2_SEND_BUFFER)
        .max_concurrent_streams(rules.h2_max_streams)
        .keep_alive_interval(rules.h2_keepalive)
        .keep_alive_timeout(rules.h2_keepalive.unwrap_or(Duration::from_secs(20)));
    let builder = Arc::new(builder);
    // Connections hold a receiver; dropping the sender tells them to shut down gracefully.
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(());
    // Every connection holds a clone; `closed()` completes when the last one is done.
    let (done_tx, done_rx) = tokio::sync::watch::channel(());
    let mut signal = std::pin::pin!(signal);
    loop {
        let (tcp, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(c) => c,
                Err(e) => {
                    // Out of file descriptors and the like: wait rather than spin.
                    tracing::warn!(error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = &mut signal => break,
        };
        let Some(slot) = rules.limit.try_open() else {
            // Every slot is taken: this one is closed at once, the open ones go on.
            metrics::counter!("magtensor_connections_refused_total").increment(1);
            drop(tcp);
            continue;
        };
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::debug!(error = %e, "cannot set TCP_NODELAY");
        }
        let state = ConnectionState::new(rules.header_timeout, rules.idle_timeout);
        let service = {
            let (router, state) = (router.clone(), state.clone());
            TowerToHyperService::new(tower::service_fn(
                move |req: axum::http::Request<hyper::body::Incoming>| {
                    track_request(
                        state.clone(),
                        router.clone(),
                        req.map(axum::body::Body::new),
                    )
                },
            ))
        };
        let (builder, mut stop_rx, done_rx) = (builder.clone(), stop_rx.clone(), done_rx.clone());
        tokio::spawn(async move {
            let io = TokioIo::new(Watched::new(tcp, state.clone()));
            let conn = builder.serve_connection_with_upgrades(io, service);
            let mut conn = std::pin::pin!(conn);
            let watchdog = state.watch();
            let mut watchdog = std::pin::pin!(watchdog);
            let mut stopping = false;
            loop {
                tokio::select! {
                    result = conn.as_mut() => {
                        if let Err(e) = result {
                            tracing::trace!(error = %e, ?peer, "connection ended");
                        }
                        break;
                    }
                    _ = stop_rx.changed(), if !stopping => {
                        stopping = true;
                        conn.as_mut().graceful_shutdown();
                    }
                    verdict = watchdog.as_mut(), if !stopping => match verdict {
                        Verdict::Cut => {
                            metrics::counter!("magtensor_connections_cut_total", "reason" => "header_timeout").increment(1);
                            tracing::debug!(?peer, "closing a connection: no request head within --header-timeout");
                            break;
                        }
                        Verdict::Idle => {
                            metrics::counter!("magtensor_connections_cut_total", "reason" => "idle_timeout").increment(1);
                            stopping = true;
                            conn.as_mut().graceful_shutdown();
                        }
                    },
                }
            }
            drop(slot);
            drop(done_rx);
        });
    }
    drop(stop_tx);
    drop(done_rx);
    drop(listener);
    done_tx.closed().await;
}

/// Completes on SIGTERM or Ctrl-C.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
