//! How far to trust an Euler estimate: the first-order propagation of independent reading
//! noise through Eq 4–6 (and through the first-order offset correction where it applies).
//!
//! Model: every one of the twelve readings (sensor k, axis a, gradiometer frame) carries
//! independent noise of standard deviation σ (T). The tensor t and the centre field b that
//! Euler uses are linear in the readings (Eq 4, the mean of the four sensors, the correction's
//! 6×6 inverse and −tᵀδ̄ are all linear), so a change dx_j of reading j moves them by
//! dx_j·(T_j, β_j), with (T_j, β_j) the image of a unit reading. From t r = −3 b (Eq 5):
//!
//!   dr/dx_j = w_j = −t⁻¹ (T_j r + 3 β_j)
//!
//! and from Eq 6, M = κ |r| (3 r (r·b) − 2 |r|² b), κ = 2π/μ0:
//!
//!   dM/dx_j = (r·w_j)/|r|² M + κ|r| (3(r·b) w_j + 3(b·w_j) r − 4(r·w_j) b
//!             + 3(r·β_j) r − 2|r|² β_j).
//!
//! The covariance of (r, M) is σ² Σ_j (w_j, dM_j)(w_j, dM_j)ᵀ. The source sits at c − R r and its
//! world moment is R M, so the world covariances are R Σ Rᵀ. This is exact to first order in
//! σ; it is honest (error/std has an RMS of 1 over noise draws) while the noise moves r by a
//! small fraction of |r| — the regime where an estimate is worth having at all.

use super::euler::{EulerSolution, FirstOrderCorrection, TWO_PI_OVER_MU0};
use super::gradiometer::SensorResponse;
use super::noise::SampleCovariance;
use super::{Mat3, Vec3};

/// The images (T_j, β_j) of the twelve unit readings, j = 3k + a (sensor k, axis a), through
/// the linear map that makes Euler's tensor (T/m per T) and centre field (T per T) from the
/// raw readings, gradiometer frame: the sensors' response undone (a unit raw reading is the
/// column a of C_k⁻¹ in the field sensor k saw; the bias is a constant and drops out), then
/// Eq 4 with the offset correction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReadingImages {
    pub tensor: [Mat3; 12],
    pub field: [Vec3; 12],
}

impl ReadingImages {
    /// The images through `response` (`None`: ideal sensors) and `correction` (the identity
    /// correction gives the plain Eq 4 map).
    pub fn new(correction: &FirstOrderCorrection, response: Option<&SensorResponse>) -> Self {
        let mut tensor = [Mat3::zeros(); 12];
        let mut field = [Vec3::zeros(); 12];
        for j in 0..12 {
            let mut unit = [Vec3::zeros(); 4];
            let (k, a) = (j / 3, j % 3);
            unit[k] = match response {
                Some(r) => r.inverse_gain(k).column(a).into(),
                None => Vec3::ith(a, 1.0),
            };
            let (t, b) = correction.apply(&unit);
            tensor[j] = t;
            field[j] = b;
        }
        Self { tensor, field }
    }
}

/// Covariances of an Euler estimate, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerCovariance {
    /// Of the source position, m².
    pub position: Mat3,
    /// Of the moment, (A·m²)².
    pub moment: Mat3,
}

impl EulerCovariance {
    /// Standard errors of the position, m (the square roots of the diagonal).
    pub fn position_std(&self) -> Vec3 {
        self.position.diagonal().map(f64::sqrt)
    }

    /// Standard errors of the moment, A·m².
    pub fn moment_std(&self) -> Vec3 {
        self.moment.diagonal().map(f64::sqrt)
    }

    /// The predicted 1-σ position error √trace, m.
    pub fn position_error(&self) -> f64 {
        self.position.trace().sqrt()
    }
}

/// The 6×12 derivative of Euler's (r, M) (m, A·m², gradiometer frame) with respect to the
/// twelve readings (T), at the solution `sol` of tensor `t` (T/m) and field `b` (T), by the
/// equations of the module docs. `None` when t cannot be inverted.
pub fn euler_jacobian(
    images: &ReadingImages,
    t: &Mat3,
    b: &Vec3,
    sol: &EulerSolution,
) -> Option<nalgebra::SMatrix<f64, 6, 12>> {
    let inv = t.try_inverse()?;
    let r = sol.offset;
    let m = sol.moment;
    let r2 = r.norm_squared();
    let kr = TWO_PI_OVER_MU0 * r2.sqrt();
    let rb = r.dot(b);
    let mut j = nalgebra::SMatrix::<f64, 6, 12>::zeros();
    for (col, (tj, bj)) in images.tensor.iter().zip(&images.field).enumerate() {
        let w = -(inv * (tj * r + bj * 3.0));
        let rw = r.dot(&w);
        let dm = m * (rw / r2)
            + (w * (3.0 * rb) + r * (3.0 * b.dot(&w)) - b * (4.0 * rw) + r * (3.0 * r.dot(bj))
                - bj * (2.0 * r2))
                * kr;
        j.fixed_view_mut::<3, 1>(0, col).copy_from(&w);
        j.fixed_view_mut::<3, 1>(3, col).copy_from(&dm);
    }
    Some(j)
}

/// The world-frame covariances of an Euler estimate at a station of rotation `rot`
/// (gradiometer to world) when each reading has independent noise σ (`sigma`, T).
pub fn euler_covariance(
    images: &ReadingImages,
    t: &Mat3,
    b: &Vec3,
    sol: &EulerSolution,
    rot: &Mat3,
    sigma: f64,
) -> Option<EulerCovariance> {
    let j = euler_jacobian(images, t, b, sol)?;
    let c = j * j.transpose() * (sigma * sigma);
    let world = |m: Mat3| rot * m * rot.transpose();
    Some(EulerCovariance {
        position: world(c.fixed_view::<3, 3>(0, 0).into()),
        moment: world(c.fixed_view::<3, 3>(3, 3).into()),
    })
}

/// The world-frame covariances of an Euler estimate (as [`euler_covariance`]) when the readings'
/// noise is a sample's whole noise model `noise` (T², [`SampleCovariance`]: white, common-mode
/// and the attitude error with its lever arm): J Σ Jᵀ = σ² J Jᵀ + (J U)(J U)ᵀ.
pub fn euler_covariance_under(
    images: &ReadingImages,
    t: &Mat3,
    b: &Vec3,
    sol: &EulerSolution,
    rot: &Mat3,
    noise: &SampleCovariance,
) -> Option<EulerCovariance> {
    let j = euler_jacobian(images, t, b, sol)?;
    let (sigma2, u) = noise.low_rank();
    let ju = j * u;
    let c = j * j.transpose() * sigma2 + ju * ju.transpose();
    let world = |m: Mat3| rot * m * rot.transpose();
    Some(EulerCovariance {
        position: world(c.fixed_view::<3, 3>(0, 0).into()),
        moment: world(c.fixed_view::<3, 3>(3, 3).into()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::euler::{OffsetHandling, SourceEstimate, euler, euler_at};
    use crate::physics::{CrossGradiometer, Dipole, FieldModel, Pose};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn scene() -> FieldModel {
        FieldModel::single(Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6)))
    }

    fn offsets() -> CrossGradiometer {
        CrossGradiometer::new(
            0.5,
            [
                Vec3::new(0.005, 0.001, -0.002),
                Vec3::new(0.0, -0.003, 0.001),
                Vec3::new(-0.002, 0.0, 0.004),
                Vec3::new(0.001, 0.002, 0.0),
            ],
        )
        .unwrap()
    }

    /// The Jacobian against central finite differences of Euler itself (the correction
    /// applied to perturbed readings, then Eq 5–6).
    #[test]
    fn the_jacobian_is_euler_differentiated() {
        for g in [CrossGradiometer::nominal(0.5).unwrap(), offsets()] {
            let corr = FirstOrderCorrection::new(&g).unwrap();
            let images = ReadingImages::new(&corr, None);
            let pose = Pose::new(Vec3::new(-120.0, 20.0, 100.0), 0.0);
            let x = g.readings(&scene(), &pose).unwrap();
            let solve = |x: &[Vec3; 4]| {
                let (t, b) = corr.apply(x);
                (t, b, euler(&t, &b).unwrap())
            };
            let (t, b, sol) = solve(&x);
            let jac = euler_jacobian(&images, &t, &b, &sol).unwrap();
            let step = 1e-12; // T: a pT on readings of µT
            for col in 0..12 {
                let mut up = x;
                let mut down = x;
                up[col / 3][col % 3] += step;
                down[col / 3][col % 3] -= step;
                let (_, _, a) = solve(&up);
                let (_, _, z) = solve(&down);
                let dr = (a.offset - z.offset) / (2.0 * step);
                let dm = (a.moment - z.moment) / (2.0 * step);
                let jr: Vec3 = jac.fixed_view::<3, 1>(0, col).into();
                let jm: Vec3 = jac.fixed_view::<3, 1>(3, col).into();
                assert!((dr - jr).norm() <= 1e-5 * jr.norm(), "{col}: {dr} vs {jr}");
                assert!((dm - jm).norm() <= 1e-5 * jm.norm(), "{col}: {dm} vs {jm}");
            }
        }
    }

    /// Over many noise draws the spread of Euler's estimate is the predicted one: per axis,
    /// (estimate − noise-free estimate)/std has an RMS near 1, and the empirical covariance
    /// matches the predicted one.
    #[test]
    fn the_covariance_is_the_spread_over_noise_draws() {
        let g = offsets();
        let corr = FirstOrderCorrection::new(&g).unwrap();
        let images = ReadingImages::new(&corr, None);
        let sigma = 50e-12; // 50 pT
        let pose = Pose::new(Vec3::new(-200.0, 20.0, 100.0), 35.0);
        let rot = pose.rotation();
        let clean = g.readings(&scene(), &pose).unwrap();
        let locate = |x: &[Vec3; 4]| {
            let (sol, _) = euler_at(
                &g,
                &pose,
                &rot,
                x,
                &Vec3::zeros(),
                OffsetHandling::FirstOrder(&corr),
            )
            .unwrap();
            SourceEstimate::from_euler_rotated(&sol, &pose, &rot)
        };
        let (t, b) = corr.apply(&clean);
        let sol = euler(&t, &b).unwrap();
        let cov = euler_covariance(&images, &t, &b, &sol, &rot, sigma).unwrap();
        let truth = locate(&clean);
        let mut rng = ChaCha8Rng::seed_from_u64(20201290);
        let normal = Normal::new(0.0, sigma).unwrap();
        let n = 2000;
        let mut sum = Mat3::zeros();
        let mut msum = Vec3::zeros();
        for _ in 0..n {
            let mut x = clean;
            for v in &mut x {
                for c in v.iter_mut() {
                    *c += normal.sample(&mut rng);
                }
            }
            let e = locate(&x);
            let d = e.position - truth.position;
            sum += d * d.transpose();
            let dm = e.moment - truth.moment;
            msum += dm.component_mul(&dm);
        }
        let empirical = sum / n as f64;
        let std = cov.position_std();
        let mstd = cov.moment_std();
        for i in 0..3 {
            let ratio = empirical[(i, i)].sqrt() / std[i];
            assert!(
                (0.9..1.1).contains(&ratio),
                "axis {i}: RMS error/std {ratio}"
            );
            let mratio = (msum[i] / n as f64).sqrt() / mstd[i];
            assert!((0.9..1.1).contains(&mratio), "moment axis {i}: {mratio}");
        }
        // The whole matrix, in the norm of the predicted one.
        let scale = cov.position.norm();
        assert!(
            (empirical - cov.position).norm() <= 0.1 * scale,
            "{empirical} vs {}",
            cov.position
        );
        // Not a trivial spread: the position moves by metres at 50 pT this far out.
        assert!(cov.position_error() > 0.05, "{}", cov.position_error());
    }

    /// With the Earth's field and an INS attitude error, Euler's spread over draws (the
    /// gradiometer really turned by δ ~ N(0, σ_att²) per axis, white noise on top; the known
    /// background taken out with the reported attitude) is the one the full noise model
    /// predicts, and several times the one white noise alone would.
    #[test]
    fn the_attitude_error_s_spread_is_the_noise_model_s() {
        use crate::physics::noise::{NoiseModel, SampleCovariance, attitude_jacobian_at};
        use nalgebra::Rotation3;
        let g = offsets();
        let corr = FirstOrderCorrection::new(&g).unwrap();
        let images = ReadingImages::new(&corr, None);
        let earth = Vec3::new(2.1e-5, 1.5e-6, -4.4e-5);
        let model = FieldModel {
            background: earth,
            ..scene()
        };
        let pose = Pose::with_attitude(Vec3::new(-40.0, 20.0, 60.0), [3.0, -4.0, 35.0]);
        let rot = pose.rotation();
        let noise = NoiseModel {
            sigma: 0.02e-9,
            sigma_common: 0.0,
            attitude_sigma: 0.01_f64.to_radians(),
        };
        let cov_noise =
            SampleCovariance::new(&noise, &attitude_jacobian_at(&g, &model, &pose).unwrap())
                .unwrap();
        let clean = g.readings(&model, &pose).unwrap();
        let locate = |x: &[Vec3; 4]| {
            let (sol, _) = euler_at(
                &g,
                &pose,
                &rot,
                x,
                &earth,
                OffsetHandling::FirstOrder(&corr),
            )
            .unwrap();
            SourceEstimate::from_euler_rotated(&sol, &pose, &rot)
        };
        let truth = locate(&clean);
        let (t, b) = corr.apply(&clean);
        let sol = euler(&t, &(b - rot.transpose() * earth)).unwrap();
        let b_anomaly = b - rot.transpose() * earth;
        let full = euler_covariance_under(&images, &t, &b_anomaly, &sol, &rot, &cov_noise).unwrap();
        let white = euler_covariance(&images, &t, &b_anomaly, &sol, &rot, noise.sigma).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(26);
        let unit = Normal::new(0.0, 1.0).unwrap();
        let n = 2000;
        let mut sum = Vec3::zeros();
        for _ in 0..n {
            let d = Vec3::from_fn(|_, _| unit.sample(&mut rng) * noise.attitude_sigma);
            let turned = rot * Rotation3::new(d).matrix();
            let mut x: [Vec3; 4] = std::array::from_fn(|k| {
                turned.transpose() * model.field(&(pose.centre + turned * g.sensor_position(k)))
            });
            for v in &mut x {
                for c in v.iter_mut() {
                    *c += unit.sample(&mut rng) * noise.sigma;
                }
            }
            let e = locate(&x).position - truth.position;
            sum += e.component_mul(&e);
        }
        let (std_full, std_white) = (full.position_std(), white.position_std());
        for i in 0..3 {
            let rms = (sum[i] / n as f64).sqrt();
            let ratio = rms / std_full[i];
            assert!(
                (0.9..1.1).contains(&ratio),
                "axis {i}: RMS error/std {ratio}"
            );
            assert!(
                rms / std_white[i] > 3.0,
                "axis {i}: white noise alone explains it"
            );
        }
    }
}
