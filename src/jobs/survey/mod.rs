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
    BackgroundSpec, DEFAULT_MAX_RELATIVE_ERROR, DEFAULT_MIN_P_VALUE, DriftSpec, LagSpec, MAX_LAG_S,
    MIN_SIGMA_NT, Method, NoiseEstimate, NoiseModelSpec, NoisePool, WindowSpec,
};

use rayon::prelude::*;

use crate::jobs::{Estimate, JobContext, JobError};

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

/// The most samples [`warnings`] looks at: evenly spread over the batch, they tell a survey of
/// raw readings from one of anomalies alone as well as every sample would, at a cost that does
/// not grow with the job.
pub const WARNING_SAMPLES: usize = 4096;

/// What a job over `batch` by `setup` should say of its input beside its estimates: under
/// background none, readings whose centre field |B̄| (the mean of the four sensors' readings,
/// nT; the same in every frame) is Earth-sized on more than half the samples looked at (up to
/// [`WARNING_SAMPLES`], evenly spread) hold the Earth's field, which one sample cannot tell from
/// a distant source.
pub fn warnings(setup: &Setup, batch: &Batch) -> Vec<String> {
    if setup.mode != Background::None || batch.is_empty() {
        return Vec::new();
    }
    let n = batch.len();
    let step = n.div_ceil(WARNING_SAMPLES);
    let (mut looked, mut earth) = (0usize, 0usize);
    let mut largest = 0.0f64;
    for i in (0..n).step_by(step) {
        let b = batch.centre_field_nt(i);
        looked += 1;
        if b > EARTH_SIZED_NT {
            earth += 1;
            largest = largest.max(b);
        }
    }
    if 2 * earth <= looked {
        return Vec::new();
    }
    let of = if looked == n {
        format!("{earth} of {n} samples")
    } else {
        format!("{earth} of {looked} samples looked at (one in {step})")
    };
    vec![format!(
        "background none, but {of} hold an Earth-sized field (|B| above {EARTH_SIZED_NT:.0} \
         nT, up to {largest:.0} nT): their estimates are of a source that explains the Earth's \
         field, not of a target; give the background (background {{\"mode\": \"known\", \
         \"field_nt\": [x, y, z]}}) or send the survey to a window method (euler_window, \
         window), which estimates it"
    )]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::{GradiometerSpec, SampleSpec};

    /// A large batch is looked at one sample in so many: 10,000 samples, the first 3,000 of
    /// the anomaly alone and the rest holding the Earth's field, are judged on 3,334 of them
    /// (one in three), 2,334 Earth-sized; the anomalies alone draw no warning, nor does a
    /// known background.
    #[test]
    fn a_large_batch_is_judged_on_samples_spread_over_it() {
        let terms = |b| Terms {
            background: Some(b),
            ..Terms::default()
        };
        let none = Setup::new(
            &GradiometerSpec::nominal(0.5),
            Method::Euler,
            &terms(BackgroundSpec::None),
            "",
            "t",
        )
        .unwrap();
        let sample = |field: f64| SampleSpec {
            position_m: [0.0, 0.0, 10.0],
            heading_deg: Some(0.0),
            attitude_deg: None,
            readings_nt: [[field, 0.0, 20.0]; 4],
            line: None,
            time_s: None,
        };
        let samples: Vec<SampleSpec> = (0..10_000)
            .map(|i| sample(if i < 3_000 { 100.0 } else { 48_000.0 }))
            .collect();
        let batch = Batch::rows(samples, "/samples", 0, "t");
        let w = warnings(&none, &batch);
        assert_eq!(w.len(), 1);
        assert!(
            w[0].contains("2334 of 3334 samples looked at (one in 3)"),
            "{}",
            w[0]
        );
        let quiet = Batch::rows(vec![sample(100.0); 10], "/samples", 0, "t");
        assert!(warnings(&none, &quiet).is_empty());
        let known = Setup::new(
            &GradiometerSpec::nominal(0.5),
            Method::Euler,
            &terms(BackgroundSpec::Known {
                field_nt: [48_000.0, 0.0, 0.0],
                sigma_nt: None,
            }),
            "",
            "t",
        )
        .unwrap();
        assert!(warnings(&known, &batch).is_empty());
    }
}
