//! The gRPC adapter: `magtensor.v1.Magtensor` on tonic. Unary calls convert the message into
//! the job request type, run the job on the pool and convert back; `LocalizeStream` validates
//! its first message once and answers each later message, in order, with its estimates.

pub mod codec;

use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;

use futures_util::future::Either;
use futures_util::stream::FuturesOrdered;
use futures_util::{Future, Stream};
use tokio::sync::mpsc;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Code, Request, Response, Status, Streaming};

use crate::jobs::calibrate::{CalibrateRequest, calibrate};
use crate::jobs::localize::{LocalizeRequest, Setup, localize};
use crate::jobs::pool::JobPool;
use crate::jobs::simulate::{SimulateRequest, simulate};
use crate::jobs::{Check, JobError, JobErrorKind};
use crate::proto as pb;
use crate::proto::localize_stream_request::Kind;
use crate::wire::{FromProto, StreamConfigSpec, ToProto, stream_samples};

/// A job error as a gRPC status: the same title and detail as the REST problem.
pub fn status(e: &JobError) -> Status {
    let code = match e.kind {
        JobErrorKind::Malformed | JobErrorKind::Invalid | JobErrorKind::UnsupportedMediaType => {
            Code::InvalidArgument
        }
        JobErrorKind::TooLarge | JobErrorKind::Overloaded => Code::ResourceExhausted,
        JobErrorKind::Timeout => Code::DeadlineExceeded,
        JobErrorKind::Internal => Code::Internal,
    };
    Status::new(code, format!("{}: {}", e.title, e.detail))
}

pub struct MagtensorService {
    pool: JobPool,
}

impl MagtensorService {
    pub fn new(pool: JobPool) -> Self {
        Self { pool }
    }
}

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
impl pb::magtensor_server::Magtensor for MagtensorService {
    async fn simulate(
        &self,
        request: Request<pb::SimulateRequest>,
    ) -> Result<Response<pb::SimulateResponse>, Status> {
        let start = Instant::now();
        let p = request.into_inner();
        let out = self
            .pool
            .run("simulate", move |ctx| {
                Ok(simulate(SimulateRequest::from_proto(p)?, ctx)?.to_proto())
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
                Ok(localize(LocalizeRequest::from_proto(p)?, ctx)?.into_proto())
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
                Ok(calibrate(CalibrateRequest::from_proto(p)?, ctx)?.to_proto())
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
            loop {
                tokio::select! {
                    biased;
                    Some(reply) = pending.next(), if !pending.is_empty() => {
                        let reply: Result<pb::LocalizeStreamResponse, Status> = reply;
                        let failed = reply.is_err();
                        if tx.send(reply).await.is_err() || failed {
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
        });
        Ok(Response::new(
            Box::pin(ReceiverStream::new(rx)) as EstimateStream
        ))
    }
}

/// Batches of one stream worked on at once.
const PIPELINE: usize = 4;

/// A stream batch, shape-checked, waiting for the pool.
enum StreamWork {
    Rows(Vec<crate::jobs::SampleSpec>),
    Columns(crate::jobs::columns::SampleColumns),
}

type BatchReply = Pin<Box<dyn Future<Output = Result<pb::LocalizeStreamResponse, Status>> + Send>>;

/// One message of a stream: a config (no reply) or a batch of samples (the work that will
/// produce its reply).
fn step(
    pool: &JobPool,
    setup: &mut Option<Arc<Setup>>,
    index: &mut usize,
    message: pb::LocalizeStreamRequest,
) -> Result<Option<BatchReply>, Status> {
    match message.kind {
        Some(Kind::Config(c)) => {
            if setup.is_some() {
                return Err(Status::invalid_argument(
                    "invalid stream: the config may be sent only once, first",
                ));
            }
            let spec = StreamConfigSpec::from_proto(c).map_err(|e| status(&e))?;
            let s = Setup::new(
                &spec.gradiometer,
                spec.method,
                spec.background_nt,
                spec.sigma_nt,
                "/config",
                "invalid stream config",
            )
            .map_err(|e| status(&e))?;
            *setup = Some(Arc::new(s));
            Ok(None)
        }
        Some(Kind::Samples(batch)) => {
            let Some(s) = setup.clone() else {
                return Err(Status::invalid_argument(
                    "invalid stream: the first message must be a config",
                ));
            };
            let first = *index;
            let work = match batch.columns {
                Some(cols) => {
                    if !batch.samples.is_empty() {
                        return Err(Status::invalid_argument(
                            "invalid stream samples: /samples/columns: give samples or columns, not both",
                        ));
                    }
                    let cols = crate::wire::sample_columns(cols);
                    let mut c = Check::default();
                    cols.check_shape(&mut c, "/samples/columns");
                    c.finish(STREAM_TITLE).map_err(|e| status(&e))?;
                    *index += cols.len();
                    StreamWork::Columns(cols)
                }
                None => {
                    let specs = stream_samples(&batch, first).map_err(|e| status(&e))?;
                    *index += specs.len();
                    StreamWork::Rows(specs)
                }
            };
            let pool = pool.clone();
            Ok(Some(Box::pin(async move {
                let start = Instant::now();
                let reply = pool
                    .run_waiting("localize_stream", move |ctx| {
                        ctx.check_deadline()?;
                        let mut reply = pb::LocalizeStreamResponse {
                            first_index: first as u64,
                            ..Default::default()
                        };
                        match work {
                            StreamWork::Rows(specs) => {
                                let samples = s.samples(&specs, "/samples", first, STREAM_TITLE)?;
                                drop(specs);
                                reply.estimates = s
                                    .estimates_by(samples.len(), |i| samples[i], ctx)?
                                    .iter()
                                    .map(|e| e.to_proto())
                                    .collect();
                            }
                            StreamWork::Columns(cols) => {
                                // Pointers index the batch's own columns.
                                let check = |from, to| {
                                    cols.check_range(from, to, "/samples/columns", STREAM_TITLE)
                                };
                                let by = |i| cols.sample_si(i);
                                reply.estimate_columns = Some(s.estimate_columns_by(
                                    cols.len(),
                                    by,
                                    check,
                                    first,
                                    ctx,
                                )?);
                            }
                        }
                        Ok(reply)
                    })
                    .await
                    .map_err(|e| status(&e));
                record("LocalizeStream", start, &reply);
                reply
            })))
        }
        None => Err(Status::invalid_argument(
            "invalid stream: a message must hold a config or samples",
        )),
    }
}
