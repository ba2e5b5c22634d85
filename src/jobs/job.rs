//! What a job is to every transport: one trait, one implementation in each job's module. A
//! transport decodes a request, hands it to the job and encodes the answer; everything in
//! between — validation, limits, the run into a sink, the JSON written while the job runs,
//! the picture — is the job's. Adding a job is one module with one `impl Job` and one line
//! per transport.

use bytes::Bytes;
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::{JobContext, JobError};

/// A job of the service.
pub trait Job: 'static {
    /// The request, as the JSON contract defines it (protobuf decodes into it too).
    type Request: DeserializeOwned + Clone + Send + 'static;
    /// The answer.
    type Answer: Serialize + Send + 'static;
    /// The job's name: "simulate", "localize" or "calibrate" (routes, metrics, logs).
    const NAME: &'static str;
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

    /// The answer drawn as SVG, for the jobs that draw one (`None`: this job does not).
    fn picture(_req: &Self::Request, _answer: &Self::Answer) -> Option<Result<String, JobError>> {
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
