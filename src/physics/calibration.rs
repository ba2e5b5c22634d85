//! Calibration of the paper's Δh (s1 pushed outwards along its arm, δ1 = (Δh, 0, 0)) from a
//! rotation dataset: the gradiometer's readings at one station (centre c, world) at M ≥ 2
//! headings about world Z (the paper's §3.2, Eq 12–14).
//!
//! - Known source, [`CalibrationModel::Linearized`]: the paper's method — least squares of
//!   (measured row 1 − Eq 7) over Δh. Eq 7 is first order in h/|r|, so the fit is biased.
//! - Known source, [`CalibrationModel::Exact`]: the same objective with the exact model, the
//!   dipole field at s1's real position c + R(s1 + Δh x̂) and at s3; unbiased.
//! - [`calibrate_blind`]: source unknown. The source's position and moment and Δh are fitted
//!   together to all twelve raw readings of every heading, started from Euler on one heading.
//!
//! Units: positions m (world), moments A·m² (world), readings T (sensor frame), row 1 in T/m
//! (gradiometer frame). Internally residuals are scaled to nT/m and nT.

use nalgebra::{DMatrix, DVector, SMatrix};

use super::NT_PER_T;
use super::dipole::Dipole;
use super::dipole::FieldModel;
use super::euler::{EulerError, SourceEstimate, euler_from_readings};
use super::fit::{Residuals, least_squares_weighted};
use super::gradiometer::{CrossGradiometer, Pose, Readings, measured_rows};
use super::inversion::{SourceProblem, whitening_blocks};
use super::noise::{Chi2, NoiseModel, covariance_from_readings};
use super::{MU0_OVER_4PI, Mat3, PhysicsError, Vec3, check_finite};

/// Which model of the measured row 1 the fit uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrationModel {
    /// Eq 7, the paper's linearisation.
    Linearized,
    /// The dipole field at the displaced sensor's real position.
    Exact,
}

/// One attitude of a rotation dataset: heading, roll and pitch (degrees, as in [`Pose`]; level
/// when roll = pitch = 0) and the four readings (T, sensor frame, s1..s4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotation {
    pub heading_deg: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub readings: Readings,
}

impl Rotation {
    /// A level rotation: heading only.
    pub fn level(heading_deg: f64, readings: Readings) -> Self {
        Self {
            heading_deg,
            roll_deg: 0.0,
            pitch_deg: 0.0,
            readings,
        }
    }

    /// The gradiometer's pose at `centre` (m, world).
    pub fn pose(&self, centre: Vec3) -> Pose {
        Pose::with_attitude(centre, [self.roll_deg, self.pitch_deg, self.heading_deg])
    }
}

/// The fitted Δh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationResult {
    /// Δh, m.
    pub delta_h: f64,
    /// Its standard error, m (from the noise model when given, else σ from the residuals);
    /// `None` if not determined.
    pub delta_h_std: Option<f64>,
    /// RMS of (measured row 1 − model row 1) at the solution, T/m.
    pub residual_rms: f64,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
    pub converged: bool,
    pub model: CalibrationModel,
    /// With a noise model: χ² of the fit and its degrees of freedom.
    pub chi2: Option<Chi2>,
}

/// Blind calibration: Δh and the source found with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlindCalibration {
    /// Δh and its fit; `residual_rms` is that of row 1 (T/m) with the fitted source and model
    /// `Exact`.
    pub calibration: CalibrationResult,
    /// The fitted source (m, A·m², world).
    pub source: Dipole,
    /// Standard errors of the position (m) and moment (A·m²) components.
    pub position_std: [Option<f64>; 3],
    pub moment_std: [Option<f64>; 3],
    /// Covariance of the position, m², world (when every parameter is determined).
    pub position_covariance: Option<super::Mat3>,
    /// RMS of the raw-reading residuals, T.
    pub reading_residual_rms: f64,
}

/// Eq 7: the linearised row 1 (G′_xx, G′_xy, G′_xz) in T/m, gradiometer frame, for the centre
/// at `rel` = (x, y, z) relative to the source (m, gradiometer frame), moment `m` (A·m²,
/// gradiometer frame), half-baseline h and Δh (m). With Q = 2hx + hΔh + xΔh, L = 2h + Δh:
/// row = μ0/(4π r⁷ 2h) · K M with
/// K = [[(9r² − 15x²)Q, 3yr²L − 15xyQ, 3zr²L − 15xzQ],
///      [3yr²L − 15xyQ, (3r² − 15y²)Q, −15yzQ],
///      [3zr²L − 15xzQ, −15yzQ, (3r² − 15z²)Q]].
/// At Δh = 0 it is Eq 3's row 1 at the centre. It is affine in Δh.
pub fn eq7_row1(rel: &Vec3, m: &Vec3, h: f64, delta_h: f64) -> Vec3 {
    let x = rel.x;
    let q = 2.0 * h * x + h * delta_h + x * delta_h;
    let l = 2.0 * h + delta_h;
    eq7_kernel(rel, m, h, q, l)
}

/// ∂(Eq 7)/∂Δh, T/m per m: Eq 7's kernel with Q → h + x and L → 1.
pub fn eq7_row1_d_delta_h(rel: &Vec3, m: &Vec3, h: f64) -> Vec3 {
    eq7_kernel(rel, m, h, h + rel.x, 1.0)
}

fn eq7_kernel(rel: &Vec3, m: &Vec3, h: f64, q: f64, l: f64) -> Vec3 {
    let (x, y, z) = (rel.x, rel.y, rel.z);
    let r2 = rel.norm_squared();
    let r7 = r2 * r2 * r2 * r2.sqrt();
    let k = MU0_OVER_4PI / (r7 * 2.0 * h);
    let kxy = 3.0 * y * r2 * l - 15.0 * x * y * q;
    let kxz = 3.0 * z * r2 * l - 15.0 * x * z * q;
    let kyz = -15.0 * y * z * q;
    let kmat = Mat3::new(
        (9.0 * r2 - 15.0 * x * x) * q,
        kxy,
        kxz,
        kxy,
        (3.0 * r2 - 15.0 * y * y) * q,
        kyz,
        kxz,
        kyz,
        (3.0 * r2 - 15.0 * z * z) * q,
    );
    kmat * m * k
}

fn check_dataset(h: f64, centre: &Vec3, rotations: &[Rotation]) -> Result<(), PhysicsError> {
    if !h.is_finite() {
        return Err(PhysicsError::NonFinite {
            what: "half_baseline",
        });
    }
    if h <= 0.0 {
        return Err(PhysicsError::NonPositiveBaseline(h));
    }
    check_finite(centre, "station position")?;
    if rotations.len() < 2 {
        return Err(PhysicsError::TooFewHeadings {
            got: rotations.len(),
            need: 2,
        });
    }
    for r in rotations {
        r.pose(*centre).check()?;
        for b in &r.readings {
            check_finite(b, "reading")?;
        }
    }
    // Not all the same rotation (R equal to rounding, whatever the angles that gave it).
    let first = rotations[0].pose(*centre).rotation();
    if rotations
        .iter()
        .all(|r| (r.pose(*centre).rotation() - first).abs().max() < 1e-11)
    {
        return Err(PhysicsError::HeadingsNotDistinct);
    }
    Ok(())
}

/// Per-heading quantities of the known-source fit, computed once.
struct Heading {
    rot: Mat3,
    /// Measured row 1, T/m.
    row1: Vec3,
    /// Rᵀ B(s3's world position) / 2h, T/m (exact model).
    b3_term: Vec3,
    /// (x, y, z) of Eq 7 and the moment in the gradiometer frame (linearised model).
    rel: Vec3,
    moment: Vec3,
}

struct KnownSource<'a> {
    h: f64,
    centre: Vec3,
    source: &'a Dipole,
    model: CalibrationModel,
    headings: Vec<Heading>,
}

impl KnownSource<'_> {
    fn s1_world(&self, hd: &Heading, delta_h: f64) -> Vec3 {
        self.centre + hd.rot * Vec3::new(self.h + delta_h, 0.0, 0.0)
    }

    /// Model row 1 (T/m) at one heading.
    fn row1(&self, hd: &Heading, delta_h: f64) -> Vec3 {
        match self.model {
            CalibrationModel::Linearized => eq7_row1(&hd.rel, &hd.moment, self.h, delta_h),
            CalibrationModel::Exact => {
                let b1 = hd.rot.transpose() * self.source.field(&self.s1_world(hd, delta_h));
                b1 / (2.0 * self.h) - hd.b3_term
            }
        }
    }

    fn d_row1(&self, hd: &Heading, delta_h: f64) -> Vec3 {
        match self.model {
            CalibrationModel::Linearized => eq7_row1_d_delta_h(&hd.rel, &hd.moment, self.h),
            CalibrationModel::Exact => {
                let g = self.source.gradient(&self.s1_world(hd, delta_h));
                hd.rot.transpose() * g * hd.rot.column(0) / (2.0 * self.h)
            }
        }
    }
}

impl Residuals for KnownSource<'_> {
    fn n_params(&self) -> usize {
        1
    }
    fn n_residuals(&self) -> usize {
        3 * self.headings.len()
    }
    fn residuals(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        for (i, hd) in self.headings.iter().enumerate() {
            let r = (hd.row1 - self.row1(hd, x[0])) * NT_PER_T;
            out.fixed_rows_mut::<3>(3 * i).copy_from(&r);
        }
    }
    fn jacobian(&self, x: &DVector<f64>, jac: &mut DMatrix<f64>) {
        for (i, hd) in self.headings.iter().enumerate() {
            let d = self.d_row1(hd, x[0]) * -NT_PER_T;
            jac.fixed_view_mut::<3, 1>(3 * i, 0).copy_from(&d);
        }
    }
}

/// Fit Δh (m) with a known source (m, A·m², world) from a rotation dataset at `centre` (m,
/// world) with half-baseline `h` (m): minimise Σ‖measured row 1 − model row 1‖² (Eq 14).
pub fn calibrate_known_source(
    h: f64,
    centre: &Vec3,
    rotations: &[Rotation],
    source: &Dipole,
    model: CalibrationModel,
) -> Result<CalibrationResult, PhysicsError> {
    calibrate_known_source_under(h, centre, rotations, source, model, None)
}

/// W (m/nT) of each rotation's row 1 under `noise`: row 1 = D y with D = [I, 0, −I, 0]/2h of
/// the twelve readings, so its covariance is D Σ Dᵀ (Σ of the readings, from the readings
/// themselves), W = L⁻¹ of it in (nT/m)². `None` when a covariance is not positive definite.
fn row1_factors(h: f64, rotations: &[Rotation], noise: &NoiseModel) -> Option<Vec<DMatrix<f64>>> {
    let nominal = CrossGradiometer::nominal(h).ok()?;
    rotations
        .iter()
        .map(|r| {
            let sigma = covariance_from_readings(&nominal, &r.readings, noise)?.dense();
            let d = SMatrix::<f64, 3, 12>::from_fn(|i, j| match j {
                _ if j == i => 0.5 / h,
                _ if j == i + 6 => -0.5 / h,
                _ => 0.0,
            });
            let c = d * sigma * d.transpose() * (NT_PER_T * NT_PER_T);
            let l = c.cholesky()?.l().try_inverse()?;
            Some(DMatrix::from_column_slice(3, 3, l.as_slice()))
        })
        .collect()
}

/// [`calibrate_known_source`] weighted by the readings' `noise` when given (generalised least
/// squares of row 1; Δh's standard error from it, and χ² with 3M − 1 degrees of freedom).
pub fn calibrate_known_source_under(
    h: f64,
    centre: &Vec3,
    rotations: &[Rotation],
    source: &Dipole,
    model: CalibrationModel,
    noise: Option<&NoiseModel>,
) -> Result<CalibrationResult, PhysicsError> {
    check_dataset(h, centre, rotations)?;
    check_finite(&source.position, "source position")?;
    check_finite(&source.moment, "source moment")?;
    let distance = (centre - source.position).norm();
    if distance <= 2.0 * h {
        return Err(PhysicsError::SensorAtSource {
            sensor: 1,
            distance,
        });
    }
    let headings = rotations
        .iter()
        .map(|r| {
            let pose = r.pose(*centre);
            let rot = pose.rotation();
            let s3 = centre + rot * Vec3::new(-h, 0.0, 0.0);
            Heading {
                rot,
                row1: measured_rows(&r.readings, h).0,
                b3_term: rot.transpose() * source.field(&s3) / (2.0 * h),
                rel: rot.transpose() * (centre - source.position),
                moment: rot.transpose() * source.moment,
            }
        })
        .collect();
    let problem = KnownSource {
        h,
        centre: *centre,
        source,
        model,
        headings,
    };
    let factors = match noise {
        Some(n) => Some(row1_factors(h, rotations, n).ok_or(PhysicsError::InvalidSigma(n.sigma))?),
        None => None,
    };
    let (out, chi2) =
        least_squares_weighted(&problem, DVector::from_element(1, 0.0), factors.as_deref());
    let dof = problem.n_residuals().saturating_sub(1);
    Ok(CalibrationResult {
        delta_h: out.x[0],
        delta_h_std: out.std[0],
        residual_rms: out.residual_rms / NT_PER_T,
        iterations: out.iterations,
        converged: out.converged,
        model,
        chi2: chi2.map(|chi2| Chi2 { chi2, dof }),
    })
}

/// W (1/nT) of each rotation's twelve readings under `noise`, Σ from the readings of
/// `gradiometer` themselves: what whitens residuals in nT. `None` when a Σ cannot be formed.
pub(crate) fn reading_factors(
    gradiometer: &CrossGradiometer,
    readings: impl Iterator<Item = Readings>,
    noise: &NoiseModel,
) -> Option<Vec<DMatrix<f64>>> {
    let covs: Option<Vec<_>> = readings
        .map(|r| covariance_from_readings(gradiometer, &r, noise))
        .collect();
    whitening_blocks(&covs?)
}

/// Blind calibration: fit the source (position m and moment A·m², world) and Δh (m) together
/// to the raw readings of every heading, with a known uniform `background` (T, world).
/// Starts from Euler (nominal geometry) on the first heading where it succeeds, with Δh = 0.
pub fn calibrate_blind(
    h: f64,
    centre: &Vec3,
    rotations: &[Rotation],
    background: &Vec3,
) -> Result<BlindCalibration, PhysicsError> {
    calibrate_blind_under(h, centre, rotations, background, None)
}

/// [`calibrate_blind`] weighted by the readings' `noise` when given (generalised least squares
/// of the raw readings; standard errors from it, χ² with 12M − 7 degrees of freedom).
pub fn calibrate_blind_under(
    h: f64,
    centre: &Vec3,
    rotations: &[Rotation],
    background: &Vec3,
    noise: Option<&NoiseModel>,
) -> Result<BlindCalibration, PhysicsError> {
    check_dataset(h, centre, rotations)?;
    check_finite(background, "background")?;
    let start = rotations
        .iter()
        .find_map(|r| {
            let pose = r.pose(*centre);
            let bg = pose.rotation().transpose() * background;
            euler_from_readings(&r.readings, h, &bg)
                .ok()
                .map(|s| SourceEstimate::from_euler(&s, &pose))
        })
        .ok_or(PhysicsError::BadStart(
            "Euler fails on every heading (singular tensor)",
        ))?;
    let nominal = CrossGradiometer::nominal(h)?;
    let poses: Vec<Pose> = rotations.iter().map(|r| r.pose(*centre)).collect();
    let readings: Vec<Readings> = rotations.iter().map(|r| r.readings).collect();
    let problem = SourceProblem::new(&nominal, &poses, &readings, *background, true, false);
    let start = Dipole::new(start.position, start.moment);
    let factors = match noise {
        Some(n) => Some(
            reading_factors(&nominal, readings.iter().copied(), n)
                .ok_or(PhysicsError::InvalidSigma(n.sigma))?,
        ),
        None => None,
    };
    let (out, chi2) = least_squares_weighted(
        &problem,
        problem.start_vector(&start, 0.0),
        factors.as_deref(),
    );
    let (source, delta_h, _) = problem.unpack(&out.x);
    let dof = problem.n_residuals().saturating_sub(problem.n_params());
    // Row-1 residual with the fitted source, for a figure comparable with the known-source fits.
    let fitted = CrossGradiometer::with_delta_h(h, delta_h).map_err(|_| {
        PhysicsError::BadStart("blind fit diverged: |Δh| reached the half-baseline")
    })?;
    let model = FieldModel::single(source);
    let mut sum2 = 0.0;
    for (pose, r) in poses.iter().zip(rotations) {
        let modelled = fitted.readings(&model, pose)?;
        let row = measured_rows(&modelled, h).0;
        sum2 += (measured_rows(&r.readings, h).0 - row).norm_squared();
    }
    let row_rms = (sum2 / (3 * rotations.len()) as f64).sqrt();
    Ok(BlindCalibration {
        calibration: CalibrationResult {
            delta_h,
            delta_h_std: out.std[6],
            residual_rms: if row_rms.is_finite() {
                row_rms
            } else {
                f64::INFINITY
            },
            iterations: out.iterations,
            converged: out.converged,
            model: CalibrationModel::Exact,
            chi2: chi2.map(|chi2| Chi2 { chi2, dof }),
        },
        source,
        position_std: [out.std[0], out.std[1], out.std[2]],
        moment_std: [out.std[3], out.std[4], out.std[5]],
        position_covariance: out
            .covariance
            .as_ref()
            .map(|c| c.fixed_view::<3, 3>(0, 0).into()),
        reading_residual_rms: out.residual_rms / NT_PER_T,
    })
}

/// Readings for a rotation dataset: the real instrument (offsets included) at `centre` at each
/// heading. A convenience over [`crate::physics::survey::simulate`] for tests and `reproduce`.
pub fn rotation_dataset(
    gradiometer: &super::gradiometer::CrossGradiometer,
    model: &super::dipole::FieldModel,
    centre: &Vec3,
    headings_deg: &[f64],
    noise: Option<super::survey::Noise>,
) -> Result<Vec<Rotation>, PhysicsError> {
    let poses: Vec<Pose> = headings_deg
        .iter()
        .map(|h| Pose::new(*centre, *h))
        .collect();
    let readings = super::survey::simulate(gradiometer, model, &poses, noise)?;
    Ok(headings_deg
        .iter()
        .zip(readings)
        .map(|(h, readings)| Rotation::level(*h, readings))
        .collect())
}

/// The paper's headings: every 30° from 0° to 330°.
pub fn paper_headings() -> Vec<f64> {
    (0..12).map(|i| 30.0 * i as f64).collect()
}

impl From<EulerError> for PhysicsError {
    fn from(_: EulerError) -> Self {
        PhysicsError::BadStart("Euler fails (singular tensor)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::survey::Noise;

    const TABLE1: [f64; 8] = [0.001, 0.002, 0.003, 0.004, 0.005, 0.007, 0.008, 0.01];

    fn source() -> Dipole {
        Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6))
    }

    fn dataset(dh: f64, centre: Vec3, noise: Option<Noise>) -> Vec<Rotation> {
        let g = CrossGradiometer::with_delta_h(0.5, dh).unwrap();
        rotation_dataset(
            &g,
            &FieldModel::single(source()),
            &centre,
            &paper_headings(),
            noise,
        )
        .unwrap()
    }

    #[test]
    fn eq7_at_zero_delta_h_is_eq3_row1() {
        let s = source();
        for c in [
            Vec3::new(20.0, 20.0, 100.0),
            Vec3::new(-300.0, 20.0, 100.0),
            Vec3::new(5.0, -3.0, 8.0),
        ] {
            let row = eq7_row1(&(c - s.position), &s.moment, 0.5, 0.0);
            let g = s.gradient(&c);
            // Row 1 of Eq 4 is ∂B/∂x: (G_xx, G_yx, G_zx) = (G_xx, G_xy, G_xz) by symmetry.
            for j in 0..3 {
                assert!(
                    (row[j] - g[(j, 0)]).abs() < 1e-12 * g.norm(),
                    "{j}: {} vs {}",
                    row[j],
                    g[(j, 0)]
                );
            }
        }
    }

    #[test]
    fn eq7_derivative_matches_finite_difference() {
        let s = source();
        let rel = Vec3::new(20.0, 20.0, 100.0);
        let d = eq7_row1_d_delta_h(&rel, &s.moment, 0.5);
        let fd =
            (eq7_row1(&rel, &s.moment, 0.5, 1e-3) - eq7_row1(&rel, &s.moment, 0.5, -1e-3)) / 2e-3;
        assert!((d - fd).norm() < 1e-8 * d.norm());
    }

    #[test]
    fn eq7_tracks_the_exact_row_to_first_order() {
        // Independent route: Eq 7 against the finite-difference row of the exact field.
        let s = source();
        let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
        let pose = Pose::new(Vec3::new(20.0, 20.0, 100.0), 0.0);
        let r = g.readings(&FieldModel::single(s), &pose).unwrap();
        let exact = measured_rows(&r, 0.5).0;
        let lin = eq7_row1(&pose.centre, &s.moment, 0.5, 0.005);
        let rel = (exact - lin).norm() / exact.norm();
        assert!(rel < 1e-3, "{rel}");
    }

    #[test]
    fn exact_recovers_every_table1_delta_h_noise_free() {
        for centre in [Vec3::new(20.0, 20.0, 100.0), Vec3::new(-300.0, 20.0, 100.0)] {
            for dh in TABLE1 {
                let data = dataset(dh, centre, None);
                let c =
                    calibrate_known_source(0.5, &centre, &data, &source(), CalibrationModel::Exact)
                        .unwrap();
                assert!(c.converged);
                assert!(
                    (c.delta_h - dh).abs() < 1e-9,
                    "{centre:?} {dh}: {}",
                    c.delta_h
                );
            }
        }
    }

    #[test]
    fn linearized_is_biased_low_at_the_near_station() {
        let centre = Vec3::new(20.0, 20.0, 100.0);
        for dh in TABLE1 {
            let data = dataset(dh, centre, None);
            let c = calibrate_known_source(
                0.5,
                &centre,
                &data,
                &source(),
                CalibrationModel::Linearized,
            )
            .unwrap();
            let bias = dh - c.delta_h;
            assert!((4e-5..=6e-5).contains(&bias), "Δh {dh}: bias {bias}");
        }
    }

    #[test]
    fn exact_with_one_picotesla_noise_is_micrometric() {
        let centre = Vec3::new(20.0, 20.0, 100.0);
        let mut errs = vec![];
        let mut z2 = 0.0;
        let seeds = 40;
        for seed in 0..seeds {
            let data = dataset(0.005, centre, Some(Noise { sigma: 1e-12, seed }));
            let c = calibrate_known_source(0.5, &centre, &data, &source(), CalibrationModel::Exact)
                .unwrap();
            errs.push((c.delta_h - 0.005).abs());
            z2 += ((c.delta_h - 0.005) / c.delta_h_std.unwrap()).powi(2);
        }
        errs.sort_by(f64::total_cmp);
        let median = errs[errs.len() / 2];
        assert!(median <= 1e-5, "median {median}");
        let z_rms = (z2 / seeds as f64).sqrt();
        assert!((0.7..1.3).contains(&z_rms), "error/std RMS {z_rms}");
    }

    #[test]
    fn blind_recovers_delta_h_and_source() {
        let centre = Vec3::new(20.0, 20.0, 100.0);
        let seeds = 12;
        let (mut z2, mut chi2) = (0.0, 0.0);
        for seed in 0..seeds {
            let data = dataset(
                0.005,
                centre,
                Some(Noise {
                    sigma: 1e-12,
                    seed: 100 + seed,
                }),
            );
            let b = calibrate_blind(0.5, &centre, &data, &Vec3::zeros()).unwrap();
            assert!(b.calibration.converged);
            let e = b.calibration.delta_h - 0.005;
            assert!(e.abs() <= 2e-5, "seed {seed}: Δh error {e}");
            assert!((b.source.position - source().position).norm() <= 0.01);
            z2 += (e / b.calibration.delta_h_std.unwrap()).powi(2);
            // The source's covariance: its diagonal is the standard errors squared, and the
            // position error's Mahalanobis length eᵀC⁻¹e averages 3 (χ² of three degrees).
            let c = b.position_covariance.expect("covariance");
            for i in 0..3 {
                let s = b.position_std[i].unwrap();
                assert!((c[(i, i)] - s * s).abs() <= 1e-9 * s * s);
            }
            let d = b.source.position - source().position;
            chi2 += (d.transpose() * c.try_inverse().unwrap() * d)[0];
        }
        let z_rms = (z2 / seeds as f64).sqrt();
        assert!((0.5..1.6).contains(&z_rms), "error/std RMS {z_rms}");
        let per_dof = chi2 / (3 * seeds) as f64;
        assert!((0.4..1.8).contains(&per_dof), "source χ²/dof {per_dof}");
    }

    /// The paper's 12 headings at (20, 20, 100) m in the Earth's field, Δh = 5 mm, σ = 1 pT,
    /// σ_c = 10 pT and the reported attitude 0.01° off (`Pose::turned`; its lever arm and turn
    /// of the tensor move row 1 by ~10 pT/m, ten times the white noise): over 200 draws, under
    /// the noise model, the RMS of error/std of Δh is within 0.85–1.2 for the known-source fit
    /// and for the blind one (its source position's too), and χ²/ν averages 1 within 10 %.
    #[test]
    fn delta_h_under_the_whole_noise_model_is_honest() {
        use crate::physics::noise::{NoiseModel, draw_rotation};
        use rand::SeedableRng;
        let centre = Vec3::new(20.0, 20.0, 100.0);
        let earth = Vec3::new(21_000e-9, 1_500e-9, -44_000e-9);
        let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
        let model = FieldModel {
            dipoles: vec![source()],
            background: earth,
        };
        let noise = NoiseModel {
            sigma: 1e-12,
            sigma_common: 10e-12,
            attitude_sigma: 0.01f64.to_radians(),
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
        let draws = 200;
        let (mut known, mut blind, mut position, mut chi2) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..draws {
            let data: Vec<Rotation> = paper_headings()
                .iter()
                .map(|&hd| draw_rotation(&g, &model, &Pose::new(centre, hd), &noise, &mut rng))
                .collect();
            let k = calibrate_known_source_under(
                0.5,
                &centre,
                &data,
                &source(),
                CalibrationModel::Exact,
                Some(&noise),
            )
            .unwrap();
            known += ((k.delta_h - 0.005) / k.delta_h_std.unwrap()).powi(2) / draws as f64;
            chi2 += k.chi2.unwrap().per_dof() / (2 * draws) as f64;
            let b = calibrate_blind_under(0.5, &centre, &data, &earth, Some(&noise)).unwrap();
            let e = b.calibration.delta_h - 0.005;
            blind += (e / b.calibration.delta_h_std.unwrap()).powi(2) / draws as f64;
            for i in 0..3 {
                let d = b.source.position[i] - source().position[i];
                position += (d / b.position_std[i].unwrap()).powi(2) / (3 * draws) as f64;
            }
            chi2 += b.calibration.chi2.unwrap().per_dof() / (2 * draws) as f64;
        }
        let (known, blind, position) = (known.sqrt(), blind.sqrt(), position.sqrt());
        assert!(
            (0.85..1.2).contains(&known),
            "known source: RMS error/std {known}"
        );
        assert!((0.85..1.2).contains(&blind), "blind: RMS error/std {blind}");
        assert!(
            (0.85..1.2).contains(&position),
            "blind position: {position}"
        );
        assert!((0.9..1.1).contains(&chi2), "χ²/ν {chi2}");
    }

    #[test]
    fn blind_noise_free_is_exact() {
        let centre = Vec3::new(20.0, 20.0, 100.0);
        let data = dataset(0.005, centre, None);
        let b = calibrate_blind(0.5, &centre, &data, &Vec3::zeros()).unwrap();
        assert!((b.calibration.delta_h - 0.005).abs() < 1e-9);
        assert!((b.source.position - source().position).norm() < 1e-6);
        assert!((b.source.moment - source().moment).norm() < 1e-6 * 4.5e7);
    }

    #[test]
    fn exact_jacobian_matches_finite_difference() {
        let centre = Vec3::new(-300.0, 20.0, 100.0);
        let data = dataset(0.005, centre, None);
        let s = source();
        for model in [CalibrationModel::Exact, CalibrationModel::Linearized] {
            let headings = data
                .iter()
                .map(|r| {
                    let rot = Pose::new(centre, r.heading_deg).rotation();
                    Heading {
                        rot,
                        row1: measured_rows(&r.readings, 0.5).0,
                        b3_term: rot.transpose()
                            * s.field(&(centre + rot * Vec3::new(-0.5, 0.0, 0.0)))
                            / 1.0,
                        rel: rot.transpose() * centre,
                        moment: rot.transpose() * s.moment,
                    }
                })
                .collect();
            let p = KnownSource {
                h: 0.5,
                centre,
                source: &s,
                model,
                headings,
            };
            let x = DVector::from_element(1, 0.003);
            let mut jac = DMatrix::zeros(p.n_residuals(), 1);
            p.jacobian(&x, &mut jac);
            let mut rp = DVector::zeros(p.n_residuals());
            let mut rm = DVector::zeros(p.n_residuals());
            p.residuals(&DVector::from_element(1, 0.003 + 1e-6), &mut rp);
            p.residuals(&DVector::from_element(1, 0.003 - 1e-6), &mut rm);
            let fd = (rp - rm) / 2e-6;
            assert!(
                (fd - jac.column(0)).norm() <= 1e-6 * jac.column(0).norm(),
                "{model:?}"
            );
        }
    }

    #[test]
    fn degenerate_datasets_are_refused() {
        let centre = Vec3::new(20.0, 20.0, 100.0);
        let data = dataset(0.005, centre, None);
        let s = source();
        assert_eq!(
            calibrate_known_source(0.5, &centre, &data[..1], &s, CalibrationModel::Exact),
            Err(PhysicsError::TooFewHeadings { got: 1, need: 2 })
        );
        assert_eq!(
            calibrate_known_source(0.0, &centre, &data, &s, CalibrationModel::Exact),
            Err(PhysicsError::NonPositiveBaseline(0.0))
        );
        let mut bad = data.clone();
        bad[3].readings[1].z = f64::INFINITY;
        assert!(matches!(
            calibrate_blind(0.5, &centre, &bad, &Vec3::zeros()),
            Err(PhysicsError::NonFinite { .. })
        ));
        let zero: Vec<Rotation> = data
            .iter()
            .map(|r| Rotation {
                readings: [Vec3::zeros(); 4],
                ..*r
            })
            .collect();
        assert!(matches!(
            calibrate_blind(0.5, &centre, &zero, &Vec3::zeros()),
            Err(PhysicsError::BadStart(_))
        ));
        let same: Vec<Rotation> = data
            .iter()
            .map(|r| Rotation {
                heading_deg: 0.0,
                ..*r
            })
            .collect();
        assert_eq!(
            calibrate_blind(0.5, &centre, &same, &Vec3::zeros()),
            Err(PhysicsError::HeadingsNotDistinct)
        );
        // Known source at the station: refused, not a NaN.
        let at = Dipole::new(centre, s.moment);
        assert!(calibrate_known_source(0.5, &centre, &data, &at, CalibrationModel::Exact).is_err());
    }
}
