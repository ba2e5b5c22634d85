//! The jobs of the service — simulate, localize, calibrate, targets — as plain functions from
//! a request type to a response type, one folder each. A job's folder holds its request and
//! result types (the JSON contract, with their OpenAPI schemas), their validation, the unit
//! conversion at the edge (nT ↔ T, nT/m ↔ T/m), the call into [`crate::physics`] and its
//! picture. REST (JSON and protobuf), gRPC and the command line all call exactly these
//! functions, through [`crate::registry`]; the transports only decode and encode. The jobs know
//! nothing of the process: no metrics, no logs, no async. A job uses the floor beneath the
//! jobs and no other job.
//!
//! The floor:
//! - [`job`]: the traits every job (and every stream job) implements and every transport runs.
//! - [`spec`]: the pieces of a request (gradiometer, dipole, sample) and the units at the edge.
//! - [`estimate`]: one sample's estimate and its status.
//! - [`check`]: validation, each failure with its JSON pointer.
//! - [`context`]: limits and deadline.
//! - [`columns`]: samples and estimates as flat arrays (the bulk form).
//! - [`survey`]: what the jobs over a survey's samples share (terms, set-up, batches, windows,
//!   streams).
//! - [`picture`]: what the pictures share.
//!
//! The jobs: [`simulate`], [`localize`], [`calibrate`], [`targets`].

pub mod calibrate;
pub mod check;
pub mod columns;
pub mod context;
pub mod error;
pub mod estimate;
pub mod job;
pub mod localize;
pub mod picture;
pub mod schema;
pub mod simulate;
pub mod site;
pub mod spec;
pub mod survey;
pub mod targets;

pub(crate) use check::Check;
pub use context::{JobContext, Limits};
pub use error::{FieldError, JobError, JobErrorKind};
pub use estimate::{Diagnostics, Estimate, FitQuality, SourceFit, Status, WindowFit};
pub use job::{Job, StreamJob};
pub use spec::{
    DipoleSpec, GainsFrame, GradiometerSpec, MAX_HALF_BASELINE_M, MIN_HALF_BASELINE_M, SampleSpec,
    T_PER_NT, V3,
};
