//! The localize pipeline: one function, [`run`], takes validated samples through the
//! per-sample methods into a [`Sink`] — the estimates as rows, as columns, the JSON answer
//! written as it goes, a stream batch's answer. REST JSON, REST protobuf, unary gRPC and the
//! stream all run a job through it; they differ only in the sink.
//!
//! The samples are cut into runs (of the sink's length) worked on in parallel; the deadline is
//! checked before each run. A sample's numbers are checked on the way: Euler finds a number that
//! is not finite itself (`EulerError::NonFinite`, which every non-finite position, heading or
//! reading gives), so a run is checked only when Euler found one; the nonlinear method's runs
//! are checked before they start. A number that is not finite fails the whole job, naming every
//! such number of the batch.

use rayon::prelude::*;

use super::TITLE;
use super::joint::joint_fit;
use super::request::{JointFit, LocalizeRequest};
use crate::jobs::columns::OptionalColumns;
use crate::jobs::survey::{
    Background, Batch, Method, NoiseEstimate, NoisePool, Setup, WindowSpec, sample_count, window,
};
use crate::jobs::{Check, Estimate, JobContext, JobError, T_PER_NT};
use crate::physics::{Pose, Readings, Vec3};

/// Where the outcomes of a job's samples go. [`run`] asks for one writer a run of
/// [`Sink::run_len`] samples ([`Sink::runs`]), fills the writers in parallel, each with its
/// samples in order, then gives what they left, in order, to [`Sink::finish`].
pub trait Sink {
    /// What a run's writer leaves once its samples are written.
    type Done: Send;
    /// The writer of one run of samples.
    type Run<'a>: RunSink<Done = Self::Done>
    where
        Self: 'a;
    /// The answer.
    type Output;

    /// Samples a run.
    fn run_len(&self) -> usize;

    /// The writers of the runs of samples `0..n`: `n.div_ceil(run_len())` of them, run `k`
    /// for samples `k·run_len()..` up to `n`; `method` is the job's.
    fn runs(&mut self, n: usize, shape: OptionalColumns) -> Vec<Self::Run<'_>>;

    /// The answer, from what the runs left (in order) and what the job says beside its
    /// estimates.
    fn finish(self, runs: Vec<Self::Done>, extras: Extras) -> Result<Self::Output, JobError>;
}

/// What a job answers beside its estimates: the joint fit when it was asked for, and σ pooled
/// over the estimates that estimated it.
#[derive(Debug, Clone, Default)]
pub struct Extras {
    pub joint: Option<JointFit>,
    pub noise_estimate: Option<NoiseEstimate>,
    /// What the job noticed of its input ([`crate::jobs::survey::warnings`]).
    pub warnings: Vec<String>,
}

/// The writer of one run of samples.
pub trait RunSink: Send {
    /// What the writer leaves.
    type Done;
    /// The estimate of sample `i` (counted from the batch's first sample); the run's samples
    /// come in order.
    fn put(&mut self, i: usize, estimate: &Estimate);
    /// Done writing.
    fn done(self) -> Self::Done;
}

/// Run the batch's samples through `setup`'s method into `sink`; `joint` (called once every
/// sample is done and checked) gives the joint fit, if any. The one way a localize job runs.
pub fn run<S: Sink>(
    setup: &Setup,
    batch: &Batch,
    sink: S,
    ctx: &JobContext,
    joint: impl FnOnce() -> Result<Option<JointFit>, JobError>,
) -> Result<S::Output, JobError> {
    run_given(setup, batch, sink, ctx, joint, None)
}

/// [`run`], with the estimates made beforehand when `given` (a window method's, which need
/// every sample's neighbours): they go into the sink as the per-sample ones do.
fn run_given<S: Sink>(
    setup: &Setup,
    batch: &Batch,
    mut sink: S,
    ctx: &JobContext,
    joint: impl FnOnce() -> Result<Option<JointFit>, JobError>,
    given: Option<&[Estimate]>,
) -> Result<S::Output, JobError> {
    let n = batch.len();
    let len = sink.run_len().max(1);
    let runs = sink.runs(n, setup.shape());
    let work = |(k, mut writer): (usize, S::Run<'_>)| {
        ctx.check_deadline()?;
        let (from, to) = (k * len, ((k + 1) * len).min(n));
        let mut pool = NoisePool::default();
        if let Some(given) = given {
            for (i, e) in given.iter().enumerate().take(to).skip(from) {
                pool.add(e);
                writer.put(i, e);
            }
            return Ok::<_, JobError>((writer.done(), pool));
        }
        if setup.method == Method::Nonlinear {
            batch.check(from, to)?;
        }
        let mut non_finite = false;
        setup.outcomes(from, to, &|i| batch.sample(i), |i, estimate, nf| {
            non_finite |= nf;
            pool.add(estimate);
            writer.put(i, estimate);
        });
        if non_finite {
            batch.check(from, to)?;
        }
        Ok::<_, JobError>((writer.done(), pool))
    };
    let done: Vec<(S::Done, NoisePool)> = if runs.len() > 1 {
        runs.into_par_iter()
            .enumerate()
            .map(work)
            .collect::<Result<_, _>>()?
    } else {
        runs.into_iter()
            .enumerate()
            .map(work)
            .collect::<Result<_, _>>()?
    };
    let (done, pools): (Vec<S::Done>, Vec<NoisePool>) = done.into_iter().unzip();
    let pool = pools
        .into_iter()
        .fold(NoisePool::default(), NoisePool::merged);
    let extras = Extras {
        joint: joint()?,
        noise_estimate: pool.estimate(),
        warnings: crate::jobs::survey::warnings(setup, batch),
    };
    sink.finish(done, extras)
}

/// A validated localize request.
pub struct Prepared {
    pub setup: Setup,
    pub batch: Batch,
    joint: bool,
    window: Option<WindowSpec>,
}

impl Prepared {
    /// Run the job into `sink` ([`run`]), with the joint fit when it was asked for. When the
    /// joint fit estimates the background it runs first, and the per-sample estimates use the
    /// background it found.
    pub fn run<S: Sink>(&self, sink: S, ctx: &JobContext) -> Result<S::Output, JobError> {
        if self.setup.method.is_window() {
            let given = window::estimates(&self.setup, &self.batch, &self.window, ctx)?;
            return run_given(
                &self.setup,
                &self.batch,
                sink,
                ctx,
                || self.joint(ctx),
                Some(&given),
            );
        }
        if self.joint && self.setup.mode == Background::Estimate {
            self.batch.check(0, self.batch.len())?;
            let joint = self.joint(ctx)?;
            let field = joint
                .as_ref()
                .map(|j| Vec3::from(j.background_nt) * T_PER_NT)
                .unwrap_or_else(Vec3::zeros);
            let setup = self.setup.with_background(field);
            return run(&setup, &self.batch, sink, ctx, move || Ok(joint));
        }
        run(&self.setup, &self.batch, sink, ctx, || self.joint(ctx))
    }

    /// The joint fit, when asked for (every sample checked).
    fn joint(&self, ctx: &JobContext) -> Result<Option<JointFit>, JobError> {
        if !self.joint {
            return Ok(None);
        }
        ctx.check_deadline()?;
        let samples: Vec<(Pose, Readings)> = (0..self.batch.len())
            .map(|i| self.batch.sample(i))
            .collect();
        joint_fit(&self.setup, &samples).map(Some)
    }
}

/// Validate a localize request (taken by value: its samples move into the job).
pub fn prepare(req: LocalizeRequest, ctx: &JobContext) -> Result<Prepared, JobError> {
    // Every problem of the request at once: the set-up's and the samples'.
    let setup = Setup::new(&req.gradiometer, req.method, &req.terms(), "", TITLE);
    let mut c = Check::default();
    let (n, pointer) = sample_count(&mut c, &req.samples, req.sample_columns.as_ref(), ctx);
    if req.joint && n > ctx.limits.max_joint_samples {
        c.fail(
            pointer,
            format!(
                "a joint fit takes at most {} samples (limit --max-joint-samples), got {n}",
                ctx.limits.max_joint_samples,
            ),
        );
    }
    if let Ok(s) = &setup {
        window::check_spec(&mut c, &req.window, s.drift);
    }
    if req.window.is_some() && !req.method.is_window() {
        c.fail(
            "/window",
            "is the window of a window method (euler_window, window)",
        );
    }
    let setup = JobError::either(setup, c.finish(TITLE))?;
    let batch = Batch::of(req.samples, req.sample_columns, TITLE)?;
    Ok(Prepared {
        setup,
        batch,
        joint: req.joint,
        window: req.window,
    })
}
