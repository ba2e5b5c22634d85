use nalgebra::{DMatrix, DVector};

use super::*;
use crate::physics::dipole::Dipole;
use crate::physics::dipole::FieldModel;
use crate::physics::euler::{EulerError, FirstOrderCorrection};
use crate::physics::fit::{Residuals, normal_equations_from_jacobian};
use crate::physics::gradiometer::{CrossGradiometer, Pose, Readings};
use crate::physics::gradiometer::{real_instrument, real_response};
use crate::physics::noise::SampleCovariance;
use crate::physics::survey::{Noise, line_stations, simulate};
use crate::physics::{PhysicsError, Vec3};

fn source() -> Dipole {
    Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6))
}

fn line() -> Vec<Pose> {
    line_stations(
        Vec3::new(-300.0, 20.0, 100.0),
        Vec3::new(300.0, 20.0, 100.0),
        100,
        0.0,
    )
    .unwrap()
}

fn per_sample_max_error(g: &CrossGradiometer, model: &FieldModel, noise: Option<Noise>) -> f64 {
    let st = line();
    let r = simulate(g, model, &st, noise).unwrap();
    let corr = FirstOrderCorrection::new(g).unwrap();
    st.iter()
        .zip(&r)
        .map(|(p, rd)| {
            let (_, fit) = localize_nonlinear(g, &corr, p, rd, &model.background, None).unwrap();
            assert!(fit.converged);
            (fit.source.position - source().position).norm()
        })
        .fold(0.0, f64::max)
}

#[test]
fn nonlinear_fit_is_exact_noise_free() {
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let m = per_sample_max_error(&g, &FieldModel::single(source()), None);
    assert!(m < 1e-6, "max error {m}");
}

#[test]
fn nonlinear_fit_with_true_offsets_removes_delta_h() {
    let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
    let m = per_sample_max_error(&g, &FieldModel::single(source()), None);
    assert!(m < 1e-6, "max error {m}");
}

/// Offsets on all four sensors, gains, biases, a background and a tilt that changes
/// along the line, noise-free: the fit inside the full forward model is exact.
#[test]
fn nonlinear_fit_with_offsets_gains_biases_and_tilt() {
    let g = real_instrument();
    let model = FieldModel {
        dipoles: vec![source()],
        background: Vec3::new(2e-5, -3e-6, 4.5e-5),
    };
    let st: Vec<Pose> = line()
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let t = i as f64 * 0.1;
            Pose::with_attitude(p.centre, [20.0 * t.sin(), -15.0 * t.cos(), 10.0 * t])
        })
        .collect();
    let r = simulate(&g, &model, &st, None).unwrap();
    let corr = FirstOrderCorrection::new(&g).unwrap();
    let mut worst: f64 = 0.0;
    for (p, rd) in st.iter().zip(&r) {
        let (_, fit) = localize_nonlinear(&g, &corr, p, rd, &model.background, None).unwrap();
        assert!(fit.converged);
        worst = worst.max((fit.source.position - source().position).norm());
    }
    assert!(worst < 1e-5, "max error {worst} m");
    // The same readings with the response ignored: far off at some stations.
    let ideal = g.with_response(None);
    let corr = FirstOrderCorrection::new(&ideal).unwrap();
    let ignored = st
        .iter()
        .zip(&r)
        .filter_map(|(p, rd)| {
            localize_nonlinear(&ideal, &corr, p, rd, &model.background, None)
                .ok()
                .map(|(_, f)| (f.source.position - source().position).norm())
        })
        .fold(0.0, f64::max);
    assert!(
        ignored > 1.0,
        "ignoring the response costs only {ignored} m"
    );
}

#[test]
fn nonlinear_fit_with_background_known() {
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let model = FieldModel {
        dipoles: vec![source()],
        background: Vec3::new(2e-5, -3e-6, 4.5e-5),
    };
    let m = per_sample_max_error(&g, &model, None);
    assert!(m < 1e-6, "max error {m}");
}

#[test]
fn joint_fit_is_millimetric_with_one_picotesla() {
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let st = line();
    let model = FieldModel::single(source());
    let mut z2 = 0.0;
    let seeds = 10;
    for seed in 0..seeds {
        let r = simulate(&g, &model, &st, Some(Noise { sigma: 1e-12, seed })).unwrap();
        let fit = fit_joint(
            &g,
            &st,
            &r,
            BackgroundMode::Known(Vec3::zeros()),
            None,
            None,
        )
        .unwrap();
        assert!(fit.converged);
        let e = fit.source.position - source().position;
        assert!(e.norm() <= 1e-3, "seed {seed}: {e:?}");
        // Residual RMS is the noise σ.
        assert!(
            (fit.residual_rms / 1e-12 - 1.0).abs() < 0.1,
            "{}",
            fit.residual_rms
        );
        for i in 0..3 {
            z2 += (e[i] / fit.position_std[i].unwrap()).powi(2);
        }
    }
    let z_rms = (z2 / (3 * seeds) as f64).sqrt();
    assert!((0.7..1.3).contains(&z_rms), "error/std RMS {z_rms}");
}

#[test]
fn joint_fit_estimates_the_background() {
    let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
    let st = line();
    let b0 = Vec3::new(2e-5, -3e-6, 4.5e-5);
    let model = FieldModel {
        dipoles: vec![source()],
        background: b0,
    };
    let r = simulate(
        &g,
        &model,
        &st,
        Some(Noise {
            sigma: 1e-12,
            seed: 3,
        }),
    )
    .unwrap();
    // Start the background at zero, as a user who does not know it would.
    let fit = fit_joint(
        &g,
        &st,
        &r,
        BackgroundMode::Estimate {
            initial: Vec3::zeros(),
        },
        None,
        None,
    );
    let fit = fit.unwrap();
    assert!(fit.converged);
    assert!(
        (fit.source.position - source().position).norm() < 1e-2,
        "{:?}",
        fit.source.position
    );
    assert!(
        (fit.background - b0).norm() < 1e-12,
        "{:?}",
        fit.background - b0
    );
    assert!(
        fit.background_std
            .unwrap()
            .iter()
            .all(|s| s.unwrap() < 1e-12)
    );
}

#[test]
fn euler_with_background_finds_source_and_background() {
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let b0 = Vec3::new(2e-5, -3e-6, 4.5e-5);
    let model = FieldModel {
        dipoles: vec![source()],
        background: b0,
    };
    let st = line();
    let r = simulate(&g, &model, &st, None).unwrap();
    let (s, b) = euler_background_start(&g, &st, &r).unwrap().unwrap();
    assert!(
        (s.position - source().position).norm() < 0.05,
        "{:?}",
        s.position
    );
    assert!((b - b0).norm() < 1e-3 * b0.norm(), "{:?}", b - b0);
    assert!((s.moment - source().moment).norm() < 1e-2 * source().moment.norm());
    // Plain Euler with the background left in is nowhere near.
    let plain = median_euler_start(&g, &st, &r, &Vec3::zeros())
        .unwrap()
        .unwrap();
    assert!((plain.position - source().position).norm() > 10.0);
}

#[test]
fn per_sample_standard_errors_are_honest() {
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let model = FieldModel::single(source());
    let pose = Pose::new(Vec3::new(20.0, 20.0, 100.0), 0.0);
    let corr = FirstOrderCorrection::new(&g).unwrap();
    let clean = g.readings(&model, &pose).unwrap();
    let mut z2 = 0.0;
    let n = 60;
    for seed in 0..n {
        let mut r = [clean];
        crate::physics::survey::add_noise(&mut r, Noise { sigma: 1e-12, seed }).unwrap();
        // σ given: with 12 readings and 6 parameters an estimated σ is itself too noisy.
        let (_, fit) =
            localize_nonlinear(&g, &corr, &pose, &r[0], &Vec3::zeros(), Some(1e-12)).unwrap();
        let e = fit.source.position - source().position;
        for i in 0..3 {
            z2 += (e[i] / fit.position_std[i].unwrap()).powi(2);
        }
    }
    let z_rms = (z2 / (3 * n) as f64).sqrt();
    assert!((0.8..1.2).contains(&z_rms), "error/std RMS {z_rms}");
}

#[test]
fn jacobian_matches_finite_differences_with_background_and_delta_h() {
    let g = CrossGradiometer::with_delta_h(0.5, 0.002)
        .unwrap()
        .with_response(Some(real_response()));
    let poses = [
        Pose::new(Vec3::new(20.0, 20.0, 100.0), 30.0),
        Pose::with_attitude(Vec3::new(-50.0, 20.0, 100.0), [12.0, -7.0, 0.0]),
    ];
    let r = [[Vec3::zeros(); 4]; 2];
    let p = SourceProblem::new(&g, &poses, &r, Vec3::new(1e-5, 0.0, 4e-5), true, true);
    let x = DVector::from_vec(vec![
        0.3, -0.2, 0.5, 4.4e7, 2e5, 9e5, 0.004, 1e-5, 2e-6, 4e-5,
    ]);
    let n = p.n_params();
    let mut jac = DMatrix::zeros(p.n_residuals(), n);
    p.jacobian(&x, &mut jac);
    for j in 0..n {
        let step = [1e-3, 1e-3, 1e-3, 1e2, 1e2, 1e2, 1e-5, 1e-9, 1e-9, 1e-9][j];
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[j] += step;
        xm[j] -= step;
        let (mut rp, mut rm) = (
            DVector::zeros(p.n_residuals()),
            DVector::zeros(p.n_residuals()),
        );
        p.residuals(&xp, &mut rp);
        p.residuals(&xm, &mut rm);
        let fd = (rp - rm) / (2.0 * step);
        assert!(
            (fd - jac.column(j)).norm() <= 1e-6 * jac.column(j).norm(),
            "column {j}"
        );
    }
}

/// A fit that ends where it has settled ([`FIT_SOURCES_SETTLE`]: one Gauss–Newton step, its
/// standard errors from the normal equations the step was made from) against the same problem solved to the
/// relative tests alone, with its standard errors made afresh at the end: over 20 noise
/// draws of two sources with the Earth's field drifting and every noise, every parameter
/// within a hundredth of its standard error and every standard error within 0.1 %.
#[test]
fn a_settled_fit_is_the_converged_fit() {
    use crate::physics::noise::{NoiseModel, covariance_from_readings, draw_survey_readings};
    use rand::SeedableRng;
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let truth = [
        Dipole::new(Vec3::new(-6.0, -1.0, -5.0), Vec3::new(20.0, -10.0, 30.0)),
        Dipole::new(Vec3::new(8.0, 2.0, -7.0), Vec3::new(-25.0, 30.0, 40.0)),
    ];
    let b0 = Vec3::new(2.1e-5, 1.5e-6, -4.4e-5);
    let rate = Vec3::new(1e-11, -2e-11, 5e-12);
    let poses: Vec<Pose> = (0..4)
        .flat_map(|l| {
            let y = -6.0 + 4.0 * l as f64;
            line_stations(Vec3::new(-30.0, y, 0.0), Vec3::new(30.0, y, 0.0), 61, 0.0).unwrap()
        })
        .collect();
    let times: Vec<f64> = (0..poses.len()).map(|i| i as f64 - 122.0).collect();
    let noise = NoiseModel {
        sigma: 0.05e-9,
        sigma_common: 0.1e-9,
        attitude_sigma: 0.005f64.to_radians(),
    };
    let starts: Vec<Dipole> = truth
        .iter()
        .map(|d| Dipole::new(d.position + Vec3::new(0.8, -0.6, 0.4), d.moment * 1.1))
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(43);
    for draw in 0..20 {
        let (reported, readings): (Vec<Pose>, Vec<Readings>) = poses
            .iter()
            .zip(&times)
            .map(|(p, t)| {
                let model = FieldModel {
                    dipoles: truth.to_vec(),
                    background: b0 + rate * *t,
                };
                draw_survey_readings(&g, &model, p, &noise, &mut rng)
            })
            .unzip();
        let cov: Vec<SampleCovariance> = readings
            .iter()
            .map(|r| covariance_from_readings(&g, r, &noise).unwrap())
            .collect();
        let (settled, sources) = fit_sources(
            &g,
            &reported,
            &readings,
            &times,
            &starts,
            b0,
            Some(Vec3::zeros()),
            Weights::Noise(&cov),
        )
        .unwrap();
        assert!(settled.converged, "draw {draw}");
        let mut problem = SourceProblem::new(&g, &reported, &readings, b0, false, true)
            .with_sources(2)
            .with_drift(&times, Vec3::zeros());
        problem.normal_equations = true;
        let x0 = problem.start_vector_of(&starts, 0.0);
        let (full, out) = solve_weighted_outcome(problem, x0, Weights::Noise(&cov)).unwrap();
        assert!(full.converged, "draw {draw}");
        assert!(full.iterations >= settled.iterations);
        for (s, src) in sources.iter().enumerate() {
            let x: Vec<f64> = src
                .source
                .position
                .iter()
                .chain(src.source.moment.iter())
                .copied()
                .collect();
            let std: Vec<f64> = src
                .position_std
                .iter()
                .chain(src.moment_std.iter())
                .map(|s| s.unwrap())
                .collect();
            for k in 0..6 {
                let reference = out.x[6 * s + k];
                let reference_std = out.std[6 * s + k].unwrap();
                assert!(
                    (x[k] - reference).abs() <= 0.01 * reference_std,
                    "draw {draw}, source {s}, parameter {k}: {} against {reference} ± {reference_std}",
                    x[k]
                );
                assert!(
                    (std[k] / reference_std - 1.0).abs() <= 1e-3,
                    "draw {draw}, source {s}, parameter {k}: σ {} against {reference_std}",
                    std[k]
                );
            }
        }
    }
}

/// Five lines over two sources of different depths and moments, the Earth's field
/// drifting in the readings: started a few metres and 10 % off, the two-source fit is
/// exact noise-free; with white, common-mode and attitude noise drawn (each sample's Σ
/// from its readings) its errors over the standard errors it reports have an RMS within
/// 0.8–1.25 on every axis of both sources over 200 draws, and χ²/ν averages to 1 within 5 %.
#[test]
fn two_sources_with_the_background_fitted_together_are_exact_and_honest() {
    use crate::physics::noise::{NoiseModel, covariance_from_readings, draw_survey_readings};
    use rand::SeedableRng;
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let truth = [
        Dipole::new(Vec3::new(-10.0, -2.0, -8.0), Vec3::new(30.0, -20.0, 60.0)),
        Dipole::new(Vec3::new(12.0, 3.0, -12.0), Vec3::new(-40.0, 50.0, 80.0)),
    ];
    let b0 = Vec3::new(2.1e-5, 1.5e-6, -4.4e-5);
    let rate = Vec3::new(1e-11, -2e-11, 5e-12);
    let poses: Vec<Pose> = (0..5)
        .flat_map(|l| {
            let y = -8.0 + 4.0 * l as f64;
            line_stations(Vec3::new(-40.0, y, 0.0), Vec3::new(40.0, y, 0.0), 41, 0.0).unwrap()
        })
        .collect();
    let times: Vec<f64> = (0..poses.len()).map(|i| i as f64 - 102.0).collect();
    let model_at = |t: f64| FieldModel {
        dipoles: truth.to_vec(),
        background: b0 + rate * t,
    };
    let starts = [
        Dipole::new(
            truth[0].position + Vec3::new(1.0, -1.0, 0.5),
            truth[0].moment * 1.1,
        ),
        Dipole::new(
            truth[1].position + Vec3::new(-1.5, 0.5, -1.0),
            truth[1].moment * 0.9,
        ),
    ];
    let fit = |poses: &[Pose], readings: &[Readings], weights: Weights<'_>| {
        fit_sources(
            &g,
            poses,
            readings,
            &times,
            &starts,
            b0 + Vec3::new(1e-7, -1e-7, 1e-7),
            Some(Vec3::zeros()),
            weights,
        )
        .unwrap()
    };
    let clean: Vec<Readings> = poses
        .iter()
        .zip(&times)
        .map(|(p, t)| g.readings(&model_at(*t), p).unwrap())
        .collect();
    let (shared, sources) = fit(&poses, &clean, Weights::Sigma(Some(1e-11)));
    assert!(shared.converged);
    for (s, d) in sources.iter().zip(&truth) {
        assert!(
            (s.source.position - d.position).norm() < 1e-6,
            "{:?}",
            s.source
        );
        assert!((s.source.moment - d.moment).norm() < 1e-6 * d.moment.norm());
    }
    assert!((shared.background - b0).norm() < 1e-15);
    let noise = NoiseModel {
        sigma: 0.05e-9,
        sigma_common: 0.1e-9,
        attitude_sigma: 0.005f64.to_radians(),
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let draws = 200;
    let mut z2 = [[0.0; 3]; 2];
    let mut chi2_over_dof = 0.0;
    for _ in 0..draws {
        let (reported, readings): (Vec<Pose>, Vec<Readings>) = poses
            .iter()
            .zip(&times)
            .map(|(p, t)| draw_survey_readings(&g, &model_at(*t), p, &noise, &mut rng))
            .unzip();
        let cov: Vec<SampleCovariance> = readings
            .iter()
            .map(|r| covariance_from_readings(&g, r, &noise).unwrap())
            .collect();
        let (shared, sources) = fit(&reported, &readings, Weights::Noise(&cov));
        assert!(shared.converged);
        chi2_over_dof += shared.chi2.unwrap() / shared.dof as f64 / draws as f64;
        for ((src, d), z2) in sources.iter().zip(&truth).zip(z2.iter_mut()) {
            for (a, z2) in z2.iter_mut().enumerate() {
                let z = (src.source.position[a] - d.position[a]) / src.position_std[a].unwrap();
                *z2 += z * z / draws as f64;
            }
        }
    }
    for (s, axes) in z2.iter().enumerate() {
        for (a, m) in axes.iter().enumerate() {
            let rms = m.sqrt();
            assert!((0.8..1.25).contains(&rms), "source {s} axis {a}: RMS {rms}");
        }
    }
    assert!((chi2_over_dof - 1.0).abs() < 0.05, "χ²/ν {chi2_over_dof}");
}

/// A fit of six shallow sources 5 m apart on lines 1 m apart (2,613 stations): the normal
/// equations leave out each source's columns past [`COLUMN_DEPTHS`] of its depth, and the
/// answer is the full problem's to a small part of its standard errors. Reference: the full
/// Jacobian (every source's columns at every station, [`SourceProblem::jacobian`]) at the
/// fit's answer gives a Gauss–Newton step within a tenth of a standard error on every
/// parameter (the two answers differ by the noise on what was left out: about the square root
/// of its 0.07 % share of the information, 3 % of σ),
/// and standard errors at most 2 % below the reported ones and none above (what is left out
/// only widens them); and the two end sources' block,
/// which the full problem has, is left out (the test is not of a problem too small to leave
/// anything out).
#[test]
fn a_fit_of_many_sources_is_the_full_problems_answer() {
    use crate::physics::noise::{NoiseModel, draw_survey_readings};
    use rand::SeedableRng;
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let truth: Vec<Dipole> = (0..6)
        .map(|k| {
            let x = -12.5 + 5.0 * k as f64;
            let m = Vec3::new(
                0.3 * k as f64 - 0.8,
                0.6 - 0.2 * k as f64,
                -1.0 - 0.1 * k as f64,
            );
            Dipole::new(Vec3::new(x, 0.3 * (k % 2) as f64, -1.5), m)
        })
        .collect();
    let model = FieldModel {
        dipoles: truth.clone(),
        background: Vec3::new(1.8e-5, 2e-6, -4.5e-5),
    };
    let poses: Vec<Pose> = (0..13)
        .flat_map(|l| {
            let y = -6.0 + l as f64;
            line_stations(Vec3::new(-20.0, y, 0.0), Vec3::new(20.0, y, 0.0), 201, 0.0).unwrap()
        })
        .collect();
    let sigma = 0.1e-9;
    let noise = NoiseModel {
        sigma,
        sigma_common: 0.0,
        attitude_sigma: 0.0,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let readings: Vec<Readings> = poses
        .iter()
        .map(|p| draw_survey_readings(&g, &model, p, &noise, &mut rng).1)
        .collect();
    let times = vec![0.0; poses.len()];
    let starts: Vec<Dipole> = truth
        .iter()
        .map(|d| Dipole::new(d.position + Vec3::new(0.2, -0.1, 0.15), d.moment * 1.2))
        .collect();
    let start_background = model.background + Vec3::new(2e-8, -1e-8, 3e-8);
    let (shared, sources) = fit_sources(
        &g,
        &poses,
        &readings,
        &times,
        &starts,
        start_background,
        None,
        Weights::Sigma(Some(sigma)),
    )
    .unwrap();
    assert!(shared.converged);
    // The full problem at the answer, in units of σ.
    let problem = SourceProblem::new(&g, &poses, &readings, shared.background, false, true)
        .with_sources(truth.len());
    let answer: Vec<Dipole> = sources.iter().map(|s| s.source).collect();
    let x = problem.start_vector_of(&answer, 0.0);
    let scale = 1.0 / (sigma * crate::physics::NT_PER_T);
    let mut r = DVector::zeros(problem.n_residuals());
    problem.residuals(&x, &mut r);
    r *= scale;
    let (mut full, mut grad) = (DMatrix::zeros(0, 0), DVector::zeros(0));
    assert!(normal_equations_from_jacobian(
        &problem, &x, &r, &mut full, &mut grad
    ));
    full *= scale * scale;
    grad *= scale;
    let (mut left_out, mut grad_left_out) = (DMatrix::zeros(0, 0), DVector::zeros(0));
    assert!(problem.normal_equations(&x, &r, &mut left_out, &mut grad_left_out));
    left_out *= scale * scale;
    // The sources at the two ends, 25 m apart, share no station's columns.
    let ends = |a: &DMatrix<f64>| a.view((0, 30), (6, 6)).norm();
    assert!(
        ends(&left_out) == 0.0 && ends(&full) > 0.0,
        "nothing was left out"
    );
    let covariance = full.clone().cholesky().unwrap().inverse();
    let step = -(covariance.clone() * grad);
    for (s, fit) in sources.iter().enumerate() {
        for a in 0..6 {
            let k = 6 * s + a;
            let std = covariance[(k, k)].sqrt();
            assert!(
                step[k].abs() < 0.1 * std,
                "source {s} parameter {a}: step {:e} of σ {std:e}",
                step[k]
            );
            let reported = if a < 3 {
                fit.position_std[a]
            } else {
                fit.moment_std[a - 3]
            }
            .unwrap();
            assert!(
                (-1e-3..0.02).contains(&(reported / std - 1.0)),
                "source {s} parameter {a}: σ {reported:e} against {std:e}"
            );
        }
    }
}

/// A window of 30 tilted samples with the Earth's field drifting, a real response and a
/// known offset, under the full noise model (white, common-mode, attitude): the fit from a
/// start metres off finds the source, B0 and Ḃ0 exactly on noise-free readings, and its
/// reported covariance is the Cramér–Rao bound F⁻¹, F = Σ JᵢᵀΣᵢ⁻¹Jᵢ with Jᵢ the central
/// differences of the simulated readings in the twelve parameters.
#[test]
fn window_fit_is_exact_noise_free_and_reports_the_cramer_rao_bound() {
    use crate::physics::noise::{NoiseModel, attitude_jacobian_at};
    let g = CrossGradiometer::with_delta_h(0.5, 0.002)
        .unwrap()
        .with_response(Some(real_response()));
    let poses: Vec<Pose> = (0..30)
        .map(|i| {
            let x = -150.0 + 10.0 * i as f64;
            let a = i as f64;
            Pose::with_attitude(
                Vec3::new(x, 20.0 + 0.1 * a, 100.0),
                [2.0 * (0.3 * a).sin(), -1.5 * (0.2 * a).cos(), 5.0 + 0.5 * a],
            )
        })
        .collect();
    let times: Vec<f64> = (0..30).map(|i| 2.0 * i as f64).collect();
    let reference = times[10];
    let dt: Vec<f64> = times.iter().map(|t| t - reference).collect();
    // θ = position m, moment A·m², B0 T, Ḃ0 T/s.
    let truth = [
        3.0, -4.0, 1.0, 4.5e7, 1e5, 1e6, 21e-6, 1.5e-6, -44e-6, 0.5e-9, -0.2e-9, 0.3e-9,
    ];
    let readings_at = |th: &[f64; 12], i: usize| {
        let v = |k: usize| Vec3::new(th[k], th[k + 1], th[k + 2]);
        let model = FieldModel {
            dipoles: vec![Dipole::new(v(0), v(3))],
            background: v(6) + v(9) * dt[i],
        };
        (g.readings(&model, &poses[i]).unwrap(), model)
    };
    let readings: Vec<Readings> = (0..30).map(|i| readings_at(&truth, i).0).collect();
    let noise = NoiseModel {
        sigma: 0.02e-9,
        sigma_common: 0.05e-9,
        attitude_sigma: 0.005f64.to_radians(),
    };
    let cov: Vec<SampleCovariance> = (0..30)
        .map(|i| {
            let (_, model) = readings_at(&truth, i);
            let j = attitude_jacobian_at(&g, &model, &poses[i]).unwrap();
            SampleCovariance::new(&noise, &j).unwrap()
        })
        .collect();
    let start = Dipole::new(Vec3::new(6.0, -6.0, 5.0), Vec3::new(5e7, 0.0, 0.0));
    let fit = fit_window(
        &g,
        &poses,
        &readings,
        &dt,
        &start,
        Vec3::new(21.005e-6, 1.5e-6, -44e-6),
        Some(Vec3::zeros()),
        Weights::Noise(&cov),
    )
    .unwrap();
    assert!(fit.converged);
    let want = |k: usize| Vec3::new(truth[k], truth[k + 1], truth[k + 2]);
    assert!((fit.source.position - want(0)).norm() < 1e-6);
    assert!((fit.source.moment - want(3)).norm() < 1e-2);
    assert!((fit.background - want(6)).norm() < 1e-15);
    assert!((fit.drift.unwrap() - want(9)).norm() < 1e-17);
    assert!(fit.chi2.unwrap() < 1e-6);
    assert_eq!(fit.dof, 12 * 30 - 12);
    // The bound, from central differences of the simulator.
    let steps = [
        1e-3, 1e-3, 1e-3, 1e2, 1e2, 1e2, 1e-10, 1e-10, 1e-10, 1e-12, 1e-12, 1e-12,
    ];
    let mut fisher = nalgebra::SMatrix::<f64, 12, 12>::zeros();
    for (i, sample_cov) in cov.iter().enumerate() {
        let mut jac = nalgebra::SMatrix::<f64, 12, 12>::zeros();
        for (p, step) in steps.iter().enumerate() {
            let (mut up, mut down) = (truth, truth);
            up[p] += step;
            down[p] -= step;
            let (ru, rd) = (readings_at(&up, i).0, readings_at(&down, i).0);
            for k in 0..4 {
                for a in 0..3 {
                    jac[(3 * k + a, p)] = (ru[k][a] - rd[k][a]) / (2.0 * step);
                }
            }
        }
        let sigma_inv = sample_cov.dense().try_inverse().unwrap();
        fisher += jac.transpose() * sigma_inv * jac;
    }
    // Inverted in scaled units (the parameters span 16 decades).
    let d = nalgebra::SVector::<f64, 12>::from_fn(|i, _| fisher[(i, i)].sqrt());
    let scaled = fisher.component_div(&(d * d.transpose()));
    let crb = scaled
        .try_inverse()
        .unwrap()
        .component_div(&(d * d.transpose()));
    let reported = fit.position_covariance.unwrap();
    let bound = crb.fixed_view::<3, 3>(0, 0).into_owned();
    assert!(
        (reported - bound).norm() <= 0.01 * bound.norm(),
        "{reported} vs {bound}"
    );
    let stds = [
        fit.moment_std,
        fit.background_std.unwrap(),
        fit.drift_std.unwrap(),
    ];
    for (b, block) in stds.iter().enumerate() {
        for (a, s) in block.iter().enumerate() {
            let i = 3 * (b + 1) + a;
            let s = s.unwrap();
            let want = crb[(i, i)].sqrt();
            assert!(
                (s / want - 1.0).abs() < 0.01,
                "parameter {i}: {s} vs {want}"
            );
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
    /// The window fit on the normal equations ends where the MINPACK path ends: random
    /// sources, backgrounds, drifts and noise over a 30-sample window, white or with the
    /// attitude term; the same minimum (χ² to 10⁻⁹ relative), the position within 10⁻³ of
    /// its standard error, the standard errors to 10⁻⁶.
    #[test]
    fn the_normal_equations_find_the_minpack_minimum(
        x in -40.0..40.0f64, y in -20.0..20.0f64, depth in 40.0..120.0f64,
        mx in -5e7..5e7f64, my in -5e7..5e7f64, mz in 1e6..5e7f64,
        bx in -3e4..3e4f64, drift in -1.0..1.0f64, seed in 0u64..1000, attitude in proptest::bool::ANY,
    ) {
        use crate::physics::noise::{NoiseModel, attitude_jacobian_at};
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let poses = line_stations(
            Vec3::new(-150.0, 20.0, 0.0),
            Vec3::new(150.0, 20.0, 0.0),
            30,
            0.0,
        )
        .unwrap();
        let source = Dipole::new(Vec3::new(x, y, -depth), Vec3::new(mx, my, mz));
        let b0 = Vec3::new(bx, 1.5e3, -4.4e4) * 1e-9;
        let rate = Vec3::new(drift, -drift, 0.5 * drift) * 1e-9;
        let dt: Vec<f64> = (0..30).map(|i| i as f64 - 15.0).collect();
        let mut readings = simulate(
            &g,
            &FieldModel { dipoles: vec![source], background: b0 },
            &poses,
            Some(Noise { sigma: 2e-11, seed }),
        )
        .unwrap();
        for (r, t) in readings.iter_mut().zip(&dt) {
            for v in r.iter_mut() {
                *v += rate * *t;
            }
        }
        let noise = NoiseModel {
            sigma: 2e-11,
            sigma_common: 0.0,
            attitude_sigma: if attitude { 0.005f64.to_radians() } else { 0.0 },
        };
        let cov: Vec<SampleCovariance> = poses
            .iter()
            .map(|p| {
                let model = FieldModel { dipoles: vec![source], background: b0 };
                let j = attitude_jacobian_at(&g, &model, p).unwrap();
                SampleCovariance::new(&noise, &j).unwrap()
            })
            .collect();
        let factors = inverse_factors(&cov).unwrap();
        // A start a few metres and per cent off, as euler_window's would be.
        let start = Dipole::new(
            source.position + Vec3::new(2.0, -1.0, 3.0),
            source.moment * 1.05,
        );
        let fit = |normal: bool| {
            let mut p = SourceProblem::new(&g, &poses, &readings, b0, false, true)
                .with_drift(&dt, Vec3::zeros());
            p.normal_equations = normal;
            let x0 = p.start_vector(&start, 0.0);
            solve_weighted(p, x0, Weights::Whitened { factors: &factors, sigma: 2e-11 })
                .unwrap()
        };
        let (fast, plain) = (fit(true), fit(false));
        proptest::prop_assert!(fast.converged && plain.converged);
        let (cf, cp) = (fast.chi2.unwrap(), plain.chi2.unwrap());
        proptest::prop_assert!((cf - cp).abs() <= 1e-9 * cp, "chi2 {} vs {}", cf, cp);
        for a in 0..3 {
            let s = plain.position_std[a].unwrap();
            let d = (fast.source.position[a] - plain.source.position[a]).abs();
            proptest::prop_assert!(d <= 1e-3 * s, "axis {}: {} m apart, std {}", a, d, s);
            let sf = fast.position_std[a].unwrap();
            proptest::prop_assert!((sf / s - 1.0).abs() < 1e-6, "std {} vs {}", sf, s);
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// The normal equations accumulated station by station equal JᵀJ and Jᵀr made from
    /// the whole Jacobian, entry by entry (to 10⁻¹¹ of the diagonal's scale): random
    /// the whole Jacobian, entry by entry (to 10⁻¹¹ of the diagonal's scale): random
    /// known, fitted, or fitted with Ḃ0.
    #[test]
    fn structured_normal_equations_equal_the_jacobians(
        x in -40.0..40.0f64, y in -20.0..20.0f64, depth in 20.0..120.0f64,
        mx in -5e7..5e7f64, my in -5e7..5e7f64, mz in 1e6..5e7f64,
        tilt in -20.0..20.0f64, whiten in proptest::bool::ANY, background in 0usize..3,
        sources in 1usize..4,
    ) {
        use crate::physics::noise::{NoiseModel, attitude_jacobian_at};
        let g = CrossGradiometer::nominal(0.5).unwrap().with_response(Some(real_response()));
        let poses: Vec<Pose> = (0..12)
            .map(|i| {
                let t = i as f64;
                Pose::with_attitude(
                    Vec3::new(-60.0 + 10.0 * t, 20.0, 0.0),
                    [tilt * (0.3 * t).sin(), -0.5 * tilt, 7.0 * t],
                )
            })
            .collect();
        let source = Dipole::new(Vec3::new(x, y, -depth), Vec3::new(mx, my, mz));
        // Further sources along the line, of other moments.
        let all: Vec<Dipole> = (0..sources)
            .map(|s| {
                let f = s as f64;
                Dipole::new(
                    source.position + Vec3::new(25.0 * f, -5.0 * f, 3.0 * f),
                    source.moment * (1.0 - 0.3 * f),
                )
            })
            .collect();
        let b0 = Vec3::new(2.1e-5, 1.5e-6, -4.4e-5);
        let model = FieldModel { dipoles: all.clone(), background: b0 };
        let readings = simulate(&g, &model, &poses, Some(Noise { sigma: 1e-10, seed: 7 }))
            .unwrap();
        let dt: Vec<f64> = (0..12).map(|i| i as f64 - 6.0).collect();
        let noise = NoiseModel {
            sigma: 2e-11,
            sigma_common: 1e-10,
            attitude_sigma: 0.01f64.to_radians(),
        };
        let cov: Vec<SampleCovariance> = poses
            .iter()
            .map(|p| {
                let j = attitude_jacobian_at(&g, &model, p).unwrap();
                SampleCovariance::new(&noise, &j).unwrap()
            })
            .collect();
        let factors = inverse_factors(&cov).unwrap();
        let mut problem =
            SourceProblem::new(&g, &poses, &readings, b0 * 0.99, false, background > 0)
                .with_sources(sources);
        if background == 2 {
            problem = problem.with_drift(&dt, Vec3::new(1e-10, -2e-10, 3e-11));
        }
        if whiten {
            problem.whitened_by(std::borrow::Cow::Borrowed(&factors));
        }
        let starts: Vec<Dipole> = all
            .iter()
            .map(|d| Dipole::new(d.position + Vec3::new(1.0, -2.0, 0.5), d.moment * 0.97))
            .collect();
        let x0 = problem.start_vector_of(&starts, 0.0);
        let mut r = DVector::zeros(problem.n_residuals());
        problem.residuals(&x0, &mut r);
        let n = problem.n_params();
        let (mut a, mut gr) = (DMatrix::zeros(n, n), DVector::zeros(n));
        let (mut a_ref, mut g_ref) = (DMatrix::zeros(n, n), DVector::zeros(n));
        proptest::prop_assert!(problem.normal_equations(&x0, &r, &mut a, &mut gr));
        proptest::prop_assert!(normal_equations_from_jacobian(
            &problem, &x0, &r, &mut a_ref, &mut g_ref
        ));
        for i in 0..n {
            for j in 0..n {
                let scale = (a_ref[(i, i)] * a_ref[(j, j)]).sqrt();
                let d = (a[(i, j)] - a_ref[(i, j)]).abs();
                proptest::prop_assert!(d <= 1e-11 * scale, "A[{},{}]: {} vs {}", i, j, a[(i, j)], a_ref[(i, j)]);
            }
            let scale = (a_ref[(i, i)] * r.norm_squared()).sqrt();
            let d = (gr[i] - g_ref[i]).abs();
            proptest::prop_assert!(d <= 1e-11 * scale, "g[{}]: {} vs {}", i, gr[i], g_ref[i]);
        }
    }
}

#[test]
fn degenerate_inputs_are_errors() {
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let pose = Pose::new(Vec3::new(0.0, 0.0, 100.0), 0.0);
    let corr = FirstOrderCorrection::new(&g).unwrap();
    let zero = [Vec3::zeros(); 4];
    assert!(matches!(
        localize_nonlinear(&g, &corr, &pose, &zero, &Vec3::zeros(), None),
        Err(NonlinearError::Euler(EulerError::Singular { .. }))
    ));
    assert_eq!(
        fit_joint(
            &g,
            &[pose],
            &[zero],
            BackgroundMode::Known(Vec3::zeros()),
            None,
            None
        ),
        Err(PhysicsError::BadStart(
            "Euler fails on every sample (singular tensor)"
        ))
    );
    assert_eq!(
        fit_joint(
            &g,
            &[],
            &[],
            BackgroundMode::Known(Vec3::zeros()),
            None,
            None
        ),
        Err(PhysicsError::NoSamples)
    );
    let mut nan = zero;
    nan[0].x = f64::NAN;
    assert!(fit_sample(&g, &pose, &nan, &Vec3::zeros(), &source(), None).is_err());
    assert_eq!(
        fit_sample(&g, &pose, &zero, &Vec3::zeros(), &source(), Some(-1.0)),
        Err(PhysicsError::InvalidSigma(-1.0))
    );
}
