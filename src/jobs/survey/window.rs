//! The window methods' estimates: each sample fitted with its neighbours along its line
//! (`physics::window`), the samples grouped by their `line` (in the order they came), the
//! window's length chosen per line, and each estimate's covariance propagated from the noise
//! model.

use std::collections::HashMap;

use rayon::prelude::*;

use super::batch::Batch;
use super::setup::{Setup, unlocated};
use super::terms::{Method, WindowSpec};
use crate::jobs::spec::{LineId, arr, finite, rows, std3};
use crate::jobs::{Check, Estimate, JobContext, JobError, SourceFit, Status, T_PER_NT, WindowFit};
use crate::physics::inversion::{Weights, fit_sources_navigated, inverse_factors};
use crate::physics::lag::{LagError, lagged};
use crate::physics::noise::{Mat12, SampleCovariance};
use crate::physics::uncertainty::ReadingImages;
use crate::physics::window::{
    Drift, Instrument, WindowError, WindowSolution, euler_window, window_covariance,
};
use crate::physics::{Dipole, Pose, Readings, SourceEstimate, Vec3};

/// The window of the first pass of the default choice, samples.
pub const FIRST_PASS: usize = 41;
/// The default window spans this many times the median range of the first pass.
pub const RANGES: f64 = 3.0;

/// The fewest samples of a window: the unknowns (6, or 9 with a drift) over three equations a
/// sample, with room for the noise to average.
pub fn min_samples(drift: Drift) -> usize {
    match drift {
        Drift::Constant => 5,
        Drift::Linear => 9,
    }
}

/// Validate a window spec (pointers under `/window`).
pub(crate) fn check_spec(c: &mut Check, w: &Option<WindowSpec>, drift: Drift) {
    let Some(w) = w else { return };
    match (w.samples, w.length_m) {
        (Some(_), Some(_)) => c.fail("/window", "give samples or length_m, not both"),
        (Some(k), None) if (k as usize) < min_samples(drift) => c.fail(
            "/window/samples",
            format!(
                "must be at least {} with a {} background",
                min_samples(drift),
                if drift == Drift::Linear {
                    "drifting"
                } else {
                    "constant"
                }
            ),
        ),
        (None, Some(l)) if !(l.is_finite() && l > 0.0) => {
            c.fail("/window/length_m", "must be a finite number > 0 (m)")
        }
        (None, None) => c.fail("/window", "give samples or length_m"),
        _ => {}
    }
}

/// The estimates of every sample of `batch` by `setup`'s window method, in the batch's order.
/// Every number is checked first; a job whose samples give `time_s` to some and not others is
/// refused.
pub fn estimates(
    setup: &Setup,
    batch: &Batch,
    window: &Option<WindowSpec>,
    ctx: &JobContext,
) -> Result<Vec<Estimate>, JobError> {
    let n = batch.len();
    batch.check(0, n)?;
    // The lines, each its samples' indices in the order they came.
    let mut index: HashMap<Option<LineId>, usize> = HashMap::new();
    let mut lines: Vec<Vec<usize>> = Vec::new();
    let mut timed = 0usize;
    for i in 0..n {
        let (line, time) = batch.line_and_time(i);
        timed += usize::from(time.is_some());
        let k = *index.entry(line).or_insert_with(|| {
            lines.push(Vec::new());
            lines.len() - 1
        });
        lines[k].push(i);
    }
    if timed == 0
        && n > 0
        && setup
            .navigation
            .is_some_and(|nav| nav.correlation.is_some())
    {
        return Err(JobError::field(
            batch.title(),
            "/noise/position_correlation_s",
            "a correlation in time needs every sample's time_s",
        ));
    }
    if timed == 0 && n > 0 && setup.lag.is_some() {
        return Err(JobError::field(
            batch.title(),
            "/lag",
            "a lag moves each sample back along its line by the line's speed: give every \
             sample time_s",
        ));
    }
    if timed != 0 && timed != n {
        let missing = (0..n)
            .find(|&i| batch.line_and_time(i).1.is_none())
            .unwrap_or(0);
        return Err(JobError::field(
            batch.title(),
            batch.pointer(missing, "time_s"),
            "give time_s for every sample or for none",
        ));
    }
    let images = ReadingImages::new(&setup.correction, setup.gradiometer.response());
    let per_line: Vec<Vec<(usize, Estimate)>> = lines
        .par_iter()
        .map(|line| {
            ctx.check_deadline()?;
            line_estimates(setup, batch, line, window, &images)
        })
        .collect::<Result<_, JobError>>()?;
    let mut out = vec![None; n];
    for (i, e) in per_line.into_iter().flatten() {
        out[i] = Some(e);
    }
    Ok(out
        .into_iter()
        .map(|e| e.unwrap_or_else(|| no_window("the sample has no window")))
        .collect())
}

/// The estimates of one line's samples (indices `line` of the batch), each sample moved back
/// along the line by the set-up's lag; refused when the line's times do not increase under a
/// lag.
fn line_estimates(
    setup: &Setup,
    batch: &Batch,
    line: &[usize],
    window: &Option<WindowSpec>,
    images: &ReadingImages,
) -> Result<Vec<(usize, Estimate)>, JobError> {
    let mut samples: Vec<(Pose, Readings)> = line.iter().map(|&i| batch.sample(i)).collect();
    let times: Vec<f64> = line
        .iter()
        .enumerate()
        .map(|(k, &i)| batch.line_and_time(i).1.unwrap_or(k as f64))
        .collect();
    if let Some(lag) = setup.lag {
        let poses: Vec<Pose> = samples.iter().map(|s| s.0).collect();
        let moved = lagged(&poses, &times, &vec![0; poses.len()], lag).map_err(|e| match e {
            LagError::NotIncreasing { index } => JobError::field(
                batch.title(),
                batch.pointer(line[index], "time_s"),
                "must increase along its line (a lag moves each sample by its line's speed)",
            ),
            LagError::NotFinite { .. } => {
                JobError::field(batch.title(), "/lag/lag_s", "must be a finite number")
            }
        })?;
        for (s, p) in samples.iter_mut().zip(moved) {
            s.0 = p;
        }
    }
    let drift = setup.drift;
    let len = window_len(setup, &samples, &times, window);
    let solved = euler_window(
        &setup.gradiometer,
        &setup.correction,
        &samples,
        &times,
        len,
        drift,
    );
    let solved = match solved {
        Ok(s) => s,
        Err(e) => {
            let message = e.to_string();
            return Ok(line.iter().map(|&i| (i, no_window(&message))).collect());
        }
    };
    let noise: Option<Vec<SampleCovariance>> = setup.noise.and_then(|model| {
        if setup.full_noise() {
            samples
                .iter()
                .map(|(_, r)| setup.covariance_of(r))
                .collect()
        } else {
            let zero = crate::physics::noise::AttitudeJacobian::zeros();
            SampleCovariance::new(&model, &zero).map(|s| vec![s])
        }
    });
    if setup.method == Method::Window {
        let fit = WindowFitter::new(setup, &samples, &times, noise.as_deref());
        return Ok(line
            .iter()
            .enumerate()
            .map(|(k, &i)| {
                let e = match &solved[k] {
                    Ok(sol) => fit.estimate(k, sol, line[sol.first]),
                    Err(e) => window_failure(e),
                };
                (i, e.sanitized())
            })
            .collect());
    }
    Ok(line
        .iter()
        .enumerate()
        .map(|(k, &i)| {
            let e = match &solved[k] {
                Ok(sol) => {
                    let cov = noise.as_ref().and_then(|noise| {
                        window_covariance(
                            &Instrument {
                                gradiometer: &setup.gradiometer,
                                correction: &setup.correction,
                                images,
                            },
                            &samples,
                            &times,
                            k,
                            sol,
                            noise,
                        )
                    });
                    located(setup, &samples[k].0, sol, line[sol.first], cov.as_ref())
                }
                Err(e) => window_failure(e),
            };
            (i, e.sanitized())
        })
        .collect())
}

/// The window length of one line, samples: the request's, or three times the median range
/// of a first pass of [`FIRST_PASS`] samples (clamped to the line, and to at least
/// [`min_samples`]).
fn window_len(
    setup: &Setup,
    samples: &[(Pose, Readings)],
    times: &[f64],
    window: &Option<WindowSpec>,
) -> usize {
    let n = samples.len();
    let least = min_samples(setup.drift);
    let spacing = || {
        let mut d: Vec<f64> = samples
            .windows(2)
            .map(|w| (w[1].0.centre - w[0].0.centre).norm())
            .filter(|d| *d > 0.0)
            .collect();
        d.sort_by(f64::total_cmp);
        d.get(d.len() / 2).copied()
    };
    let from_length = |l: f64| match spacing() {
        Some(s) => (l / s).round() as usize + 1,
        None => n,
    };
    let k = match window {
        Some(WindowSpec {
            samples: Some(k), ..
        }) => *k as usize,
        Some(WindowSpec {
            length_m: Some(l), ..
        }) => from_length(*l),
        _ => {
            let first = euler_window(
                &setup.gradiometer,
                &setup.correction,
                samples,
                times,
                FIRST_PASS.min(n),
                setup.drift,
            );
            let mut ranges: Vec<f64> = first
                .iter()
                .flatten()
                .zip(samples)
                .filter_map(|(s, (p, _))| s.as_ref().ok().map(|s| (p.centre - s.position).norm()))
                .filter(|r| r.is_finite())
                .collect();
            ranges.sort_by(f64::total_cmp);
            match ranges.get(ranges.len() / 2) {
                Some(r) => from_length(RANGES * r),
                None => FIRST_PASS,
            }
        }
    };
    k.clamp(least.min(n), n.max(1))
}

/// The estimate of a sample's window solution `sol` at `pose` (its window's first sample is
/// `first` in the job), with the covariance `cov` when the noise is known.
fn located(
    setup: &Setup,
    pose: &Pose,
    sol: &WindowSolution,
    first: usize,
    cov: Option<&crate::physics::window::WindowCovariance>,
) -> Estimate {
    let euler = crate::physics::SourceEstimate {
        position: sol.position,
        moment: sol.moment,
        range: (pose.centre - sol.position).norm(),
        condition_number: sol.condition_number,
    };
    let mut e = Estimate::located(&euler, None);
    let std = |m: &crate::physics::Mat3| arr(&m.diagonal().map(f64::sqrt));
    let nt = |v: &Vec3| arr(&(v / T_PER_NT));
    e.window = Some(Box::new(WindowFit {
        samples: u32::try_from(sol.len).unwrap_or(u32::MAX),
        first: first as u64,
        background_nt: nt(&sol.background),
        background_std_nt: cov
            .map(|c| std(&c.background))
            .map(|s| s.map(|x| x / T_PER_NT)),
        drift_nt_per_s: sol.drift.as_ref().map(nt),
        drift_std_nt_per_s: cov
            .and_then(|c| c.drift.as_ref().map(std))
            .map(|s| s.map(|x| x / T_PER_NT)),
    }));
    if let Some(c) = cov {
        e.position_std_m = Some(std(&c.position));
        e.moment_std_am2 = Some(std(&c.moment));
        e.position_covariance_m2 = Some(rows(&c.position));
        e.diagnostics.sigma_nt = setup.sigma.and_then(|s| finite(s / T_PER_NT));
        e.judge(setup.max_relative_error);
    }
    e
}

/// The `window` method's fit of one line's windows: the line's samples split into poses and
/// readings, with each sample's L⁻¹ (Σ = LLᵀ) made once for every window it is in.
struct WindowFitter<'a> {
    setup: &'a Setup,
    poses: Vec<Pose>,
    readings: Vec<Readings>,
    times: &'a [f64],
    weights: Result<Option<Vec<Mat12>>, String>,
}

impl<'a> WindowFitter<'a> {
    fn new(
        setup: &'a Setup,
        samples: &[(Pose, Readings)],
        times: &'a [f64],
        noise: Option<&[SampleCovariance]>,
    ) -> Self {
        let weights = match noise {
            Some(n) if setup.full_noise() => inverse_factors(n)
                .map(Some)
                .ok_or_else(|| "a sample's noise covariance is not positive definite".to_string()),
            _ => Ok(None),
        };
        Self {
            setup,
            poses: samples.iter().map(|s| s.0).collect(),
            readings: samples.iter().map(|s| s.1).collect(),
            times,
            weights,
        }
    }

    /// The estimate of the line's sample `k` from its window's linear solution `sol` (whose
    /// first sample is `first` in the job): the fit of its window's readings started there.
    fn estimate(&self, k: usize, sol: &WindowSolution, first: usize) -> Estimate {
        let setup = self.setup;
        let span = sol.first..sol.first + sol.len;
        let factors = match &self.weights {
            Ok(f) => f.as_ref().map(|f| &f[span.clone()]),
            Err(why) => return no_window(why),
        };
        let weights = match (factors, setup.noise) {
            (Some(factors), Some(n)) => Weights::Whitened {
                factors,
                sigma: n.sigma,
            },
            _ => Weights::Sigma(setup.sigma),
        };
        let dt: Vec<f64> = self.times[span.clone()]
            .iter()
            .map(|t| t - self.times[k])
            .collect();
        let pose = &self.poses[k];
        let clock = &self.times[span.clone()];
        let fit = fit_sources_navigated(
            &setup.gradiometer,
            &self.poses[span.clone()],
            &self.readings[span],
            &dt,
            &[Dipole::new(sol.position, sol.moment)],
            sol.background,
            sol.drift,
            weights,
            setup.navigation.as_ref().map(|n| (n, Some(clock))),
        )
        .map(|(fit, _, _)| fit);
        let fit = match fit {
            Ok(f) if f.source.position.iter().all(|x| x.is_finite()) => f,
            Ok(_) => return no_window("the window fit diverged"),
            Err(e) => return no_window(&e.to_string()),
        };
        let mut e = Estimate::located(
            &SourceEstimate {
                position: fit.source.position,
                moment: fit.source.moment,
                range: (pose.centre - fit.source.position).norm(),
                condition_number: sol.condition_number,
            },
            finite(fit.residual_rms / T_PER_NT),
        );
        e.set_source(
            SourceFit::fitted(
                &fit.source,
                &fit.position_std,
                &fit.moment_std,
                fit.position_covariance.as_ref(),
            )
            .finite_covariance(),
            &pose.centre,
        );
        let d = &mut e.diagnostics;
        d.sigma_nt = fit.sigma.and_then(|s| finite(s / T_PER_NT));
        d.sigma_dof = fit.sigma_dof.map(|d| u32::try_from(d).unwrap_or(u32::MAX));
        d.iterations = Some(u32::try_from(fit.iterations).unwrap_or(u32::MAX));
        d.converged = Some(fit.converged);
        d.set_chi2(fit.chi2, fit.dof);
        let nt = |v: &Vec3| arr(&(v / T_PER_NT));
        let std_nt = |s: &Option<[Option<f64>; 3]>| {
            s.as_ref()
                .and_then(std3)
                .map(|s| [s[0] / T_PER_NT, s[1] / T_PER_NT, s[2] / T_PER_NT])
        };
        e.window = Some(Box::new(WindowFit {
            samples: u32::try_from(sol.len).unwrap_or(u32::MAX),
            first: first as u64,
            background_nt: nt(&fit.background),
            background_std_nt: std_nt(&fit.background_std),
            drift_nt_per_s: fit.drift.as_ref().map(nt),
            drift_std_nt_per_s: std_nt(&fit.drift_std),
        }));
        if fit.converged {
            setup.judge(&mut e);
        } else {
            e.status = Status::Failed;
            e.diagnostics.message = Some("the window fit did not converge".into());
        }
        e
    }
}

/// The estimate of a sample whose window has no solution.
fn window_failure(e: &WindowError) -> Estimate {
    let condition = match e {
        WindowError::Singular { condition_number } => Some(*condition_number),
        WindowError::TooFew | WindowError::NonFinite => None,
    };
    unlocated(condition, e.to_string())
}

/// The estimate of a sample that has no window, and why.
fn no_window(message: &str) -> Estimate {
    unlocated(None, message.to_string())
}
