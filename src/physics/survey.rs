//! Survey simulation: stations along a straight line or from a list, the readings of the real
//! instrument (offsets included) at each, and seeded Gaussian noise.
//!
//! Noise is independent Gaussian, σ (T) on each axis of each sensor, drawn from ChaCha8
//! seeded with a u64, in the order station, sensor (s1..s4), axis (x, y, z). ChaCha is a
//! portable generator and the normal sampler is integer and IEEE arithmetic only, so the same
//! seed gives the same readings on every machine (for the versions pinned in Cargo.lock).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::dipole::FieldModel;
use super::gradiometer::{CrossGradiometer, Pose, Readings};
use super::{PhysicsError, Vec3, check_finite};

/// Seeded Gaussian noise: σ in T per axis per sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    pub sigma: f64,
    pub seed: u64,
}

/// `points` stations evenly spaced from `start` to `end` inclusive (m, world), all at
/// `heading_deg`. One point gives just `start`.
pub fn line_stations(
    start: Vec3,
    end: Vec3,
    points: usize,
    heading_deg: f64,
) -> Result<Vec<Pose>, PhysicsError> {
    check_finite(&start, "line start")?;
    check_finite(&end, "line end")?;
    if points == 0 {
        return Err(PhysicsError::NoStations);
    }
    let span = (points.max(2) - 1) as f64;
    Ok((0..points)
        .map(|i| Pose::new(start + (end - start) * (i as f64 / span), heading_deg))
        .collect())
}

/// Readings (T, sensor frame) of `gradiometer` at each station in the field of `model`, with
/// optional noise. The readings come from the sensors' real positions (offsets included).
pub fn simulate(
    gradiometer: &CrossGradiometer,
    model: &FieldModel,
    stations: &[Pose],
    noise: Option<Noise>,
) -> Result<Vec<Readings>, PhysicsError> {
    if stations.is_empty() {
        return Err(PhysicsError::NoStations);
    }
    let mut out = Vec::with_capacity(stations.len());
    for pose in stations {
        out.push(gradiometer.readings(model, pose)?);
    }
    if let Some(noise) = noise {
        add_noise(&mut out, noise)?;
    }
    Ok(out)
}

/// Add seeded Gaussian noise (σ in T) to every axis of every reading, in place.
pub fn add_noise(readings: &mut [Readings], noise: Noise) -> Result<(), PhysicsError> {
    if !noise.sigma.is_finite() || noise.sigma < 0.0 {
        return Err(PhysicsError::InvalidSigma(noise.sigma));
    }
    if noise.sigma == 0.0 {
        return Ok(());
    }
    let normal =
        Normal::new(0.0, noise.sigma).map_err(|_| PhysicsError::InvalidSigma(noise.sigma))?;
    let mut rng = ChaCha8Rng::seed_from_u64(noise.seed);
    for station in readings.iter_mut() {
        for sensor in station.iter_mut() {
            for axis in sensor.iter_mut() {
                *axis += normal.sample(&mut rng);
            }
        }
    }
    Ok(())
}

/// The noise of a real platform beyond white noise: an error shared by the four sensors
/// (σ_c per axis, T, the same vector added to every sensor's reading) and the reported
/// attitude's error (σ_att per axis of the gradiometer frame, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformNoise {
    pub sigma_common: f64,
    pub attitude_sigma: f64,
    pub seed: u64,
}

/// Each station's draws of `noise`, in order: the common error added to all four readings
/// (T, sensor frame) and the attitude error δ (rad), the reported pose being the true one
/// turned by δ ([`Pose::turned`]). Seeded by `noise.seed`, a stream apart from
/// [`add_noise`]'s.
pub fn platform_draws(stations: usize, noise: PlatformNoise) -> Vec<(Vec3, Vec3)> {
    let mut rng = ChaCha8Rng::seed_from_u64(noise.seed);
    rng.set_stream(1);
    let unit = rand_distr::StandardNormal;
    let mut draw = |s: f64| {
        let v: [f64; 3] = std::array::from_fn(|_| unit.sample(&mut rng));
        Vec3::from(v) * s
    };
    (0..stations)
        .map(|_| {
            let common = draw(noise.sigma_common);
            let turn = draw(noise.attitude_sigma);
            (common, turn)
        })
        .collect()
}

/// A survey's navigation errors to draw: the reported centre's error, a first-order
/// Gauss–Markov process of σ `sigma` (m, world east, north, up) and correlation time
/// `correlation` (s; `None`: one offset for the whole survey), on the survey's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionNoise {
    pub sigma: Vec3,
    pub correlation: Option<f64>,
    pub seed: u64,
}

/// Each station's reported-centre error (m, world) at `times` (s, in the stations' order; a
/// station earlier in time than the one before restarts nothing: the process runs on the
/// sorted clock), e_{k+1} = ρ e_k + √(1 − ρ²) σ ξ with ρ = exp(−Δt/τ) (ρ = 1 without τ), e₀ ~
/// N(0, σ²). Seeded by `noise.seed`, a stream apart from [`add_noise`]'s and
/// [`platform_draws`]'.
pub fn position_draws(times: &[f64], noise: PositionNoise) -> Vec<Vec3> {
    let mut rng = ChaCha8Rng::seed_from_u64(noise.seed);
    rng.set_stream(2);
    let unit = rand_distr::StandardNormal;
    let mut draw = || {
        let v: [f64; 3] = std::array::from_fn(|_| unit.sample(&mut rng));
        Vec3::from(v).component_mul(&noise.sigma)
    };
    let mut order: Vec<usize> = (0..times.len()).collect();
    order.sort_by(|&a, &b| times[a].total_cmp(&times[b]));
    let mut out = vec![Vec3::zeros(); times.len()];
    let mut e = draw();
    let mut last: Option<f64> = None;
    for &k in &order {
        if let (Some(t0), Some(tau)) = (last, noise.correlation) {
            let rho = (-(times[k] - t0) / tau).exp();
            e = e * rho + draw() * (1.0 - rho * rho).sqrt();
        }
        out[k] = e;
        last = Some(times[k]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::Dipole;

    /// The drawn process has the variance and the correlation it was asked for: over 200,000
    /// steps of 1 s with τ = 5 s, each axis's variance within 3 % of σ² and its lag-one
    /// correlation within 0.01 of e^(−1/5); without τ, one offset for every station.
    #[test]
    fn position_draws_are_the_gauss_markov_process() {
        let times: Vec<f64> = (0..200_000).map(f64::from).collect();
        let sigma = Vec3::new(0.02, 0.01, 0.03);
        let e = position_draws(
            &times,
            PositionNoise {
                sigma,
                correlation: Some(5.0),
                seed: 4,
            },
        );
        for a in 0..3 {
            let n = e.len() as f64;
            let var = e.iter().map(|v| v[a] * v[a]).sum::<f64>() / n;
            let lag = e.windows(2).map(|w| w[0][a] * w[1][a]).sum::<f64>() / (n - 1.0) / var;
            assert!(
                (var / (sigma[a] * sigma[a]) - 1.0).abs() < 0.03,
                "axis {a}: {var}"
            );
            assert!((lag - (-0.2f64).exp()).abs() < 0.01, "axis {a}: {lag}");
        }
        let one = position_draws(
            &times[..10],
            PositionNoise {
                sigma,
                correlation: None,
                seed: 4,
            },
        );
        assert!(one.iter().all(|v| *v == one[0]) && one[0] != Vec3::zeros());
    }

    fn scene() -> FieldModel {
        FieldModel::single(Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6)))
    }

    #[test]
    fn line_is_evenly_spaced_and_inclusive() {
        let s = line_stations(
            Vec3::new(-300.0, 20.0, 100.0),
            Vec3::new(300.0, 20.0, 100.0),
            100,
            0.0,
        )
        .unwrap();
        assert_eq!(s.len(), 100);
        assert_eq!(s[0].centre.x, -300.0);
        assert!((s[99].centre.x - 300.0).abs() < 1e-12);
        assert!((s[1].centre.x - s[0].centre.x - 600.0 / 99.0).abs() < 1e-12);
        assert_eq!(
            line_stations(Vec3::zeros(), Vec3::x(), 0, 0.0),
            Err(PhysicsError::NoStations)
        );
    }

    #[test]
    fn same_seed_same_noise_and_sigma_is_right() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let st = line_stations(
            Vec3::new(-300.0, 20.0, 100.0),
            Vec3::new(300.0, 20.0, 100.0),
            500,
            0.0,
        )
        .unwrap();
        let noise = Noise {
            sigma: 1e-12,
            seed: 7,
        };
        let a = simulate(&g, &scene(), &st, Some(noise)).unwrap();
        let b = simulate(&g, &scene(), &st, Some(noise)).unwrap();
        assert_eq!(a, b);
        let clean = simulate(&g, &scene(), &st, None).unwrap();
        let mut sum2 = 0.0;
        let mut n = 0.0;
        for (x, y) in a.iter().zip(&clean) {
            for k in 0..4 {
                sum2 += (x[k] - y[k]).norm_squared();
                n += 3.0;
            }
        }
        let rms = (sum2 / n).sqrt();
        // 6000 draws: the sample σ is within 5 % of 1 pT.
        assert!((rms / 1e-12 - 1.0).abs() < 0.05, "rms {rms}");
        let c = simulate(
            &g,
            &scene(),
            &st,
            Some(Noise {
                sigma: 1e-12,
                seed: 8,
            }),
        )
        .unwrap();
        assert_ne!(a, c);
    }

    #[test]
    fn first_noise_draws_are_pinned() {
        // Pins the generator and the draw order: a change of either changes every archived run.
        let mut r = [[Vec3::zeros(); 4]];
        add_noise(
            &mut r,
            Noise {
                sigma: 1.0,
                seed: 42,
            },
        )
        .unwrap();
        let first = r[0][0];
        let mut again = [[Vec3::zeros(); 4]];
        add_noise(
            &mut again,
            Noise {
                sigma: 1.0,
                seed: 42,
            },
        )
        .unwrap();
        assert_eq!(first, again[0][0]);
        let pinned = Vec3::new(
            4.779_812_383_510_217e-1,
            1.334_070_610_231_808,
            -2.108_666_832_710_303e-1,
        );
        assert!((first - pinned).norm() < 1e-15, "{first:?}");
    }

    #[test]
    fn negative_sigma_is_refused() {
        let mut r = [[Vec3::zeros(); 4]];
        assert_eq!(
            add_noise(
                &mut r,
                Noise {
                    sigma: -1.0,
                    seed: 1
                }
            ),
            Err(PhysicsError::InvalidSigma(-1.0))
        );
    }
}
