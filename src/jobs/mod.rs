//! The three jobs of the service — simulate, localize, calibrate — as plain functions from a
//! request type to a response type. Each job's module holds its request and result types (the
//! JSON contract, with their OpenAPI schemas), their validation, the unit conversion at the
//! edge (nT ↔ T, nT/m ↔ T/m) and the call into [`crate::physics`]. REST (JSON and protobuf)
//! and gRPC all call exactly these functions; the transports only decode and encode. The jobs
//! know nothing of the process: no metrics, no logs, no async.
//!
//! - [`spec`]: the pieces of a request (gradiometer, dipole, sample) and the units at the edge.
//! - [`estimate`]: one sample's estimate and its status.
//! - [`check`]: validation, each failure with its JSON pointer.
//! - [`job`]: the one trait every job implements and every transport runs.
//! - [`context`]: limits and deadline.
//! - [`columns`]: samples and estimates as flat arrays (the bulk form).
//! - [`simulate`], [`localize`], [`calibrate`]: the jobs.

pub mod calibrate;
pub mod check;
pub mod columns;
pub mod context;
pub mod error;
pub mod estimate;
pub mod job;
pub mod localize;
pub mod pictures;
pub mod schema;
pub mod simulate;
pub mod spec;
pub mod targets;

pub(crate) use check::Check;
pub use context::{JobContext, Limits};
pub use error::{FieldError, JobError, JobErrorKind};
pub use estimate::{Diagnostics, Estimate, SourceFit, Status, WindowFit};
pub use job::Job;
pub use spec::{
    DipoleSpec, GainsFrame, GradiometerSpec, MAX_HALF_BASELINE_M, MIN_HALF_BASELINE_M, NT,
    SampleSpec, V3,
};
