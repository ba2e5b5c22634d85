//! The survey's lag estimated with its targets (PHYSICS.md, "Navigation, lag and heading"):
//! one τ (s) for the whole survey, readings stamped at t taken at t − τ
//! ([`crate::physics::lag::lagged`]).
//!
//! χ²(τ), the sum of the target groups' χ² with every sample's pose moved by τ, is about a
//! parabola a (τ − τ̂)² + c near its least; three refits of the list at τ_c − δ, τ_c, τ_c + δ
//! give a and τ̂, re-centred until τ̂ is within δ of the centre. σ_τ = 1/√a (Δχ² = 1). The list
//! is then searched again at τ̂, and each target's position covariance takes the lag's share,
//! J σ_τ² Jᵀ, J = ∂position/∂τ from its refits at τ̂ ± δ. On lines flown one way a lag only
//! moves the targets along the track: χ² does not see it, and the estimate is refused.

use std::sync::Arc;
use std::sync::atomic::AtomicUsize;

use crate::physics::euler::FirstOrderCorrection;
use crate::physics::lag::lagged;
use crate::physics::noise::NoiseModel;
use crate::physics::uncertainty::ReadingImages;
use crate::physics::{CrossGradiometer, Mat3, PhysicsError, Pose};

use super::*;

/// The profile's first step, s: a tenth of a metre at 2 m/s, inside χ²'s parabola for targets
/// a metre or more down. Each profile after takes five of the last one's σ_τ (Δχ² ≈ 25, far
/// above the fits' settling), down to a fiftieth of this, so that χ²'s departure from a
/// parabola (its cubic term) does not move the least.
pub const LAG_STEP_S: f64 = 0.05;

/// The most profiles.
const MAX_CENTRINGS: usize = 8;

/// The lag found and its standard error, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagEstimate {
    pub lag: f64,
    pub std: f64,
}

/// Why the lag could not be estimated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LagProblem {
    #[error(
        "the targets' chi-square does not change with the lag (curvature {curvature:.3e} per s²): a lag is observable only on lines flown both ways over a target"
    )]
    NotObservable { curvature: f64 },
    #[error(transparent)]
    Poses(#[from] crate::physics::lag::LagError),
    #[error(transparent)]
    Physics(#[from] PhysicsError),
}

/// [`find_targets`] with the survey's lag estimated (module docs), its search started at
/// `start` s; no estimate when the survey has no targets (the list, searched at `start`, is
/// empty). `survey.times` must hold every sample's time (the lag moves a sample by its line's
/// speed).
pub fn find_targets_lagged(
    gradiometer: &CrossGradiometer,
    correction: &FirstOrderCorrection,
    survey: &Survey<'_>,
    noise: &NoiseModel,
    detect: &Detect,
    start: f64,
    go_on: &dyn Fn() -> bool,
) -> Result<(Detection, Option<LagEstimate>), LagProblem> {
    let clock = survey
        .clock
        .or(survey.times)
        .ok_or(PhysicsError::NoSamples)?;
    let at = |tau: f64| lagged(survey.poses, clock, survey.lines, tau);
    let search = |poses: &[Pose]| {
        let moved = Survey { poses, ..*survey };
        find_targets(gradiometer, correction, &moved, noise, detect, go_on)
    };
    let refit = |poses: &[Pose], targets: &[Target]| {
        let moved = Survey { poses, ..*survey };
        refit_targets(gradiometer, correction, &moved, noise, detect, targets)
    };
    let mut centre = start;
    let mut found = search(&at(centre)?)?;
    let mut estimate = None;
    let mut step = LAG_STEP_S;
    for _ in 0..MAX_CENTRINGS {
        if !go_on() {
            return Err(PhysicsError::Stopped.into());
        }
        if found.targets.is_empty() {
            return Ok((found, None));
        }
        let chi2 = |tau: f64| -> Result<Vec<(usize, f64)>, LagProblem> {
            Ok(group_chi2(&refit(&at(tau)?, &found.targets)?))
        };
        let [minus, mid, plus] =
            common_sums([chi2(centre - step)?, chi2(centre)?, chi2(centre + step)?]);
        let curvature = (plus + minus - 2.0 * mid) / (2.0 * step * step);
        let slope = (plus - minus) / (2.0 * step);
        // Δχ² = 1 over a lag of a whole second or more: nothing to estimate. A finer profile
        // that the fits' own settling bends (a shallow χ², the lag mostly absorbed by the
        // navigation's error) leaves the wider one's estimate.
        if !(curvature.is_finite() && curvature > 1.0) {
            if estimate.is_some() {
                break;
            }
            return Err(LagProblem::NotObservable { curvature });
        }
        let best = centre - slope / (2.0 * curvature);
        let next = centre + (best - centre).clamp(-4.0 * step, 4.0 * step);
        let std = curvature.sqrt().recip();
        estimate = Some(LagEstimate { lag: next, std });
        let finer = (5.0 * std).clamp(LAG_STEP_S / 50.0, LAG_STEP_S);
        let settled = (next - centre).abs() <= 0.5 * step && finer >= 0.5 * step;
        step = finer.min(step);
        if settled {
            break;
        }
        if (next - centre).abs() > 0.5 * step {
            centre = next;
            found = search(&at(centre)?)?;
        }
    }
    let Some(estimate) = estimate else {
        return Err(LagProblem::NotObservable { curvature: 0.0 });
    };
    if estimate.lag != centre {
        found = search(&at(estimate.lag)?)?;
    }
    // Each target's position moved by the lag's error: J σ_τ² Jᵀ.
    let before = refit(&at(estimate.lag - step)?, &found.targets)?;
    let after = refit(&at(estimate.lag + step)?, &found.targets)?;
    let mut targets = found.targets;
    for (k, t) in targets.iter_mut().enumerate() {
        let (Some(b), Some(a)) = (&before[k], &after[k]) else {
            continue;
        };
        let j = (a.fit.source.position - b.fit.source.position) / (2.0 * step);
        let share: Mat3 = j * j.transpose() * (estimate.std * estimate.std);
        if let Some(c) = t.fit.position_covariance.as_mut() {
            *c += share;
        }
        for (axis, s) in t.fit.position_std.iter_mut().enumerate() {
            if let Some(s) = s.as_mut() {
                *s = (*s * *s + share[(axis, axis)]).sqrt();
            }
        }
    }
    Ok((Detection { targets, ..found }, Some(estimate)))
}

/// Every group's χ² once, by its key: the groups whose fit converged to a finite χ².
fn group_chi2(fits: &[Option<Target>]) -> Vec<(usize, f64)> {
    let mut out: Vec<(usize, f64)> = Vec::new();
    for t in fits.iter().flatten() {
        if out.iter().any(|(k, _)| *k == t.group.key) {
            continue;
        }
        if let Some(c) = t
            .group
            .chi2
            .filter(|c| t.group.converged && c.chi2.is_finite())
        {
            out.push((t.group.key, c.chi2));
        }
    }
    out
}

/// The three profiles' χ² summed over the groups all three have (a group whose fit failed or
/// stopped at one lag is left out of all three, so that the sums compare the same fits).
fn common_sums(profiles: [Vec<(usize, f64)>; 3]) -> [f64; 3] {
    let has = |p: &[(usize, f64)], key: usize| p.iter().any(|(k, _)| *k == key);
    let keys: Vec<usize> = profiles[0]
        .iter()
        .map(|(k, _)| *k)
        .filter(|&k| has(&profiles[1], k) && has(&profiles[2], k))
        .collect();
    profiles.map(|p| {
        p.iter()
            .filter(|(k, _)| keys.contains(k))
            .map(|(_, c)| c)
            .sum()
    })
}

/// The fits of `targets` (as candidates, started where they are) on `survey`, one pass, in
/// their order: `None` where a fit could not be made.
pub(super) fn refit_targets(
    gradiometer: &CrossGradiometer,
    correction: &FirstOrderCorrection,
    survey: &Survey<'_>,
    noise: &NoiseModel,
    detect: &Detect,
    targets: &[Target],
) -> Result<Vec<Option<Target>>, PhysicsError> {
    let images = ReadingImages::new(correction, gradiometer.response());
    let floor = amplitude_floor(&images, noise);
    let grid = Grid::new(survey.poses);
    let found: Vec<Candidate> = targets
        .iter()
        .enumerate()
        .map(|(id, t)| Candidate {
            source: t.fit.source,
            depth: t.depth_m,
            snr: t.snr,
            fit: Some(t.clone()),
            dirty: true,
            id,
            group: None,
        })
        .collect();
    let make = readings_whitening(gradiometer, survey, noise);
    let weights: Option<&SampleWhitening<'_>> = full_noise(noise).then_some(&make);
    let kept = Arc::new(AtomicUsize::new(0));
    let fitted = fit_groups(
        gradiometer,
        survey,
        &grid,
        &found,
        noise,
        floor,
        detect,
        weights,
        &kept,
    )?;
    Ok(fitted.into_iter().map(|f| f.map(|(t, _)| t)).collect())
}
