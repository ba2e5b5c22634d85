//! One generic stream driver over a [`StreamJob`]: each message read, turned by the job's state
//! into what to do ([`Step`]), its work run on the pool — at most [`StreamJob::PIPELINE`]
//! messages at once (decoding the next while the last is computed and sent), the answers in
//! the order of the messages. A message its work finds invalid is answered with its problem and
//! the stream goes on; any other error ends the call with its status. When the client ends its
//! side, the job's last work ([`StreamJob::finish`]) answers last.

use std::marker::PhantomData;
use std::pin::Pin;
use std::time::Instant;

use futures_util::future::BoxFuture;
use futures_util::stream::FuturesOrdered;
use tokio::sync::mpsc;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::body::Body;
use tonic::server::{Grpc, StreamingService};
use tonic::{Request, Response, Status, Streaming};

use super::{Shared, record};
use crate::jobs::job::{Step, StreamWork};
use crate::jobs::{JobErrorKind, StreamJob};
use crate::pool::JobPool;
use crate::registry::rpc_name;
use crate::wire::StreamProto;
use crate::wire::codec::{ProtoCodec, status};

type Answers<S> =
    Pin<Box<dyn futures_util::Stream<Item = Result<<S as StreamProto>::Out, Status>> + Send>>;

/// A message's answer, when it has one, as it will be sent.
type Pending<S> = BoxFuture<'static, Result<Option<<S as StreamProto>::Out>, Status>>;

/// Stream job `S` as a tonic streaming service.
struct Streamed<S> {
    shared: Shared,
    job: PhantomData<fn() -> S>,
}

impl<S: StreamJob + StreamProto> StreamingService<S::In> for Streamed<S> {
    type Response = S::Out;
    type ResponseStream = Answers<S>;
    type Future = BoxFuture<'static, Result<Response<Answers<S>>, Status>>;

    fn call(&mut self, request: Request<Streaming<S::In>>) -> Self::Future {
        let pool = self.shared.pool.clone();
        Box::pin(async move {
            let (tx, rx) = mpsc::channel(8);
            tokio::spawn(drive::<S>(pool, request.into_inner(), tx));
            Ok(Response::new(
                Box::pin(ReceiverStream::new(rx)) as Answers<S>
            ))
        })
    }
}

/// A call of stream job `S`'s method.
pub(super) async fn call<S: StreamJob + StreamProto>(
    shared: Shared,
    req: http::Request<Body>,
) -> http::Response<Body> {
    let max = shared.max_message_bytes;
    let mut grpc = Grpc::new(ProtoCodec::<S::Out, S::In>::default())
        .apply_max_message_size_config(Some(max), Some(usize::MAX));
    grpc.streaming(
        Streamed::<S> {
            shared,
            job: PhantomData,
        },
        req,
    )
    .await
}

/// Count a message's outcome ("ok", "refused", "failed").
fn count(outcome: &'static str) {
    metrics::counter!("magtensor_grpc_stream_batches_total", "outcome" => outcome).increment(1);
}

/// The stream of one call: messages in, answers out through `tx`, until either side ends.
async fn drive<S: StreamJob + StreamProto>(
    pool: JobPool,
    mut inbound: Streaming<S::In>,
    tx: mpsc::Sender<Result<S::Out, Status>>,
) {
    let start = Instant::now();
    let mut state = S::new();
    let mut pending: FuturesOrdered<Pending<S>> = FuturesOrdered::new();
    let mut reading = true;
    // How the call ends: OK, or the status that ended it.
    let mut outcome: Result<(), Status> = Ok(());
    let now = |r: Result<Option<S::Out>, Status>| -> Pending<S> { Box::pin(std::future::ready(r)) };
    loop {
        tokio::select! {
            biased;
            Some(answer) = pending.next(), if !pending.is_empty() => {
                match answer {
                    Ok(None) => {}
                    Ok(Some(a)) => {
                        if tx.send(Ok(a)).await.is_err() {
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
            }
            message = inbound.next(), if reading && pending.len() < S::PIPELINE => {
                match message {
                    None => {
                        reading = false;
                        if let Some(work) = state.finish() {
                            pending.push_back(run::<S>(&pool, work));
                        }
                    }
                    Some(Err(s)) => {
                        reading = false;
                        pending.push_back(now(Err(s)));
                    }
                    Some(Ok(m)) => match state.step(S::message(m, state.index())) {
                        Ok(Step::Nothing) => {}
                        Ok(Step::Reply(r)) => {
                            count(if S::is_refusal(&r) { "refused" } else { "ok" });
                            pending.push_back(now(Ok(Some(S::reply(r)))));
                        }
                        Ok(Step::Work(work)) => pending.push_back(run::<S>(&pool, work)),
                        Err(e) => {
                            reading = false;
                            pending.push_back(now(Err(status(&e))));
                        }
                    },
                }
            }
            else => break,
        }
    }
    record(&rpc_name(S::NAME), start, &outcome);
}

/// One message's work on the pool (waiting for a slot), its answer encoded there.
fn run<S: StreamJob + StreamProto>(pool: &JobPool, work: StreamWork<S::Reply>) -> Pending<S> {
    let pool = pool.clone();
    Box::pin(async move {
        let StreamWork { first, run } = work;
        let encode = |r: S::Reply| (S::is_refusal(&r), S::reply(r));
        let answer = pool
            .run_waiting(S::NAME, move |ctx| match run(ctx) {
                Ok(r) => Ok(r.map(encode)),
                // A message the job found invalid (a number that is not finite) is answered
                // with its problem; anything else (the time limit) ends the stream.
                Err(e) if e.kind == JobErrorKind::Invalid => Ok(Some(encode(S::refused(first, e)))),
                Err(e) => Err(e),
            })
            .await;
        let (answer, outcome) = match answer {
            Ok(Some((refusal, a))) => (Ok(Some(a)), if refusal { "refused" } else { "ok" }),
            Ok(None) => (Ok(None), "ok"),
            Err(e) => (Err(status(&e)), "failed"),
        };
        count(outcome);
        answer
    })
}
