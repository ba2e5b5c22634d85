//! The gRPC adapter: `magtensor.v1.MagtensorService` on tonic. Unary calls convert the message
//! into the job request type, run the job on the pool and convert back; `LocalizeStream`
//! validates its first message once and answers each later message, in order, with its
//! estimates or, when the batch is invalid, with the problem (the stream goes on).

use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;

use futures_util::future::Either;
use futures_util::stream::FuturesOrdered;
use futures_util::{Future, Stream};
use tokio::sync::mpsc;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::jobs::calibrate::{CalibrateRequest, calibrate};
use crate::jobs::localize::{self, Batch, Columns, LocalizeRequest, Rows, Setup};
use crate::jobs::simulate::{SimulateRequest, simulate};
use crate::jobs::{JobError, JobErrorKind};
use crate::pool::JobPool;
use crate::telemetry::sized;
use crate::wire::codec::status;
use crate::wire::pb;
use crate::wire::pb::localize_stream_request::Kind;
use crate::wire::pb::sample_batch::Input;
use crate::wire::{FromProto, StreamConfigSpec, ToProto, problem, stream_samples};

/// `magtensor.v1.MagtensorService` over the job pool.
pub struct Service {
    pool: JobPool,
}

impl Service {
    pub fn new(pool: JobPool) -> Self {
        Self { pool }
    }
}

/// Count a finished call once, labelled with its gRPC status (`code`: "OK",
/// "InvalidArgument", …), and its duration.
fn record(method: &'static str, start: Instant, result: &Result<impl Sized, Status>) {
    let code = match result {
        Ok(_) => "OK".to_string(),
        Err(s) => format!("{:?}", s.code()),
    };
    metrics::counter!("magtensor_grpc_requests_total", "method" => method, "code" => code)
        .increment(1);
    metrics::histogram!("magtensor_grpc_request_duration_seconds", "method" => method)
        .record(start.elapsed().as_secs_f64());
}

type EstimateStream =
    Pin<Box<dyn Stream<Item = Result<pb::LocalizeStreamResponse, Status>> + Send + 'static>>;

const STREAM_TITLE: &str = "invalid stream samples";

#[tonic::async_trait]
impl pb::magtensor_service_server::MagtensorService for Service {
    async fn simulate(
        &self,
        request: Request<pb::SimulateRequest>,
    ) -> Result<Response<pb::SimulateResponse>, Status> {
        let start = Instant::now();
        let p = request.into_inner();
        let out = self
            .pool
            .run("simulate", move |ctx| {
                let req = SimulateRequest::from_proto(p)?;
                Ok(sized(req, |r| simulate(r, ctx))?.to_proto())
            })
            .await
            .map(Response::new)
            .map_err(|e| status(&e));
        record("Simulate", start, &out);
        out
    }

    async fn localize(
        &self,
        request: Request<pb::LocalizeRequest>,
    ) -> Result<Response<pb::LocalizeResponse>, Status> {
        let start = Instant::now();
        let p = request.into_inner();
        let out = self
            .pool
            .run("localize", move |ctx| {
                let req = LocalizeRequest::from_proto(p)?;
                Ok(sized(req, |r| localize::localize(r, ctx))?.into_proto())
            })
            .await
            .map(Response::new)
            .map_err(|e| status(&e));
        record("Localize", start, &out);
        out
    }

    async fn calibrate(
        &self,
        request: Request<pb::CalibrateRequest>,
    ) -> Result<Response<pb::CalibrateResponse>, Status> {
        let start = Instant::now();
        let p = request.into_inner();
        let out = self
            .pool
            .run("calibrate", move |ctx| {
                let req = CalibrateRequest::from_proto(p)?;
                Ok(sized(req, |r| calibrate(r, ctx))?.to_proto())
            })
            .await
            .map(Response::new)
            .map_err(|e| status(&e));
        record("Calibrate", start, &out);
        out
    }

    type LocalizeStreamStream = EstimateStream;

    async fn localize_stream(
        &self,
        request: Request<Streaming<pb::LocalizeStreamRequest>>,
    ) -> Result<Response<Self::LocalizeStreamStream>, Status> {
        let start = Instant::now();
        let mut inbound = request.into_inner();
        let (tx, rx) = mpsc::channel(8);
        let pool = self.pool.clone();
        tokio::spawn(async move {
            // Up to PIPELINE batches are worked on at once (decoding the next while the last is
            // computed and sent); FuturesOrdered keeps the answers in order.
            let mut setup: Option<Arc<Setup>> = None;
            let mut index = 0usize;
            let mut pending = FuturesOrdered::new();
            let mut reading = true;
            // How the call ends: OK, or the status that ended it.
            let mut outcome: Result<(), Status> = Ok(());
            loop {
                tokio::select! {
                    biased;
                    Some(reply) = pending.next(), if !pending.is_empty() => {
                        let reply: Result<pb::LocalizeStreamResponse, Status> = reply;
                        if let Err(s) = &reply {
                            outcome = Err(s.clone());
                        }
                        if tx.send(reply).await.is_err() {
                            outcome = Err(Status::cancelled("the client went away"));
                            break;
                        }
                        if outcome.is_err() {
                            break;
                        }
                    }
                    message = inbound.next(), if reading && pending.len() < PIPELINE => {
                        match message {
                            None => reading = false,
                            Some(Err(s)) => {
                                reading = false;
                                pending.push_back(Either::Left(std::future::ready(Err(s))));
                            }
                            Some(Ok(m)) => match step(&pool, &mut setup, &mut index, m) {
                                Ok(None) => {}
                                Ok(Some(work)) => pending.push_back(Either::Right(work)),
                                Err(s) => {
                                    reading = false;
                                    pending.push_back(Either::Left(std::future::ready(Err(s))));
                                }
                            },
                        }
                    }
                    else => break,
                }
            }
            record("LocalizeStream", start, &outcome);
        });
        Ok(Response::new(
            Box::pin(ReceiverStream::new(rx)) as EstimateStream
        ))
    }
}

/// Batches of one stream worked on at once.
const PIPELINE: usize = 4;

type BatchReply = Pin<Box<dyn Future<Output = Result<pb::LocalizeStreamResponse, Status>> + Send>>;

/// The answer of a batch that was refused: its problem in place of its estimates.
fn refused(first: usize, e: &JobError) -> pb::LocalizeStreamResponse {
    pb::LocalizeStreamResponse {
        first_index: first as u64,
        error: Some(problem(e)),
        ..Default::default()
    }
}

/// Count a batch's outcome ("ok", "refused", "failed").
fn count_batch(outcome: &'static str) {
    metrics::counter!("magtensor_grpc_stream_batches_total", "outcome" => outcome).increment(1);
}

/// The reply to a message refused before any work.
fn refuse_now(first: usize, e: &JobError) -> BatchReply {
    count_batch("refused");
    Box::pin(std::future::ready(Ok(refused(first, e))))
}

/// One message of a stream: a config (no reply) or a batch of samples (the work that will
/// produce its reply). Before a valid config every error ends the stream; after it, a message
/// that is not a valid batch gets a reply holding its problem, and the stream goes on. Every
/// batch's samples count in the stream's indices, refused or not.
fn step(
    pool: &JobPool,
    setup: &mut Option<Arc<Setup>>,
    index: &mut usize,
    message: pb::LocalizeStreamRequest,
) -> Result<Option<BatchReply>, Status> {
    let Some(s) = setup.clone() else {
        let Some(Kind::Config(c)) = message.kind else {
            return Err(status(&JobError::field(
                "invalid stream",
                "/config",
                "the first message must be a config",
            )));
        };
        let spec = StreamConfigSpec::from_proto(c).map_err(|e| status(&e))?;
        let s = Setup::new(
            &spec.gradiometer,
            spec.method,
            spec.background_nt,
            spec.sigma_nt,
            spec.max_relative_error,
            "/config",
            "invalid stream config",
        )
        .map_err(|e| status(&e))?;
        *setup = Some(Arc::new(s));
        return Ok(None);
    };
    let first = *index;
    let batch = match message.kind {
        Some(Kind::Batch(b)) => b,
        Some(Kind::Config(_)) => {
            let e = JobError::field(
                "invalid stream",
                "/config",
                "the config may be sent only once, first",
            );
            return Ok(Some(refuse_now(first, &e)));
        }
        None => {
            let e = JobError::field(
                "invalid stream",
                "/batch",
                "a message must hold a config or a batch",
            );
            return Ok(Some(refuse_now(first, &e)));
        }
    };
    let batch = match batch.input {
        Some(Input::Columns(cols)) => {
            *index += cols.len();
            match Batch::columns(cols, "/samples/columns", first, STREAM_TITLE) {
                Ok(batch) => batch,
                Err(e) => return Ok(Some(refuse_now(first, &e))),
            }
        }
        Some(Input::Samples(list)) => {
            *index += list.samples.len();
            match stream_samples(&list.samples, first) {
                Ok(specs) => Batch::rows(specs, "/samples", first, STREAM_TITLE),
                Err(e) => return Ok(Some(refuse_now(first, &e))),
            }
        }
        None => {
            let e = JobError::field(STREAM_TITLE, "/samples", "a batch needs samples or columns");
            return Ok(Some(refuse_now(first, &e)));
        }
    };
    let pool = pool.clone();
    Ok(Some(Box::pin(async move {
        let reply = pool
            .run_waiting("localize_stream", move |ctx| {
                let none = || Ok(None);
                let answer = if batch.is_columnar() {
                    localize::run(&s, &batch, Columns::new(first), ctx, none)?
                } else {
                    localize::run(&s, &batch, Rows, ctx, none)?
                };
                Ok(pb::LocalizeStreamResponse {
                    first_index: first as u64,
                    estimates: answer.estimates.iter().map(|e| e.to_proto()).collect(),
                    estimate_columns: answer.estimate_columns,
                    error: None,
                })
            })
            .await;
        // A batch the job found invalid (a number that is not finite) is answered with its
        // problem; anything else (the time limit) ends the stream with its status.
        let (reply, outcome) = match reply {
            Ok(r) => (Ok(r), "ok"),
            Err(e) if e.kind == JobErrorKind::Invalid => (Ok(refused(first, &e)), "refused"),
            Err(e) => (Err(status(&e)), "failed"),
        };
        count_batch(outcome);
        reply
    })))
}
