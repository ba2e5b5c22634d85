//! Integration tests: the real server on port 0, driven over HTTP (reqwest) and gRPC (tonic),
//! as a client would.
mod errors;
mod grpc;
mod helpers;
mod ops;
mod rest;
