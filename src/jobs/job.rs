//! What a job is to every transport: one trait, one implementation in each job's folder, and
//! [`StreamJob`] for a job that is also answered over a stream of batches. A transport decodes a
//! request, hands it to the job and encodes the answer; everything in between — validation,
//! limits, the run into a sink, the JSON written while the job runs, the picture — is the job's.
//! Each job also declares what the transports say of it (its route, its OpenAPI entry), so that
//! they iterate over the registry ([`crate::registry`]) and hold no job of their own.

use bytes::Bytes;
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::{JobContext, JobError};

/// A job of the service.
pub trait Job: 'static {
    /// The request, as the JSON contract defines it (protobuf decodes into it too).
    type Request: DeserializeOwned + Clone + Send + utoipa::ToSchema + 'static;
    /// The answer.
    type Answer: Serialize + Send + utoipa::ToSchema + 'static;
    /// The job's name: "simulate", "localize", "calibrate", "targets" — its REST route
    /// (`/v1/{NAME}`), its gRPC method (the name capitalised: `Simulate`), its metrics' and
    /// logs' label.
    const NAME: &'static str;
    /// What the job does, in one sentence: the OpenAPI operation's summary.
    const SUMMARY: &'static str;
    /// What a 200 answer holds: the OpenAPI response's description.
    const ANSWER: &'static str;
    /// The request body a user can start from (`examples/{NAME}.json`), with its name in the
    /// OpenAPI document; `None`: no example.
    const EXAMPLE: Option<(&'static str, &'static str)> = None;
    /// The title of every problem with an invalid field of this job's requests, whether the
    /// decoder or the job's own checks found it: "invalid localize request".
    const INVALID: &'static str;

    /// Validate the request and run the job.
    fn run(req: Self::Request, ctx: &JobContext) -> Result<Self::Answer, JobError>;

    /// True when the job takes a few microseconds (a handful of samples by Euler, a
    /// known-source calibration): it is then run where the request was decoded instead of on
    /// the pool.
    fn is_cheap(req: &Self::Request) -> bool;

    /// The job's size as the request states it: samples, stations (or line points) or
    /// rotations (the request is not validated yet).
    fn size(req: &Self::Request) -> usize;

    /// The bytes the job holds while it runs, for each byte of its body (its peak RSS less
    /// the server's at rest, over the body: RELIABILITY.md, "What a replica holds"), a JSON
    /// body and a protobuf body: what the server's memory budget reserves for it before the
    /// body is read.
    const HELD_PER_BODY_BYTE: [f64; 2] = [3.0, 3.0];

    /// The bytes the job will hold for what its request asks, when that is more than its body
    /// says (a simulation's answer grows with its stations, not its body); 0 otherwise. The
    /// reservation grows to it once the request is decoded.
    fn held_by_request(_req: &Self::Request) -> usize {
        0
    }

    /// The documents besides its data the job answers ([`Job::render`]), by media type from
    /// [`crate::jobs::picture::RENDERINGS`]: REST answers an `Accept` of one of them, and 406
    /// one of the others.
    const RENDERS: &'static [&'static str] = &[];

    /// The request's fields that exclude each other, as the `oneOf` of its OpenAPI schema
    /// (`None`: no such fields).
    fn exclusive_fields() -> Option<serde_json::Value> {
        None
    }

    /// The answer as the document of media type `media` (one of [`Job::RENDERS`]: the
    /// picture as SVG, the target list as GeoJSON); `None` for another.
    fn render(
        _req: &Self::Request,
        _answer: &Self::Answer,
        _media: &str,
    ) -> Option<Result<String, JobError>> {
        None
    }

    /// A large JSON body parsed on every core ([`crate::json`]), or the body back to be
    /// parsed serially.
    fn parse_json_parallel(body: Bytes) -> Result<Self::Request, Bytes> {
        Err(body)
    }

    /// The JSON answer written while the job runs (less memory, one pass over the results),
    /// or the request back when this one is answered the usual way.
    #[allow(clippy::result_large_err)]
    fn run_json(
        req: Self::Request,
        _ctx: &JobContext,
    ) -> Result<Result<Vec<Bytes>, JobError>, Self::Request> {
        Err(req)
    }

    /// The answer's JSON as chunks of a body: serde_json's encoding, unless a job's large
    /// arrays are encoded in parallel.
    fn answer_json(answer: &Self::Answer) -> Result<Vec<Bytes>, JobError> {
        serde_json::to_vec(answer)
            .map(|v| vec![Bytes::from(v)])
            .map_err(JobError::encoding)
    }
}

/// One message of a stream as [`StreamJob::step`] takes it: what to answer at once, or the
/// work whose answer follows.
pub enum Step<R> {
    /// No answer (the config was taken).
    Nothing,
    /// The answer now (a message refused before any work).
    Reply(R),
    /// Work to run on the pool; its answer, in the order of the messages.
    Work(StreamWork<R>),
}

/// The work of one message of a stream, run on the pool: the index of its first sample and
/// what makes its answer (`None`: nothing to answer).
pub struct StreamWork<R> {
    pub first: usize,
    #[allow(clippy::type_complexity)]
    pub run: Box<dyn FnOnce(&JobContext) -> Result<Option<R>, JobError> + Send>,
}

/// A job answered over a stream: a config, then batches of samples as they are recorded. The
/// state lives on the transport's task; it turns each message into what to do ([`Step`]), and
/// the transport runs the work on the pool, at most [`StreamJob::PIPELINE`] messages at once,
/// the answers in order. `Err` from a step ends the stream; so does a work's error unless it is
/// of kind `Invalid`, which refuses that message only ([`StreamJob::refused`]).
pub trait StreamJob: Send + 'static {
    /// The stream's name: "localize_stream" (metrics, logs); its gRPC method is the name in
    /// camel case (`LocalizeStream`).
    const NAME: &'static str;
    /// Messages worked on at once (1: each needs every message before it).
    const PIPELINE: usize;
    /// The first message.
    type Config: Send + 'static;
    /// What the stream answers to a message.
    type Reply: Send + 'static;

    fn new() -> Self;

    /// The index in the stream of the next message's first sample (what its pointers count
    /// from).
    fn index(&self) -> usize;

    /// Take one message.
    fn step(
        &mut self,
        message: super::survey::stream::Message<Self::Config>,
    ) -> Result<Step<Self::Reply>, JobError>;

    /// The client has ended its side: the last work, if any.
    fn finish(&mut self) -> Option<StreamWork<Self::Reply>> {
        None
    }

    /// The answer to a message that its work found invalid (the stream goes on).
    fn refused(first: usize, error: JobError) -> Self::Reply;

    /// Whether an answer refuses its message (counted apart).
    fn is_refusal(reply: &Self::Reply) -> bool;
}

/// The bytes job `J` holds for a body of `body_bytes` ([`Job::HELD_PER_BODY_BYTE`]).
pub fn held_by_body<J: Job>(body_bytes: u64, protobuf: bool) -> usize {
    let per = J::HELD_PER_BODY_BYTE[usize::from(protobuf)];
    // A body's bytes themselves are held too, whatever the job makes of them.
    (body_bytes as f64 * per.max(1.0)).min(usize::MAX as f64) as usize
}
