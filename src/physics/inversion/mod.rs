//! Nonlinear localisation: fit a dipole's position and moment to the raw readings at the
//! sensors' real positions (offsets included), started from Euler — per sample, or jointly to
//! every sample of a survey, optionally with a uniform background field B0 as three more
//! parameters. The same residual model, with Δh as a seventh parameter, is the blind
//! calibration of [`crate::physics::calibration`].
//!
//! Model: reading_k = C_k Rᵀ (B_dipole(c + R(s_k + δ_k)) + B0) + b_k (T, sensor frame; C_k
//! and b_k the known sensor response, I and 0 for ideal sensors). Parameters are
//! world frame: position m, moment A·m², B0 T. Standard errors come from the Jacobian at the
//! solution, σ estimated from the residuals unless given.
//!
//! - `model`: the residual model and its normal equations.
//! - `solve`: the solvers, into a [`NonlinearFit`].
//! - `fits`: the entry points with their starting guesses.
//! - `navigation`: the platform's position and heading errors, marginalised.

use nalgebra::DMatrix;

use super::dipole::Dipole;
use super::noise::{Mat12, SampleCovariance};
use super::{Mat3, NT_PER_T, Vec3};

mod fits;
mod model;
mod navigation;
mod solve;
#[cfg(test)]
mod tests;

pub use fits::*;
pub(crate) use model::*;
pub use navigation::Navigation;
use solve::*;

/// How the joint fit treats the uniform background field (T, world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BackgroundMode {
    /// Known: subtracted from every reading.
    Known(Vec3),
    /// Unknown: fitted as three more parameters, starting from the given value.
    Estimate { initial: Vec3 },
}

/// A fitted source with its uncertainties.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonlinearFit {
    /// Position (m) and moment (A·m²), world.
    pub source: Dipole,
    pub position_std: [Option<f64>; 3],
    pub moment_std: [Option<f64>; 3],
    /// Covariance of the position, m², world (when every parameter is determined).
    pub position_covariance: Option<Mat3>,
    /// The reading σ behind the standard errors, T: the one given, or the residuals' own.
    pub sigma: Option<f64>,
    /// Degrees of freedom of σ when it was estimated from the residuals (the standard errors
    /// are then widened by √(ν/(ν − 2)), so that error/std has an RMS of 1 over draws).
    pub sigma_dof: Option<usize>,
    /// The background used (known) or fitted (T, world).
    pub background: Vec3,
    /// Standard errors of the fitted background (T); `None` when it was known.
    pub background_std: Option<[Option<f64>; 3]>,
    /// The fitted drift of the background, T per unit of time, world (a window fit with a
    /// linear drift).
    pub drift: Option<Vec3>,
    /// Its standard errors.
    pub drift_std: Option<[Option<f64>; 3]>,
    /// RMS of the reading residuals, T.
    pub residual_rms: f64,
    pub iterations: usize,
    pub converged: bool,
    /// χ² of the residuals under the known noise (Σ rᵀΣ⁻¹r, or RSS/σ² for white noise of a
    /// given σ); `None` when σ was estimated from the residuals.
    pub chi2: Option<f64>,
    /// Degrees of freedom of χ²: readings less parameters.
    pub dof: usize,
}

/// How the readings of a fit are weighted.
#[derive(Debug, Clone, Copy)]
pub enum Weights<'a> {
    /// Independent noise σ (T) on every reading, or (`None`) σ estimated from the residuals.
    Sigma(Option<f64>),
    /// Each sample's whole noise model Σ (one for every sample, or one for all): generalised
    /// least squares, r → L⁻¹ r with Σ = L Lᵀ.
    Noise(&'a [SampleCovariance]),
    /// The same, with each Σ's L⁻¹ (1/nT) already made by [`inverse_factors`] (a window fit
    /// shares its samples' with its neighbours'); `sigma` (T) is the model's white σ.
    Whitened { factors: &'a [Mat12], sigma: f64 },
}

impl From<Option<f64>> for Weights<'_> {
    fn from(sigma: Option<f64>) -> Self {
        Weights::Sigma(sigma)
    }
}

/// L⁻¹ (1/nT) of each sample's Σ = L Lᵀ (nT²): what whitens its twelve residuals (nT).
/// `None` when a Σ is not positive definite.
pub fn inverse_factors(noise: &[SampleCovariance]) -> Option<Vec<Mat12>> {
    noise.iter().map(inverse_factor).collect()
}

/// L⁻¹ (1/nT) of one sample's Σ = L Lᵀ (nT²); `None` when Σ is not positive definite.
pub fn inverse_factor(noise: &SampleCovariance) -> Option<Mat12> {
    let dense = noise.dense() * (NT_PER_T * NT_PER_T);
    let l = nalgebra::Cholesky::new(dense)?.l();
    l.solve_lower_triangular(&Mat12::identity())
}

/// [`inverse_factors`] as the blocks of a [`Whitened`](super::fit::Whitened) problem.
pub(crate) fn whitening_blocks(noise: &[SampleCovariance]) -> Option<Vec<DMatrix<f64>>> {
    Some(
        inverse_factors(noise)?
            .iter()
            .map(|w| DMatrix::from_column_slice(12, 12, w.as_slice()))
            .collect(),
    )
}
