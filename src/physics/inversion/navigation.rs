//! The platform's navigation errors as nuisance parameters of a fit of many samples
//! (docs/PHYSICS.md, "Detecting targets"): the reported centre's error e(t), a first-order
//! Gauss–Markov process (E[e(t) e(t')ᵀ] = diag(σ_E², σ_N², σ_U²) exp(−|t − t'|/τ); without τ one
//! offset for the whole survey), and a heading bias β constant over the survey (the true
//! attitude Rz(β) R̂).
//!
//! Units and frames: e in m, world (east, north, up); β in rad about the world's vertical;
//! times in s. To first order sensor j of sample k reads
//!   δreading_kj = −C_j R̂_kᵀ G(p_kj) e(t_k)                      (the true sensor is at p − e)
//!               + β C_j R̂_kᵀ (G(p_kj) [ẑ]× (p_kj − c_k) − [ẑ]× B(p_kj)),
//! G and B the model's tensor and field (the background with them) at the sensor's reported
//! position p_kj: the readings' errors are K n, n = (e at every sample time, β), with the
//! prior n ~ N(0, C_n).
//!
//! After the fit of the other parameters θ has converged (the navigation left out), one
//! Gauss–Newton step of the augmented problem — min ‖r + J δθ + K n‖² + nᵀ C_n⁻¹ n over the
//! whitened residuals r — gives what generalised least squares under Σ + K C_n Kᵀ gives, to
//! first order in the navigation error: θ moved by δθ, its covariance the θ block of the
//! augmented normal equations' inverse (the navigation's marginal), and χ² that minimum on ν
//! unchanged (each state brings as many parameters as pseudo-observations).
//!
//! The process is carried exactly, at every distinct sample time: a Gauss–Markov process is
//! Markov, so its precision at sorted times is tridiagonal on each axis,
//!   σ² Q = e₁² + Σ_i (e_{i+1} − ρ_i e_i)² / (1 − ρ_i²),  ρ_i = exp(−(t_{i+1} − t_i)/τ),
//! and each sample's readings see only its own state: the states' block of the augmented
//! normal equations is banded (half-bandwidth the axes kept), solved by a banded Cholesky in
//! O(states), and the θ block is its Schur complement. The heading bias, and the offset of a
//! process without τ, are few and shared by every sample: they join θ, with their prior.

use nalgebra::{DMatrix, DVector};

use super::model::SourceProblem;
use crate::physics::fit::Residuals;
use crate::physics::gradiometer::Pose;
use crate::physics::{Mat3, NT_PER_T, Vec3};

/// The navigation's errors, as the noise model gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Navigation {
    /// σ of the reported centre's error, m, world (east, north, up); 0 on an axis: none.
    pub position_sigma: Vec3,
    /// The process's correlation time τ, s; `None`: one offset for the whole survey.
    pub correlation: Option<f64>,
    /// σ of the heading bias, rad (0: none).
    pub heading_sigma: f64,
}

impl Navigation {
    /// Whether it holds any error at all.
    pub fn is_some(&self) -> bool {
        self.position_sigma.iter().any(|&s| s > 0.0) || self.heading_sigma > 0.0
    }
}

/// A symmetric positive definite band matrix, n × n with half-bandwidth w, stored by rows
/// from the diagonal: `a[i (w + 1) + d]` = M[i][i + d], d = 0..=w.
#[derive(Debug, Clone)]
pub(crate) struct Band {
    n: usize,
    w: usize,
    a: Vec<f64>,
}

impl Band {
    pub(crate) fn zeros(n: usize, w: usize) -> Self {
        Band {
            n,
            w,
            a: vec![0.0; n * (w + 1)],
        }
    }

    /// M[i][j] += v for j ≥ i within the band (the lower triangle is its mirror).
    pub(crate) fn add(&mut self, i: usize, j: usize, v: f64) {
        let (i, j) = if j >= i { (i, j) } else { (j, i) };
        debug_assert!(j - i <= self.w);
        self.a[i * (self.w + 1) + (j - i)] += v;
    }

    fn at(&self, i: usize, d: usize) -> f64 {
        self.a[i * (self.w + 1) + d]
    }

    /// In place, M = Uᵀ U with U upper triangular in the same band; false when M is not
    /// positive definite.
    pub(crate) fn cholesky(&mut self) -> bool {
        let w = self.w;
        for i in 0..self.n {
            for d in 0..=w {
                let j = i + d;
                if j >= self.n {
                    break;
                }
                let mut s = self.at(i, d);
                for k in j.saturating_sub(w)..i {
                    s -= self.at(k, i - k) * self.at(k, j - k);
                }
                if d == 0 {
                    if !(s > 0.0 && s.is_finite()) {
                        return false;
                    }
                    self.a[i * (w + 1)] = s.sqrt();
                } else {
                    self.a[i * (w + 1) + d] = s / self.at(i, 0);
                }
            }
        }
        true
    }

    /// x = M⁻¹ b in place, after [`Band::cholesky`].
    pub(crate) fn solve(&self, b: &mut [f64]) {
        let w = self.w;
        for i in 0..self.n {
            let from = i.saturating_sub(w);
            let s = b[from..i]
                .iter()
                .enumerate()
                .fold(b[i], |s, (j, x)| s - self.at(from + j, i - from - j) * x);
            b[i] = s / self.at(i, 0);
        }
        for i in (0..self.n).rev() {
            let mut s = b[i];
            for d in 1..=w {
                if i + d < self.n {
                    s -= self.at(i, d) * b[i + d];
                }
            }
            b[i] = s / self.at(i, 0);
        }
    }
}

/// The precision of a Gauss–Markov process of variance `s2` and correlation time `tau` at
/// sorted `times` (distinct): tridiagonal, its diagonal and its first off-diagonal,
///   σ² Q = e₁² + Σ_i (e_{i+1} − ρ_i e_i)² / (1 − ρ_i²),  ρ_i = exp(−(t_{i+1} − t_i)/τ).
pub(crate) fn markov_precision(times: &[f64], tau: f64, s2: f64) -> (Vec<f64>, Vec<f64>) {
    let m = times.len();
    let mut diag = vec![0.0; m];
    let mut off = vec![0.0; m.saturating_sub(1)];
    if m > 0 {
        diag[0] = 1.0 / s2;
    }
    for u in 0..m.saturating_sub(1) {
        let rho = (-(times[u + 1] - times[u]) / tau).exp();
        let q = 1.0 / (s2 * (1.0 - rho * rho));
        diag[u] += rho * rho * q;
        diag[u + 1] += q;
        off[u] = -rho * q;
    }
    (diag, off)
}

/// What the navigation's marginal makes of a converged fit.
#[derive(Debug, Clone)]
pub(crate) struct Marginal {
    /// The step of the fit's parameters.
    pub dx: DVector<f64>,
    /// Their covariance, the navigation marginalised (the parameters' own units).
    pub covariance: DMatrix<f64>,
    /// χ² of the augmented problem at its solution.
    pub chi2: f64,
    /// Each sample's share of it: its twelve whitened residuals' square, and the prior's term
    /// shared by the samples evenly.
    pub squares: Vec<f64>,
}

/// The navigation's marginal of `problem` (its residuals whitened, or scaled by `scale` to
/// unit variance: 1/σ in the residuals' units) at its converged `x`, the samples at `poses`
/// and `times` (s, the survey's clock; needed with a correlation time). `None` when the
/// augmented normal equations are not positive definite.
pub(crate) fn marginalize(
    problem: &SourceProblem<'_>,
    x: &DVector<f64>,
    poses: &[Pose],
    times: Option<&[f64]>,
    nav: &Navigation,
    scale: f64,
) -> Option<Marginal> {
    let n = poses.len();
    let axes: Vec<usize> = (0..3).filter(|&a| nav.position_sigma[a] > 0.0).collect();
    let na = axes.len();
    let tau = times.and(nav.correlation);
    // The process's states: one per distinct sample time (sorted), or none when it is one
    // offset (then three shared parameters).
    let (state_of, state_times): (Vec<usize>, Vec<f64>) = match (tau, times) {
        (Some(_), Some(t)) if na > 0 => {
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by(|&a, &b| t[a].total_cmp(&t[b]));
            let mut state = vec![0; n];
            let mut at: Vec<f64> = Vec::new();
            for &k in &order {
                if at.last() != Some(&t[k]) {
                    at.push(t[k]);
                }
                state[k] = at.len() - 1;
            }
            (state, at)
        }
        _ => (Vec::new(), Vec::new()),
    };
    let local = !state_times.is_empty();
    let offset = if local { 0 } else { na };
    let heading = nav.heading_sigma > 0.0;
    let p = problem.n_params();
    let pg = p + offset + usize::from(heading);
    let l = state_times.len() * na;
    let rows = problem.n_residuals();
    let mut r = DVector::zeros(rows);
    problem.residuals(x, &mut r);
    r *= scale;
    // J with the shared nuisances' columns (the offset's axes, then β) beside θ's.
    let mut jg = DMatrix::zeros(rows, pg);
    {
        let mut j = DMatrix::zeros(rows, p);
        problem.jacobian(x, &mut j);
        jg.view_mut((0, 0), (rows, p)).copy_from(&(j * scale));
    }
    let dipoles: Vec<_> = (0..problem.sources)
        .map(|s| SourceProblem::dipole(x, s))
        .collect();
    let (_, _, bg) = problem.unpack(x);
    let drift = problem.unpack_drift(x);
    let up = Vec3::z();
    // Each sample's columns of its own state (12 × na), whitened as the residuals are.
    let mut own: Vec<DMatrix<f64>> = Vec::with_capacity(if local { n } else { 0 });
    for (i, st) in problem.stations.iter().enumerate() {
        let background = problem.background_at(i, &bg, &drift);
        let mut block = DMatrix::<f64>::zeros(12, na + usize::from(heading));
        for s in 0..4 {
            let at = st.sensors[s];
            let (mut field, mut grad) = (background, Mat3::zeros());
            for d in &dipoles {
                let (b, g) = d.field_and_gradient(&at);
                field += b;
                grad += g;
            }
            let rt = &st.rt[s];
            // The residual (reading − model) moves as the reading does.
            let shift = rt * grad * -NT_PER_T;
            for (c, &a) in axes.iter().enumerate() {
                for row in 0..3 {
                    block[(3 * s + row, c)] = shift[(row, a)];
                }
            }
            if heading {
                let turn =
                    rt * (grad * up.cross(&(at - poses[i].centre)) - up.cross(&field)) * NT_PER_T;
                for row in 0..3 {
                    block[(3 * s + row, na)] = turn[row];
                }
            }
        }
        let white = match problem.whitener(i) {
            Some(w) => DMatrix::from_iterator(12, 12, w.iter().copied()) * block,
            None => block,
        } * scale;
        if !local && na > 0 {
            jg.view_mut((12 * i, p), (12, na))
                .copy_from(&white.columns(0, na));
        }
        if heading {
            jg.view_mut((12 * i, pg - 1), (12, 1))
                .copy_from(&white.columns(na, 1));
        }
        if local {
            own.push(white.columns(0, na).into_owned());
        }
    }
    // The shared block: JᵀJ with the shared nuisances' prior.
    let jt = jg.transpose();
    let mut a = &jt * &jg;
    let mut g = &jt * &r;
    for (c, &ax) in axes.iter().enumerate().take(offset) {
        a[(p + c, p + c)] += 1.0 / nav.position_sigma[ax].powi(2);
    }
    if heading {
        a[(pg - 1, pg - 1)] += 1.0 / nav.heading_sigma.powi(2);
    }
    let step;
    let mut states = vec![0.0; l];
    let mut prior_term = 0.0;
    let covariance;
    if local {
        // D = KᵀK + Q (banded), B = J_gᵀ K, the states' gradient Kᵀ r.
        let mut d = Band::zeros(l, na);
        let mut b = DMatrix::zeros(pg, l);
        let mut gl = vec![0.0; l];
        for (i, k) in own.iter().enumerate() {
            let c0 = state_of[i] * na;
            let kk = k.transpose() * k;
            for u in 0..na {
                for v in u..na {
                    d.add(c0 + u, c0 + v, kk[(u, v)]);
                }
            }
            let rows_i = jg.rows(12 * i, 12);
            let cross = rows_i.transpose() * k;
            for u in 0..na {
                for row in 0..pg {
                    b[(row, c0 + u)] += cross[(row, u)];
                }
            }
            let kr = k.transpose() * r.rows(12 * i, 12);
            for u in 0..na {
                gl[c0 + u] += kr[u];
            }
        }
        let tau = tau.unwrap_or(f64::INFINITY);
        let precision: Vec<(Vec<f64>, Vec<f64>)> = axes
            .iter()
            .map(|&ax| markov_precision(&state_times, tau, nav.position_sigma[ax].powi(2)))
            .collect();
        for (c, (diag, off)) in precision.iter().enumerate() {
            for (u, v) in diag.iter().enumerate() {
                d.add(u * na + c, u * na + c, *v);
            }
            for (u, v) in off.iter().enumerate() {
                d.add(u * na + c, (u + 1) * na + c, *v);
            }
        }
        if !d.cholesky() {
            return None;
        }
        // S = A − B D⁻¹ Bᵀ, h = g − B D⁻¹ gl.
        let mut dinv_bt = DMatrix::zeros(l, pg);
        for row in 0..pg {
            let mut col: Vec<f64> = b.row(row).iter().copied().collect();
            d.solve(&mut col);
            dinv_bt.column_mut(row).copy_from_slice(&col);
        }
        let mut dinv_gl = gl.clone();
        d.solve(&mut dinv_gl);
        a -= &b * &dinv_bt;
        g -= &b * DVector::from_vec(dinv_gl);
        let chol = a.clone().cholesky()?;
        step = -chol.solve(&g);
        covariance = chol.inverse();
        // n = −D⁻¹(gl + Bᵀ δΘ).
        let bt_step = b.transpose() * &step;
        for (s, (g, bs)) in states.iter_mut().zip(gl.iter().zip(bt_step.iter())) {
            *s = -(g + bs);
        }
        d.solve(&mut states);
        // The process's prior term nᵀ Q n, axis by axis along the clock.
        for (c, (diag, off)) in precision.iter().enumerate() {
            let e = |u: usize| states[u * na + c];
            for (u, v) in diag.iter().enumerate() {
                prior_term += v * e(u) * e(u);
            }
            for (u, v) in off.iter().enumerate() {
                prior_term += 2.0 * v * e(u) * e(u + 1);
            }
        }
    } else {
        let chol = a.cholesky()?;
        step = -chol.solve(&g);
        covariance = chol.inverse();
    }
    for (c, &ax) in axes.iter().enumerate().take(offset) {
        prior_term += step[p + c].powi(2) / nav.position_sigma[ax].powi(2);
    }
    if heading {
        prior_term += step[pg - 1].powi(2) / nav.heading_sigma.powi(2);
    }
    let mut after = &r + &jg * &step;
    if local {
        for (i, k) in own.iter().enumerate() {
            let c0 = state_of[i] * na;
            let e = DVector::from_fn(na, |u, _| states[c0 + u]);
            let moved = k * e;
            let mut rows_i = after.rows_mut(12 * i, 12);
            rows_i += moved;
        }
    }
    let squares: Vec<f64> = (0..n)
        .map(|i| after.rows(12 * i, 12).norm_squared() + prior_term / n as f64)
        .collect();
    let chi2 = after.norm_squared() + prior_term;
    chi2.is_finite().then(|| Marginal {
        dx: step.rows(0, p).into_owned(),
        covariance: covariance.view((0, 0), (p, p)).into_owned(),
        chi2,
        squares,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// A random symmetric positive definite band matrix solved by [`Band`] agrees with
    /// nalgebra's dense Cholesky to 1e-10, at several bandwidths.
    #[test]
    fn a_band_solve_is_the_dense_solve() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (n, w) in [(1, 0), (7, 1), (40, 3), (90, 5)] {
            let mut dense = DMatrix::<f64>::zeros(n, n);
            let mut band = Band::zeros(n, w);
            for i in 0..n {
                for j in i..(i + w + 1).min(n) {
                    let v: f64 = if i == j {
                        2.0 * (w as f64 + 1.0) + rng.random::<f64>()
                    } else {
                        rng.random::<f64>() - 0.5
                    };
                    dense[(i, j)] = v;
                    dense[(j, i)] = v;
                    band.add(i, j, v);
                }
            }
            let b: Vec<f64> = (0..n).map(|_| rng.random::<f64>() - 0.5).collect();
            let want = dense
                .cholesky()
                .unwrap()
                .solve(&DVector::from_vec(b.clone()));
            assert!(band.cholesky());
            let mut got = b;
            band.solve(&mut got);
            for (g, w) in got.iter().zip(want.iter()) {
                assert!((g - w).abs() < 1e-10, "n {n} w {}: {g} vs {w}", band.w);
            }
        }
    }

    /// The Gauss–Markov precision at sorted times times the process's covariance built
    /// directly, σ² exp(−|t − t'|/τ), is the identity to 1e-9 on uneven times.
    #[test]
    fn the_markov_precision_inverts_the_covariance() {
        let times = [0.0, 0.5, 1.7, 2.0, 9.0, 9.1, 30.0];
        let (tau, s2) = (3.0, 0.25);
        let m = times.len();
        let cov = DMatrix::from_fn(m, m, |i, j| {
            let dt: f64 = times[i] - times[j];
            s2 * (-dt.abs() / tau).exp()
        });
        let (diag, off) = markov_precision(&times, tau, s2);
        let q = DMatrix::from_fn(m, m, |i, j| match i.abs_diff(j) {
            0 => diag[i],
            1 => off[i.min(j)],
            _ => 0.0,
        });
        let id = &q * &cov;
        for i in 0..m {
            for j in 0..m {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((id[(i, j)] - want).abs() < 1e-9, "{i},{j}: {}", id[(i, j)]);
            }
        }
    }
}
