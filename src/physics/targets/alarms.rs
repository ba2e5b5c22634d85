//! How often noise alone makes a candidate: the distribution of the per-sample statistic A/F.
//!
//! Units and frames: readings T, sensor frame; the amplitude A = ‖T‖_F, T/m. The corrected
//! tensor is linear in the twelve raw readings, T = Σ_j T_j r_j ([`ReadingImages`]), so under
//! reading noise n ~ N(0, Σ) (Σ = σ² I₁₂ + σ_c² 1₄1₄ᵀ ⊗ I₃; the attitude error only turns the
//! tensor, and ‖T‖_F does not see a turn) A² = nᵀ Vᵀ V n with V the 9 × 12 matrix whose row ab
//! holds (T_j)_ab. A² is then a weighted sum of χ²(1) variables, A² = Σ_i λ_i z_i², λ_i the
//! eigenvalues of V Σ Vᵀ (9 × 9), and F² = E\[A²\] = Σ_i λ_i is the floor of
//! [`amplitude_floor`](super::amplitude_floor). It is not Gaussian: on the ideal cross under
//! white noise six λ are not zero, in the ratio 3 : 2 : 2 : 1 : 1 : 1, and P(A/F > 4.5) is
//! 1.3×10⁻¹⁵ a sample where a Gaussian z says 3.4×10⁻⁶; at the default threshold 6, 4×10⁻²⁷.
//!
//! The tail is the Lugannani–Rice saddlepoint approximation (Butler, *Saddlepoint
//! Approximations with Applications*, 2007, §1.2): with K(s) = −½ Σ ln(1 − 2λ_i s) the
//! cumulant generating function of A², ŝ the root of K′(ŝ) = x, ŵ = sgn(ŝ)√(2(ŝx − K(ŝ))) and
//! û = ŝ√K″(ŝ), P(A² > x) ≈ 1 − Φ(ŵ) + φ(ŵ)(1/û − 1/ŵ); within 6 % of the exact tail of a
//! χ² (all λ equal) from the mean out to 10⁻³⁰ (tested), and against a Monte Carlo of the
//! readings' noise.

use statrs::distribution::{Continuous, ContinuousCDF, Normal};

use crate::physics::noise::NoiseModel;
use crate::physics::uncertainty::ReadingImages;

/// The noise of the amplitude A = ‖T‖_F of one sample: A² = Σ λ_i z_i².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AmplitudeNoise {
    /// λ_i, T²/m², the non-zero eigenvalues of V Σ Vᵀ.
    lambda: [f64; 9],
    /// How many of `lambda` are in use.
    used: usize,
}

impl AmplitudeNoise {
    /// The amplitude's noise for `images` (the raw readings' images through the response and
    /// the correction) under `noise` (its white and common-mode terms).
    pub fn new(images: &ReadingImages, noise: &NoiseModel) -> Self {
        use nalgebra::{SMatrix, SymmetricEigen};
        // V: row 3a + b holds (T_j)_ab.
        let v = SMatrix::<f64, 9, 12>::from_fn(|r, j| images.tensor[j][(r / 3, r % 3)]);
        let mut sigma = SMatrix::<f64, 12, 12>::identity() * (noise.sigma * noise.sigma);
        let c2 = noise.sigma_common * noise.sigma_common;
        for k in 0..4 {
            for l in 0..4 {
                for a in 0..3 {
                    sigma[(3 * k + a, 3 * l + a)] += c2;
                }
            }
        }
        let w = v * sigma * v.transpose();
        let eig = SymmetricEigen::new(w);
        let top = eig.eigenvalues.iter().fold(0.0f64, |m, &x| m.max(x));
        let mut lambda = [0.0; 9];
        let mut used = 0;
        for &x in eig.eigenvalues.iter() {
            // Zero up to rounding: a direction the tensor does not take.
            if x > 1e-12 * top {
                lambda[used] = x;
                used += 1;
            }
        }
        Self { lambda, used }
    }

    /// The weights λ_i, T²/m².
    pub fn weights(&self) -> &[f64] {
        &self.lambda[..self.used]
    }

    /// The floor F = √(Σ λ_i), T/m.
    pub fn floor(&self) -> f64 {
        self.weights().iter().sum::<f64>().sqrt()
    }

    /// P(A/F > t) for one sample of noise alone (the saddlepoint tail; 1 for t ≤ 0).
    pub fn tail(&self, t: f64) -> f64 {
        let l = self.weights();
        if l.is_empty() || t.is_nan() || t <= 0.0 {
            return 1.0;
        }
        let mean: f64 = l.iter().sum();
        let x = t * t * mean;
        let k = |s: f64| -0.5 * l.iter().map(|&li| (1.0 - 2.0 * li * s).ln()).sum::<f64>();
        let k1 = |s: f64| l.iter().map(|&li| li / (1.0 - 2.0 * li * s)).sum::<f64>();
        let k2 = |s: f64| {
            l.iter()
                .map(|&li| 2.0 * li * li / (1.0 - 2.0 * li * s).powi(2))
                .sum::<f64>()
        };
        // K′ rises from 0 (s → −∞) through the mean (s = 0) to ∞ (s → 1/(2 λ_max)): bisect
        // for K′(ŝ) = x on a bracket, in units of 1/λ_max.
        let top = l.iter().fold(0.0f64, |m, &v| m.max(v));
        let upper = 0.5 / top;
        let (mut lo, mut hi) = if x > mean {
            (0.0, upper)
        } else {
            let mut lo = -upper;
            while k1(lo) > x {
                lo *= 2.0;
            }
            (lo, 0.0)
        };
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid == lo || mid == hi {
                break;
            }
            if k1(mid) < x {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let s = 0.5 * (lo + hi);
        let normal = Normal::standard();
        // At the mean the formula is 0/0; its limit there is ½ + the skewness term, and the
        // statistic's tail is wanted far out in any case.
        if (s * top).abs() < 1e-6 {
            let k3: f64 = l.iter().map(|&li| 8.0 * li.powi(3)).sum();
            return 0.5 + k3 / (6.0 * (2.0 * std::f64::consts::PI).sqrt() * k2(0.0).powf(1.5));
        }
        let w = s.signum() * (2.0 * (s * x - k(s))).max(0.0).sqrt();
        let u = s * k2(s).sqrt();
        let p = normal.sf(w) + normal.pdf(w) * (1.0 / u - 1.0 / w);
        p.clamp(0.0, 1.0)
    }

    /// The threshold t for which `samples` samples of noise alone give `expected` samples with
    /// A/F > t ([`AmplitudeNoise::tail`] = expected / samples), found by bisection; at least
    /// `min` and at most 100.
    pub fn threshold(&self, samples: usize, expected: f64, min: f64) -> f64 {
        let want = (expected / samples.max(1) as f64).min(1.0);
        let (mut lo, mut hi) = (min, 100.0f64);
        if self.tail(lo) <= want {
            return lo;
        }
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if self.tail(mid) > want {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        hi
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::euler::FirstOrderCorrection;
    use crate::physics::gradiometer::real_instrument;
    use crate::physics::targets::amplitude_floor;
    use crate::physics::{CrossGradiometer, Mat3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};
    use statrs::distribution::ChiSquared;

    fn noise() -> NoiseModel {
        NoiseModel {
            sigma: 0.05e-9,
            sigma_common: 0.1e-9,
            attitude_sigma: 0.0,
        }
    }

    /// The floor from the eigenvalues is the floor from the images' norms (two routes), on the
    /// ideal cross and on a real instrument with offsets and a response.
    #[test]
    fn the_weights_sum_to_the_floor() {
        for g in [CrossGradiometer::nominal(0.5).unwrap(), real_instrument()] {
            let c = FirstOrderCorrection::new(&g).unwrap();
            let images = ReadingImages::new(&c, g.response());
            let a = AmplitudeNoise::new(&images, &noise());
            let f = amplitude_floor(&images, &noise());
            assert!((a.floor() / f - 1.0).abs() < 1e-10, "{} vs {f}", a.floor());
        }
    }

    /// All weights equal, A²/λ is χ²(k): the saddlepoint tail is within 6 % of the exact one
    /// from near the mean out to 10⁻³⁰.
    #[test]
    fn the_tail_of_equal_weights_is_the_chi_square_tail() {
        for k in [3usize, 5, 9] {
            let a = AmplitudeNoise {
                lambda: std::array::from_fn(|i| if i < k { 2.0 } else { 0.0 }),
                used: k,
            };
            let chi = ChiSquared::new(k as f64).unwrap();
            for t in [1.3, 1.6, 2.0, 3.0, 4.5, 6.0] {
                let exact = chi.sf(t * t * k as f64);
                if exact < 1e-30 {
                    continue;
                }
                let p = a.tail(t);
                assert!(
                    (p / exact - 1.0).abs() < 0.06,
                    "k {k} t {t}: {p} vs {exact}"
                );
            }
        }
    }

    /// Noise drawn as the readings' (white and common-mode on a real instrument), taken through
    /// the images to A/F: the fraction above t is the tail within its binomial error (4σ) and
    /// 3 %, over 400,000 draws; P(A/F > 4.5) is some ten orders below a Gaussian's.
    #[test]
    fn the_tail_is_what_drawn_noise_gives() {
        let g = real_instrument();
        let c = FirstOrderCorrection::new(&g).unwrap();
        let images = ReadingImages::new(&c, g.response());
        let n = noise();
        let a = AmplitudeNoise::new(&images, &n);
        let f = a.floor();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let draws = 400_000;
        let ts = [1.2, 1.5, 1.8, 2.1];
        let mut above = [0usize; 4];
        for _ in 0..draws {
            let common: [f64; 3] = std::array::from_fn(|_| StandardNormal.sample(&mut rng));
            let mut t = Mat3::zeros();
            for j in 0..12 {
                let z: f64 = StandardNormal.sample(&mut rng);
                t += images.tensor[j] * (n.sigma * z + n.sigma_common * common[j % 3]);
            }
            let r = t.norm() / f;
            for (k, &th) in ts.iter().enumerate() {
                if r > th {
                    above[k] += 1;
                }
            }
        }
        for (k, &th) in ts.iter().enumerate() {
            let p = a.tail(th);
            let seen = above[k] as f64 / draws as f64;
            let err = (p * (1.0 - p) / draws as f64).sqrt();
            assert!(
                (seen - p).abs() < 4.0 * err + 0.03 * p,
                "t {th}: drawn {seen} vs {p} (±{err})"
            );
        }
        let gaussian = Normal::standard().sf(4.5);
        assert!(a.tail(4.5) < 1e-9 * gaussian, "{}", a.tail(4.5));
        // The threshold for one false sample in 10⁶ gives that tail back.
        let t = a.threshold(1_000_000, 1.0, 0.0);
        assert!((a.tail(t) * 1e6 - 1.0).abs() < 1e-6, "{t}: {}", a.tail(t));
    }
}
