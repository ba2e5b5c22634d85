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
    let x = problem.x;
    let m = model.n_residuals();
    let n = model.n_params();
    let mut r = DVector::zeros(m);
    model.residuals(&x, &mut r);
    let rss = r.norm_squared();
    let finite = all_finite(x.iter()) && rss.is_finite();
    let converged = report.termination.was_successful() && finite;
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
        Some(s) if finite && s.is_finite() => {
            let mut jac = DMatrix::zeros(m, n);
            model.jacobian(&x, &mut jac);
            standard_errors(&jac, s)
        }
        _ => (vec![None; n], None),
    };
    FitOutcome {
        x,
        residual_rms,
        iterations: problem.jacobians.get(),
        converged,
        std,
        covariance,
        sigma,
        sigma_dof,
    }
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
    let std: Vec<Option<f64>> = (0..n)
        .map(|j| {
            if scale[j] == 0.0 {
                return None;
            }
            let mut var = 0.0;
            for (k, s) in svd.singular_values.iter().enumerate() {
                let v = v_t[(k, j)];
                if !kept[k] {
                    if v.abs() > 1e-9 {
                        return None;
                    }
                    continue;
                }
                var += (v / s) * (v / s);
            }
            let std = sigma * var.sqrt() / scale[j];
            std.is_finite().then_some(std)
        })
        .collect();
    let covariance = (std.iter().all(Option::is_some) && kept.iter().all(|k| *k)).then(|| {
        // V diag(σ²/s²) Vᵀ in scaled columns, then back to the parameters' units.
        let mut c = DMatrix::zeros(n, n);
        for (k, s) in svd.singular_values.iter().enumerate() {
            let w = (sigma / s) * (sigma / s);
            for i in 0..n {
                for j in 0..n {
                    c[(i, j)] += w * v_t[(k, i)] * v_t[(k, j)];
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
