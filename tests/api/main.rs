//! Integration tests: the real server on port 0, driven over HTTP (reqwest) and gRPC (tonic),
//! as a client would.
mod background;
mod calibration;
mod cli;
mod cli_dig;
mod connections;
mod dig;
mod errors;
mod fuzz;
mod grpc;
mod helpers;
mod instrument;
mod memory;
mod ops;
mod pictures;
mod properties;
mod rest;
mod survey;
mod targets;
mod uncertainty;
mod window;
