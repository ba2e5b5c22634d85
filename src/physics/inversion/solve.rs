//! The solvers over [`SourceProblem`]: weighted by a reading σ, by each sample's noise model
//! (whitened residuals) or by factors made before, into a [`NonlinearFit`] with its χ² and
//! standard errors.

use nalgebra::DVector;

use super::*;
use crate::physics::dipole::Dipole;
use crate::physics::fit::{FitOutcome, Residuals};
use crate::physics::gradiometer::{Pose, Readings};
use crate::physics::noise::Mat12;
use crate::physics::{NT_PER_T, PhysicsError, Vec3, check_finite};

/// Solve `problem` from `x0` weighted by `weights`, into the fit's answer.
pub(super) fn solve_weighted(
    problem: SourceProblem<'_>,
    x0: DVector<f64>,
    weights: Weights<'_>,
) -> Result<NonlinearFit, PhysicsError> {
    solve_weighted_outcome(problem, x0, weights).map(|(fit, _)| fit)
}

/// [`solve_weighted_problem`] without the problem.
pub(super) fn solve_weighted_outcome(
    problem: SourceProblem<'_>,
    x0: DVector<f64>,
    weights: Weights<'_>,
) -> Result<(NonlinearFit, FitOutcome), PhysicsError> {
    solve_weighted_problem(problem, x0, weights).map(|(fit, out, _)| (fit, out))
}

/// [`solve_weighted`], with the minimiser's outcome (every parameter, its standard error and
/// the covariance) and the problem as it was solved (whitened, when it was).
pub(super) fn solve_weighted_problem<'a>(
    problem: SourceProblem<'a>,
    x0: DVector<f64>,
    weights: Weights<'a>,
) -> Result<(NonlinearFit, FitOutcome, SourceProblem<'a>), PhysicsError> {
    let m = problem.n_residuals();
    let dof = m.saturating_sub(problem.n_params());
    match weights {
        Weights::Sigma(sigma) => {
            check_sigma(sigma)?;
            let out = problem.minimize(x0, sigma.map(|s| s * NT_PER_T));
            let (d, _, bg) = problem.unpack(&out.x);
            let mut fit = to_fit(&problem, &out, d, bg);
            fit.chi2 = sigma.map(|s| {
                let z = out.residual_rms / (s * NT_PER_T);
                z * z * m as f64
            });
            fit.dof = dof;
            Ok((fit, out, problem))
        }
        Weights::Noise(noise) => {
            if noise.is_empty() || (noise.len() != 1 && noise.len() != problem.stations.len()) {
                return Err(PhysicsError::NoSamples);
            }
            let factors = inverse_factors(noise).ok_or(PhysicsError::InvalidSigma(f64::NAN))?;
            solve_whitened(
                problem,
                x0,
                std::borrow::Cow::Owned(factors),
                noise[0].sigma(),
            )
        }
        Weights::Whitened { factors, sigma } => {
            if factors.is_empty() || (factors.len() != 1 && factors.len() != problem.stations.len())
            {
                return Err(PhysicsError::NoSamples);
            }
            solve_whitened(problem, x0, std::borrow::Cow::Borrowed(factors), sigma)
        }
    }
}

/// Solve `problem` from `x0` with its residuals whitened by `factors` (L⁻¹ of each station's
/// Σ, 1/nT); `sigma` (T) is the noise model's white σ, reported.
pub(super) fn solve_whitened<'a>(
    mut problem: SourceProblem<'a>,
    x0: DVector<f64>,
    factors: std::borrow::Cow<'a, [Mat12]>,
    sigma: f64,
) -> Result<(NonlinearFit, FitOutcome, SourceProblem<'a>), PhysicsError> {
    let m = problem.n_residuals();
    let dof = m.saturating_sub(problem.n_params());
    problem.whitened_by(factors);
    // Whitened residuals have unit variance: σ = 1 in them.
    let out = problem.minimize(x0, Some(1.0));
    let (d, _, bg) = problem.unpack(&out.x);
    let mut fit = to_fit(&problem, &out, d, bg);
    let mut raw = DVector::zeros(m);
    problem.raw_residuals(&out.x, &mut raw);
    let rss = raw.norm_squared();
    fit.residual_rms = if rss.is_finite() {
        (rss / m as f64).sqrt() / NT_PER_T
    } else {
        f64::INFINITY
    };
    fit.sigma = Some(sigma);
    fit.chi2 = Some(out.residual_rms * out.residual_rms * m as f64);
    fit.dof = dof;
    Ok((fit, out, problem))
}

pub(super) fn to_fit(
    problem: &SourceProblem<'_>,
    out: &FitOutcome,
    d: Dipole,
    bg: Vec3,
) -> NonlinearFit {
    let background_std = problem.fit_background.then(|| {
        let i = problem.bg_index();
        [out.std[i], out.std[i + 1], out.std[i + 2]]
    });
    let fit_drift = problem.fit_drift();
    let drift_std = fit_drift.then(|| {
        let i = problem.bg_index() + 3;
        [out.std[i], out.std[i + 1], out.std[i + 2]]
    });
    NonlinearFit {
        source: d,
        position_std: [out.std[0], out.std[1], out.std[2]],
        moment_std: [out.std[3], out.std[4], out.std[5]],
        position_covariance: out
            .covariance
            .as_ref()
            .map(|c| c.fixed_view::<3, 3>(0, 0).into()),
        sigma: out.sigma.map(|s| s / NT_PER_T),
        sigma_dof: out.sigma_dof,
        background: bg,
        background_std,
        drift: fit_drift.then(|| problem.unpack_drift(&out.x)),
        drift_std,
        residual_rms: out.residual_rms / NT_PER_T,
        iterations: out.iterations,
        converged: out.converged,
        chi2: None,
        dof: 0,
    }
}

pub(super) fn check_inputs(
    poses: &[Pose],
    readings: &[Readings],
    background: &Vec3,
) -> Result<(), PhysicsError> {
    if poses.is_empty() || poses.len() != readings.len() {
        return Err(PhysicsError::NoSamples);
    }
    check_finite(background, "background")?;
    for (p, r) in poses.iter().zip(readings) {
        p.check()?;
        for b in r {
            check_finite(b, "reading")?;
        }
    }
    Ok(())
}

pub(super) fn check_sigma(sigma: Option<f64>) -> Result<(), PhysicsError> {
    match sigma {
        Some(s) if !s.is_finite() || s <= 0.0 => Err(PhysicsError::InvalidSigma(s)),
        _ => Ok(()),
    }
}
