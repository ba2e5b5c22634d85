//! The platform's navigation errors as nuisance parameters of a fit of many samples
//! (docs/PHYSICS.md, "Navigation, lag and heading"): the reported centre's error e(t), a
//! first-order Gauss–Markov process (E[e(t) e(t')ᵀ] = diag(σ_E², σ_N², σ_U²) exp(−|t − t'|/τ),
//! τ → ∞ one offset for the whole survey), represented at knots along the window's clock, and
//! a heading bias β constant over the survey (the true attitude Rz(β) R̂).
//!
//! Units and frames: e in m, world (east, north, up); β in rad about the world's vertical;
//! times in s. To first order sensor j of sample k reads
//!   δreading_kj = −C_j R̂_kᵀ G(p_kj) e(t_k)                      (the true sensor is at p − e)
//!               + β C_j R̂_kᵀ (G(p_kj) [ẑ]× (p_kj − c_k) − [ẑ]× B(p_kj)),
//! G and B the model's tensor and field (the background with them) at the sensor's reported
//! position p_kj. With e(t_k) = Σ_m w_m(t_k) e_m (linear between knots), the readings' errors
//! are K n, n = (the knots' e_m, β), with the prior n ~ N(0, C_n).
//!
//! After the fit of the other parameters θ has converged (the navigation left out), one
//! Gauss–Newton step of the augmented problem — min ‖r + J δθ + K n‖² + nᵀ C_n⁻¹ n over the
//! whitened residuals r — gives what generalised least squares under Σ + K C_n Kᵀ gives, to
//! first order in the navigation error: θ moved by δθ, its covariance the θ block of the
//! augmented normal equations' inverse (the navigation's marginal), and χ² that term's value
//! on ν unchanged (each knot adds three parameters and three pseudo-observations).

use nalgebra::{DMatrix, DVector};

use super::model::SourceProblem;
use crate::physics::fit::Residuals;
use crate::physics::gradiometer::Pose;
use crate::physics::{NT_PER_T, Vec3};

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

/// The most knots a window's process is represented at: past it the spacing grows.
pub const MAX_KNOTS: usize = 48;

/// A knot a quarter of τ from the next (at most): between knots the process differs from the
/// line through them by at most ≈ 12 % of its variance, at the middle.
const KNOTS_PER_TAU: f64 = 4.0;

/// Knots along a window's clock and each sample's two weights on them.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Knots {
    /// The knots' times, s, increasing.
    pub times: Vec<f64>,
    /// Sample k's error is w₀ e_{i₀} + w₁ e_{i₁}.
    pub weights: Vec<[(usize, f64); 2]>,
}

/// Knots for samples at `times` (s) of a process with correlation time `tau` (s; `None`: one
/// knot, the offset of the whole survey). The samples are cut into runs where the clock jumps
/// by more than a knot's spacing (the lines of a window); each run gets knots at its ends and
/// between them at most τ/4 apart (wider when a window would need more than [`MAX_KNOTS`]).
pub(crate) fn knots(times: &[f64], tau: Option<f64>) -> Knots {
    let Some(tau) = tau.filter(|t| t.is_finite() && *t > 0.0) else {
        return Knots {
            times: vec![0.0],
            weights: vec![[(0, 1.0), (0, 0.0)]; times.len()],
        };
    };
    let mut order: Vec<usize> = (0..times.len()).collect();
    order.sort_by(|&a, &b| times[a].total_cmp(&times[b]));
    let mut spacing = tau / KNOTS_PER_TAU;
    loop {
        let (knot_times, weights) = place(times, &order, spacing);
        if knot_times.len() <= MAX_KNOTS || spacing > 1e12 {
            return Knots {
                times: knot_times,
                weights,
            };
        }
        spacing *= 1.5;
    }
}

/// [`knots`] at a given spacing (s).
type Placed = (Vec<f64>, Vec<[(usize, f64); 2]>);
fn place(times: &[f64], order: &[usize], spacing: f64) -> Placed {
    let mut knot_times: Vec<f64> = Vec::new();
    let mut weights = vec![[(0, 1.0), (0, 0.0)]; times.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && times[order[end]] - times[order[end - 1]] <= spacing {
            end += 1;
        }
        let (a, b) = (times[order[start]], times[order[end - 1]]);
        let first = knot_times.len();
        let gaps = ((b - a) / spacing).ceil().max(0.0) as usize;
        let step = if gaps == 0 {
            0.0
        } else {
            (b - a) / gaps as f64
        };
        for g in 0..=gaps {
            knot_times.push(a + step * g as f64);
        }
        for &k in &order[start..end] {
            if gaps == 0 {
                weights[k] = [(first, 1.0), (first, 0.0)];
                continue;
            }
            let u = ((times[k] - a) / step).clamp(0.0, gaps as f64);
            let g = (u.floor() as usize).min(gaps - 1);
            let f = u - g as f64;
            weights[k] = [(first + g, 1.0 - f), (first + g + 1, f)];
        }
        start = end;
    }
    (knot_times, weights)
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
    let zero = vec![0.0; n];
    let knots = knots(times.unwrap_or(&zero), times.and(nav.correlation));
    let axes: Vec<usize> = (0..3).filter(|&a| nav.position_sigma[a] > 0.0).collect();
    let m_knots = knots.times.len();
    let heading = nav.heading_sigma > 0.0;
    let q = axes.len() * m_knots + usize::from(heading);
    let p = problem.n_params();
    let rows = problem.n_residuals();
    let mut r = DVector::zeros(rows);
    problem.residuals(x, &mut r);
    r *= scale;
    let mut j = DMatrix::zeros(rows, p);
    problem.jacobian(x, &mut j);
    j *= scale;
    // K, station by station: the readings' derivative by each knot's e (world axes kept) and
    // by β, in nT, whitened as the residuals are.
    let mut k_mat = DMatrix::zeros(rows, q);
    let dipoles: Vec<_> = (0..problem.sources)
        .map(|s| SourceProblem::dipole(x, s))
        .collect();
    let (_, _, bg) = problem.unpack(x);
    let drift = problem.unpack_drift(x);
    let up = Vec3::z();
    for (i, st) in problem.stations.iter().enumerate() {
        let background = problem.background_at(i, &bg, &drift);
        let mut block = DMatrix::<f64>::zeros(12, q);
        for s in 0..4 {
            let at = st.sensors[s];
            let (mut field, mut grad) = (background, crate::physics::Mat3::zeros());
            for d in &dipoles {
                let (b, g) = d.field_and_gradient(&at);
                field += b;
                grad += g;
            }
            let rt = &st.rt[s];
            // The residual (reading − model) moves as the reading does.
            let shift = rt * grad * -NT_PER_T;
            for (c, &a) in axes.iter().enumerate() {
                for (knot, w) in knots.weights[i] {
                    if w == 0.0 {
                        continue;
                    }
                    for row in 0..3 {
                        block[(3 * s + row, c * m_knots + knot)] += w * shift[(row, a)];
                    }
                }
            }
            if heading {
                let turn =
                    rt * (grad * up.cross(&(at - poses[i].centre)) - up.cross(&field)) * NT_PER_T;
                for row in 0..3 {
                    block[(3 * s + row, q - 1)] = turn[row];
                }
            }
        }
        let white = match problem.whitener(i) {
            Some(w) => {
                let w = DMatrix::from_iterator(12, 12, w.iter().copied());
                w * block
            }
            None => block,
        } * scale;
        k_mat.view_mut((12 * i, 0), (12, q)).copy_from(&white);
    }
    // The prior's information: per axis, the process's correlation between knots inverted,
    // over σ²; β's 1/σ_β².
    let mut prior = DMatrix::zeros(q, q);
    let corr = DMatrix::from_fn(m_knots, m_knots, |a, b| match nav.correlation {
        Some(tau) if times.is_some() => (-(knots.times[a] - knots.times[b]).abs() / tau).exp(),
        _ => 1.0,
    });
    let corr_inv = corr.cholesky()?.inverse();
    for (c, &a) in axes.iter().enumerate() {
        let s2 = nav.position_sigma[a] * nav.position_sigma[a];
        prior
            .view_mut((c * m_knots, c * m_knots), (m_knots, m_knots))
            .copy_from(&(&corr_inv / s2));
    }
    if heading {
        prior[(q - 1, q - 1)] = 1.0 / (nav.heading_sigma * nav.heading_sigma);
    }
    let jt = j.transpose();
    let kt = k_mat.transpose();
    let mut normal = DMatrix::zeros(p + q, p + q);
    normal.view_mut((0, 0), (p, p)).copy_from(&(&jt * &j));
    let cross = &jt * &k_mat;
    normal.view_mut((0, p), (p, q)).copy_from(&cross);
    normal
        .view_mut((p, 0), (q, p))
        .copy_from(&cross.transpose());
    normal
        .view_mut((p, p), (q, q))
        .copy_from(&(&kt * &k_mat + &prior));
    let mut g = DVector::zeros(p + q);
    g.rows_mut(0, p).copy_from(&(&jt * &r));
    g.rows_mut(p, q).copy_from(&(&kt * &r));
    let chol = normal.cholesky()?;
    let step = -chol.solve(&g);
    let inverse = chol.inverse();
    let dx = step.rows(0, p).into_owned();
    let nuisance = step.rows(p, q).into_owned();
    let after = &r + &j * &dx + &k_mat * &nuisance;
    let prior_term = (nuisance.transpose() * &prior * &nuisance)[(0, 0)];
    let squares: Vec<f64> = (0..n)
        .map(|i| after.rows(12 * i, 12).norm_squared() + prior_term / n as f64)
        .collect();
    let chi2 = after.norm_squared() + prior_term;
    chi2.is_finite().then(|| Marginal {
        dx,
        covariance: inverse.view((0, 0), (p, p)).into_owned(),
        chi2,
        squares,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One knot without a correlation time; with one, knots at each run's ends at most τ/4
    /// apart, every sample's weights summing to one and reproducing its time.
    #[test]
    fn knots_follow_the_clock_of_each_run() {
        let one = knots(&[0.0, 5.0, 100.0], None);
        assert_eq!(one.times.len(), 1);
        assert!(one.weights.iter().all(|w| w[0] == (0, 1.0)));
        // Two runs 0–10 s and 100–104 s, τ = 8 s: knots every ≤ 2 s.
        let times: Vec<f64> = (0..=10)
            .map(f64::from)
            .chain((100..=104).map(f64::from))
            .collect();
        let k = knots(&times, Some(8.0));
        assert_eq!(
            k.times,
            [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 100.0, 102.0, 104.0]
        );
        for (t, w) in times.iter().zip(&k.weights) {
            assert!((w[0].1 + w[1].1 - 1.0).abs() < 1e-12);
            let at = w[0].1 * k.times[w[0].0] + w[1].1 * k.times[w[1].0];
            assert!((at - t).abs() < 1e-9, "{t} from {w:?}");
        }
        // A long run is held to MAX_KNOTS.
        let long: Vec<f64> = (0..10_000).map(f64::from).collect();
        assert!(knots(&long, Some(1.0)).times.len() <= MAX_KNOTS);
    }
}
