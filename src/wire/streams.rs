//! The stream jobs' messages as protobuf: each stream's request message read into the job's
//! [`Message`], and its answers written as the stream's response message.

use super::{ToProto, decode, encode, pb, problem};
use crate::jobs::StreamJob;
use crate::jobs::localize::stream::{Answer, Stream, StreamConfig};
use crate::jobs::survey::stream::Message;
use crate::jobs::targets::stream::{Feed, StreamConfig as TargetsConfig, Update};

/// A stream job whose messages come and go as protobuf.
pub trait StreamProto: StreamJob {
    /// The stream's request message.
    type In: prost::Message + Default + Send + 'static;
    /// The stream's response message.
    type Out: prost::Message + Send + 'static;
    /// A message as the job takes it; `first` is the stream's index of its first sample, which
    /// its pointers count from (`/samples/{index in the stream}/…`).
    fn message(m: Self::In, first: usize) -> Message<Self::Config>;
    /// An answer as the response message.
    fn reply(r: Self::Reply) -> Self::Out;
}

impl StreamProto for Stream {
    type In = pb::LocalizeStreamRequest;
    type Out = pb::LocalizeStreamResponse;

    fn message(m: pb::LocalizeStreamRequest, first: usize) -> Message<StreamConfig> {
        decode::stream_message(m, first)
    }

    fn reply(a: Answer) -> pb::LocalizeStreamResponse {
        pb::LocalizeStreamResponse {
            first_index: a.first as u64,
            estimates: a.estimates.iter().map(|e| e.to_proto()).collect(),
            estimate_columns: a.estimate_columns,
            error: a.error.as_ref().map(problem),
            noise_estimate: a.noise_estimate.as_ref().map(encode::noise_estimate),
            warnings: a.warnings,
        }
    }
}

impl StreamProto for Feed {
    type In = pb::TargetsStreamRequest;
    type Out = pb::TargetsStreamResponse;

    fn message(m: pb::TargetsStreamRequest, first: usize) -> Message<TargetsConfig> {
        decode::targets_stream_message(m, first)
    }

    fn reply(u: Update) -> pb::TargetsStreamResponse {
        pb::TargetsStreamResponse {
            first_index: u.first as u64,
            targets: u
                .targets
                .iter()
                .map(|(t, revised)| encode::target(t, *revised))
                .collect(),
            withdrawn: u.withdrawn,
            error: u.error.as_ref().map(problem),
            summary: u.summary.as_ref().map(encode::targets_summary),
        }
    }
}
