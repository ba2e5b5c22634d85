//! Array calibration in a uniform field: the gain C_k (3×3, dimensionless) and bias b_k (T) of
//! each of the four sensors from readings taken far from any source, the gradiometer turned
//! through many attitudes.
//!
//! Model: at attitude i (R_i, gradiometer to world) in the uniform field F (T, world), sensor k
//! reads y_{k,i} = C_k v_i + b_k (+ noise), with v_i = R_iᵀ F the field in the gradiometer
//! frame.
//!
//! - **Field known** ([`calibrate_array_known_field`]): v_i is known, and each row a of C_k with
//!   b_k\[a\] is an ordinary linear least-squares fit of y_{k,i}\[a\] on (v_i, 1): twelve fits of
//!   four unknowns sharing one design matrix. The v_i must span three dimensions affinely
//!   (turns about one axis alone leave the component of v along it constant, and that axis's
//!   gain cannot be told from its bias).
//! - **Magnitude known** ([`calibrate_array_magnitude`]): v_i is unknown but |v_i| = |F|.
//!   Each sensor alone determines C_k up to a rotation (the ellipsoid |C_k⁻¹(y − b_k)| = |F|);
//!   requiring the four sensors to see the same v_i fixes their relative rotations, leaving one
//!   common rotation Q (C_k → C_k Q, v_i → Qᵀ v_i), fixed here by convention: sensor 1's gain
//!   is upper triangular with a positive diagonal. The rows of C_k are the directions sensor
//!   k's axes sense, so this makes sensor 1's z axis the gradiometer's z axis and puts its y
//!   axis in the gradiometer's y–z plane. Start: an algebraic ellipsoid fit per
//!   sensor, its upper-triangular factor, the rotations between sensors by Kabsch's method;
//!   then Levenberg–Marquardt on every reading at once (C_1's six entries, the other three
//!   gains, the biases, and two angles per attitude for v_i).
//!
//! Standard errors: σ estimated from the residuals (ν = readings − unknowns), widened by
//! Student's factor √(ν/(ν − 2)); or, with a noise model (the `_under` forms), generalised least
//! squares weighted by each attitude's 12 × 12 Σ = σ² I + σ_c² (1 1ᵀ ⊗ I) + σ_att² J Jᵀ,
//! J_k = C_k \[v_i\]× (a uniform field: no lever arm), the standard errors from it and χ². The
//! magnitude fit has no attitudes to be wrong: its σ_att term is left out (each attitude's
//! direction is a parameter of the fit, which takes any error of it up).

use nalgebra::{DMatrix, DVector, Matrix4, Vector4};

use super::NT_PER_T;
use super::fit::{Residuals, least_squares_weighted, t_scale};
use super::inversion::whitening_blocks;
use super::noise::{Chi2, NoiseModel, SampleCovariance, attitude_jacobian};
use super::{Mat3, Vec3};

/// A fitted response of the four sensors with standard errors.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayCalibration {
    /// C_k, dimensionless.
    pub gains: [Mat3; 4],
    /// Standard error of each entry of C_k (0 for an entry the convention fixes).
    pub gains_std: [Mat3; 4],
    /// b_k, T.
    pub biases: [Vec3; 4],
    /// Standard errors of b_k, T.
    pub biases_std: [Vec3; 4],
    /// RMS of the readings minus the model, T.
    pub residual_rms: f64,
    /// Levenberg–Marquardt iterations (1 for the linear fit).
    pub iterations: usize,
    pub converged: bool,
    /// With a noise model: χ² of the fit and its degrees of freedom.
    pub chi2: Option<Chi2>,
}

/// Why the attitudes cannot give the response.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArrayError {
    #[error("at least {need} attitudes are needed for the unknowns, got {got}")]
    TooFew { got: usize, need: usize },
    #[error(
        "the attitudes leave the field's direction in the gradiometer frame unvaried along ({:.3}, {:.3}, {:.3}): that axis's gain cannot be told from its bias; tilt the gradiometer about at least two axes",
        .0[0], .0[1], .0[2]
    )]
    Unvaried([f64; 3]),
    #[error(
        "the readings of sensor {sensor} do not span three dimensions: the attitudes must turn the gradiometer about at least two axes"
    )]
    Flat { sensor: usize },
    #[error("the field magnitude must be a finite number > 0")]
    BadMagnitude,
    #[error("a reading or a field is not finite")]
    NonFinite,
    #[error("the fit does not determine every gain and bias: {0}")]
    Undetermined(&'static str),
}

/// Largest condition number of the column-scaled design past which the attitudes count as not
/// spanning the field's directions.
const MAX_DESIGN_CONDITION: f64 = 1e6;

/// Field known: `fields[i]` = v_i = R_iᵀ F (T, gradiometer frame) and `readings[i]` the four
/// readings there (T, sensor frame).
pub fn calibrate_array_known_field(
    fields: &[Vec3],
    readings: &[[Vec3; 4]],
) -> Result<ArrayCalibration, ArrayError> {
    let n = fields.len();
    if n < 5 {
        // Four unknowns a row; five attitudes leave one degree of freedom for σ.
        return Err(ArrayError::TooFew { got: n, need: 5 });
    }
    if !fields
        .iter()
        .chain(readings.iter().flatten())
        .all(|v| v.iter().all(|x| x.is_finite()))
    {
        return Err(ArrayError::NonFinite);
    }
    // The design A = [v_iᵀ 1], column-scaled; its SVD serves all twelve fits.
    let a = DMatrix::from_fn(n, 4, |i, j| if j < 3 { fields[i][j] } else { 1.0 });
    let scale: Vec<f64> = (0..4).map(|j| a.column(j).norm()).collect();
    if scale.contains(&0.0) {
        return Err(ArrayError::Unvaried([0.0, 0.0, 1.0]));
    }
    let mut scaled = a.clone();
    for (j, s) in scale.iter().enumerate() {
        scaled.column_mut(j).unscale_mut(*s);
    }
    let svd = scaled.clone().svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(ArrayError::Undetermined("the design has no SVD"));
    };
    let sv = &svd.singular_values;
    let (smax, smin) = (sv.max(), sv.min());
    if !(smin > 0.0 && smax / smin <= MAX_DESIGN_CONDITION) {
        // The null direction in (v, 1): its v part is the direction the field never varies in.
        let k = sv.imin();
        let d = Vec3::new(
            v_t[(k, 0)] / scale[0],
            v_t[(k, 1)] / scale[1],
            v_t[(k, 2)] / scale[2],
        );
        let d = if d.norm() > 0.0 { d.normalize() } else { d };
        return Err(ArrayError::Unvaried([d.x, d.y, d.z]));
    }
    // (AᵀA)⁻¹ in scaled columns: V Σ⁻² Vᵀ, then unscaled.
    let mut inv = Matrix4::<f64>::zeros();
    for (k, s) in sv.iter().enumerate() {
        for i in 0..4 {
            for j in 0..4 {
                inv[(i, j)] += v_t[(k, i)] * v_t[(k, j)] / (s * s);
            }
        }
    }
    for i in 0..4 {
        for j in 0..4 {
            inv[(i, j)] /= scale[i] * scale[j];
        }
    }
    let mut gains = [Mat3::zeros(); 4];
    let mut biases = [Vec3::zeros(); 4];
    let mut rss = 0.0;
    for k in 0..4 {
        for axis in 0..3 {
            let y = DVector::from_fn(n, |i, _| readings[i][k][axis]);
            // x = V Σ⁻¹ Uᵀ y, unscaled.
            let uty = u.transpose() * &y;
            let mut x = Vector4::zeros();
            for (kk, s) in sv.iter().enumerate() {
                for j in 0..4 {
                    x[j] += v_t[(kk, j)] * uty[kk] / s;
                }
            }
            for j in 0..4 {
                x[j] /= scale[j];
            }
            let fit = &a * DVector::from_column_slice(x.as_slice());
            rss += (y - fit).norm_squared();
            for j in 0..3 {
                gains[k][(axis, j)] = x[j];
            }
            biases[k][axis] = x[3];
        }
    }
    let dof = 12 * (n - 4);
    let sigma = (rss / dof as f64).sqrt() * t_scale(dof).unwrap_or(1.0);
    let std = |j: usize| sigma * inv[(j, j)].sqrt();
    let row_std = Vec3::new(std(0), std(1), std(2));
    let gains_std = [Mat3::from_rows(&[
        row_std.transpose(),
        row_std.transpose(),
        row_std.transpose(),
    ]); 4];
    let b_std = Vec3::repeat(std(3));
    Ok(ArrayCalibration {
        gains,
        gains_std,
        biases,
        biases_std: [b_std; 4],
        residual_rms: (rss / (12 * n) as f64).sqrt(),
        iterations: 1,
        converged: true,
        chi2: None,
    })
}

/// The known-field model as least squares (nT): C_k v_i + b_k − y_{k,i} for attitude i and
/// sensor k at rows 12i + 3k; the parameters sensor by sensor, C_k by rows (9) then b_k (3, nT).
struct KnownField<'a> {
    /// v_i, nT.
    fields: Vec<Vec3>,
    readings: &'a [[Vec3; 4]],
}

impl KnownField<'_> {
    fn unpack(x: &DVector<f64>, k: usize) -> (Mat3, Vec3) {
        let o = 12 * k;
        (
            Mat3::from_fn(|a, j| x[o + 3 * a + j]),
            Vec3::new(x[o + 9], x[o + 10], x[o + 11]),
        )
    }
}

impl Residuals for KnownField<'_> {
    fn n_params(&self) -> usize {
        48
    }
    fn n_residuals(&self) -> usize {
        12 * self.readings.len()
    }
    fn residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        for (i, (v, r)) in self.fields.iter().zip(self.readings).enumerate() {
            for (k, y) in r.iter().enumerate() {
                let (c, b) = Self::unpack(x, k);
                out.fixed_rows_mut::<3>(12 * i + 3 * k)
                    .copy_from(&(c * v + b - y * NT_PER_T));
            }
        }
    }
    fn jacobian(&self, _: &DVector<f64>, jac: &mut DMatrix<f64>) {
        for (i, v) in self.fields.iter().enumerate() {
            for k in 0..4 {
                for a in 0..3 {
                    let row = 12 * i + 3 * k + a;
                    for j in 0..3 {
                        jac[(row, 12 * k + 3 * a + j)] = v[j];
                    }
                    jac[(row, 12 * k + 9 + a)] = 1.0;
                }
            }
        }
    }
}

/// W (1/nT) of each attitude's twelve readings in a uniform field: Σ with the tensor zero, the
/// attitude term from `seen` (what each sensor saw, T) through `gains`.
fn uniform_factors(
    seen: impl Iterator<Item = [Vec3; 4]>,
    gains: Option<&[Mat3; 4]>,
    noise: &NoiseModel,
) -> Option<Vec<DMatrix<f64>>> {
    let zero = [Mat3::zeros(); 4];
    let sensors = [Vec3::zeros(); 4];
    let covs: Option<Vec<SampleCovariance>> = seen
        .map(|v| SampleCovariance::new(noise, &attitude_jacobian(&v, &zero, &sensors, gains)))
        .collect();
    whitening_blocks(&covs?)
}

/// [`calibrate_array_known_field`] weighted by the readings' `noise` when given: generalised
/// least squares of all 48 numbers at once from the unweighted fit (the problem is linear: one
/// step), Σ of each attitude from that fit's gains; the standard errors from it, and χ² with
/// 12n − 48 degrees of freedom.
pub fn calibrate_array_known_field_under(
    fields: &[Vec3],
    readings: &[[Vec3; 4]],
    noise: Option<&NoiseModel>,
) -> Result<ArrayCalibration, ArrayError> {
    let plain = calibrate_array_known_field(fields, readings)?;
    let Some(noise) = noise else {
        return Ok(plain);
    };
    let factors = uniform_factors(fields.iter().map(|v| [*v; 4]), Some(&plain.gains), noise)
        .ok_or(ArrayError::Undetermined(
            "the noise model's Σ is not positive definite",
        ))?;
    let problem = KnownField {
        fields: fields.iter().map(|v| v * NT_PER_T).collect(),
        readings,
    };
    let mut x0 = DVector::zeros(48);
    for k in 0..4 {
        for a in 0..3 {
            for j in 0..3 {
                x0[12 * k + 3 * a + j] = plain.gains[k][(a, j)];
            }
            x0[12 * k + 9 + a] = plain.biases[k][a] * NT_PER_T;
        }
    }
    let (out, chi2) = least_squares_weighted(&problem, x0, Some(&factors));
    if out.std.iter().any(Option::is_none) {
        return Err(ArrayError::Undetermined(
            "the attitudes do not turn the gradiometer through enough directions",
        ));
    }
    let s = |p: usize| out.std[p].unwrap_or(f64::NAN);
    let dof = problem.n_residuals().saturating_sub(48);
    Ok(ArrayCalibration {
        gains: std::array::from_fn(|k| KnownField::unpack(&out.x, k).0),
        gains_std: std::array::from_fn(|k| Mat3::from_fn(|a, j| s(12 * k + 3 * a + j))),
        biases: std::array::from_fn(|k| KnownField::unpack(&out.x, k).1 / NT_PER_T),
        biases_std: std::array::from_fn(|k| {
            Vec3::new(s(12 * k + 9), s(12 * k + 10), s(12 * k + 11)) / NT_PER_T
        }),
        residual_rms: out.residual_rms / NT_PER_T,
        iterations: out.iterations,
        converged: out.converged,
        chi2: chi2.map(|chi2| Chi2 { chi2, dof }),
    })
}

/// The magnitude fit's unknowns: C_1's upper triangle (6), C_2..C_4 (27), b_1..b_4 (12, nT), two
/// angles per attitude (v_i = |F| P_i (cos α cos β, sin α cos β, sin β), P_i a rotation taking x̂
/// to the start's direction of v_i, so that every attitude starts at α = β = 0, far from the
/// parametrisation's poles).
struct Magnitude<'a> {
    readings: &'a [[Vec3; 4]],
    magnitude: f64,
    frames: Vec<Mat3>,
}

/// The upper triangle of sensor 1's gain, by parameter index.
const UPPER: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];
const ANGLES: usize = 6 + 27 + 12;

impl Magnitude<'_> {
    fn gain(x: &DVector<f64>, k: usize) -> Mat3 {
        if k == 0 {
            let mut c = Mat3::zeros();
            for (p, &(i, j)) in UPPER.iter().enumerate() {
                c[(i, j)] = x[p];
            }
            c
        } else {
            let o = 6 + 9 * (k - 1);
            Mat3::from_fn(|i, j| x[o + 3 * i + j])
        }
    }

    fn bias(x: &DVector<f64>, k: usize) -> Vec3 {
        let o = 33 + 3 * k;
        Vec3::new(x[o], x[o + 1], x[o + 2])
    }

    /// v_i (nT) and its derivatives by α and β.
    fn field(&self, x: &DVector<f64>, i: usize) -> (Vec3, Vec3, Vec3) {
        let (a, b) = (x[ANGLES + 2 * i], x[ANGLES + 2 * i + 1]);
        let (sa, ca) = a.sin_cos();
        let (sb, cb) = b.sin_cos();
        let p = &self.frames[i];
        let m = self.magnitude;
        (
            p * Vec3::new(ca * cb, sa * cb, sb) * m,
            p * Vec3::new(-sa * cb, ca * cb, 0.0) * m,
            p * Vec3::new(-ca * sb, -sa * sb, cb) * m,
        )
    }
}

impl Residuals for Magnitude<'_> {
    fn n_params(&self) -> usize {
        ANGLES + 2 * self.readings.len()
    }
    fn n_residuals(&self) -> usize {
        12 * self.readings.len()
    }
    fn residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        let gains: [Mat3; 4] = std::array::from_fn(|k| Self::gain(x, k));
        for (i, r) in self.readings.iter().enumerate() {
            let (v, _, _) = self.field(x, i);
            for k in 0..4 {
                let d = gains[k] * v + Self::bias(x, k) - r[k] * NT_PER_T;
                out.fixed_rows_mut::<3>(12 * i + 3 * k).copy_from(&d);
            }
        }
    }
    fn jacobian(&self, x: &DVector<f64>, jac: &mut DMatrix<f64>) {
        let gains: [Mat3; 4] = std::array::from_fn(|k| Self::gain(x, k));
        for i in 0..self.readings.len() {
            let (v, da, db) = self.field(x, i);
            for (k, c) in gains.iter().enumerate() {
                let row = 12 * i + 3 * k;
                if k == 0 {
                    for (p, &(a, j)) in UPPER.iter().enumerate() {
                        jac[(row + a, p)] = v[j];
                    }
                } else {
                    let o = 6 + 9 * (k - 1);
                    for a in 0..3 {
                        for j in 0..3 {
                            jac[(row + a, o + 3 * a + j)] = v[j];
                        }
                    }
                }
                for a in 0..3 {
                    jac[(row + a, 33 + 3 * k + a)] = 1.0;
                }
                jac.fixed_view_mut::<3, 1>(row, ANGLES + 2 * i)
                    .copy_from(&(c * da));
                jac.fixed_view_mut::<3, 1>(row, ANGLES + 2 * i + 1)
                    .copy_from(&(c * db));
            }
        }
    }
}

/// The upper-triangular U with a positive diagonal and U Uᵀ = `p` (p symmetric positive
/// definite): the Cholesky factor of p with rows and columns reversed.
fn upper_factor(p: &Mat3) -> Option<Mat3> {
    let j = Mat3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let l = (j * p * j).cholesky()?.l();
    Some(j * l * j)
}

/// The algebraic ellipsoid through `points` (nT): (y − b)ᵀ A (y − b) = m², returning the bias b
/// and the factor U (upper triangular) with U Uᵀ = A⁻¹, i.e. y = U w + b with |w| = m.
fn ellipsoid(points: &[Vec3], m: f64) -> Option<(Mat3, Vec3)> {
    // yᵀ M y + pᵀ y + q = 0 with M symmetric: ten coefficients, the right singular vector of
    // the smallest singular value; points centred and scaled first for conditioning.
    let n = points.len() as f64;
    let centre = points.iter().sum::<Vec3>() / n;
    let spread = points.iter().map(|p| (p - centre).norm()).sum::<f64>() / n;
    if spread <= 0.0 {
        return None;
    }
    let d = DMatrix::from_fn(points.len(), 10, |i, j| {
        let y = (points[i] - centre) / spread;
        match j {
            0 => y.x * y.x,
            1 => y.y * y.y,
            2 => y.z * y.z,
            3 => 2.0 * y.x * y.y,
            4 => 2.0 * y.x * y.z,
            5 => 2.0 * y.y * y.z,
            6 => y.x,
            7 => y.y,
            8 => y.z,
            _ => 1.0,
        }
    });
    // A flat set of points (turns about one axis: a circle) has no ellipsoid: its spread
    // across the plane is only the noise.
    let cov: Mat3 = points
        .iter()
        .map(|p| (p - centre) * (p - centre).transpose())
        .sum::<Mat3>()
        / n;
    let eig = cov.symmetric_eigenvalues();
    // (The points are finite: the eigenvalues are.)
    if eig.min() <= 1e-6 * eig.max() {
        return None;
    }
    let svd = d.svd(false, true);
    let v_t = svd.v_t?;
    let k = svd.singular_values.imin();
    let c = v_t.row(k);
    let mm = Mat3::new(c[0], c[3], c[4], c[3], c[1], c[5], c[4], c[5], c[2]);
    let p = Vec3::new(c[6], c[7], c[8]);
    let b = -(mm.try_inverse()? * p) * 0.5;
    let rhs = b.dot(&(mm * b)) - c[9];
    let a = mm / rhs; // (y − b)ᵀ a (y − b) = 1 in scaled units
    let p_mat = a.try_inverse()? * (m / spread).powi(2);
    let u = upper_factor(&p_mat)? * spread;
    Some((u, centre + b * spread))
}

/// The rotation S minimising Σ |S a_i − b_i|² (Kabsch).
pub(crate) fn kabsch(a: &[Vec3], b: &[Vec3]) -> Mat3 {
    let h: Mat3 = a.iter().zip(b).map(|(x, y)| x * y.transpose()).sum();
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Mat3::identity();
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    v * Mat3::from_diagonal(&Vec3::new(1.0, 1.0, d)) * u.transpose()
}

/// A rotation taking x̂ to the direction of `v`.
fn frame_of(v: &Vec3) -> Mat3 {
    let x = v.normalize();
    let helper = if x.z.abs() < 0.9 {
        Vec3::z()
    } else {
        Vec3::x()
    };
    let y = helper.cross(&x).normalize();
    let z = x.cross(&y);
    Mat3::from_columns(&[x, y, z])
}

/// Magnitude known: `readings[i]` the four readings (T, sensor frame) at attitude i (unknown)
/// in a uniform field of magnitude `magnitude` (T). C_1 comes out upper triangular with a
/// positive diagonal (the convention that fixes the common rotation).
pub fn calibrate_array_magnitude(
    readings: &[[Vec3; 4]],
    magnitude: f64,
) -> Result<ArrayCalibration, ArrayError> {
    calibrate_array_magnitude_under(readings, magnitude, None)
}

/// [`calibrate_array_magnitude`] weighted by the readings' `noise` when given (its white and
/// common-mode terms; the attitudes are fitted, so their error has no term): generalised least
/// squares, the standard errors from it, and χ² with 12n − 45 − 2n degrees of freedom.
pub fn calibrate_array_magnitude_under(
    readings: &[[Vec3; 4]],
    magnitude: f64,
    noise: Option<&NoiseModel>,
) -> Result<ArrayCalibration, ArrayError> {
    let n = readings.len();
    if !(magnitude.is_finite() && magnitude > 0.0) {
        return Err(ArrayError::BadMagnitude);
    }
    // 45 + 2n unknowns in 12n readings, and ten per sensor for its ellipsoid.
    if n < 12 {
        return Err(ArrayError::TooFew { got: n, need: 12 });
    }
    if !readings
        .iter()
        .flatten()
        .all(|v| v.iter().all(|x| x.is_finite()))
    {
        return Err(ArrayError::NonFinite);
    }
    let m = magnitude * NT_PER_T;
    let mut factors = [(Mat3::identity(), Vec3::zeros()); 4];
    for (k, f) in factors.iter_mut().enumerate() {
        let pts: Vec<Vec3> = readings.iter().map(|r| r[k] * NT_PER_T).collect();
        *f = ellipsoid(&pts, m).ok_or(ArrayError::Flat { sensor: k + 1 })?;
    }
    // What each sensor saw, up to its own rotation; turn sensors 2–4 onto sensor 1.
    let seen = |k: usize| -> Vec<Vec3> {
        let (u, b) = factors[k];
        let inv = u.try_inverse().unwrap_or_else(Mat3::identity);
        readings
            .iter()
            .map(|r| inv * (r[k] * NT_PER_T - b))
            .collect()
    };
    let w1 = seen(0);
    let mut gains = [factors[0].0; 4];
    let mut views = vec![w1.clone()];
    for (k, gain) in gains.iter_mut().enumerate().skip(1) {
        let wk = seen(k);
        let s = kabsch(&wk, &w1);
        *gain = factors[k].0 * s.transpose();
        views.push(wk.iter().map(|w| s * w).collect());
    }
    let frames: Vec<Mat3> = (0..n)
        .map(|i| frame_of(&(views.iter().map(|v| v[i]).sum::<Vec3>() / 4.0)))
        .collect();
    let mut x0 = DVector::zeros(ANGLES + 2 * n);
    for (p, &(i, j)) in UPPER.iter().enumerate() {
        x0[p] = gains[0][(i, j)];
    }
    for (k, g) in gains.iter().enumerate().skip(1) {
        for i in 0..3 {
            for j in 0..3 {
                x0[6 + 9 * (k - 1) + 3 * i + j] = g[(i, j)];
            }
        }
    }
    for (k, f) in factors.iter().enumerate() {
        for a in 0..3 {
            x0[33 + 3 * k + a] = f.1[a];
        }
    }
    let problem = Magnitude {
        readings,
        magnitude: m,
        frames,
    };
    let factors = match noise {
        Some(n) => {
            let n = NoiseModel {
                attitude_sigma: 0.0,
                ..*n
            };
            Some(uniform_factors(readings.iter().copied(), None, &n).ok_or(
                ArrayError::Undetermined("the noise model's Σ is not positive definite"),
            )?)
        }
        None => None,
    };
    let (out, chi2) = least_squares_weighted(&problem, x0, factors.as_deref());
    let dof = problem.n_residuals().saturating_sub(problem.n_params());
    let x = &out.x;
    let std = |p: usize| out.std[p];
    if (0..ANGLES).any(|p| std(p).is_none()) {
        return Err(ArrayError::Undetermined(
            "the attitudes do not turn the gradiometer through enough directions",
        ));
    }
    let s = |p: usize| std(p).unwrap_or(f64::NAN);
    let gains: [Mat3; 4] = std::array::from_fn(|k| Magnitude::gain(x, k));
    let gains_std: [Mat3; 4] = std::array::from_fn(|k| {
        if k == 0 {
            let mut c = Mat3::zeros();
            for (p, &(i, j)) in UPPER.iter().enumerate() {
                c[(i, j)] = s(p);
            }
            c
        } else {
            Mat3::from_fn(|i, j| s(6 + 9 * (k - 1) + 3 * i + j))
        }
    });
    Ok(ArrayCalibration {
        gains,
        gains_std,
        biases: std::array::from_fn(|k| Magnitude::bias(x, k) / NT_PER_T),
        biases_std: std::array::from_fn(|k| {
            Vec3::new(s(33 + 3 * k), s(34 + 3 * k), s(35 + 3 * k)) / NT_PER_T
        }),
        residual_rms: out.residual_rms / NT_PER_T,
        iterations: out.iterations,
        converged: out.converged,
        chi2: chi2.map(|chi2| Chi2 { chi2, dof }),
    })
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use crate::physics::gradiometer::SensorResponse;
    use crate::physics::noise::draw_survey_readings;
    use crate::physics::{CrossGradiometer, FieldModel, Pose};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// Gains within 1 % of the identity (scale, non-orthogonality, misalignment), biases up to
    /// 100 nT.
    fn response(rng: &mut ChaCha8Rng) -> SensorResponse {
        SensorResponse::new(
            std::array::from_fn(|_| {
                Mat3::identity() + Mat3::from_fn(|_, _| rng.random_range(-0.01..0.01))
            }),
            std::array::from_fn(|_| Vec3::from_fn(|_, _| rng.random_range(-100.0..100.0)) * 1e-9),
        )
        .unwrap()
    }

    fn field() -> Vec3 {
        Vec3::new(2.0e-5, -3.0e-6, 4.5e-5)
    }

    /// Readings C_k R_iᵀ F + b_k + σ-noise at each attitude.
    fn readings(
        resp: &SensorResponse,
        poses: &[Pose],
        sigma: f64,
        rng: &mut ChaCha8Rng,
    ) -> (Vec<Vec3>, Vec<[Vec3; 4]>) {
        let fields: Vec<Vec3> = poses
            .iter()
            .map(|p| p.rotation().transpose() * field())
            .collect();
        let r = fields
            .iter()
            .map(|v| {
                std::array::from_fn(|k| {
                    resp.apply(k, v)
                        + Vec3::from_fn(|_, _| {
                            sigma
                                * <StandardNormal as Distribution<f64>>::sample(
                                    &StandardNormal,
                                    rng,
                                )
                        })
                })
            })
            .collect();
        (fields, r)
    }

    /// `n` attitudes, roll and pitch within ±60°, any heading.
    fn attitudes(n: usize, rng: &mut ChaCha8Rng) -> Vec<Pose> {
        (0..n)
            .map(|_| {
                Pose::with_attitude(
                    Vec3::zeros(),
                    [
                        rng.random_range(-60.0..60.0),
                        rng.random_range(-60.0..60.0),
                        rng.random_range(-180.0..180.0),
                    ],
                )
            })
            .collect()
    }

    /// 24 attitudes within ±60° of tilt, σ = 0.1 nT: gains within 5×10⁻⁵, biases within
    /// 0.5 nT; over 200 seeds the errors divided by the standard errors have an RMS near 1.
    #[test]
    fn known_field_recovers_gains_and_biases_with_honest_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (mut sum, mut count) = (0.0, 0);
        for seed in 0..200 {
            let resp = response(&mut rng);
            let poses = attitudes(24, &mut rng);
            let (fields, r) = readings(&resp, &poses, 1e-10, &mut rng);
            let fit = calibrate_array_known_field(&fields, &r).unwrap();
            for k in 0..4 {
                let dg = fit.gains[k] - resp.gain(k);
                let db = fit.biases[k] - resp.bias(k);
                if seed < 20 {
                    assert!(dg.abs().max() < 5e-5, "gain error {}", dg.abs().max());
                    assert!(db.abs().max() < 0.5e-9, "bias error {}", db.abs().max());
                }
                for i in 0..3 {
                    for j in 0..3 {
                        sum += (dg[(i, j)] / fit.gains_std[k][(i, j)]).powi(2);
                    }
                    sum += (db[i] / fit.biases_std[k][i]).powi(2);
                    count += 4;
                }
            }
            assert!(fit.residual_rms < 2e-10 && fit.residual_rms > 0.5e-10);
        }
        let rms = (sum / count as f64).sqrt();
        assert!((0.9..1.1).contains(&rms), "RMS error/std {rms}");
    }

    /// RMS of error/std over gains and over biases, pooled over sensors and entries.
    fn z_rms(fit: &ArrayCalibration, resp: &SensorResponse) -> (f64, f64) {
        let (mut g, mut b) = (0.0, 0.0);
        for k in 0..4 {
            let dg = fit.gains[k] - resp.gain(k);
            let db = fit.biases[k] - resp.bias(k);
            for i in 0..3 {
                for j in 0..3 {
                    g += (dg[(i, j)] / fit.gains_std[k][(i, j)]).powi(2);
                }
                b += (db[i] / fit.biases_std[k][i]).powi(2);
            }
        }
        (g / 36.0, b / 12.0)
    }

    /// The instrument of `resp` in the uniform field, and a survey's noise: σ = 0.1 nT,
    /// σ_c = 0.3 nT, σ_att = 0.01°.
    fn survey_instrument(resp: SensorResponse) -> (CrossGradiometer, FieldModel, NoiseModel) {
        let g = CrossGradiometer::nominal(0.5)
            .unwrap()
            .with_response(Some(resp));
        let uniform = FieldModel {
            dipoles: vec![],
            background: field(),
        };
        let noise = NoiseModel {
            sigma: 0.1e-9,
            sigma_common: 0.3e-9,
            attitude_sigma: 0.01f64.to_radians(),
        };
        (g, uniform, noise)
    }

    /// 24 attitudes within ±60° of tilt, σ = 0.1 nT, σ_c = 0.3 nT, and the reported attitudes
    /// 0.01° off (8 nT across the field, the same on the four sensors; `Pose::turned`): with
    /// the noise model, over 200 draws, the RMS of error/std is within 0.9–1.1 over the gains
    /// and over the biases, and χ²/ν averages 1 within 3 %.
    #[test]
    fn known_field_under_the_whole_noise_model_is_honest() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let resp = response(&mut rng);
        let (g, uniform, noise) = survey_instrument(resp);
        let poses = attitudes(24, &mut rng);
        let draws = 200;
        let (mut gains, mut biases, mut chi2) = (0.0, 0.0, 0.0);
        for _ in 0..draws {
            let (fields, r): (Vec<Vec3>, Vec<[Vec3; 4]>) = poses
                .iter()
                .map(|p| {
                    let (seen, r) = draw_survey_readings(&g, &uniform, p, &noise, &mut rng);
                    (seen.rotation().transpose() * field(), r)
                })
                .unzip();
            let fit = calibrate_array_known_field_under(&fields, &r, Some(&noise)).unwrap();
            let (zg, zb) = z_rms(&fit, &resp);
            gains += zg / draws as f64;
            biases += zb / draws as f64;
            let c = fit.chi2.unwrap();
            chi2 += c.per_dof() / draws as f64;
        }
        let (gains, biases) = (gains.sqrt(), biases.sqrt());
        assert!((0.9..1.1).contains(&gains), "gains: RMS error/std {gains}");
        assert!(
            (0.9..1.1).contains(&biases),
            "biases: RMS error/std {biases}"
        );
        assert!((0.97..1.03).contains(&chi2), "χ²/ν {chi2}");
    }

    /// Magnitude only, 40 attitudes, σ = 0.1 nT and σ_c = 0.3 nT (and an attitude error,
    /// which the fit takes up): the true C_1 upper triangular, so the convention's frame is the
    /// truth's; over 100 draws the RMS of error/std is within 0.85–1.15 over the gains and over
    /// the biases under the noise model, and χ²/ν averages 1 within 5 %.
    #[test]
    fn magnitude_only_under_a_noise_model_is_honest() {
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let r0 = response(&mut rng);
        let mut gains = *r0.gains();
        gains[0] = gains[0].upper_triangle();
        let resp = SensorResponse::new(gains, *r0.biases()).unwrap();
        let (g, uniform, noise) = survey_instrument(resp);
        let poses = any_attitudes(40, &mut rng);
        let draws = 100;
        let (mut zg, mut zb, mut chi2) = (0.0, 0.0, 0.0);
        for _ in 0..draws {
            let r: Vec<[Vec3; 4]> = poses
                .iter()
                .map(|p| draw_survey_readings(&g, &uniform, p, &noise, &mut rng).1)
                .collect();
            let fit = calibrate_array_magnitude_under(&r, field().norm(), Some(&noise)).unwrap();
            for k in 0..4 {
                let dg = fit.gains[k] - resp.gain(k);
                for i in 0..3 {
                    for j in 0..3 {
                        if k == 0 && j < i {
                            assert_eq!(fit.gains_std[k][(i, j)], 0.0);
                        } else {
                            zg += (dg[(i, j)] / fit.gains_std[k][(i, j)]).powi(2)
                                / (33 * draws) as f64;
                        }
                    }
                    let db = fit.biases[k][i] - resp.bias(k)[i];
                    zb += (db / fit.biases_std[k][i]).powi(2) / (12 * draws) as f64;
                }
            }
            let c = fit.chi2.unwrap();
            chi2 += c.per_dof() / draws as f64;
        }
        let (zg, zb) = (zg.sqrt(), zb.sqrt());
        assert!((0.85..1.15).contains(&zg), "gains: RMS error/std {zg}");
        assert!((0.85..1.15).contains(&zb), "biases: RMS error/std {zb}");
        assert!((0.95..1.05).contains(&chi2), "χ²/ν {chi2}");
    }

    /// Exact readings: the fit is exact; headings only (level): refused, naming the vertical;
    /// four attitudes: too few.
    #[test]
    fn known_field_is_exact_noise_free_and_refuses_level_turns() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let resp = response(&mut rng);
        let poses = attitudes(8, &mut rng);
        let (fields, r) = readings(&resp, &poses, 0.0, &mut rng);
        let fit = calibrate_array_known_field(&fields, &r).unwrap();
        for k in 0..4 {
            assert!((fit.gains[k] - resp.gain(k)).abs().max() < 1e-12);
            assert!((fit.biases[k] - resp.bias(k)).abs().max() < 1e-18);
        }
        let level: Vec<Pose> = (0..12)
            .map(|i| Pose::new(Vec3::zeros(), 30.0 * i as f64))
            .collect();
        let (fields, r) = readings(&resp, &level, 1e-10, &mut rng);
        match calibrate_array_known_field(&fields, &r) {
            Err(ArrayError::Unvaried(d)) => assert!(d[2].abs() > 0.999, "{d:?}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(
            calibrate_array_known_field(&fields[..4], &r[..4]),
            Err(ArrayError::TooFew { got: 4, need: 5 })
        );
    }

    /// Uniformly random attitudes.
    fn any_attitudes(n: usize, rng: &mut ChaCha8Rng) -> Vec<Pose> {
        (0..n)
            .map(|_| {
                let pitch = (rng.random_range(-1.0..1.0f64)).asin().to_degrees();
                Pose::with_attitude(
                    Vec3::zeros(),
                    [
                        rng.random_range(-180.0..180.0),
                        pitch,
                        rng.random_range(-180.0..180.0),
                    ],
                )
            })
            .collect()
    }

    /// Magnitude only, 60 attitudes, σ = 0.1 nT: what the convention does not touch —
    /// C_k C_kᵀ, C_j C_1⁻¹ — within 2×10⁻⁴, biases within 2 nT; C_1 upper triangular.
    #[test]
    fn magnitude_only_recovers_the_response_up_to_one_rotation() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..5 {
            let resp = response(&mut rng);
            let poses = any_attitudes(60, &mut rng);
            let (_, r) = readings(&resp, &poses, 1e-10, &mut rng);
            let fit = calibrate_array_magnitude(&r, field().norm()).unwrap();
            assert!(fit.converged);
            let g = &fit.gains;
            assert!(g[0][(1, 0)] == 0.0 && g[0][(2, 0)] == 0.0 && g[0][(2, 1)] == 0.0);
            assert!((0..3).all(|i| g[0][(i, i)] > 0.0));
            let c1_inv = g[0].try_inverse().unwrap();
            let t1_inv = resp.gain(0).try_inverse().unwrap();
            for k in 0..4 {
                let cct = g[k] * g[k].transpose() - resp.gain(k) * resp.gain(k).transpose();
                assert!(
                    cct.abs().max() < 2e-4,
                    "C{k}C{k}ᵀ off by {}",
                    cct.abs().max()
                );
                let rel = g[k] * c1_inv - resp.gain(k) * t1_inv;
                assert!(
                    rel.abs().max() < 2e-4,
                    "C{k}C1⁻¹ off by {}",
                    rel.abs().max()
                );
                let db = (fit.biases[k] - resp.bias(k)).abs().max();
                assert!(db < 2e-9, "bias {k} off by {db}");
                // The standard errors are of the size the errors are.
                assert!(fit.biases_std[k].max() < 1e-9 && fit.biases_std[k].min() > 0.0);
            }
            assert!(fit.residual_rms < 1.5e-10);
        }
    }

    /// Turns about one axis put every reading on a circle: refused, naming the sensor.
    #[test]
    fn magnitude_only_refuses_a_flat_set_of_attitudes() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let resp = response(&mut rng);
        let level: Vec<Pose> = (0..24)
            .map(|i| Pose::new(Vec3::zeros(), 15.0 * i as f64))
            .collect();
        let (_, r) = readings(&resp, &level, 1e-10, &mut rng);
        assert_eq!(
            calibrate_array_magnitude(&r, field().norm()),
            Err(ArrayError::Flat { sensor: 1 })
        );
        assert_eq!(
            calibrate_array_magnitude(&r[..5], field().norm()),
            Err(ArrayError::TooFew { got: 5, need: 12 })
        );
        assert_eq!(
            calibrate_array_magnitude(&r, f64::NAN),
            Err(ArrayError::BadMagnitude)
        );
    }
}
