//! The survey floor: what every job over a survey's samples stands on — localize and targets
//! take samples, simulate estimates the samples it makes — so that no job reaches into another.
//!
//! - [`terms`]: the per-sample method, the window, the background and its drift, the noise
//!   model as the contract gives them; σ pooled over estimates.
//! - [`setup`]: those terms with the gradiometer validated once, and what the set-up makes of
//!   one sample (Euler in vector lanes, the nonlinear fit).
//! - [`batch`]: a batch of samples (objects or columns, as they came) and a request's count.
//! - [`window`]: the window methods' estimates, each sample fitted with its neighbours.
//! - [`stream`]: the messages of a stream of samples and a batch's samples as they came.

pub mod batch;
pub mod setup;
pub mod stream;
pub mod terms;
pub mod window;

pub use batch::Batch;
pub(crate) use batch::sample_count;
pub(crate) use setup::merged_noise;
pub use setup::{Background, Setup, Terms};
pub use terms::{
    BackgroundSpec, DEFAULT_MAX_RELATIVE_ERROR, DEFAULT_MIN_P_VALUE, DriftSpec, MIN_SIGMA_NT,
    Method, NoiseEstimate, NoiseModelSpec, NoisePool, WindowSpec,
};

use rayon::prelude::*;

use crate::jobs::{Estimate, JobContext, JobError};
use crate::physics::Vec3;

/// Every sample of `batch` estimated by `setup`'s method, in the batch's order: the window
/// methods over each line (`window`), the others sample by sample in parallel. Every number is
/// checked; one that is not finite refuses the batch, naming it.
pub fn estimates(
    setup: &Setup,
    batch: &Batch,
    window: &Option<WindowSpec>,
    ctx: &JobContext,
) -> Result<Vec<Estimate>, JobError> {
    if setup.method.is_window() {
        return window::estimates(setup, batch, window, ctx);
    }
    batch.check(0, batch.len())?;
    const ESTIMATE_RUN: usize = 256;
    let runs: Vec<Vec<Estimate>> = (0..batch.len().div_ceil(ESTIMATE_RUN))
        .into_par_iter()
        .map(|k| {
            ctx.check_deadline()?;
            let (from, to) = (k * ESTIMATE_RUN, ((k + 1) * ESTIMATE_RUN).min(batch.len()));
            let mut out = Vec::with_capacity(to - from);
            setup.outcomes(from, to, &|i| batch.sample(i), |_, e, _| {
                out.push(e.clone())
            });
            Ok(out)
        })
        .collect::<Result<_, JobError>>()?;
    Ok(runs.into_iter().flatten().collect())
}

/// A centre field above this (nT) is Earth-sized: a target's anomaly is 10⁻¹–10⁴ nT, the
/// Earth's field 2.5–6.5×10⁴ nT.
pub const EARTH_SIZED_NT: f64 = 10_000.0;

/// What a job over `batch` by `setup` should say of its input beside its estimates: under
/// background none, readings whose centre field |B̄| (the mean of the four sensors' readings,
/// nT; the same in every frame) is Earth-sized on more than half the samples hold the Earth's
/// field, which one sample cannot tell from a distant source.
pub fn warnings(setup: &Setup, batch: &Batch) -> Vec<String> {
    if setup.mode != Background::None || batch.is_empty() {
        return Vec::new();
    }
    let n = batch.len();
    let mut earth = 0usize;
    let mut largest = 0.0f64;
    for i in 0..n {
        let (_, r) = batch.sample(i);
        let mean: Vec3 = r.iter().sum::<Vec3>() / 4.0;
        let b = mean.norm() / crate::physics::T_PER_NT;
        if b > EARTH_SIZED_NT {
            earth += 1;
            largest = largest.max(b);
        }
    }
    if 2 * earth <= n {
        return Vec::new();
    }
    vec![format!(
        "background none, but {earth} of {n} samples hold an Earth-sized field (|B| above \
         {EARTH_SIZED_NT:.0} nT, up to {largest:.0} nT): their estimates are of a source that \
         explains the Earth's field, not of a target; give the background (background \
         {{\"mode\": \"known\", \"field_nt\": [x, y, z]}}) or send the survey to a window \
         method (euler_window, window), which estimates it"
    )]
}
