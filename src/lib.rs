//! magtensor: locate magnetic dipoles with a cross-shaped tensor gradiometer and calibrate the
//! gradiometer's sensor positions.
//!
//! - [`physics`]: the numerical core (SI, nalgebra, no I/O).
//! - [`jobs`]: the jobs — simulate, localize, calibrate, targets: request and response types,
//!   validation, units — that every transport calls, each in its folder over a shared floor;
//!   [`registry`] lists them for the transports; [`pool`] runs them; [`doubles`] holds a column
//!   of numbers as it came.
//! - [`wire`]: protobuf — the generated types, their conversion to and from the job types, the
//!   packed columns and the gRPC codec.
//! - [`codec`]: a job's request and answer as bytes (JSON or protobuf), for REST and the batch
//!   command line ([`cli`]).
//! - [`http`], [`grpc`]: the REST and gRPC adapters, their routes and methods made from the
//!   registry; [`startup`] puts them on one port;
//!   [`connection`] bounds what one connection may hold.
//! - [`config`], [`telemetry`]: options, logs, metrics.
//! - [`reproduce`]: the paper's simulations side by side with ours.
#![forbid(unsafe_code)]
#![deny(rust_2018_idioms)]

pub mod cli;
pub mod codec;
pub mod config;
pub mod connection;
pub mod doubles;
pub mod grpc;
pub mod health;
pub mod http;
pub mod jobs;
pub mod json;
pub mod physics;
pub mod plots;
pub mod pool;
pub mod registry;
pub mod reproduce;
pub mod startup;
pub mod telemetry;
pub mod wire;
