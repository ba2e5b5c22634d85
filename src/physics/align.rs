//! The alignment of a gradiometer whose gains are known up to one common rotation (a
//! magnitude-only array calibration's, in sensor 1's frame) to the frame its attitudes describe
//! (the INS's, the gradiometer frame of every other job).
//!
//! Units and frames: fields T; F the uniform field, world; R_i the reported attitude i
//! (gradiometer → world); v_i = R_iᵀ F the field in the gradiometer frame; u_{k,i} =
//! C_k⁻¹(y_{k,i} − b_k) what sensor k saw, in the gains' frame G. With Q the rotation taking
//! gradiometer-frame coordinates to G's,
//!
//!   u_{k,i} = Q v_i + noise,
//!
//! the same on the four sensors, so the fit works on their mean ū_i. Kabsch's solution of
//! min Σ |ū_i − Q v_i|² (Wahba's problem) starts Gauss–Newton on the rotation Q = Q̂ exp(\[θ\]×),
//! θ rad in the gradiometer frame: the residual moves by ∂r_i/∂θ = Q̂ \[v_i\]×. With a noise
//! model the steps are weighted by each attitude's 3 × 3 covariance of ū_i,
//!
//!   Σ_i = σ²/16 Σ_k M_k M_kᵀ + σ_c² M̄ M̄ᵀ + σ_att² Q̂ \[v_i\]× \[v_i\]×ᵀ Q̂ᵀ,
//!
//! M_k = C_k⁻¹, M̄ their mean: the white noise of four sensors averaged, the common-mode noise
//! (the same vector on the four readings), and the reported attitude's error δ (R = R̂ exp(\[δ\]×)
//! turns v_i by \[v_i\]× δ); the covariance of θ is (Σ_i J_iᵀ Σ_i⁻¹ J_i)⁻¹ and χ² = Σ_i r_iᵀ Σ_i⁻¹ r_i
//! has ν = 3n − 3. Without a noise model the variance is estimated from the residuals' two
//! components across v_i, the only ones θ (and an attitude error) moves: ν = 2n − 3, widened by
//! ν/(ν − 2) as the array calibration's. The aligned gains are
//! C_k Q: a sensor then reads C_k Q v + b_k, the gradiometer frame's field. The gains
//! themselves are taken as exact.

use nalgebra::Rotation3;

use super::array::kabsch;
use super::gradiometer::SensorResponse;
use super::noise::{Chi2, NoiseModel};
use super::{Mat3, Readings, Vec3};

/// The rotation of the gains' frame against the gradiometer frame, with its uncertainty.
#[derive(Debug, Clone, PartialEq)]
pub struct Alignment {
    /// Q: gradiometer-frame coordinates → the gains' frame.
    pub rotation: Mat3,
    /// Q as a rotation vector (axis × angle), rad.
    pub rotation_vector: Vec3,
    /// Covariance of θ (Q = Q̂ exp(\[θ\]×)), rad², gradiometer frame.
    pub covariance: Mat3,
    /// RMS over the attitudes and axes of ū_i − Q v_i, T.
    pub residual_rms: f64,
    /// χ² and its degrees of freedom, with a noise model.
    pub chi2: Option<Chi2>,
    /// Gauss–Newton steps taken after Kabsch's start.
    pub iterations: usize,
}

/// Why the attitudes cannot give the alignment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AlignError {
    #[error("at least {MIN_ATTITUDES} attitudes are needed, got {0}")]
    TooFew(usize),
    #[error(
        "the field in the gradiometer frame takes one direction at every attitude (condition \
         number {0:.3e}): a turn about that direction cannot be seen; turn the gradiometer \
         about an axis that is not along the field"
    )]
    OneDirection(f64),
    #[error("the readings and attitudes give a field that is not finite")]
    NotFinite,
}

/// The fewest attitudes: two directions of the field fix a rotation; three leave ν = 6.
pub const MIN_ATTITUDES: usize = 3;

/// Largest condition number of Σ \[v_i\]×ᵀ\[v_i\]× past which the field's directions count as one.
const MAX_CONDITION: f64 = 1e10;

/// \[a\]×: the matrix of a × ·.
fn skew(a: &Vec3) -> Mat3 {
    Mat3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Align: `fields[i]` = v_i = R_iᵀ F (T, gradiometer frame) at the reported attitude i,
/// `readings[i]` the four readings there (T, sensor frame), `response` the sensors' gains and
/// biases (`None`: ideal), `noise` the readings' noise model (`None`: σ from the residuals).
pub fn align(
    fields: &[Vec3],
    readings: &[Readings],
    response: Option<&SensorResponse>,
    noise: Option<&NoiseModel>,
) -> Result<Alignment, AlignError> {
    let n = fields.len().min(readings.len());
    if n < MIN_ATTITUDES {
        return Err(AlignError::TooFew(n));
    }
    // Work in nT: the residuals are then of order one.
    let scale = 1e9;
    let inverse: [Mat3; 4] =
        std::array::from_fn(|k| response.map_or_else(Mat3::identity, |r| *r.inverse_gain(k)));
    let seen: Vec<Vec3> = readings[..n]
        .iter()
        .map(|r| {
            let u = response.map_or(*r, |resp| resp.undo(r));
            (u[0] + u[1] + u[2] + u[3]) * (scale / 4.0)
        })
        .collect();
    let v: Vec<Vec3> = fields[..n].iter().map(|f| f * scale).collect();
    if !(seen
        .iter()
        .chain(&v)
        .all(|x| x.iter().all(|c| c.is_finite())))
    {
        return Err(AlignError::NotFinite);
    }
    let spread: Mat3 = v.iter().map(|x| skew(x).transpose() * skew(x)).sum();
    let sv = spread.singular_values();
    let condition = if sv.min() > 0.0 {
        sv.max() / sv.min()
    } else {
        f64::INFINITY
    };
    if condition.is_nan() || condition > MAX_CONDITION {
        return Err(AlignError::OneDirection(condition));
    }

    // Each attitude's covariance of ū_i without the attitude term (nT²), and the attitude's
    // variance (rad²).
    let fixed = noise.map(|m| {
        let s = m.sigma * scale;
        let c = m.sigma_common * scale;
        let white: Mat3 =
            inverse.iter().map(|mk| mk * mk.transpose()).sum::<Mat3>() * (s * s / 16.0);
        let mean = inverse.iter().sum::<Mat3>() / 4.0;
        (
            white + mean * mean.transpose() * (c * c),
            m.attitude_sigma.powi(2),
        )
    });
    let weights = |q: &Mat3| -> Option<Vec<Mat3>> {
        let (base, att) = fixed?;
        v.iter()
            .map(|x| {
                let turn = q * skew(x);
                (base + turn * turn.transpose() * att).try_inverse()
            })
            .collect()
    };

    let mut q = kabsch(&v, &seen);
    let mut iterations = 0;
    for _ in 0..20 {
        let w = weights(&q);
        let mut normal = Mat3::zeros();
        let mut rhs = Vec3::zeros();
        for (i, (x, u)) in v.iter().zip(&seen).enumerate() {
            let j = q * skew(x);
            let r = u - q * x;
            let jw = match &w {
                Some(w) => j.transpose() * w[i],
                None => j.transpose(),
            };
            normal += jw * j;
            rhs += jw * r;
        }
        let Some(step) = normal.try_inverse().map(|inv| -(inv * rhs)) else {
            return Err(AlignError::OneDirection(f64::INFINITY));
        };
        q *= Rotation3::new(step).into_inner();
        iterations += 1;
        if step.norm() < 1e-13 {
            break;
        }
    }

    let residuals: Vec<Vec3> = v.iter().zip(&seen).map(|(x, u)| u - q * x).collect();
    let square: f64 = residuals.iter().map(|r| r.norm_squared()).sum();
    let residual_rms = (square / (3 * n) as f64).sqrt() / scale;
    let dof = 3 * n - 3;
    let w = weights(&q);
    let mut normal = Mat3::zeros();
    for (i, x) in v.iter().enumerate() {
        let j = q * skew(x);
        normal += match &w {
            Some(w) => j.transpose() * w[i] * j,
            None => j.transpose() * j,
        };
    }
    let inverse_normal = normal
        .try_inverse()
        .ok_or(AlignError::OneDirection(f64::INFINITY))?;
    let (covariance, chi2) = match &w {
        Some(w) => {
            let chi2: f64 = residuals
                .iter()
                .zip(w)
                .map(|(r, w)| (r.transpose() * w * r)[0])
                .sum();
            (inverse_normal, Some(Chi2 { chi2, dof }))
        }
        None => {
            // Only the residual across v_i carries θ (and the attitude's error), so the
            // variance is that of the two components across, ν = 2n − 3.
            let across: f64 = residuals
                .iter()
                .zip(&v)
                .map(|(r, x)| r.norm_squared() - (r.dot(&(q * x.normalize()))).powi(2))
                .sum();
            let nu = 2 * n - 3;
            let widen = if nu > 2 {
                nu as f64 / (nu - 2) as f64
            } else {
                f64::INFINITY
            };
            (inverse_normal * (across / nu as f64 * widen), None)
        }
    };
    let rotation_vector = Rotation3::from_matrix(&q).scaled_axis();
    if !(covariance.iter().all(|x| x.is_finite()) && q.iter().all(|x| x.is_finite())) {
        return Err(AlignError::NotFinite);
    }
    Ok(Alignment {
        rotation: q,
        rotation_vector,
        covariance,
        residual_rms,
        chi2,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::Pose;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    const F: [f64; 3] = [21_000e-9, 1_500e-9, -44_000e-9];

    /// Gains within 1 % of the identity, biases up to 100 nT.
    fn response(rng: &mut ChaCha8Rng) -> SensorResponse {
        let gains = std::array::from_fn(|_| {
            Mat3::identity() + Mat3::from_fn(|_, _| rng.random_range(-0.01..0.01))
        });
        let biases =
            std::array::from_fn(|_| Vec3::from_fn(|_, _| rng.random_range(-100e-9..100e-9)));
        SensorResponse::new(gains, biases).expect("near-identity gains")
    }

    /// `n` attitudes: roll and pitch within ±30°, any heading.
    fn attitudes(rng: &mut ChaCha8Rng, n: usize) -> Vec<Pose> {
        (0..n)
            .map(|_| {
                Pose::with_attitude(
                    Vec3::zeros(),
                    [
                        rng.random_range(-30.0..30.0),
                        rng.random_range(-30.0..30.0),
                        rng.random_range(-180.0..180.0),
                    ],
                )
            })
            .collect()
    }

    /// The readings of sensors whose gains are in a frame turned by `q` from the gradiometer's
    /// (a sensor sees Q v), at the true poses; the attitudes reported are the poses turned by
    /// δ ~ N(0, σ_att²) per axis (Pose::turned), σ and σ_c as in `noise`. Returns the
    /// reported fields v̂_i = R̂_iᵀ F and the readings.
    fn draw(
        rng: &mut ChaCha8Rng,
        poses: &[Pose],
        q: &Mat3,
        resp: &SensorResponse,
        noise: &NoiseModel,
    ) -> (Vec<Vec3>, Vec<Readings>) {
        let f = Vec3::from(F);
        let mut gauss = |s: f64| {
            Vec3::from_fn(|_, _| {
                let z: f64 = StandardNormal.sample(rng);
                s * z
            })
        };
        let mut fields = vec![];
        let mut readings = vec![];
        for pose in poses {
            let truth = pose.rotation().transpose() * f;
            let common = gauss(noise.sigma_common);
            readings.push(std::array::from_fn(|k| {
                resp.apply(k, &(q * truth)) + common + gauss(noise.sigma)
            }));
            let reported = pose.turned(&gauss(noise.attitude_sigma));
            fields.push(reported.rotation().transpose() * f);
        }
        (fields, readings)
    }

    fn turn_deg(v: [f64; 3]) -> Mat3 {
        Rotation3::new(Vec3::from(v.map(f64::to_radians))).into_inner()
    }

    /// Exact readings: the rotation comes back to 10⁻¹² rad whatever its size, with or without
    /// a noise model; every field along one direction is refused.
    #[test]
    fn exact_readings_give_the_rotation_back() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let resp = response(&mut rng);
        let poses = attitudes(&mut rng, 8);
        let quiet = NoiseModel {
            sigma: 0.0,
            sigma_common: 0.0,
            attitude_sigma: 0.0,
        };
        for angles in [[0.1, -0.05, 0.2], [20.0, -35.0, 120.0]] {
            let q = turn_deg(angles);
            let (fields, readings) = draw(&mut rng, &poses, &q, &resp, &quiet);
            for model in [
                None,
                Some(NoiseModel {
                    sigma: 0.1e-9,
                    ..quiet
                }),
            ] {
                let a = align(&fields, &readings, Some(&resp), model.as_ref()).expect("aligns");
                let error = Rotation3::from_matrix(&(q.transpose() * a.rotation))
                    .scaled_axis()
                    .norm();
                assert!(error < 1e-12, "{angles:?}: {error:e} rad");
                let expected = Rotation3::new(Vec3::from(angles.map(f64::to_radians)));
                assert!((a.rotation_vector - expected.scaled_axis()).norm() < 1e-12);
            }
        }
        let level: Vec<Pose> = (0..6).map(|_| Pose::new(Vec3::zeros(), 0.0)).collect();
        let (fields, readings) = draw(&mut rng, &level, &Mat3::identity(), &resp, &quiet);
        assert!(matches!(
            align(&fields, &readings, Some(&resp), None),
            Err(AlignError::OneDirection(_))
        ));
        assert!(matches!(
            align(&fields[..2], &readings[..2], Some(&resp), None),
            Err(AlignError::TooFew(2))
        ));
    }

    /// 20 attitudes, σ = 0.1 nT, σ_c = 0.5 nT, σ_att = 0.01° drawn into the reported attitudes:
    /// over 300 draws the error of θ over its standard error has an RMS in 0.85–1.2 on each
    /// axis with the noise model, and the mean χ²/ν is near 1; from the residuals alone (no
    /// noise model) the RMS is in 0.8–1.25 too, the attitude error looking like white noise of
    /// the mean.
    #[test]
    fn the_alignments_standard_errors_are_honest() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let resp = response(&mut rng);
        let poses = attitudes(&mut rng, 20);
        let q = turn_deg([0.1, -0.07, 0.15]);
        let noise = NoiseModel {
            sigma: 0.1e-9,
            sigma_common: 0.5e-9,
            attitude_sigma: 0.01f64.to_radians(),
        };
        let draws = 300;
        let mut with = Vec3::zeros();
        let mut without = Vec3::zeros();
        let mut chi2_per_dof = 0.0;
        for _ in 0..draws {
            let (fields, readings) = draw(&mut rng, &poses, &q, &resp, &noise);
            for (model, sum) in [(Some(&noise), &mut with), (None, &mut without)] {
                let a = align(&fields, &readings, Some(&resp), model).expect("aligns");
                let e = Rotation3::from_matrix(&(q.transpose() * a.rotation)).scaled_axis();
                for axis in 0..3 {
                    sum[axis] += (e[axis] / a.covariance[(axis, axis)].sqrt()).powi(2);
                }
                if let Some(c) = a.chi2 {
                    chi2_per_dof += c.per_dof() / draws as f64;
                }
            }
        }
        let rms = |s: Vec3| s.map(|x| (x / draws as f64).sqrt());
        let (with, without) = (rms(with), rms(without));
        for axis in 0..3 {
            assert!((0.85..1.2).contains(&with[axis]), "noise model: {with:?}");
            assert!(
                (0.8..1.25).contains(&without[axis]),
                "residuals: {without:?}"
            );
        }
        assert!((0.9..1.1).contains(&chi2_per_dof), "χ²/ν = {chi2_per_dof}");
    }
}
