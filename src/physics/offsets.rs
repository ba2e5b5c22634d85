//! The installation offsets δ_k of all four sensors (twelve numbers, m, gradiometer frame) from
//! a rotation dataset near a source: the readings at one station under several attitudes, the
//! sensors' gain and bias known.
//!
//! Model (exact, no linearisation): at attitude R_i sensor k reads
//! y_{k,i} = C_k R_iᵀ (B(c + R_i(s_k + δ_k)) + B0) + b_k, with B the source's field (Eq 1).
//! Each δ_k moves only sensor k's readings, by about C_k R_iᵀ G R_i δ_k (G the gradient at the
//! sensor, Eq 3). With the source known the twelve numbers are fitted by Levenberg–Marquardt
//! from δ = 0; with it unknown its position and moment are fitted too, and a common translation
//! of the four sensors cannot be told from a move of the source. What the data do not determine
//! — the directions of parameter space along which the Jacobian at the solution is (near)
//! singular — is reported as such, with the rank, instead of numbers.

use nalgebra::{DMatrix, DVector, SMatrix};

use super::NT_PER_T;
use super::calibration::Rotation;
use super::calibration::reading_factors;
use super::dipole::Dipole;
use super::euler::{OffsetHandling, localize_euler};
use super::fit::{Residuals, least_squares_weighted};
use super::noise::{Chi2, NoiseModel};
use super::{CrossGradiometer, Mat3, PhysicsError, Vec3, check_finite};

/// What the offsets fit found.
#[derive(Debug, Clone, PartialEq)]
pub struct OffsetsCalibration {
    /// δ_1..δ_4, m, gradiometer frame; `None` when the data leave some combination
    /// undetermined (see `undetermined`).
    pub offsets: Option<[Vec3; 4]>,
    /// Their standard errors, m (from the noise model when given, else σ from the
    /// residuals).
    pub offsets_std: Option<[Vec3; 4]>,
    /// The number of independent combinations of the twelve offsets the data determine.
    pub rank: usize,
    /// Unit vectors (δ_1x, δ_1y, δ_1z, δ_2x, …, δ_4z) along which the data cannot tell the
    /// offsets apart; empty when rank = 12.
    pub undetermined: Vec<[f64; 12]>,
    /// The source: the one given, or the one fitted (blind).
    pub source: Dipole,
    /// RMS of the readings minus the model, T.
    pub residual_rms: f64,
    pub iterations: usize,
    pub converged: bool,
    /// With a noise model: χ² of the fit and its degrees of freedom.
    pub chi2: Option<Chi2>,
}

/// Below this fraction of the largest singular value (columns scaled to unit norm), a
/// direction of the Jacobian counts as undetermined.
const RANK_TOLERANCE: f64 = 1e-7;

struct Problem<'a> {
    /// Per rotation: C_k Rᵀ and the sensors' nominal world places c + R s_k, and R.
    stations: Vec<([Mat3; 4], [Vec3; 4], Mat3)>,
    rotations: &'a [Rotation],
    biases: [Vec3; 4],
    background: Vec3,
    /// The source when known; otherwise parameters 12..18.
    source: Option<Dipole>,
}

impl Problem<'_> {
    fn unpack(&self, x: &DVector<f64>) -> ([Vec3; 4], Dipole) {
        let d = std::array::from_fn(|k| Vec3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]));
        let s = self.source.unwrap_or_else(|| {
            Dipole::new(
                Vec3::new(x[12], x[13], x[14]),
                Vec3::new(x[15], x[16], x[17]),
            )
        });
        (d, s)
    }
}

impl Residuals for Problem<'_> {
    fn n_params(&self) -> usize {
        12 + if self.source.is_some() { 0 } else { 6 }
    }
    fn n_residuals(&self) -> usize {
        12 * self.rotations.len()
    }
    fn residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        let (d, s) = self.unpack(x);
        for (i, ((crt, places, rot), r)) in self.stations.iter().zip(self.rotations).enumerate() {
            for k in 0..4 {
                let p = places[k] + rot * d[k];
                let model = crt[k] * (s.field(&p) + self.background) + self.biases[k];
                out.fixed_rows_mut::<3>(12 * i + 3 * k)
                    .copy_from(&((r.readings[k] - model) * NT_PER_T));
            }
        }
    }
    fn jacobian(&self, x: &DVector<f64>, jac: &mut DMatrix<f64>) {
        let (d, s) = self.unpack(x);
        for (i, (crt, places, rot)) in self.stations.iter().enumerate() {
            for k in 0..4 {
                let p = places[k] + rot * d[k];
                let (_, g) = s.field_and_gradient(&p);
                let row = 12 * i + 3 * k;
                // residual = y − C Rᵀ (B(p − s) + B0) − b: ∂/∂δ_k = −C Rᵀ G R,
                // ∂/∂s = +C Rᵀ G, ∂/∂M = −C Rᵀ K.
                jac.fixed_view_mut::<3, 3>(row, 3 * k)
                    .copy_from(&(crt[k] * g * rot * -NT_PER_T));
                if self.source.is_none() {
                    jac.fixed_view_mut::<3, 3>(row, 12)
                        .copy_from(&(crt[k] * g * NT_PER_T));
                    jac.fixed_view_mut::<3, 3>(row, 15)
                        .copy_from(&(crt[k] * Dipole::moment_kernel(&s.position, &p) * -NT_PER_T));
                }
            }
        }
    }
}

/// Fit the four offsets of `gradiometer` (its half-baseline and response are used; its own
/// offsets are ignored) from `rotations` at `centre` (m, world), with the uniform `background`
/// (T, world), near `source` (position m, moment A·m², world) or, when `None`, with the source
/// fitted too.
pub fn calibrate_offsets(
    gradiometer: &CrossGradiometer,
    centre: &Vec3,
    rotations: &[Rotation],
    source: Option<&Dipole>,
    background: &Vec3,
) -> Result<OffsetsCalibration, PhysicsError> {
    calibrate_offsets_under(gradiometer, centre, rotations, source, background, None)
}

/// [`calibrate_offsets`] weighted by the readings' `noise` when given (generalised least
/// squares; the standard errors from it, and χ²).
pub fn calibrate_offsets_under(
    gradiometer: &CrossGradiometer,
    centre: &Vec3,
    rotations: &[Rotation],
    source: Option<&Dipole>,
    background: &Vec3,
    noise: Option<&NoiseModel>,
) -> Result<OffsetsCalibration, PhysicsError> {
    check_finite(centre, "station position")?;
    check_finite(background, "background")?;
    let unknowns = 12 + if source.is_some() { 0 } else { 6 };
    // Each attitude gives twelve readings; one more than the unknowns leaves σ a degree of
    // freedom.
    if 12 * rotations.len() <= unknowns {
        return Err(PhysicsError::TooFewHeadings {
            got: rotations.len(),
            need: unknowns / 12 + 1,
        });
    }
    for r in rotations {
        r.pose(*centre).check()?;
        for b in &r.readings {
            check_finite(b, "reading")?;
        }
    }
    let nominal = gradiometer.without_offsets();
    let h = gradiometer.half_baseline();
    if let Some(s) = source {
        check_finite(&s.position, "source position")?;
        check_finite(&s.moment, "source moment")?;
        let distance = (centre - s.position).norm();
        if distance <= 2.0 * h {
            return Err(PhysicsError::SensorAtSource {
                sensor: 1,
                distance,
            });
        }
    }
    let start = match source {
        Some(s) => *s,
        None => {
            let corr = super::euler::FirstOrderCorrection::new(&nominal)?;
            let e = rotations
                .iter()
                .find_map(|r| {
                    localize_euler(
                        &nominal,
                        &r.pose(*centre),
                        &r.readings,
                        background,
                        OffsetHandling::FirstOrder(&corr),
                    )
                    .ok()
                })
                .ok_or(PhysicsError::BadStart(
                    "Euler fails on every attitude (singular tensor)",
                ))?;
            Dipole::new(e.position, e.moment)
        }
    };
    let resp = gradiometer.response();
    let stations = rotations
        .iter()
        .map(|r| {
            let pose = r.pose(*centre);
            let rot = pose.rotation();
            let rt = rot.transpose();
            let crt = std::array::from_fn(|k| match resp {
                Some(c) => c.gain(k) * rt,
                None => rt,
            });
            let places = std::array::from_fn(|k| pose.centre + rot * nominal.nominal_position(k));
            (crt, places, rot)
        })
        .collect();
    let problem = Problem {
        stations,
        rotations,
        biases: resp.map(|c| *c.biases()).unwrap_or([Vec3::zeros(); 4]),
        background: *background,
        source: source.copied(),
    };
    let mut x0 = DVector::zeros(problem.n_params());
    if source.is_none() {
        for i in 0..3 {
            x0[12 + i] = start.position[i];
            x0[15 + i] = start.moment[i];
        }
    }
    let factors = match noise {
        Some(n) => Some(
            reading_factors(&nominal, rotations.iter().map(|r| r.readings), n)
                .ok_or(PhysicsError::InvalidSigma(n.sigma))?,
        ),
        None => None,
    };
    let (out, chi2) = least_squares_weighted(&problem, x0, factors.as_deref());
    let dof = problem.n_residuals().saturating_sub(problem.n_params());
    let (d, s) = problem.unpack(&out.x);
    // The rank and null directions of the Jacobian at the solution, columns scaled.
    let mut jac = DMatrix::zeros(problem.n_residuals(), problem.n_params());
    problem.jacobian(&out.x, &mut jac);
    let scale: Vec<f64> = (0..jac.ncols()).map(|j| jac.column(j).norm()).collect();
    for (j, sc) in scale.iter().enumerate() {
        if *sc > 0.0 {
            jac.column_mut(j).unscale_mut(*sc);
        }
    }
    let svd = jac.svd(false, true);
    let smax = svd.singular_values.max();
    let mut undetermined = Vec::new();
    if let Some(v_t) = &svd.v_t {
        for (k, sv) in svd.singular_values.iter().enumerate() {
            if *sv <= RANK_TOLERANCE * smax {
                // The null direction in the parameters' own units, its offsets part.
                let mut v = SMatrix::<f64, 12, 1>::from_fn(|j, _| {
                    if scale[j] > 0.0 {
                        v_t[(k, j)] / scale[j]
                    } else {
                        v_t[(k, j)]
                    }
                });
                let norm = v.norm();
                if norm > 0.0 {
                    v /= norm;
                }
                undetermined.push(std::array::from_fn(|j| v[j]));
            }
        }
    }
    let null = undetermined.len();
    let rank = 12usize.saturating_sub(null);
    let determined = null == 0 && out.std[..12].iter().all(Option::is_some);
    let std = determined.then(|| {
        std::array::from_fn(|k| Vec3::from_fn(|i, _| out.std[3 * k + i].unwrap_or(f64::NAN)))
    });
    Ok(OffsetsCalibration {
        offsets: determined.then_some(d),
        offsets_std: std,
        rank,
        undetermined,
        source: s,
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
    use crate::physics::{FieldModel, Noise, Pose};

    fn source() -> Dipole {
        Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6))
    }

    fn offsets() -> [Vec3; 4] {
        [
            Vec3::new(0.005, 0.001, -0.002),
            Vec3::new(-0.001, 0.003, 0.0005),
            Vec3::new(0.002, -0.0015, 0.001),
            Vec3::new(0.0, -0.004, 0.002),
        ]
    }

    fn real() -> CrossGradiometer {
        CrossGradiometer::new(0.5, offsets())
            .unwrap()
            .with_response(Some(
                SensorResponse::new(
                    std::array::from_fn(|k| {
                        Mat3::identity()
                            + Mat3::from_fn(|i, j| 0.004 * ((2 * i + j + 3 * k) as f64).cos())
                    }),
                    std::array::from_fn(|k| Vec3::new(30.0, -10.0 * k as f64, 50.0) * 1e-9),
                )
                .unwrap(),
            ))
    }

    fn dataset(poses: &[Pose], sigma: f64) -> Vec<Rotation> {
        let scene = FieldModel {
            dipoles: vec![source()],
            background: Vec3::new(2e-5, -3e-6, 4.5e-5),
        };
        let r = crate::physics::simulate(
            &real(),
            &scene,
            poses,
            (sigma > 0.0).then_some(Noise { sigma, seed: 9 }),
        )
        .unwrap();
        poses
            .iter()
            .zip(r)
            .map(|(p, readings)| Rotation {
                heading_deg: p.heading_deg,
                roll_deg: p.roll_deg,
                pitch_deg: p.pitch_deg,
                readings,
            })
            .collect()
    }

    fn tilted(n: usize) -> Vec<Pose> {
        (0..n)
            .map(|i| {
                let t = i as f64;
                Pose::with_attitude(
                    Vec3::new(20.0, 20.0, 100.0),
                    [25.0 * (0.9 * t).sin(), 20.0 * (1.3 * t).cos(), 30.0 * t],
                )
            })
            .collect()
    }

    /// 12 tilted attitudes at (20, 20, 100) m in the Earth's field, σ = 1 pT, σ_c = 10 pT and
    /// the reported attitudes 0.01° off (8 nT on every reading, the same on the four sensors,
    /// and ~10 pT of lever arm): over 200 draws under the noise model the RMS of error/std
    /// over the twelve offsets is within 0.85–1.2 and χ²/ν averages 1 within 5 %.
    #[test]
    fn the_offsets_under_the_whole_noise_model_are_honest() {
        use crate::physics::noise::{NoiseModel, draw_rotation};
        use rand::SeedableRng;
        let bg = Vec3::new(2e-5, -3e-6, 4.5e-5);
        let scene = FieldModel {
            dipoles: vec![source()],
            background: bg,
        };
        let centre = Vec3::new(20.0, 20.0, 100.0);
        let noise = NoiseModel {
            sigma: 1e-12,
            sigma_common: 10e-12,
            attitude_sigma: 0.01f64.to_radians(),
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(41);
        let poses = tilted(12);
        let draws = 200;
        let (mut z, mut chi2) = (0.0, 0.0);
        for _ in 0..draws {
            let data: Vec<Rotation> = poses
                .iter()
                .map(|p| draw_rotation(&real(), &scene, p, &noise, &mut rng))
                .collect();
            let fit = calibrate_offsets_under(
                &real(),
                &centre,
                &data,
                Some(&source()),
                &bg,
                Some(&noise),
            )
            .unwrap();
            let (d, std) = (fit.offsets.unwrap(), fit.offsets_std.unwrap());
            for k in 0..4 {
                for i in 0..3 {
                    z += ((d[k][i] - offsets()[k][i]) / std[k][i]).powi(2) / (12 * draws) as f64;
                }
            }
            let c = fit.chi2.unwrap();
            chi2 += c.per_dof() / draws as f64;
        }
        let z = z.sqrt();
        assert!((0.85..1.2).contains(&z), "RMS error/std {z}");
        assert!((0.95..1.05).contains(&chi2), "χ²/ν {chi2}");
    }

    /// 12 tilted attitudes at (20, 20, 100) m, 1 pT: every δ within 5×10⁻⁵ m, and the errors
    /// of the size of the standard errors.
    #[test]
    fn the_twelve_offsets_come_back_from_tilted_attitudes() {
        let data = dataset(&tilted(12), 1e-12);
        let bg = Vec3::new(2e-5, -3e-6, 4.5e-5);
        let centre = Vec3::new(20.0, 20.0, 100.0);
        let fit = calibrate_offsets(&real(), &centre, &data, Some(&source()), &bg).unwrap();
        assert!(fit.converged);
        assert_eq!(fit.rank, 12);
        let (d, s) = (fit.offsets.unwrap(), fit.offsets_std.unwrap());
        let mut worst: f64 = 0.0;
        for k in 0..4 {
            let e = d[k] - offsets()[k];
            worst = worst.max(e.abs().max());
            for i in 0..3 {
                assert!(
                    e[i].abs() < 5.0 * s[k][i],
                    "δ{k}[{i}] off by {} (std {})",
                    e[i],
                    s[k][i]
                );
            }
        }
        assert!(worst < 5e-5, "worst {worst} m");
        // Headings only (level turns): with the source known, still all twelve.
        let level: Vec<Pose> = (0..12)
            .map(|i| Pose::new(centre, 30.0 * i as f64))
            .collect();
        let fit = calibrate_offsets(
            &real(),
            &centre,
            &dataset(&level, 1e-12),
            Some(&source()),
            &bg,
        )
        .unwrap();
        assert_eq!(fit.rank, 12);
        let d = fit.offsets.unwrap();
        for k in 0..4 {
            assert!((d[k] - offsets()[k]).abs().max() < 5e-5);
        }
    }

    /// Without the source, the attitudes still fix a common translation of the four sensors
    /// (it turns with the gradiometer, a move of the source does not), but not a dilation of
    /// the cross, δ_k ∝ s_k: to first order in h/r it scales the tensor as moving the source
    /// along the range and scaling its moment do. Rank 11, the one undetermined direction
    /// (x̂, ŷ, −x̂, −ŷ)/2.
    #[test]
    fn blind_offsets_report_the_dilation_of_the_cross_as_undetermined() {
        let data = dataset(&tilted(12), 0.0);
        let bg = Vec3::new(2e-5, -3e-6, 4.5e-5);
        let fit =
            calibrate_offsets(&real(), &Vec3::new(20.0, 20.0, 100.0), &data, None, &bg).unwrap();
        assert_eq!(fit.rank, 11, "{:?}", fit.undetermined);
        assert!(fit.offsets.is_none() && fit.offsets_std.is_none());
        let v = fit.undetermined[0];
        let sign = v[0].signum();
        let want = [0.5, 0.0, 0.0, 0.0, 0.5, 0.0, -0.5, 0.0, 0.0, 0.0, -0.5, 0.0];
        for j in 0..12 {
            assert!((sign * v[j] - want[j]).abs() < 0.01, "{v:?}");
        }
        // Known source, too few attitudes for the unknowns: refused.
        assert!(matches!(
            calibrate_offsets(
                &real(),
                &Vec3::new(20.0, 20.0, 100.0),
                &data[..1],
                Some(&source()),
                &bg
            ),
            Err(PhysicsError::TooFewHeadings { got: 1, need: 2 })
        ));
    }
}
