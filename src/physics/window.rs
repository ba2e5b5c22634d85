//! Tensor Euler with a base level over a window of samples (PHYSICS.md, "A real survey"): the
//! uniform background B0 — the Earth's field, which one sample cannot tell from a distant
//! source — is fitted with the source position from the samples around each sample, and, with a
//! linear drift, its rate Ḃ0 too.
//!
//! Units and frames: positions m, world; fields T, world; tensors T/m, world; times s (or any
//! monotonic count: the drift is then per unit of it). For each sample i of a window (centre
//! c_i, tensor G_i = R_i T_i R_iᵀ and centre field B̄_i = R_i b_i from the corrected readings,
//! [`FirstOrderCorrection`]), Euler's equation for a dipole (N = 3) with a base level,
//!
//!   G_i (c_i − r0) = −3 (B̄_i − B0 − τ_i Ḃ0),   τ_i = t_i − t_ref,
//!
//! is three equations linear in the unknowns (r0, B0[, Ḃ0]). Least squares: with
//! y_i = G_i c_i + 3 B̄_i the residual is G_i r0 + 3B0 + 3τ_iḂ0 − y_i, and for a given r0 the best
//! base level is the per-axis regression of G_i r0 − y_i on (1, τ_i); what is left for r0 is
//! the 3 × 3 system
//!
//!   S r0 = q,   S = Σ G_iᵀG_i − Aᵀ M⁻¹ A,   q = Σ G_iᵀ y_i − Aᵀ M⁻¹ (Σ y_i; Σ τ_i y_i),
//!   A = (Σ G_i; Σ τ_i G_i),   M = \[\[K, Σ τ_i\], \[Σ τ_i, Σ τ_i²\]\]   (constant: M = \[K\], A = Σ G_i)
//!
//! (M⁻¹ acting on each axis; G_i is the measured tensor, symmetric only to its noise, hence
//! the transposes).
//!
//! Every term is a sum over the window's samples, so a sliding window updates its sums in O(1)
//! a sample whatever its length; the sums are made afresh every [`REFRESH`] steps or four window
//! lengths, whichever is more (remaking them then costs at most a quarter of a sample's update),
//! about a reference sample (which the base level absorbs), so that rounding does not build up. The
//! moment of each sample then follows from its own centre field less the base level at its
//! time (Eq 6).

use super::euler::{FirstOrderCorrection, moment_from_field};
use super::{CrossGradiometer, Mat3, PhysicsError, Pose, Readings, Vec3};

/// How the background moves within a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drift {
    /// B0 constant over the window: six unknowns.
    Constant,
    /// B0 + (t − t̄) Ḃ0: nine unknowns.
    Linear,
}

/// The fewest sliding steps between two fresh computations of a window's sums (a window of
/// `len` samples waits 4 `len` steps when that is more).
pub const REFRESH: usize = 256;

/// The largest condition number (1-norm) of S the solution is given for.
pub const MAX_WINDOW_CONDITION: f64 = 1e12;

/// One sample's window solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowSolution {
    /// Source position r0, m, world.
    pub position: Vec3,
    /// Moment, A·m², world: Eq 6 on the sample's centre field less the base level at its time.
    pub moment: Vec3,
    /// The base level B0 at the sample's time, T, world.
    pub background: Vec3,
    /// Ḃ0, T per unit of time, world (a linear drift).
    pub drift: Option<Vec3>,
    /// The window: samples `first..first + len`.
    pub first: usize,
    pub len: usize,
    /// 1-norm condition number of S.
    pub condition_number: f64,
}

/// Why a window has no solution.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum WindowError {
    /// Too few samples for the unknowns, or times that do not vary (a linear drift).
    #[error("the window has too few samples (or, for a drift, times that do not vary)")]
    TooFew,
    /// The tensor does not vary enough over the window to tell the source from the base level.
    #[error(
        "the tensor does not vary enough over the window (condition number {condition_number:.3e})"
    )]
    Singular { condition_number: f64 },
    /// A number of the window is not finite.
    #[error("a number of the window is not finite")]
    NonFinite,
}

/// What one sample brings to the sums, world frame.
#[derive(Debug, Clone, Copy)]
struct Term {
    centre: Vec3,
    tensor: Mat3,
    /// 3 B̄_i, T.
    field3: Vec3,
    time: f64,
}

/// The window's sums, about a reference centre c_ref and field y_ref (y_i taken as
/// G_i (c_i − c_ref) + 3B̄_i − y_ref, r0 as r0 − c_ref) and time t_ref.
#[derive(Debug, Clone, Copy)]
struct Sums {
    c_ref: Vec3,
    y_ref: Vec3,
    t_ref: f64,
    n: f64,
    st: f64,
    stt: f64,
    sg: Mat3,
    stg: Mat3,
    sgg: Mat3,
    sy: Vec3,
    sty: Vec3,
    sgy: Vec3,
}

impl Sums {
    fn new(reference: &Term) -> Self {
        Self {
            c_ref: reference.centre,
            y_ref: reference.field3,
            t_ref: reference.time,
            n: 0.0,
            st: 0.0,
            stt: 0.0,
            sg: Mat3::zeros(),
            stg: Mat3::zeros(),
            sgg: Mat3::zeros(),
            sy: Vec3::zeros(),
            sty: Vec3::zeros(),
            sgy: Vec3::zeros(),
        }
    }

    /// Adds (`sign` = 1) or removes (−1) a sample.
    fn add(&mut self, t: &Term, sign: f64) {
        let g = t.tensor;
        let y = g * (t.centre - self.c_ref) + t.field3 - self.y_ref;
        let tau = t.time - self.t_ref;
        self.n += sign;
        self.st += sign * tau;
        self.stt += sign * tau * tau;
        self.sg += g * sign;
        self.stg += g * (sign * tau);
        self.sgg += g.transpose() * g * sign;
        self.sy += y * sign;
        self.sty += y * (sign * tau);
        self.sgy += g.transpose() * y * sign;
    }

    /// The window's solution from its sums: r0, B0 at t_ref, Ḃ0, the condition number.
    fn solve(&self, drift: Drift) -> Result<(Vec3, Vec3, Option<Vec3>, f64), WindowError> {
        let n = self.n;
        // The hat matrix's inverse M⁻¹ by its entries.
        let (m00, m01, m11) = match drift {
            Drift::Constant => {
                if n < 2.0 {
                    return Err(WindowError::TooFew);
                }
                (1.0 / n, 0.0, 0.0)
            }
            Drift::Linear => {
                let det = n * self.stt - self.st * self.st;
                if n < 3.0 || det.is_nan() || det <= 1e-12 * n * self.stt {
                    return Err(WindowError::TooFew);
                }
                (self.stt / det, -self.st / det, n / det)
            }
        };
        // G is Eq 4's measured tensor, symmetric only to its noise: the normal equations take
        // its transpose where it multiplies a residual.
        let (a0, a1) = (self.sg, self.stg);
        let (t0, t1) = (a0.transpose(), a1.transpose());
        let s = self.sgg - (t0 * a0 * m00 + (t0 * a1 + t1 * a0) * m01 + t1 * a1 * m11);
        let q = self.sgy
            - (t0 * (self.sy * m00 + self.sty * m01) + t1 * (self.sy * m01 + self.sty * m11));
        if !(s.iter().all(|x| x.is_finite()) && q.iter().all(|x| x.is_finite())) {
            return Err(WindowError::NonFinite);
        }
        let s = (s + s.transpose()) * 0.5;
        // What is left of Σ G² once the base level has taken its share: nothing (to rounding)
        // when the tensor does not vary over the window.
        if one_norm(&s) <= 1e-10 * one_norm(&self.sgg) {
            return Err(WindowError::Singular {
                condition_number: f64::INFINITY,
            });
        }
        let Some(inv) = s.try_inverse() else {
            return Err(WindowError::Singular {
                condition_number: f64::INFINITY,
            });
        };
        let condition_number = one_norm(&s) * one_norm(&inv);
        if condition_number.is_nan() || condition_number > MAX_WINDOW_CONDITION {
            return Err(WindowError::Singular { condition_number });
        }
        let r = inv * q;
        // The base level: G_i r0 − y_i regressed on (1, τ_i) is −3 (B0 + τ_i Ḃ0).
        let w0 = self.sg * r - self.sy;
        let w1 = self.stg * r - self.sty;
        let (b, d) = match drift {
            Drift::Constant => (w0 * m00, None),
            Drift::Linear => (w0 * m00 + w1 * m01, Some(w0 * m01 + w1 * m11)),
        };
        // Back from the reference: y_i was shifted by y_ref, r0 by c_ref.
        let b0 = (self.y_ref - b) / 3.0;
        let d = d.map(|d| -d / 3.0);
        Ok((r + self.c_ref, b0, d, condition_number))
    }
}

fn one_norm(m: &Mat3) -> f64 {
    (0..3)
        .map(|j| m.column(j).iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// The first sample of the window of `len` samples around sample `i` of `n` (the window
/// slides to stay whole at the ends of a line).
pub fn window_start(i: usize, n: usize, len: usize) -> usize {
    if n <= len {
        0
    } else {
        i.saturating_sub(len / 2).min(n - len)
    }
}

/// Tensor Euler with a base level over a window of `len` samples around each of `samples`
/// (one line, in order: centre m and attitude, world; readings T, sensor frame) at `times`
/// (one per sample). The gradiometer's response is undone and its offsets corrected to first
/// order by `correction`. One answer per sample.
pub fn euler_window(
    gradiometer: &CrossGradiometer,
    correction: &FirstOrderCorrection,
    samples: &[(Pose, Readings)],
    times: &[f64],
    len: usize,
    drift: Drift,
) -> Result<Vec<Result<WindowSolution, WindowError>>, PhysicsError> {
    if times.len() != samples.len() {
        return Err(PhysicsError::NoStations);
    }
    let terms: Vec<Option<Term>> = samples
        .iter()
        .zip(times)
        .map(|((pose, readings), &time)| term(gradiometer, correction, pose, readings, time))
        .collect();
    let n = samples.len();
    let len = len.max(1);
    let refresh = REFRESH.max(4 * len);
    // How many of the first i samples have no term: a window holds one when the count grows
    // across it (O(1) a sample, whatever the window's length).
    let mut unfit = Vec::with_capacity(n + 1);
    unfit.push(0usize);
    for t in &terms {
        unfit.push(unfit[unfit.len() - 1] + usize::from(t.is_none()));
    }
    let mut out = Vec::with_capacity(n);
    let mut window: Option<(usize, Sums, usize)> = None; // (first, sums, steps since fresh)
    for i in 0..n {
        let first = window_start(i, n, len);
        let end = (first + len).min(n);
        let span = &terms[first..end];
        if unfit[end] > unfit[first] {
            window = None;
            out.push(Err(WindowError::NonFinite));
            continue;
        }
        let sums = match window.take() {
            Some((prev, mut sums, steps)) if prev + 1 == first && steps < refresh => {
                // Slide by one: the sample that left, the one that came.
                if let (Some(gone), Some(new)) = (&terms[prev], &terms[end - 1]) {
                    sums.add(gone, -1.0);
                    sums.add(new, 1.0);
                }
                (first, sums, steps + 1)
            }
            Some((prev, sums, steps)) if prev == first => (first, sums, steps),
            _ => (first, fresh(span), 0),
        };
        let solved = sums.1.solve(drift);
        window = Some(sums);
        let Some(own) = terms[i] else {
            out.push(Err(WindowError::NonFinite));
            continue;
        };
        out.push(solved.map(|(position, b0, d, condition_number)| {
            let background = b0 + d.unwrap_or_else(Vec3::zeros) * (own.time - sums.1.t_ref);
            let r = own.centre - position;
            WindowSolution {
                position,
                moment: moment_from_field(&r, &(own.field3 / 3.0 - background)),
                background,
                drift: d,
                first,
                len: end - first,
                condition_number,
            }
        }));
    }
    Ok(out)
}

/// The covariances of one sample's window solution, world frame: first-order propagation of
/// each window sample's reading noise (PHYSICS.md, "A real survey").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowCovariance {
    /// Source position, m².
    pub position: Mat3,
    /// The base level at the sample's time, T².
    pub background: Mat3,
    /// Its rate (a linear drift), (T/s)².
    pub drift: Option<Mat3>,
    /// The sample's moment, (A·m²)².
    pub moment: Mat3,
}

/// ∂M/∂r and ∂M/∂b of Eq 6, M = κ|r| (3 r (r·b) − 2|r|² b) (`moment_from_field`; r m, b T):
/// κ f rᵀ/|r| + κ|r| (3(r·b) I + 3 r bᵀ − 4 b rᵀ), and κ|r| (3 r rᵀ − 2|r|² I).
pub fn moment_jacobian(r: &Vec3, b: &Vec3) -> (Mat3, Mat3) {
    use super::euler::TWO_PI_OVER_MU0 as KAPPA;
    let r2 = r.norm_squared();
    let len = r2.sqrt();
    let f = r * (3.0 * r.dot(b)) - b * (2.0 * r2);
    let dr = f * r.transpose() * (KAPPA / len)
        + (Mat3::identity() * (3.0 * r.dot(b)) + r * b.transpose() * 3.0 - b * r.transpose() * 4.0)
            * (KAPPA * len);
    let db = (r * r.transpose() * 3.0 - Mat3::identity() * (2.0 * r2)) * (KAPPA * len);
    (dr, db)
}

/// What the readings went through: the gradiometer (its response), the first-order offset
/// correction, and the unit readings' images through both
/// ([`crate::physics::uncertainty::ReadingImages`]).
#[derive(Debug, Clone, Copy)]
pub struct Instrument<'a> {
    pub gradiometer: &'a CrossGradiometer,
    pub correction: &'a FirstOrderCorrection,
    pub images: &'a super::uncertainty::ReadingImages,
}

/// The covariances of sample `i`'s window solution `sol` (from [`euler_window`] over the same
/// `samples` and `times`), each sample's readings carrying the noise `noise[k]` (T², over its
/// twelve raw readings; one for all when `noise` has one entry), through `instrument`.
///
/// With θ = (r0, B0 at t_i, Ḃ0) and, for window sample k, A_k = \[G_k, 3I, 3(t_k − t_i) I\]
/// and the residual e_k = G_k (r0 − c_k) + 3(B0 + (t_k − t_i) Ḃ0 − B̄_k), a change δx_k of its
/// readings moves e_k by D_k δx_k, column j of D_k = R_k (T_j u_k − 3 β_j), u_k = R_kᵀ(r0 − c_k)
/// (T_j, β_j the images of reading j, gradiometer frame), and the least squares by
/// δθ = −N⁻¹ Σ_k A_kᵀ D_k δx_k (N = Σ A_kᵀ A_k). The moment M(c_i − r0, B̄_i − B0) moves by
/// its Jacobian through δr0, δB0 and sample i's own δB̄_i. Every sum is over the window: O(K).
pub fn window_covariance(
    instrument: &Instrument<'_>,
    samples: &[(Pose, Readings)],
    times: &[f64],
    i: usize,
    sol: &WindowSolution,
    noise: &[super::noise::SampleCovariance],
) -> Option<WindowCovariance> {
    use nalgebra::{DMatrix, SMatrix};
    let Instrument {
        gradiometer,
        correction,
        images,
    } = *instrument;
    let p = if sol.drift.is_some() { 9 } else { 6 };
    let range = sol.first..sol.first + sol.len;
    if samples.len() != times.len() || range.end > samples.len() || i >= samples.len() {
        return None;
    }
    let noise_of = |k: usize| {
        noise
            .get(k)
            .or_else(|| noise.first().filter(|_| noise.len() == 1))
    };
    let ti = times[i];
    // Column scales: m for r0 by the tensor's size, T for B0, T/s for Ḃ0, so that N is
    // well conditioned.
    let mut gscale = 0.0f64;
    let mut tscale = 0.0f64;
    let mut rows: Vec<(DMatrix<f64>, SMatrix<f64, 3, 12>, usize)> = Vec::with_capacity(sol.len);
    for k in range.clone() {
        let (pose, readings) = &samples[k];
        let rot = pose.rotation();
        let seen = gradiometer.undo_response(readings);
        let (t, _) = correction.apply(&seen);
        let g = rot * t * rot.transpose();
        let tau = times[k] - ti;
        gscale = gscale.max(g.norm());
        tscale = tscale.max(tau.abs());
        let mut a = DMatrix::zeros(3, p);
        a.view_mut((0, 0), (3, 3)).copy_from(&g);
        a.view_mut((0, 3), (3, 3))
            .copy_from(&(Mat3::identity() * 3.0));
        if p == 9 {
            a.view_mut((0, 6), (3, 3))
                .copy_from(&(Mat3::identity() * (3.0 * tau)));
        }
        let u = rot.transpose() * (sol.position - pose.centre);
        let mut d = SMatrix::<f64, 3, 12>::zeros();
        for j in 0..12 {
            let col = rot * (images.tensor[j] * u - images.field[j] * 3.0);
            d.set_column(j, &col);
        }
        rows.push((a, d, k));
    }
    if gscale.is_nan() || gscale <= 0.0 {
        return None;
    }
    let mut scale = vec![1.0 / gscale; 3];
    scale.extend([1.0; 3]);
    if p == 9 {
        scale.extend([1.0 / tscale.max(f64::MIN_POSITIVE); 3]);
    }
    let sc = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(scale));
    let mut n = DMatrix::zeros(p, p);
    for (a, _, _) in &rows {
        let a = a * &sc;
        n += a.transpose() * &a;
    }
    let n_inv = n.try_inverse()?;
    // δθ = L_k δx_k, L_k = −S N⁻¹ S Aᵀ_k D_k (S the column scales).
    let mut cov = DMatrix::<f64>::zeros(p, p);
    let mut ls = Vec::with_capacity(rows.len());
    for (a, d, k) in &rows {
        let dk = DMatrix::from_fn(3, 12, |r, c| d[(r, c)]);
        let l = -(&sc * &n_inv * &sc * a.transpose() * dk);
        let sk = noise_of(*k)?;
        let (sigma2, u) = sk.low_rank();
        let u = DMatrix::from_fn(12, 6, |r, c| u[(r, c)]);
        let lu = &l * u;
        cov += &l * l.transpose() * sigma2 + &lu * lu.transpose();
        ls.push((l, *k));
    }
    let block =
        |m: &DMatrix<f64>, r: usize, c: usize| -> Mat3 { Mat3::from_fn(|a, b| m[(r + a, c + b)]) };
    // The moment: M(r, b), r = c_i − r0, b = B̄_i − B0; δM = −J_r δr0 + J_b (δB̄_i − δB0).
    let (pose_i, readings_i) = &samples[i];
    let rot_i = pose_i.rotation();
    let seen = gradiometer.undo_response(readings_i);
    let (_, b_i) = correction.apply(&seen);
    let r = pose_i.centre - sol.position;
    let b = rot_i * b_i - sol.background;
    let (jr, jb) = moment_jacobian(&r, &b);
    let mut beta = SMatrix::<f64, 3, 12>::zeros();
    for j in 0..12 {
        beta.set_column(j, &(rot_i * images.field[j]));
    }
    let mut moment = Mat3::zeros();
    for (l, k) in &ls {
        let lr = SMatrix::<f64, 3, 12>::from_fn(|a, c| l[(a, c)]);
        let lb = SMatrix::<f64, 3, 12>::from_fn(|a, c| l[(3 + a, c)]);
        let mut w = -(jr * lr) - jb * lb;
        if *k == i {
            w += jb * beta;
        }
        let sk = noise_of(*k)?;
        let (sigma2, u) = sk.low_rank();
        let wu = w * u;
        moment += w * w.transpose() * sigma2 + wu * wu.transpose();
    }
    let out = WindowCovariance {
        position: block(&cov, 0, 0),
        background: block(&cov, 3, 3),
        drift: (p == 9).then(|| block(&cov, 6, 6)),
        moment,
    };
    let finite = |m: &Mat3| m.iter().all(|x| x.is_finite());
    (finite(&out.position) && finite(&out.background) && finite(&out.moment)).then_some(out)
}

/// The sums of `span` made afresh about its first sample.
fn fresh(span: &[Option<Term>]) -> Sums {
    let reference = span[0].expect("checked");
    let mut sums = Sums::new(&reference);
    for t in span.iter().flatten() {
        sums.add(t, 1.0);
    }
    sums
}

/// One sample's term, world frame; `None` when a number is not finite.
fn term(
    gradiometer: &CrossGradiometer,
    correction: &FirstOrderCorrection,
    pose: &Pose,
    readings: &Readings,
    time: f64,
) -> Option<Term> {
    if pose.check().is_err() || !time.is_finite() {
        return None;
    }
    let seen = gradiometer.undo_response(readings);
    let (t, b) = correction.apply(&seen);
    let r = pose.rotation();
    let term = Term {
        centre: pose.centre,
        tensor: r * t * r.transpose(),
        field3: r * b * 3.0,
        time,
    };
    (term.tensor.iter().all(|x| x.is_finite()) && term.field3.iter().all(|x| x.is_finite()))
        .then_some(term)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::{Dipole, FieldModel, Noise, simulate};

    /// The window of `samples` solved afresh by a plain least squares of the stacked equations
    /// (SVD of the 3K × 6 or 3K × 9 system in scaled units): the independent route the sums are
    /// tested against. Position m, B0 at the first sample's time T, Ḃ0 T/s.
    fn window_least_squares(
        gradiometer: &CrossGradiometer,
        correction: &FirstOrderCorrection,
        samples: &[(Pose, Readings)],
        times: &[f64],
        drift: Drift,
    ) -> Option<(Vec3, Vec3, Option<Vec3>)> {
        use nalgebra::DMatrix;
        let terms: Vec<Term> = samples
            .iter()
            .zip(times)
            .map(|((p, r), &t)| term(gradiometer, correction, p, r, t))
            .collect::<Option<_>>()?;
        let k = terms.len();
        let cols = if drift == Drift::Linear { 9 } else { 6 };
        let t_ref = terms.first()?.time;
        // Unknowns in nT and m, residuals in nT: G r0 + 3 B0 + 3 τ Ḃ0 = y.
        let mut a = DMatrix::zeros(3 * k, cols);
        let mut y = DMatrix::zeros(3 * k, 1);
        for (i, t) in terms.iter().enumerate() {
            let yi = (t.tensor * t.centre + t.field3) * 1e9;
            for row in 0..3 {
                for col in 0..3 {
                    a[(3 * i + row, col)] = t.tensor[(row, col)] * 1e9;
                }
                a[(3 * i + row, 3 + row)] = 3.0;
                if drift == Drift::Linear {
                    a[(3 * i + row, 6 + row)] = 3.0 * (t.time - t_ref);
                }
                y[(3 * i + row, 0)] = yi[row];
            }
        }
        let x = a.svd(true, true).solve(&y, 1e-15).ok()?;
        let position = Vec3::new(x[0], x[1], x[2]);
        let b0 = Vec3::new(x[3], x[4], x[5]) * 1e-9;
        let d = (drift == Drift::Linear).then(|| Vec3::new(x[6], x[7], x[8]) * 1e-9);
        Some((position, b0, d))
    }

    const EARTH: [f64; 3] = [2.1e-5, 1.5e-6, -4.4e-5];
    const DRIFT_DIRECTION: [f64; 3] = [1.0, -0.5, 0.3];

    type Line = (CrossGradiometer, Vec<(Pose, Readings)>, Vec<f64>, Dipole);

    /// The paper's line at 100 m over a dipole at the origin, a gradiometer of half baseline
    /// `h` (m), the Earth's field drifting by `drift` T/s along `DRIFT_DIRECTION`, a second a
    /// sample, noise σ (T).
    fn line(h: f64, n: usize, drift: f64, sigma: f64) -> Line {
        let g = CrossGradiometer::nominal(h).unwrap();
        let source = Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6));
        let times: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let samples = (0..n)
            .map(|i| {
                let x = -300.0 + 600.0 * i as f64 / (n - 1) as f64;
                let pose = Pose::with_attitude(
                    Vec3::new(x, 20.0, 100.0),
                    [1.0, -2.0, 30.0 + 0.1 * i as f64],
                );
                let model = FieldModel {
                    dipoles: vec![source],
                    background: Vec3::from(EARTH) + Vec3::from(DRIFT_DIRECTION) * drift * times[i],
                };
                let noise = (sigma > 0.0).then_some(Noise {
                    sigma,
                    seed: i as u64,
                });
                let r = simulate(&g, &model, std::slice::from_ref(&pose), noise).unwrap()[0];
                (pose, r)
            })
            .collect();
        (g, samples, times, source)
    }

    /// Noise-free, the Earth's field and its drift are found with the source in every window
    /// of the line, ends included: exactly but for Eq 4's finite differences, which a 2 cm half
    /// baseline makes about (h/r)² ≈ 10⁻⁸ of the anomaly.
    #[test]
    fn the_base_level_and_the_source_are_exact_without_noise() {
        let drift = 2e-9;
        let (g, samples, times, source) = line(0.02, 101, drift, 0.0);
        let c = FirstOrderCorrection::new(&g).unwrap();
        let answers = euler_window(&g, &c, &samples, &times, 15, Drift::Linear).unwrap();
        for (i, a) in answers.iter().enumerate() {
            let a = a.as_ref().unwrap_or_else(|e| panic!("{i}: {e}"));
            assert!(
                (a.position - source.position).norm() < 1e-3,
                "{i}: {}",
                a.position
            );
            let b0 = Vec3::from(EARTH) + Vec3::from(DRIFT_DIRECTION) * drift * times[i];
            assert!(
                (a.background - b0).norm() < 1e-12,
                "{i}: {} vs {b0}",
                a.background
            );
            let d = a.drift.unwrap();
            assert!(
                (d - Vec3::from(DRIFT_DIRECTION) * drift).norm() < 1e-4 * drift,
                "{i}: {d}"
            );
            let dm = (a.moment - source.moment).norm();
            assert!(dm < 1e-5 * source.moment.norm(), "{i}: {}", a.moment);
        }
        // A constant background is the constant model's exact case.
        let (g, samples, times, source) = line(0.02, 60, 0.0, 0.0);
        let c = FirstOrderCorrection::new(&g).unwrap();
        let answers = euler_window(&g, &c, &samples, &times, 9, Drift::Constant).unwrap();
        for a in &answers {
            let a = a.as_ref().unwrap();
            assert!(
                (a.position - source.position).norm() < 1e-3,
                "{}",
                a.position
            );
            assert!((a.background - Vec3::from(EARTH)).norm() < 1e-12);
            assert_eq!(a.drift, None);
        }
    }

    /// The sums' solution is the plain least squares of the same stacked equations, on noisy
    /// readings (where the equations do not hold exactly), to rounding, which the normal
    /// equations scale by the distance from the window to the answer.
    #[test]
    fn the_sums_solve_the_stacked_least_squares() {
        let (g, samples, times, _) = line(0.5, 80, 1e-9, 0.05e-9);
        let c = FirstOrderCorrection::new(&g).unwrap();
        for drift in [Drift::Constant, Drift::Linear] {
            let answers = euler_window(&g, &c, &samples, &times, 21, drift).unwrap();
            for i in [0, 7, 40, 79] {
                let a = answers[i].as_ref().unwrap();
                let w = a.first..a.first + a.len;
                let (p, b0, d) =
                    window_least_squares(&g, &c, &samples[w.clone()], &times[w], drift).unwrap();
                let range = (samples[a.first].0.centre - p).norm();
                let dp = (a.position - p).norm();
                assert!(dp <= 1e-6 * range, "{i} {drift:?}: {} vs {p}", a.position);
                let b_at = b0 + d.unwrap_or_else(Vec3::zeros) * (times[i] - times[a.first]);
                let db = (a.background - b_at).norm();
                assert!(
                    db <= 1e-9 * b_at.norm(),
                    "{i} {drift:?}: {} vs {b_at}",
                    a.background
                );
            }
        }
    }

    /// Sliding sums (with their refreshes) against every window's sums made afresh, along a
    /// line long enough to refresh several times.
    #[test]
    fn sliding_sums_are_the_window_solved_afresh() {
        let (g, samples, times, _) = line(0.5, 1200, 1e-9, 0.05e-9);
        let c = FirstOrderCorrection::new(&g).unwrap();
        for len in [31, 100] {
            let slid = euler_window(&g, &c, &samples, &times, len, Drift::Linear).unwrap();
            for (i, a) in slid.iter().enumerate() {
                let first = window_start(i, samples.len(), len);
                let w = first..first + len;
                let alone =
                    euler_window(&g, &c, &samples[w.clone()], &times[w], len, Drift::Linear)
                        .unwrap();
                let b = alone[i - first].as_ref().unwrap();
                let a = a.as_ref().unwrap();
                assert_eq!((a.first, a.len), (first, len));
                let range = (samples[first].0.centre - b.position).norm();
                let dp = (a.position - b.position).norm();
                assert!(
                    dp <= 1e-6 * range,
                    "{len} {i}: {} vs {}",
                    a.position,
                    b.position
                );
                let db = (a.background - b.background).norm();
                assert!(db <= 1e-9 * b.background.norm(), "{len} {i}");
            }
        }
    }

    /// One sample, or a window where nothing varies, has no solution, and says so.
    #[test]
    fn a_window_that_cannot_tell_the_source_from_the_background_says_so() {
        let (g, samples, times, _) = line(0.5, 20, 0.0, 0.0);
        let c = FirstOrderCorrection::new(&g).unwrap();
        let one = euler_window(&g, &c, &samples[..1], &times[..1], 5, Drift::Constant).unwrap();
        assert_eq!(one[0], Err(WindowError::TooFew));
        let same: Vec<(Pose, Readings)> = vec![samples[3]; 10];
        let t: Vec<f64> = (0..10).map(f64::from).collect();
        let flat = euler_window(&g, &c, &same, &t, 10, Drift::Constant).unwrap();
        assert!(
            matches!(flat[0], Err(WindowError::Singular { .. })),
            "{:?}",
            flat[0]
        );
        let still = vec![0.0; 10];
        let no_time = euler_window(&g, &c, &samples[..10], &still, 10, Drift::Linear).unwrap();
        assert_eq!(no_time[0], Err(WindowError::TooFew));
    }

    /// Eq 6's Jacobian against central differences of `moment_from_field` itself.
    #[test]
    fn the_moment_jacobian_is_eq_6_differentiated() {
        let r = Vec3::new(-20.0, -20.0, 100.0);
        let b = Vec3::new(3.0e-6, -4.0e-7, 2.5e-6);
        let (dr, db) = moment_jacobian(&r, &b);
        for k in 0..3 {
            let hr = 1e-4;
            let e = Vec3::ith(k, 1.0);
            let fd = (moment_from_field(&(r + e * hr), &b) - moment_from_field(&(r - e * hr), &b))
                / (2.0 * hr);
            let col: Vec3 = dr.column(k).into();
            assert!(
                (fd - col).norm() <= 1e-7 * col.norm(),
                "r {k}: {fd} vs {col}"
            );
            let hb = 1e-12;
            let fd = (moment_from_field(&r, &(b + e * hb)) - moment_from_field(&r, &(b - e * hb)))
                / (2.0 * hb);
            let col: Vec3 = db.column(k).into();
            assert!(
                (fd - col).norm() <= 1e-7 * col.norm(),
                "b {k}: {fd} vs {col}"
            );
        }
    }
}
