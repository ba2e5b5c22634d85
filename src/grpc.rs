//! The gRPC adapter: `magtensor.v1.MagtensorService` on tonic. Unary calls convert the message
//! into the job request type, run the job on the pool and convert back; `LocalizeStream`
//! validates its first message once and answers each later message, in order, with its
//! estimates or, when the batch is invalid, with the problem (the stream goes on).

use std::pin::Pin;
use std::time::Instant;

use futures_util::Future;
use futures_util::future::Either;
use futures_util::stream::FuturesOrdered;
use tokio::sync::mpsc;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::jobs::calibrate::{Calibrate, CalibrateRequest};
use crate::jobs::localize::stream::{Step, Stream};
use crate::jobs::localize::{Localize, LocalizeRequest};
use crate::jobs::simulate::{Simulate, SimulateRequest};
use crate::jobs::targets::stream as targets_stream;
use crate::jobs::targets::{Targets, TargetsRequest};
use crate::jobs::{Job, JobError, JobErrorKind};
use crate::pool::JobPool;
use crate::telemetry::run_counted;
use crate::wire::codec::status;
use crate::wire::pb;
use crate::wire::{FromProto, ToProto, problem, stream_message, targets_stream_message};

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

type EstimateStream = Pin<
    Box<
        dyn futures_util::Stream<Item = Result<pb::LocalizeStreamResponse, Status>>
            + Send
            + 'static,
    >,
>;

type TargetsUpdates = Pin<
    Box<
        dyn futures_util::Stream<Item = Result<pb::TargetsStreamResponse, Status>> + Send + 'static,
    >,
>;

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
                Ok(run_counted::<Simulate, _>(req, |r| Simulate::run(r, ctx))?.to_proto())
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
                Ok(run_counted::<Localize, _>(req, |r| Localize::run(r, ctx))?.into_proto())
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
                Ok(run_counted::<Calibrate, _>(req, |r| Calibrate::run(r, ctx))?.to_proto())
            })
            .await
            .map(Response::new)
            .map_err(|e| status(&e));
        record("Calibrate", start, &out);
        out
    }

    async fn targets(
        &self,
        request: Request<pb::TargetsRequest>,
    ) -> Result<Response<pb::TargetsResponse>, Status> {
        let start = Instant::now();
        let p = request.into_inner();
        let out = self
            .pool
            .run("targets", move |ctx| {
                let req = TargetsRequest::from_proto(p)?;
                Ok(run_counted::<Targets, _>(req, |r| Targets::run(r, ctx))?.to_proto())
            })
            .await
            .map(Response::new)
            .map_err(|e| status(&e));
        record("Targets", start, &out);
        out
    }

    type TargetsStreamStream = TargetsUpdates;

    async fn targets_stream(
        &self,
        request: Request<Streaming<pb::TargetsStreamRequest>>,
    ) -> Result<Response<Self::TargetsStreamStream>, Status> {
        let start = Instant::now();
        let mut inbound = request.into_inner();
        let (tx, rx) = mpsc::channel(8);
        let pool = self.pool.clone();
        tokio::spawn(async move {
            // One message at a time: each search needs every sample before it.
            let mut state = Some(targets_stream::TargetsStream::new());
            let mut outcome: Result<(), Status> = Ok(());
            loop {
                let message = match inbound.next().await {
                    Some(Ok(m)) => Some(m),
                    Some(Err(s)) => {
                        outcome = Err(s.clone());
                        let _ = tx.send(Err(s)).await;
                        break;
                    }
                    None => None,
                };
                let end = message.is_none();
                let Some(s) = state.take() else { break };
                match targets_step(&pool, s, message).await {
                    Ok((s, reply)) => {
                        state = Some(s);
                        if let Some(r) = reply
                            && tx.send(Ok(r)).await.is_err()
                        {
                            outcome = Err(Status::cancelled("the client went away"));
                            break;
                        }
                    }
                    Err(s) => {
                        outcome = Err(s.clone());
                        let _ = tx.send(Err(s)).await;
                        break;
                    }
                }
                if end {
                    break;
                }
            }
            record("TargetsStream", start, &outcome);
        });
        Ok(Response::new(
            Box::pin(ReceiverStream::new(rx)) as TargetsUpdates
        ))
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
            let mut stream = Stream::new();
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
                            Some(Ok(m)) => match step(&pool, &mut stream, m) {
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

/// A targets stream's answer as its message.
fn targets_reply(u: &targets_stream::Update) -> pb::TargetsStreamResponse {
    pb::TargetsStreamResponse {
        first_index: u.first as u64,
        targets: u
            .targets
            .iter()
            .map(|(t, revised)| crate::wire::encode::target(t, *revised))
            .collect(),
        withdrawn: u.withdrawn.clone(),
        error: u.error.as_ref().map(problem),
        summary: u.summary.as_ref().map(crate::wire::encode::targets_summary),
    }
}

/// One step of a targets stream on the pool (waiting for a slot): the state goes to the job
/// and comes back with its answer. `Err` ends the stream.
async fn targets_step(
    pool: &JobPool,
    state: targets_stream::TargetsStream,
    message: Option<pb::TargetsStreamRequest>,
) -> Result<
    (
        targets_stream::TargetsStream,
        Option<pb::TargetsStreamResponse>,
    ),
    Status,
> {
    let reply = pool
        .run_waiting("targets_stream", move |ctx| {
            let mut state = state;
            let update = match message {
                Some(m) => {
                    let m = targets_stream_message(m, state.index());
                    state.step(m, ctx)?
                }
                None => state.finish(ctx)?,
            };
            Ok((state, update.as_ref().map(targets_reply)))
        })
        .await;
    let outcome = match &reply {
        Ok((_, Some(r))) if r.error.is_some() => "refused",
        Ok(_) => "ok",
        Err(_) => "failed",
    };
    count_batch(outcome);
    reply.map_err(|e| status(&e))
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

/// One message of a stream through the localize job's stream state: nothing (the config), a
/// reply at once (a refused batch), or the work whose reply will follow. `Err` ends the stream.
fn step(
    pool: &JobPool,
    stream: &mut Stream,
    message: pb::LocalizeStreamRequest,
) -> Result<Option<BatchReply>, Status> {
    let message = stream_message(message, stream.index());
    let work = match stream.step(message).map_err(|e| status(&e))? {
        Step::Configured => return Ok(None),
        Step::Refused { first, error } => return Ok(Some(refuse_now(first, &error))),
        Step::Work(work) => work,
    };
    let (pool, first) = (pool.clone(), work.first());
    Ok(Some(Box::pin(async move {
        let reply = pool
            .run_waiting("localize_stream", move |ctx| {
                let answer = work.run(ctx)?;
                Ok(pb::LocalizeStreamResponse {
                    first_index: answer.first as u64,
                    estimates: answer.estimates.iter().map(|e| e.to_proto()).collect(),
                    estimate_columns: answer.estimate_columns,
                    error: None,
                    noise_estimate: answer
                        .noise_estimate
                        .as_ref()
                        .map(crate::wire::encode::noise_estimate),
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
