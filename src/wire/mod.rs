//! Protobuf, all of it: the types generated from `proto/magtensor/v1/magtensor.proto`
//! ([`pb`]), requests into job requests ([`decode`]) and job answers into protobuf ([`encode`]),
//! the stream jobs' messages ([`streams`]), the columns' hand-written encoding ([`packed`]) and
//! the gRPC codec ([`codec`]). Both
//! protobuf transports (REST with `application/x-protobuf`, and gRPC) decode into the job
//! request types the JSON API uses, so one definition of each job drives every transport.

pub mod codec;
pub mod decode;
pub mod encode;
pub mod packed;
pub mod pb;
pub mod streams;

#[cfg(feature = "client")]
pub mod client;

pub use decode::{stream_message, targets_stream_message};
pub use streams::StreamProto;

use crate::jobs::{JobError, V3};
use prost::Message;

/// A job request that can come as protobuf.
pub trait FromProto: Sized {
    type Proto: prost::Message + Default;
    fn from_proto(p: Self::Proto) -> Result<Self, JobError>;
}

/// A job response that can go out as protobuf.
pub trait ToProto {
    type Proto: prost::Message;
    fn to_proto(&self) -> Self::Proto;
    /// The same, consuming `self`: what an answer with large columns overrides to move them
    /// instead of copying them.
    fn into_proto(self) -> Self::Proto
    where
        Self: Sized,
    {
        self.to_proto()
    }

    /// The protobuf encoding as chunks of a body (one, unless an answer hands large columns
    /// over without copying them).
    fn proto_chunks(self) -> Vec<bytes::Bytes>
    where
        Self: Sized,
    {
        vec![bytes::Bytes::from(self.into_proto().encode_to_vec())]
    }
}

/// A message's heading and attitude as the JSON fields: proto3 cannot tell a heading of 0 from
/// none, so with an attitude set a zero heading counts as absent (and a non-zero one as given
/// twice, which validation refuses).
pub(crate) fn angles(heading_deg: f64, attitude: &Option<pb::Vec3>) -> (Option<f64>, Option<V3>) {
    match attitude {
        Some(a) => (
            (heading_deg != 0.0).then_some(heading_deg),
            Some([a.x, a.y, a.z]),
        ),
        None => (Some(heading_deg), None),
    }
}

/// A line id as protobuf writes it: empty for none, an integer as its decimal, a name as it is.
pub(crate) fn line_text(line: &Option<crate::jobs::spec::LineId>) -> String {
    use crate::jobs::spec::LineId;
    match line {
        None => String::new(),
        Some(LineId::Number(n)) => n.to_string(),
        Some(LineId::Name(name)) => name.as_str().to_string(),
    }
}

/// [`line_text`] read back (a name too long for an id is none).
pub(crate) fn line_of_text(text: &str) -> Option<crate::jobs::spec::LineId> {
    use crate::jobs::spec::{LineId, LineName};
    if text.is_empty() {
        return None;
    }
    match text.parse::<i64>() {
        Ok(n) => Some(LineId::Number(n)),
        Err(_) => LineName::new(text).map(LineId::Name),
    }
}

pub(crate) fn pv(v: &V3) -> pb::Vec3 {
    pb::Vec3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

pub(crate) fn pvo(v: &Option<V3>) -> Option<pb::Vec3> {
    v.as_ref().map(pv)
}

/// A job error's field violations as the wire's problem (a refused stream batch).
pub fn problem(e: &JobError) -> pb::Problem {
    pb::Problem {
        title: e.title.clone(),
        detail: e.detail.clone(),
        field_violations: e
            .errors
            .iter()
            .map(|f| pb::FieldViolation {
                pointer: f.pointer.clone(),
                detail: f.detail.clone(),
            })
            .collect(),
    }
}
