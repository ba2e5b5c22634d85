//! The least-squares engine shared by calibration and inversion: an adapter from a residual
//! model to the `levenberg-marquardt` crate (MINPACK's algorithm), and standard errors from the
//! Jacobian at the solution.
//!
//! Models give residuals in scaled units of their choosing (the callers use nT or nT/m, so that
//! the numbers are of order one); standard errors come out in the parameters' own units.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use std::cell::Cell;

/// A residual model r(x): `m` residuals of `n` parameters, with its Jacobian ∂r/∂x (m × n).
pub(crate) trait Residuals {
    fn n_params(&self) -> usize;
    fn n_residuals(&self) -> usize;
    /// Residuals at `x` into `out` (length m).
    fn residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>);
    /// Jacobian at `x` into `jac` (m × n, zeroed by the caller).
    fn jacobian(&self, x: &DVector<f64>, jac: &mut DMatrix<f64>);
    /// The normal equations at `x`: JᵀJ (n × n) into `a` and Jᵀr (n) into `g`, `r` the
    /// residuals at `x`; false when the Jacobian is not finite. By default from the m × n
    /// Jacobian ([`normal_equations_from_jacobian`]); a model with structure accumulates them
    /// block by block.
    fn normal_equations(
        &self,
        x: &DVector<f64>,
        r: &DVector<f64>,
        a: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
    ) -> bool {
        normal_equations_from_jacobian(self, x, r, a, g)
    }
    /// The most Jacobians [`least_squares_normal`] makes before it stops, not converged.
    fn max_iterations(&self) -> usize {
        200
    }
    /// [`least_squares_normal`] ends, converged, with one undamped Gauss–Newton step where that
    /// step would move the fit by less than this: its Newton decrement gᵀ(JᵀJ)⁻¹g/σ² with
    /// g = Jᵀr and σ the one given (in squared standard errors of the parameters: 1 is one),
    /// which the damping does not shrink. What the step leaves is of the second
    /// order in it; the normal equations it was made from give the standard errors (they
    /// change by the step over the problem's scale of curvature). None (the default): the
    /// relative tests alone.
    fn settle(&self) -> Option<f64> {
        None
    }
}

/// JᵀJ into `a` and Jᵀr into `g` from `model`'s m × n Jacobian at `x` (`r` its residuals
/// there); false when the Jacobian is not finite.
pub(crate) fn normal_equations_from_jacobian<R: Residuals + ?Sized>(
    model: &R,
    x: &DVector<f64>,
    r: &DVector<f64>,
    a: &mut DMatrix<f64>,
    g: &mut DVector<f64>,
) -> bool {
    let mut jac = DMatrix::zeros(model.n_residuals(), model.n_params());
    model.jacobian(x, &mut jac);
    if !all_finite(jac.iter()) {
        return false;
    }
    // Jᵀ made once, so that both products go through the matrix-multiply kernel.
    let jt = jac.transpose();
    *a = &jt * &jac;
    *g = &jt * r;
    true
}

/// `inner`'s residuals whitened block by block: rows b·i .. b·i + b by `factors[i]` (b × b,
/// W_i Σ_i W_iᵀ = I for Σ_i the covariance of that block in the residuals' units). Least
/// squares on it is generalised least squares, its residuals have unit variance (give σ = 1),
/// and the square of their norm is χ².
pub(crate) struct Whitened<'a, R: Residuals> {
    pub inner: &'a R,
    pub factors: &'a [DMatrix<f64>],
}

impl<R: Residuals> Residuals for Whitened<'_, R> {
    fn n_params(&self) -> usize {
        self.inner.n_params()
    }
    fn n_residuals(&self) -> usize {
        self.inner.n_residuals()
    }
    fn residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        self.inner.residuals(x, out);
        let mut row = 0;
        for w in self.factors {
            let b = w.nrows();
            let block = w * out.rows(row, b);
            out.rows_mut(row, b).copy_from(&block);
            row += b;
        }
    }
    fn jacobian(&self, x: &DVector<f64>, jac: &mut DMatrix<f64>) {
        self.inner.jacobian(x, jac);
        let mut row = 0;
        for w in self.factors {
            let b = w.nrows();
            let block = w * jac.rows(row, b);
            jac.rows_mut(row, b).copy_from(&block);
            row += b;
        }
    }
}

/// Minimise `model`'s residuals whitened by `factors` when given (generalised least squares,
/// σ = 1 in them), as they are otherwise (σ from the residuals). The outcome's `residual_rms`
/// is of the residuals as `model` gives them; the second value is χ² = ‖W r‖² (with
/// `factors`).
pub(crate) fn least_squares_weighted<R: Residuals>(
    model: &R,
    x0: DVector<f64>,
    factors: Option<&[DMatrix<f64>]>,
) -> (FitOutcome, Option<f64>) {
    let Some(factors) = factors else {
        return (least_squares(model, x0, None), None);
    };
    let mut out = least_squares(
        &Whitened {
            inner: model,
            factors,
        },
        x0,
        Some(1.0),
    );
    let m = model.n_residuals();
    let chi2 = out.residual_rms.powi(2) * m as f64;
    let mut r = DVector::zeros(m);
    model.residuals(&out.x, &mut r);
    out.residual_rms = (r.norm_squared() / m.max(1) as f64).sqrt();
    (out, Some(chi2))
}

struct Problem<'a, R: Residuals> {
    model: &'a R,
    x: DVector<f64>,
    jacobians: Cell<usize>,
}

fn all_finite<'a>(it: impl IntoIterator<Item = &'a f64>) -> bool {
    it.into_iter().all(|v| v.is_finite())
}

impl<R: Residuals> LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_, R> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let mut out = DVector::zeros(self.model.n_residuals());
        self.model.residuals(&self.x, &mut out);
        all_finite(out.iter()).then_some(out)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        self.jacobians.set(self.jacobians.get() + 1);
        let mut jac = DMatrix::zeros(self.model.n_residuals(), self.model.n_params());
        self.model.jacobian(&self.x, &mut jac);
        all_finite(jac.iter()).then_some(jac)
    }
}

/// What a fit found.
#[derive(Debug, Clone)]
pub(crate) struct FitOutcome {
    pub x: DVector<f64>,
    /// Root mean square of the residuals at `x`, in the model's scaled units.
    pub residual_rms: f64,
    /// Levenberg–Marquardt iterations (Jacobian evaluations).
    pub iterations: usize,
    pub converged: bool,
    /// Standard error of each parameter, from σ² (JᵀJ)⁻¹ (see `sigma`). `None` where a
    /// parameter is not determined (a null direction of J) or m ≤ n + 2 with no σ given.
    pub std: Vec<Option<f64>>,
    /// σ² (JᵀJ)⁻¹ in the parameters' own units, when every parameter is determined.
    pub covariance: Option<DMatrix<f64>>,
    /// The σ behind the standard errors, scaled units: the one given, or the residuals' own
    /// √(RSS/ν), ν = m − n.
    pub sigma: Option<f64>,
    /// ν, when σ was estimated from the residuals.
    pub sigma_dof: Option<usize>,
}

/// The factor that makes standard errors built on a σ estimated from ν degrees of freedom
/// honest: the error divided by such a standard error follows Student's t with ν degrees of
/// freedom, whose variance is ν/(ν − 2), so the errors are scaled by √(ν/(ν − 2)) and the
/// RMS of error/std over many draws is 1. Defined for ν > 2.
pub(crate) fn t_scale(dof: usize) -> Option<f64> {
    (dof > 2).then(|| (dof as f64 / (dof as f64 - 2.0)).sqrt())
}

/// Minimise ½‖r(x)‖² from `x0` and report the solution with its standard errors.
pub(crate) fn least_squares<R: Residuals>(
    model: &R,
    x0: DVector<f64>,
    sigma: Option<f64>,
) -> FitOutcome {
    let problem = Problem {
        model,
        x: x0,
        jacobians: Cell::new(0),
    };
    let (problem, report) = LevenbergMarquardt::new()
        .with_patience(200)
        .minimize(problem);
    let converged = report.termination.was_successful();
    let iterations = problem.jacobians.get();
    outcome(model, problem.x, iterations, converged, sigma, Errors::Svd)
}

/// [`least_squares`] for a problem of many more residuals than parameters (a window of
/// samples, 12·K readings for 9–12 parameters): Levenberg–Marquardt on the normal equations,
/// (JᵀJ + λ D) δ = −Jᵀr with D = diag(JᵀJ) (Marquardt's scaling), solved by Cholesky in n × n,
/// λ updated by the gain ratio (Nielsen's rule), stopped when a step moves the residuals by
/// less than 10⁻⁶ of their norm, or x or the cost by less than 10⁻¹⁰ relative. The MINPACK path's pivoted QR of the m × n Jacobian is most of a
/// window fit's time; this one forms JᵀJ instead. Where it cannot go on (a singular JᵀJ, or
/// numbers that are not finite) the MINPACK path takes over from x0. The outcome (σ, standard
/// errors, covariance) is made as [`least_squares`] makes it, and the two agree
/// (`the_normal_equations_find_the_minpack_minimum`).
pub(crate) fn least_squares_normal<R: Residuals>(
    model: &R,
    x0: DVector<f64>,
    sigma: Option<f64>,
) -> FitOutcome {
    const TOL: f64 = 1e-10;
    const STEP: f64 = 1e-6;
    let max_iterations = model.max_iterations();
    let m = model.n_residuals();
    let n = model.n_params();
    let mut x = x0.clone();
    let mut r = DVector::zeros(m);
    let mut a = DMatrix::zeros(n, n);
    let mut g = DVector::zeros(n);
    model.residuals(&x, &mut r);
    let mut cost = 0.5 * r.norm_squared();
    if !cost.is_finite() {
        return least_squares(model, x0, sigma);
    }
    let mut lambda: Option<f64> = None;
    let mut nu = 2.0;
    let mut jacobians = 0;
    let mut converged = false;
    let mut r_new = DVector::zeros(m);
    // gᵀA⁻¹g below this (the model's settle, in the residuals' units) ends the fit.
    let settle = model.settle().zip(sigma).map(|(t, s)| t * s * s);
    // Whether `a` is of the normal equations at x, so that the outcome's standard errors can
    // be made of it.
    let mut a_at_x = false;
    'outer: while jacobians < max_iterations {
        jacobians += 1;
        if !model.normal_equations(&x, &r, &mut a, &mut g) || !all_finite(a.iter()) {
            return least_squares(model, x0, sigma);
        }
        a_at_x = true;
        // Settled: the Gauss–Newton step from here, δ = −A⁻¹g, would move the fit by
        // gᵀA⁻¹g (its Newton decrement, whatever the damping) — below the model's settle. That
        // step is taken undamped and ends the fit where it lowers the cost: what is left after
        // it is of the second order in it.
        if let Some(t) = settle
            && let Some(chol) = a.clone().cholesky()
        {
            let step = -chol.solve(&g);
            if -g.dot(&step) <= t {
                let x_new = &x + &step;
                model.residuals(&x_new, &mut r_new);
                let cost_new = 0.5 * r_new.norm_squared();
                if cost_new.is_finite() && cost_new <= cost {
                    x = x_new;
                    std::mem::swap(&mut r, &mut r_new);
                    converged = true;
                    break;
                }
            }
        }
        let d = a.diagonal().map(|v| v.max(f64::MIN_POSITIVE));
        let lam = *lambda.get_or_insert(1e-6);
        if g.iter()
            .zip(d.iter())
            .all(|(g, d)| g.abs() <= TOL * d.sqrt() * (2.0 * cost).sqrt())
        {
            converged = true;
            break;
        }
        let mut lam = lam;
        loop {
            let mut damped = a.clone();
            for i in 0..n {
                damped[(i, i)] += lam * d[i];
            }
            let Some(chol) = damped.cholesky() else {
                lam *= nu;
                nu *= 2.0;
                if lam > 1e16 {
                    return least_squares(model, x0, sigma);
                }
                continue;
            };
            let step = -chol.solve(&g);
            let x_new = &x + &step;
            model.residuals(&x_new, &mut r_new);
            let cost_new = 0.5 * r_new.norm_squared();
            // Predicted reduction of the cost by the damped Gauss–Newton model.
            let scaled: DVector<f64> = step.component_mul(&d) * lam;
            let predicted = 0.5 * step.dot(&(scaled - &g));
            // The step moves the model's residuals by ‖Jδ‖ = √(δᵀAδ): below 10⁻⁶ of the
            // residual's norm, it is noise in the last digits the standard errors care for.
            let moved = step.dot(&(&a * &step));
            let small_step =
                step.norm() <= TOL * (x.norm() + TOL) || moved <= STEP * STEP * 2.0 * cost;
            if cost_new.is_finite() && cost_new <= cost && predicted > 0.0 {
                let rho = (cost - cost_new) / predicted;
                let small_cost = cost - cost_new <= TOL * cost;
                a_at_x = false;
                x = x_new;
                std::mem::swap(&mut r, &mut r_new);
                cost = cost_new;
                lam *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                nu = 2.0;
                lambda = Some(lam);
                if small_step || small_cost {
                    converged = true;
                    break 'outer;
                }
                break;
            }
            if small_step {
                converged = true;
                break 'outer;
            }
            lam *= nu;
            nu *= 2.0;
            if lam > 1e16 {
                // No step lowers the cost: x is the minimum to the precision of the numbers.
                converged = true;
                break 'outer;
            }
        }
    }
    // The last normal equations serve the standard errors where they are of x, or of the
    // point one settling step before it, and the model asks to settle; otherwise they are
    // made again at x. The residuals are x's.
    let made = (settle.is_some() && a_at_x).then_some((&a, &r));
    outcome(model, x, jacobians, converged, sigma, Errors::Normal(made))
}

/// How [`outcome`] makes the standard errors: from the SVD of the m × n Jacobian, or from the
/// eigenvalues of the n × n JᵀJ (the normal equations' path: the same numbers while the
/// scaled columns' condition number is below 10⁷, an n × n problem instead of an m × n one),
/// with JᵀJ and the residuals at x when the caller has them (made again otherwise).
#[derive(Clone, Copy)]
enum Errors<'a> {
    Svd,
    Normal(Option<(&'a DMatrix<f64>, &'a DVector<f64>)>),
}

/// The outcome of a fit that ended at `x` after `iterations` Jacobians: its residual, σ (given,
/// or from the residuals with the t factor) and the standard errors and covariance.
fn outcome<R: Residuals>(
    model: &R,
    x: DVector<f64>,
    iterations: usize,
    converged: bool,
    sigma: Option<f64>,
    errors: Errors<'_>,
) -> FitOutcome {
    let m = model.n_residuals();
    let n = model.n_params();
    let r = match errors {
        Errors::Normal(Some((_, r))) => r.clone(),
        _ => {
            let mut r = DVector::zeros(m);
            model.residuals(&x, &mut r);
            r
        }
    };
    let rss = r.norm_squared();
    let finite = all_finite(x.iter()) && rss.is_finite();
    let converged = converged && finite;
    let residual_rms = if finite {
        (rss / m as f64).sqrt()
    } else {
        f64::INFINITY
    };
    // σ given, or estimated from the residuals with ν = m − n degrees of freedom; the
    // standard errors then widened by the t factor (`t_scale`).
    let (sigma, sigma_dof, scale) = match sigma {
        Some(s) => (Some(s), None, Some(s)),
        None => {
            let dof = m.saturating_sub(n);
            let s = (dof > 0).then(|| (rss / dof as f64).sqrt());
            (s, s.map(|_| dof), s.zip(t_scale(dof)).map(|(s, t)| s * t))
        }
    };
    let (std, covariance) = match scale {
        Some(s) if finite && s.is_finite() => match errors {
            Errors::Svd => {
                let mut jac = DMatrix::zeros(m, n);
                model.jacobian(&x, &mut jac);
                standard_errors(&jac, s)
            }
            Errors::Normal(made) => match made {
                Some((a, _)) => standard_errors_normal(a, s),
                None => {
                    let mut a = DMatrix::zeros(n, n);
                    let mut g = DVector::zeros(n);
                    if model.normal_equations(&x, &r, &mut a, &mut g) {
                        standard_errors_normal(&a, s)
                    } else {
                        (vec![None; n], None)
                    }
                }
            },
        },
        _ => (vec![None; n], None),
    };
    FitOutcome {
        x,
        residual_rms,
        iterations,
        converged,
        std,
        covariance,
        sigma,
        sigma_dof,
    }
}

/// [`standard_errors`] from the normal equations' `a` = JᵀJ: the symmetric
/// eigendecomposition of the column-scaled Jsᵀ Js = D⁻¹ A D⁻¹ (D the columns' norms, √A_jj;
/// = V diag(s²) Vᵀ, the SVD's V and squared singular values), a direction kept while
/// s² > 10⁻¹⁴ s²_max (s > 10⁻⁷ s_max: past that, squaring has spent the digits).
fn standard_errors_normal(
    a: &DMatrix<f64>,
    sigma: f64,
) -> (Vec<Option<f64>>, Option<DMatrix<f64>>) {
    let n = a.ncols();
    if !all_finite(a.iter()) {
        return (vec![None; n], None);
    }
    let scale: Vec<f64> = (0..n).map(|j| a[(j, j)].max(0.0).sqrt()).collect();
    let unscale = |s: f64| if s > 0.0 { 1.0 / s } else { 1.0 };
    let scaled = DMatrix::from_fn(n, n, |i, j| {
        a[(i, j)] * unscale(scale[i]) * unscale(scale[j])
    });
    let eigen = scaled.symmetric_eigen();
    let top = eigen.eigenvalues.max();
    let kept: Vec<bool> = eigen.eigenvalues.iter().map(|e| *e > 1e-14 * top).collect();
    let v = &eigen.eigenvectors;
    let singular = eigen.eigenvalues.map(|e| e.max(0.0).sqrt());
    errors_of_directions(&scale, singular.as_slice(), &kept, |j, k| v[(j, k)], sigma)
}

/// The standard errors and covariance from the directions of the column-scaled Jacobian:
/// direction k's singular value `s[k]` (kept or not) and its component `v(j, k)` along
/// parameter j; `scale` the columns' norms. A parameter with a component in a direction left
/// out is undetermined; the covariance is there only when every parameter is determined.
fn errors_of_directions(
    scale: &[f64],
    s: &[f64],
    kept: &[bool],
    v: impl Fn(usize, usize) -> f64,
    sigma: f64,
) -> (Vec<Option<f64>>, Option<DMatrix<f64>>) {
    let n = scale.len();
    let std: Vec<Option<f64>> = (0..n)
        .map(|j| {
            if scale[j] == 0.0 {
                return None;
            }
            let mut var = 0.0;
            for (k, s) in s.iter().enumerate() {
                let c = v(j, k);
                if !kept[k] {
                    if c.abs() > 1e-9 {
                        return None;
                    }
                    continue;
                }
                var += (c / s) * (c / s);
            }
            let std = sigma * var.sqrt() / scale[j];
            std.is_finite().then_some(std)
        })
        .collect();
    let covariance = (std.iter().all(Option::is_some) && kept.iter().all(|k| *k)).then(|| {
        // V diag(σ²/s²) Vᵀ in scaled columns, then back to the parameters' units.
        let mut c = DMatrix::zeros(n, n);
        for (k, s) in s.iter().enumerate() {
            let w = (sigma / s) * (sigma / s);
            for i in 0..n {
                for j in 0..n {
                    c[(i, j)] += w * v(i, k) * v(j, k);
                }
            }
        }
        for i in 0..n {
            for j in 0..n {
                c[(i, j)] /= scale[i] * scale[j];
            }
        }
        c
    });
    (std, covariance.filter(|c| all_finite(c.iter())))
}

/// sqrt(diag(σ² (JᵀJ)⁻¹)) and, when every parameter is determined, σ² (JᵀJ)⁻¹ itself,
/// computed stably: columns scaled to unit norm, then an SVD, so that parameters of very
/// different units (m and A·m²) do not ruin the conditioning.
fn standard_errors(jac: &DMatrix<f64>, sigma: f64) -> (Vec<Option<f64>>, Option<DMatrix<f64>>) {
    let n = jac.ncols();
    if !all_finite(jac.iter()) {
        return (vec![None; n], None);
    }
    let scale: Vec<f64> = (0..n).map(|j| jac.column(j).norm()).collect();
    let mut js = jac.clone();
    for (j, s) in scale.iter().enumerate() {
        if *s > 0.0 {
            js.column_mut(j).unscale_mut(*s);
        }
    }
    let svd = js.svd(false, true);
    let Some(v_t) = svd.v_t else {
        return (vec![None; n], None);
    };
    let smax = svd.singular_values.max();
    let kept: Vec<bool> = svd
        .singular_values
        .iter()
        .map(|s| *s > 1e-12 * smax)
        .collect();
    errors_of_directions(
        &scale,
        svd.singular_values.as_slice(),
        &kept,
        |j, k| v_t[(k, j)],
        sigma,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y = a·exp(b·t): a classic two-parameter fit with a known answer.
    struct Exp {
        t: Vec<f64>,
        y: Vec<f64>,
    }

    impl Residuals for Exp {
        fn n_params(&self) -> usize {
            2
        }
        fn n_residuals(&self) -> usize {
            self.t.len()
        }
        fn residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
            for (i, (t, y)) in self.t.iter().zip(&self.y).enumerate() {
                out[i] = x[0] * (x[1] * t).exp() - y;
            }
        }
        fn jacobian(&self, x: &DVector<f64>, jac: &mut DMatrix<f64>) {
            for (i, t) in self.t.iter().enumerate() {
                jac[(i, 0)] = (x[1] * t).exp();
                jac[(i, 1)] = x[0] * t * (x[1] * t).exp();
            }
        }
    }

    #[test]
    fn recovers_exponential_and_linear_standard_errors() {
        let t: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
        let y = t.iter().map(|t| 2.0 * (-1.5 * t).exp()).collect();
        let m = Exp { t, y };
        let out = least_squares(&m, DVector::from_vec(vec![1.0, -1.0]), Some(1e-3));
        assert!(out.converged);
        assert!((out.x[0] - 2.0).abs() < 1e-10 && (out.x[1] + 1.5).abs() < 1e-10);
        assert!(out.residual_rms < 1e-10);
        // For a straight line fit the σ of the offset is σ/√m: check the machinery on that.
        struct Line(Vec<f64>);
        impl Residuals for Line {
            fn n_params(&self) -> usize {
                1
            }
            fn n_residuals(&self) -> usize {
                self.0.len()
            }
            fn residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
                for (i, y) in self.0.iter().enumerate() {
                    out[i] = x[0] - y;
                }
            }
            fn jacobian(&self, _: &DVector<f64>, jac: &mut DMatrix<f64>) {
                jac.fill(1.0);
            }
        }
        let line = Line(vec![1.0, 2.0, 3.0, 4.0]);
        let out = least_squares(&line, DVector::from_vec(vec![0.0]), Some(2.0));
        assert!((out.x[0] - 2.5).abs() < 1e-12);
        assert!((out.std[0].unwrap() - 1.0).abs() < 1e-12);
        assert!((out.covariance.as_ref().unwrap()[(0, 0)] - 1.0).abs() < 1e-12);
        // Without σ it is estimated from the residuals: RSS = 5, ν = m − n = 3, and the
        // standard error widened by √(ν/(ν − 2)) = √3.
        let out = least_squares(&line, DVector::from_vec(vec![0.0]), None);
        let sigma = (5.0f64 / 3.0).sqrt();
        assert_eq!(out.sigma_dof, Some(3));
        assert!((out.sigma.unwrap() - sigma).abs() < 1e-12);
        assert!((out.std[0].unwrap() - sigma / 2.0 * 3f64.sqrt()).abs() < 1e-12);
    }
}
