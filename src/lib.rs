//! magtensor: locate magnetic dipoles with a cross-shaped tensor gradiometer and calibrate the
//! gradiometer's sensor positions. `physics` is the numerical core; `reproduce` runs the
//! paper's simulations through it.
#![forbid(unsafe_code)]
#![deny(rust_2018_idioms)]

pub mod physics;
pub mod reproduce;
