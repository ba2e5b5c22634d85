//! The codec of `magtensor.v1.Magtensor` (wired in by `build.rs`): prost's, with two changes.
//! A message that does not decode is the client's mistake, INVALID_ARGUMENT naming what is
//! wrong (tonic-prost's codec answers INTERNAL, a server error). And an answer is encoded into
//! a buffer reserved at its full length first: tonic's starts at 8 KiB and a 7 MB answer was
//! copied a dozen times as the buffer doubled. [`status`] is how every gRPC answer says a job
//! error, this codec's included.

use std::marker::PhantomData;

use prost::Message;
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, FieldViolation, StatusExt};

use crate::jobs::{JobError, JobErrorKind};
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};

/// Encodes `T`, decodes `U`.
#[derive(Debug, Clone)]
pub struct ProtoCodec<T, U>(PhantomData<(T, U)>);

impl<T, U> Default for ProtoCodec<T, U> {
    fn default() -> Self {
        Self(PhantomData)
    }
}

impl<T, U> Codec for ProtoCodec<T, U>
where
    T: Message + Send + 'static,
    U: Message + Default + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ProtoEncoder<T>;
    type Decoder = ProtoDecoder<U>;

    fn encoder(&mut self) -> Self::Encoder {
        ProtoEncoder(PhantomData)
    }

    fn decoder(&mut self) -> Self::Decoder {
        ProtoDecoder(PhantomData)
    }
}

#[derive(Debug, Clone)]
pub struct ProtoEncoder<T>(PhantomData<T>);

impl<T: Message> Encoder for ProtoEncoder<T> {
    type Item = T;
    type Error = Status;

    fn encode(&mut self, item: T, buf: &mut EncodeBuf<'_>) -> Result<(), Status> {
        buf.reserve(item.encoded_len());
        item.encode(buf)
            .map_err(|e| Status::internal(format!("cannot encode the answer: {e}")))
    }
}

#[derive(Debug, Clone)]
pub struct ProtoDecoder<U>(PhantomData<U>);

impl<U: Message + Default> Decoder for ProtoDecoder<U> {
    type Item = U;
    type Error = Status;

    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<U>, Status> {
        // As REST says it (`codec::decode`).
        U::decode(buf).map(Some).map_err(|e| {
            status(&crate::jobs::JobError::malformed(format!(
                "not a valid protobuf message: {e}"
            )))
        })
    }
}

/// A job error as a gRPC status: the same title and detail as the REST problem, and its
/// offending fields as `google.rpc.BadRequest` field violations (`field` is the JSON pointer).
pub fn status(e: &JobError) -> Status {
    let code = match e.kind {
        JobErrorKind::Malformed
        | JobErrorKind::Invalid
        | JobErrorKind::UnsupportedMediaType
        | JobErrorKind::NotAcceptable => Code::InvalidArgument,
        JobErrorKind::TooLarge | JobErrorKind::Overloaded => Code::ResourceExhausted,
        JobErrorKind::Timeout | JobErrorKind::BodyTimeout => Code::DeadlineExceeded,
        JobErrorKind::Internal => Code::Internal,
    };
    let message = format!("{}: {}", e.title, e.detail);
    if e.errors.is_empty() {
        return Status::new(code, message);
    }
    let violations: Vec<FieldViolation> = e
        .errors
        .iter()
        .map(|f| FieldViolation::new(f.pointer.clone(), f.detail.clone()))
        .collect();
    Status::with_error_details(code, message, ErrorDetails::with_bad_request(violations))
}
