//! The protobuf types generated from `proto/magtensor/v1/magtensor.proto`, and the encoded
//! descriptor set that gRPC reflection serves.
#![allow(clippy::all, clippy::pedantic, missing_docs)]

tonic::include_proto!("magtensor.v1");

pub mod packed;

/// The encoded `FileDescriptorSet` of `magtensor.v1`, for reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("magtensor_descriptor");
