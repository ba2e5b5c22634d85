//! The noise of one sample's twelve readings as a real survey has it (PHYSICS.md, "A real
//! survey"): each axis's own noise σ, a common-mode noise σ_c the same on the four sensors
//! (platform noise; a known background's uncertainty), and the INS attitude error σ_att, which
//! moves every reading at once and, through the lever arm, each sensor differently.
//!
//! Units and frames: readings T, sensor frame (s1..s4, x y z each: index 3k + i); the attitude
//! error δ rad, gradiometer frame, R_true = R̂·exp(\[δ\]×) with R̂ the reported attitude. To first
//! order sensor k's reading moves by J_k δ,
//!
//!   J_k = C_k ( \[v_k\]× − R̂ᵀ G(p_k) R̂ \[s_k\]× ),   v_k = R̂ᵀ B(p_k),
//!
//! B the whole field (the Earth's included) and G its gradient at the sensor p_k, s_k the
//! sensor's place in the gradiometer frame (offsets included), C_k its gain. The first term is
//! common-mode, about |B|·σ_att on every sensor (8.6 nT at 49,000 nT and 0.01°); the second,
//! the lever arm, is what a tensor sees. The readings' covariance is
//!
//!   Σ = σ² I₁₂ + σ_c² (1₄1₄ᵀ ⊗ I₃) + σ_att² J Jᵀ = σ² I₁₂ + U Uᵀ,
//!   U = [σ_c (I₃; I₃; I₃; I₃) | σ_att J]   (12 × 6),
//!
//! inverted by Woodbury: Σ⁻¹ = σ⁻² (I − U (σ² I₆ + UᵀU)⁻¹ Uᵀ). A fit with p parameters to n
//! readings whose model is right has a weighted residual rᵀΣ⁻¹r distributed as χ² with
//! ν = n − p; [`chi2_p_value`] is the probability of a larger one.

use nalgebra::{Cholesky, SMatrix, SVector, U6};
use statrs::distribution::{ChiSquared, ContinuousCDF};

use super::gradiometer::tensor_from_readings;
use super::{CrossGradiometer, FieldModel, Mat3, PhysicsError, Pose, Readings, Vec3};

/// Twelve readings s1..s4 (x, y, z each), T, sensor frame.
pub type Vec12 = SVector<f64, 12>;
/// A 12 × 12 matrix over the twelve readings.
pub type Mat12 = SMatrix<f64, 12, 12>;
/// How the twelve readings move per radian of attitude error (gradiometer frame), T/rad.
pub type AttitudeJacobian = SMatrix<f64, 12, 3>;

/// What the noise of a sample's readings is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseModel {
    /// σ, T: independent on each axis of each sensor. Must be > 0.
    pub sigma: f64,
    /// σ_c, T, per axis: the same draw on the four sensors.
    pub sigma_common: f64,
    /// σ_att, rad, per axis of the gradiometer frame: the reported attitude's error.
    pub attitude_sigma: f64,
}

impl NoiseModel {
    /// White noise σ (T) alone.
    pub fn white(sigma: f64) -> Self {
        Self {
            sigma,
            sigma_common: 0.0,
            attitude_sigma: 0.0,
        }
    }
}

/// \[a\]×, the cross-product matrix: \[a\]× b = a × b.
fn cross(a: &Vec3) -> Mat3 {
    Mat3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// J from what each sensor sees, gradiometer frame: `fields[k]` = R̂ᵀB(p_k) (T),
/// `gradients[k]` = R̂ᵀG(p_k)R̂ (T/m), `sensors[k]` = s_k + δ_k (m), `gains[k]` = C_k (none:
/// ideal sensors). From readings alone, `fields` are the readings with the response undone and
/// every `gradients[k]` the measured tensor.
pub fn attitude_jacobian(
    fields: &[Vec3; 4],
    gradients: &[Mat3; 4],
    sensors: &[Vec3; 4],
    gains: Option<&[Mat3; 4]>,
) -> AttitudeJacobian {
    let mut j = AttitudeJacobian::zeros();
    for k in 0..4 {
        let jk = cross(&fields[k]) - gradients[k] * cross(&sensors[k]);
        let jk = match gains {
            Some(c) => c[k] * jk,
            None => jk,
        };
        j.fixed_view_mut::<3, 3>(3 * k, 0).copy_from(&jk);
    }
    j
}

/// J of `gradiometer` at the reported `pose` in `model`'s field (the truth, as `simulate` knows
/// it).
pub fn attitude_jacobian_at(
    gradiometer: &CrossGradiometer,
    model: &FieldModel,
    pose: &Pose,
) -> Result<AttitudeJacobian, PhysicsError> {
    pose.check()?;
    let r = pose.rotation();
    let world = gradiometer.sensor_positions_rotated(pose, &r);
    let fields = world.map(|p| r.transpose() * model.field(&p));
    let gradients = world.map(|p| r.transpose() * model.gradient(&p) * r);
    let sensors: [Vec3; 4] = std::array::from_fn(|k| gradiometer.sensor_position(k));
    let gains = gradiometer.response().map(|resp| resp.gains());
    Ok(attitude_jacobian(&fields, &gradients, &sensors, gains))
}

/// Σ of one sample's (or rotation's) twelve readings under `noise`, the attitude term from what
/// the sensors saw (`seen`: T, the response undone, gradiometer frame) and the tensor there
/// (`tensor`, T/m, gradiometer frame). `None` as [`SampleCovariance::new`].
pub fn covariance_seen(
    gradiometer: &CrossGradiometer,
    seen: &Readings,
    tensor: &Mat3,
    noise: &NoiseModel,
) -> Option<SampleCovariance> {
    let sensors: [Vec3; 4] = std::array::from_fn(|k| gradiometer.sensor_position(k));
    let gains = gradiometer.response().map(|r| r.gains());
    let jacobian = attitude_jacobian(seen, &[*tensor; 4], &sensors, gains);
    SampleCovariance::new(noise, &jacobian)
}

/// [`covariance_seen`] from the readings alone (T, sensor frame): the response undone, the
/// tensor of their differences on the nominal cross (Eq 4).
pub fn covariance_from_readings(
    gradiometer: &CrossGradiometer,
    readings: &Readings,
    noise: &NoiseModel,
) -> Option<SampleCovariance> {
    let seen = gradiometer.undo_response(readings);
    let tensor = tensor_from_readings(&seen, gradiometer.half_baseline());
    covariance_seen(gradiometer, &seen, &tensor, noise)
}

/// [`covariance_from_readings`] with the lever arm's gradient at each sensor from a model of
/// the sources near it (`sources`, world; its background, uniform, has no gradient), at the
/// reported `pose`: in the gradiometer frame
///
///   G_k = R̂ᵀ G_m(p_k) R̂ + (T − T_m),
///
/// G_m the model's gradient at sensor k's world position p_k = c + R̂ s_k (T/m), T the tensor
/// of the readings' differences (Eq 4, the response undone) and T_m that of the model's fields
/// at the same four positions: the model gives how the gradient varies across the cross (at
/// 2.3 m from a dipole, tens of percent over the arms), the readings what it leaves out. Without
/// sources, or where the model cannot be evaluated (a sensor on a source), this is
/// [`covariance_from_readings`]. `None` as [`SampleCovariance::new`].
pub fn covariance_modelled(
    gradiometer: &CrossGradiometer,
    pose: &Pose,
    readings: &Readings,
    sources: &FieldModel,
    noise: &NoiseModel,
) -> Option<SampleCovariance> {
    let seen = gradiometer.undo_response(readings);
    let h = gradiometer.half_baseline();
    let tensor = tensor_from_readings(&seen, h);
    let r = pose.rotation();
    let world = gradiometer.sensor_positions_rotated(pose, &r);
    let model_fields: Readings = world.map(|p| r.transpose() * sources.field(&p));
    let model_gradients = world.map(|p| r.transpose() * sources.gradient(&p) * r);
    let left = tensor - tensor_from_readings(&model_fields, h);
    let gradients: [Mat3; 4] = std::array::from_fn(|k| model_gradients[k] + left);
    let sensors: [Vec3; 4] = std::array::from_fn(|k| gradiometer.sensor_position(k));
    let gains = gradiometer.response().map(|resp| resp.gains());
    if !gradients.iter().all(|g| g.iter().all(|x| x.is_finite())) {
        return covariance_seen(gradiometer, &seen, &tensor, noise);
    }
    SampleCovariance::new(
        noise,
        &attitude_jacobian(&seen, &gradients, &sensors, gains),
    )
}

/// Whether the gradient's variation across the cross under `sources` (world) moves the
/// differential part of one sample's Σ by more than 1 % of σ², at the reported `pose`: with
/// a = σ_att ρ ‖G_m(c)‖_F and b = σ_att ρ max_k ‖G_m(p_k) − G_m(c)‖_F (T; ρ the largest sensor
/// radius, m), the lever arm's term in Σ is about a² and what one tensor misses of it about
/// 2ab + b². Below that, [`covariance_from_readings`] is [`covariance_modelled`] to a small
/// part of χ²'s own spread over a window. A model that cannot be evaluated there matters.
pub fn lever_arm_matters(
    gradiometer: &CrossGradiometer,
    pose: &Pose,
    sources: &FieldModel,
    noise: &NoiseModel,
) -> bool {
    let radius = (0..4)
        .map(|k| gradiometer.sensor_position(k).norm())
        .fold(0.0, f64::max);
    let scale = noise.attitude_sigma * radius;
    let centre = sources.gradient(&pose.centre);
    let spread = gradiometer
        .sensor_world_positions(pose)
        .iter()
        .map(|p| (sources.gradient(p) - centre).norm())
        .fold(0.0, f64::max);
    let (a, b) = (scale * centre.norm(), scale * spread);
    let change = 2.0 * a * b + b * b;
    // A change that is not a number matters.
    change > 0.01 * noise.sigma * noise.sigma || change.is_nan()
}

/// One sample's Σ (T², over the twelve readings) in the form σ² I + U Uᵀ, with what Woodbury
/// needs to apply Σ⁻¹.
#[derive(Debug, Clone)]
pub struct SampleCovariance {
    sigma2: f64,
    u: SMatrix<f64, 12, 6>,
    /// σ² I₆ + UᵀU, factored.
    inner: Cholesky<f64, U6>,
}

impl SampleCovariance {
    /// Σ of `noise` with the attitude Jacobian `jacobian` (T/rad). `None` when σ is not a
    /// positive finite number or a term is not finite.
    pub fn new(noise: &NoiseModel, jacobian: &AttitudeJacobian) -> Option<Self> {
        let ok = |x: f64| x.is_finite() && x >= 0.0;
        let valid = noise.sigma.is_finite()
            && noise.sigma > 0.0
            && ok(noise.sigma_common)
            && ok(noise.attitude_sigma);
        if !valid {
            return None;
        }
        let mut u = SMatrix::<f64, 12, 6>::zeros();
        for k in 0..4 {
            for i in 0..3 {
                u[(3 * k + i, i)] = noise.sigma_common;
            }
        }
        u.fixed_view_mut::<12, 3>(0, 3)
            .copy_from(&(jacobian * noise.attitude_sigma));
        if !u.iter().all(|x| x.is_finite()) {
            return None;
        }
        let sigma2 = noise.sigma * noise.sigma;
        let inner = Cholesky::new(SMatrix::<f64, 6, 6>::identity() * sigma2 + u.transpose() * u)?;
        Some(Self { sigma2, u, inner })
    }

    /// σ, T: the white term.
    pub fn sigma(&self) -> f64 {
        self.sigma2.sqrt()
    }

    /// Σ as a matrix, T².
    pub fn dense(&self) -> Mat12 {
        Mat12::identity() * self.sigma2 + self.u * self.u.transpose()
    }

    /// σ² (T²) and U (12 × 6, T) of Σ = σ² I + U Uᵀ: a covariance propagated through a linear
    /// map J is σ² J Jᵀ + (J U)(J U)ᵀ.
    pub fn low_rank(&self) -> (f64, &SMatrix<f64, 12, 6>) {
        (self.sigma2, &self.u)
    }

    /// Σ⁻¹ v (v in T; the answer in T⁻¹), by Woodbury.
    pub fn solve(&self, v: &Vec12) -> Vec12 {
        let w = self.inner.solve(&(self.u.transpose() * v));
        (v - self.u * w) / self.sigma2
    }

    /// vᵀ Σ⁻¹ v: the weighted square of a residual v (T), dimensionless.
    pub fn weighted_square(&self, v: &Vec12) -> f64 {
        v.dot(&self.solve(v))
    }
}

/// A fit's χ² = rᵀΣ⁻¹r of its weighted residuals r and its degrees of freedom ν (residuals
/// less fitted parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chi2 {
    pub chi2: f64,
    pub dof: usize,
}

impl Chi2 {
    /// 1 − F(χ²; ν) ([`chi2_p_value`]).
    pub fn p_value(&self) -> Option<f64> {
        chi2_p_value(self.chi2, self.dof)
    }

    /// χ²/ν (NaN without degrees of freedom).
    pub fn per_dof(&self) -> f64 {
        self.chi2 / self.dof as f64
    }
}

/// The probability that χ² with `dof` degrees of freedom exceeds `chi2` (the p-value of a
/// weighted residual `chi2` = rᵀΣ⁻¹r). `None` without degrees of freedom or for a χ² that is not
/// a finite number ≥ 0.
pub fn chi2_p_value(chi2: f64, dof: usize) -> Option<f64> {
    if dof == 0 || !(chi2.is_finite() && chi2 >= 0.0) {
        return None;
    }
    let d = ChiSquared::new(dof as f64).ok()?;
    Some(d.sf(chi2))
}

/// Readings as a real survey draws them, for tests: `gradiometer` at the true `pose` in
/// `model`'s field with white noise σ on every axis and a common-mode draw σ_c shared by the
/// four sensors, and the attitude reported turned by δ ~ N(0, σ_att²) per axis
/// ([`Pose::turned`]). Returns the reported pose and the readings (T, sensor frame).
#[cfg(test)]
pub(crate) fn draw_survey_readings(
    gradiometer: &CrossGradiometer,
    model: &FieldModel,
    pose: &Pose,
    noise: &NoiseModel,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> (Pose, Readings) {
    use rand_distr::{Distribution, StandardNormal};
    let mut gauss = |s: f64| {
        Vec3::from_fn(|_, _| {
            let z: f64 = StandardNormal.sample(rng);
            s * z
        })
    };
    let clean = gradiometer
        .readings(model, pose)
        .expect("a pose away from the sources");
    let common = gauss(noise.sigma_common);
    let readings = clean.map(|r| r + common + gauss(noise.sigma));
    (pose.turned(&gauss(noise.attitude_sigma)), readings)
}

/// [`draw_survey_readings`] as one rotation of a calibration's dataset: the reported attitude
/// and the readings.
#[cfg(test)]
pub(crate) fn draw_rotation(
    gradiometer: &CrossGradiometer,
    model: &FieldModel,
    pose: &Pose,
    noise: &NoiseModel,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> super::Rotation {
    let (seen, readings) = draw_survey_readings(gradiometer, model, pose, noise, rng);
    super::Rotation {
        heading_deg: seen.heading_deg,
        roll_deg: seen.roll_deg,
        pitch_deg: seen.pitch_deg,
        readings,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::Dipole;
    use nalgebra::Rotation3;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// The Earth's field of PHYSICS.md's example, T, world.
    const EARTH: [f64; 3] = [2.1e-5, 1.5e-6, -4.4e-5];

    fn scene() -> (CrossGradiometer, FieldModel, Pose) {
        let g = CrossGradiometer::new(
            0.5,
            [
                Vec3::new(0.004, -0.002, 0.001),
                Vec3::zeros(),
                Vec3::new(0.0, 0.003, -0.002),
                Vec3::zeros(),
            ],
        )
        .unwrap();
        let model = FieldModel {
            dipoles: vec![Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6))],
            background: Vec3::from(EARTH),
        };
        let pose = Pose::with_attitude(Vec3::new(30.0, 20.0, 60.0), [8.0, -5.0, 37.0]);
        (g, model, pose)
    }

    /// The twelve readings of `g` turned to `r` (gradiometer to world) at `centre`, from the
    /// forward model written out: Rᵀ B(c + R s_k) for ideal sensors.
    fn readings_turned(g: &CrossGradiometer, model: &FieldModel, centre: &Vec3, r: &Mat3) -> Vec12 {
        let mut out = Vec12::zeros();
        for k in 0..4 {
            let b = r.transpose() * model.field(&(centre + r * g.sensor_position(k)));
            out.fixed_rows_mut::<3>(3 * k).copy_from(&b);
        }
        out
    }

    /// J against central differences of the readings of a gradiometer really turned by
    /// exp([δ]×), δ along each axis.
    #[test]
    fn the_attitude_jacobian_is_the_readings_derivative() {
        let (g, model, pose) = scene();
        let j = attitude_jacobian_at(&g, &model, &pose).unwrap();
        let r = pose.rotation();
        let step = 1e-6;
        for axis in 0..3 {
            let mut d = Vec3::zeros();
            d[axis] = step;
            let plus = readings_turned(&g, &model, &pose.centre, &(r * Rotation3::new(d).matrix()));
            let minus =
                readings_turned(&g, &model, &pose.centre, &(r * Rotation3::new(-d).matrix()));
            let fd = (plus - minus) / (2.0 * step);
            let col = j.column(axis);
            let scale = col.norm();
            assert!(
                (fd - col).norm() <= 1e-6 * scale,
                "axis {axis}: {fd} vs {col}"
            );
        }
        // The common-mode term dominates at the Earth's field: about |B| per radian.
        let b = Vec3::from(EARTH).norm();
        assert!((j.column(0).norm() / b) > 0.5, "{}", j.column(0).norm());
    }

    /// The lever arm is what differs between sensors: with no field at all but a gradient, the
    /// four sensors' rows are −G [s_k]×, and sensors on opposite ends of an arm move oppositely.
    #[test]
    fn the_lever_arm_moves_opposite_sensors_oppositely() {
        let gradient = Mat3::new(1.0, 2.0, 0.5, 2.0, -3.0, 0.2, 0.5, 0.2, 2.0) * 1e-7;
        let sensors: [Vec3; 4] =
            std::array::from_fn(|k| super::super::gradiometer::nominal_position(0.5, k));
        let j = attitude_jacobian(&[Vec3::zeros(); 4], &[gradient; 4], &sensors, None);
        for (a, b) in [(0, 2), (1, 3)] {
            let ja = j.fixed_view::<3, 3>(3 * a, 0);
            let jb = j.fixed_view::<3, 3>(3 * b, 0);
            assert!((ja + jb).norm() <= 1e-20, "{ja} {jb}");
            assert!(ja.norm() > 1e-8);
        }
    }

    /// Σ against the covariance of many drawn readings: white noise, one common-mode draw for
    /// the four sensors, and the gradiometer really turned by a drawn δ.
    #[test]
    fn the_covariance_is_what_the_draws_give() {
        let (g, model, pose) = scene();
        let noise = NoiseModel {
            sigma: 0.01e-9,
            sigma_common: 0.05e-9,
            attitude_sigma: 0.01_f64.to_radians(),
        };
        let j = attitude_jacobian_at(&g, &model, &pose).unwrap();
        let sigma = SampleCovariance::new(&noise, &j).unwrap().dense();
        let r = pose.rotation();
        let truth = readings_turned(&g, &model, &pose.centre, &r);
        let mut rng = ChaCha8Rng::seed_from_u64(26);
        let unit = Normal::new(0.0, 1.0).unwrap();
        let n = 20_000;
        let mut acc = Mat12::zeros();
        for _ in 0..n {
            let d = Vec3::from_fn(|_, _| unit.sample(&mut rng) * noise.attitude_sigma);
            let c = Vec3::from_fn(|_, _| unit.sample(&mut rng) * noise.sigma_common);
            let mut x =
                readings_turned(&g, &model, &pose.centre, &(r * Rotation3::new(d).matrix()));
            for k in 0..4 {
                for i in 0..3 {
                    x[3 * k + i] += c[i] + unit.sample(&mut rng) * noise.sigma;
                }
            }
            let e = x - truth;
            acc += e * e.transpose();
        }
        let empirical = acc / n as f64;
        // Each entry within a few of its sampling errors, √((Σ_ii Σ_jj + Σ_ij²)/n).
        for a in 0..12 {
            for b in 0..12 {
                let se =
                    ((sigma[(a, a)] * sigma[(b, b)] + sigma[(a, b)].powi(2)) / n as f64).sqrt();
                assert!(
                    (empirical[(a, b)] - sigma[(a, b)]).abs() <= 5.0 * se,
                    "({a}, {b}): {} vs {} (se {se})",
                    empirical[(a, b)],
                    sigma[(a, b)]
                );
            }
        }
    }

    /// Woodbury against the dense inverse.
    #[test]
    fn woodbury_is_the_inverse() {
        let (g, model, pose) = scene();
        let noise = NoiseModel {
            sigma: 0.02e-9,
            sigma_common: 0.1e-9,
            attitude_sigma: 0.02_f64.to_radians(),
        };
        let j = attitude_jacobian_at(&g, &model, &pose).unwrap();
        let cov = SampleCovariance::new(&noise, &j).unwrap();
        let dense = cov.dense();
        let v = Vec12::from_fn(|i, _| (i as f64 * 0.7).sin() * 1e-9);
        let x = cov.solve(&v);
        let back = dense * x;
        assert!((back - v).norm() <= 1e-9 * v.norm(), "{back} vs {v}");
        let direct = dense.cholesky().unwrap().solve(&v);
        assert!((x - direct).norm() <= 1e-6 * direct.norm());
        assert!((cov.weighted_square(&v) - v.dot(&direct)).abs() <= 1e-6 * v.dot(&direct));
    }

    /// White noise alone: Σ = σ² I, and no σ is refused.
    #[test]
    fn white_noise_is_sigma_squared_times_identity() {
        let j = AttitudeJacobian::from_fn(|i, k| (i + k) as f64);
        let cov = SampleCovariance::new(&NoiseModel::white(2e-9), &j).unwrap();
        assert!((cov.dense() - Mat12::identity() * 4e-18).norm() <= 1e-30);
        assert!(SampleCovariance::new(&NoiseModel::white(0.0), &j).is_none());
        assert!(SampleCovariance::new(&NoiseModel::white(f64::NAN), &j).is_none());
    }

    /// The p-value against values of the χ² distribution computed another way: for ν = 2 the
    /// survival function is exp(−x/2), and the median of χ²(ν) is about ν(1 − 2/(9ν))³.
    #[test]
    fn the_p_value_is_chi_squared_s_tail() {
        for x in [0.0, 0.5, 3.0, 10.0, 40.0] {
            let p = chi2_p_value(x, 2).unwrap();
            assert!((p - (-x / 2.0).exp()).abs() <= 1e-12, "{x}: {p}");
        }
        let nu: f64 = 9.0;
        let median = nu * (1.0 - 2.0 / (9.0 * nu)).powi(3);
        assert!((chi2_p_value(median, 9).unwrap() - 0.5).abs() < 2e-3);
        assert_eq!(chi2_p_value(1.0, 0), None);
        assert_eq!(chi2_p_value(-1.0, 3), None);
    }
}
