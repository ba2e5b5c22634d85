use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::*;
use crate::physics::dipole::Dipole;
use crate::physics::euler::FirstOrderCorrection;
use crate::physics::gradiometer::real_instrument;
use crate::physics::noise::draw_survey_readings;
use crate::physics::noise::{Mat12, NoiseModel};
use crate::physics::uncertainty::ReadingImages;
use crate::physics::{CrossGradiometer, FieldModel, PhysicsError, Pose, Readings, Vec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The Earth's field of PHYSICS.md's example, T, world.
const EARTH: [f64; 3] = [2.1e-5, 1.5e-6, -4.4e-5];

/// Away from every source, with the Earth's field, an attitude error and common-mode
/// noise in the readings, A²/F² averages to 1 over 20,000 draws (to 2 %; its sampling
/// error is about 0.5 %), with and without a common-mode term.
#[test]
fn the_floor_is_the_amplitude_of_noise_alone() {
    let g = real_instrument();
    let correction = FirstOrderCorrection::new(&g).unwrap();
    let images = ReadingImages::new(&correction, g.response());
    let model = FieldModel {
        dipoles: vec![],
        background: Vec3::from(EARTH),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for (sigma, common) in [(0.02e-9, 0.0), (0.02e-9, 0.5e-9)] {
        let noise = NoiseModel {
            sigma,
            sigma_common: common,
            attitude_sigma: 0.01f64.to_radians(),
        };
        let floor = amplitude_floor(&images, &noise);
        if common > 0.0 {
            // The common-mode term is a part of F² this test would miss were it left out.
            let white = amplitude_floor(&images, &NoiseModel::white(sigma));
            assert!((floor / white).powi(2) > 1.1, "{floor} vs {white}");
        }
        let draws = 20_000;
        let mean: f64 = (0..draws)
            .map(|i| {
                let pose = Pose::with_attitude(
                    Vec3::new(i as f64, 0.0, 0.0),
                    [3.0, -2.0, (i % 360) as f64],
                );
                let (_, r) = draw_survey_readings(&g, &model, &pose, &noise, &mut rng);
                let a = amplitude(&g, &correction, &r).unwrap();
                (a / floor).powi(2)
            })
            .sum::<f64>()
            / draws as f64;
        assert!((mean - 1.0).abs() < 0.02, "σ_c {common}: mean A²/F² {mean}");
    }
    // The common-mode term is there (the gains and offsets keep it from cancelling) and
    // small beside a white term of the same σ.
    let white = amplitude_floor(&images, &NoiseModel::white(1e-9));
    let common = amplitude_floor(
        &images,
        &NoiseModel {
            sigma: 1e-30,
            sigma_common: 1e-9,
            attitude_sigma: 0.0,
        },
    );
    assert!(common > 0.0 && common < 0.2 * white, "{common} vs {white}");
}

/// A line over a dipole: its amplitude is ‖G‖ of the dipole's field (the analytic gradient,
/// not Eq 4's differences) to the finite baseline's error, and the one peak above the
/// threshold is at the sample nearest the source, whatever the noise on its top.
#[test]
fn a_dipole_makes_one_peak_above_it() {
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let correction = FirstOrderCorrection::new(&g).unwrap();
    let images = ReadingImages::new(&correction, None);
    let source = Dipole::new(Vec3::new(3.0, 1.0, -12.0), Vec3::new(200.0, -100.0, 400.0));
    let model = FieldModel {
        dipoles: vec![source],
        background: Vec3::from(EARTH),
    };
    let noise = NoiseModel {
        sigma: 0.05e-9,
        sigma_common: 0.0,
        attitude_sigma: 0.01f64.to_radians(),
    };
    let floor = amplitude_floor(&images, &noise);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..20 {
        let snr: Vec<f64> = (0..401)
            .map(|i| {
                let pose = Pose::new(Vec3::new(-100.0 + 0.5 * i as f64, 0.0, 0.0), 90.0);
                let (_, r) = draw_survey_readings(&g, &model, &pose, &noise, &mut rng);
                amplitude(&g, &correction, &r).unwrap() / floor
            })
            .collect();
        let peaks = line_peaks(&snr, 6.0, 3.0);
        assert_eq!(peaks.len(), 1, "{peaks:?}");
        // The sample at x = 3 m is index 206; the amplitude's top is flat over a few.
        let x = -100.0 + 0.5 * peaks[0].index as f64;
        assert!((x - 3.0).abs() < 4.0, "peak at {x} m");
    }
    // Noise-free, the amplitude against the analytic gradient's norm at the centre.
    let pose = Pose::new(Vec3::new(3.0, 0.0, 0.0), 0.0);
    let r = g.readings(&model, &pose).unwrap();
    let a = amplitude(&g, &correction, &r).unwrap();
    let exact = model.gradient(&pose.centre).norm();
    assert!((a / exact - 1.0).abs() < 0.01, "{a} vs {exact}");
}

/// A window's whitening from the last one's: the samples both hold take the last one's
/// (marked matrices), the others are made (each the identity times its index); a window is
/// kept only while the job's count stays within the budget, and gives its samples back
/// when it goes.
#[test]
fn a_window_takes_its_whitening_from_the_last_where_that_holds_the_sample() {
    let kept = Arc::new(AtomicUsize::new(0));
    let marked = |i: usize| Mat12::from_element(-(i as f64));
    let before = KeptWindow::new(
        vec![1, 3, 5, 8],
        vec![1, 3, 5, 8].into_iter().map(marked).collect(),
        &kept,
    )
    .unwrap();
    assert_eq!(kept.load(Ordering::Relaxed), 4);
    let made = |i: usize| -> Result<Mat12, PhysicsError> { Ok(Mat12::identity() * i as f64) };
    let idx = [0, 1, 2, 3, 6, 8, 9];
    let white = whitening_of(&idx, Some(&before), &made).unwrap();
    for (&i, w) in idx.iter().zip(&white) {
        let expected = if [1, 3, 8].contains(&i) {
            marked(i)
        } else {
            Mat12::identity() * i as f64
        };
        assert_eq!(*w, expected, "sample {i}");
    }
    let fresh = whitening_of(&idx, None, &made).unwrap();
    assert!(
        idx.iter()
            .zip(&fresh)
            .all(|(&i, w)| *w == Mat12::identity() * i as f64)
    );
    let failing = |_: usize| -> Result<Mat12, PhysicsError> { Err(PhysicsError::NoSamples) };
    assert!(whitening_of(&[1, 3], Some(&before), &failing).is_ok());
    assert!(whitening_of(&[1, 2], Some(&before), &failing).is_err());
    let too_many = vec![0; WHITENING_KEPT - 3];
    let refused = KeptWindow::new(too_many, Vec::new(), &kept);
    assert!(refused.is_none());
    assert_eq!(kept.load(Ordering::Relaxed), 4);
    drop(before);
    assert_eq!(kept.load(Ordering::Relaxed), 0);
    let now = KeptWindow::new(vec![0; WHITENING_KEPT - 3], Vec::new(), &kept);
    assert!(now.is_some());
    assert_eq!(kept.load(Ordering::Relaxed), WHITENING_KEPT - 3);
}

/// Peaks by hand: a plateau stands once, a bump on a higher one's flank is not a peak of
/// its own, two tops separated by a deep valley are two, NaN breaks nothing.
#[test]
fn peaks_are_local_tops_with_their_prominence() {
    let s = [0.0, 7.0, 7.0, 1.0, 9.0, 8.5, 8.8, 2.0, f64::NAN, 6.5, 0.0];
    let p = line_peaks(&s, 6.0, 3.0);
    let idx: Vec<usize> = p.iter().map(|p| p.index).collect();
    // 1 (plateau 7, valley 1 to the higher 9: prominence 6), 4 (the highest of its
    // side), not 6 (8.8 drops only to 8.5 before the higher 9), 9 (6.5, valleys to NaN
    // and the end: no higher ground on its right, its left's lowest is the NaN gap).
    assert_eq!(idx, vec![1, 4, 9]);
    assert!(line_peaks(&s, 10.0, 3.0).is_empty());
    assert_eq!(line_peaks(&[8.0; 5], 6.0, 3.0).len(), 1);
}

/// Seven lines 5 m apart, 61 samples each (2 m apart, 1 s apart, one line after the
/// other), over `targets`, with the Earth's field drifting, white, common-mode and
/// attitude noise drawn: the survey and its reported poses.
struct Drawn {
    poses: Vec<Pose>,
    readings: Vec<Readings>,
    lines: Vec<usize>,
    times: Vec<f64>,
}

fn survey_noise() -> NoiseModel {
    NoiseModel {
        sigma: 0.05e-9,
        sigma_common: 0.1e-9,
        attitude_sigma: 0.005f64.to_radians(),
    }
}

fn draw_survey(g: &CrossGradiometer, targets: &[Dipole], rng: &mut ChaCha8Rng) -> Drawn {
    let lines: Vec<f64> = (0..7).map(|l| -15.0 + 5.0 * l as f64).collect();
    let xs: Vec<f64> = (0..61).map(|i| -60.0 + 2.0 * i as f64).collect();
    draw_survey_on(g, targets, &lines, &xs, rng)
}

/// A survey of lines along x at `lines` (y, m), samples at `xs` on each, one a second.
fn draw_survey_on(
    g: &CrossGradiometer,
    targets: &[Dipole],
    lines: &[f64],
    xs: &[f64],
    rng: &mut ChaCha8Rng,
) -> Drawn {
    draw_survey_under(g, targets, lines, xs, &survey_noise(), rng)
}

/// [`draw_survey_on`] under the noise model `noise`.
fn draw_survey_under(
    g: &CrossGradiometer,
    targets: &[Dipole],
    lines: &[f64],
    xs: &[f64],
    noise: &NoiseModel,
    rng: &mut ChaCha8Rng,
) -> Drawn {
    let rate = Vec3::new(2e-11, -1e-11, 1e-11);
    let mut d = Drawn {
        poses: vec![],
        readings: vec![],
        lines: vec![],
        times: vec![],
    };
    for (l, &y) in lines.iter().enumerate() {
        for &x in xs {
            let t = d.poses.len() as f64;
            let model = FieldModel {
                dipoles: targets.to_vec(),
                background: Vec3::from(EARTH) + rate * t,
            };
            let pose = Pose::with_attitude(Vec3::new(x, y, 0.0), [1.0, -2.0, 0.0]);
            let (seen, r) = draw_survey_readings(g, &model, &pose, noise, rng);
            d.poses.push(seen);
            d.readings.push(r);
            d.lines.push(l);
            d.times.push(t);
        }
    }
    d
}

fn detect(g: &CrossGradiometer, d: &Drawn) -> Detection {
    detect_navigated(g, d, None)
}

/// [`detect`] under the noise model `noise`.
fn detect_under(g: &CrossGradiometer, d: &Drawn, noise: &NoiseModel) -> Detection {
    detect_with(g, d, None, noise)
}

/// Three targets of different depths and moments (peak ratios about 20 to 100): each
/// found once in every one of 30 draws, nothing else, and their position errors over the
/// standard errors reported have an RMS within 0.8–1.25 on every axis over the 90 targets.
#[test]
fn every_target_is_found_once_with_an_honest_position() {
    let g = real_instrument();
    let truth = [
        Dipole::new(Vec3::new(-30.0, -5.0, -5.0), Vec3::new(30.0, -20.0, -40.0)),
        Dipole::new(Vec3::new(0.0, 7.0, -8.0), Vec3::new(-20.0, 20.0, 30.0)),
        Dipole::new(Vec3::new(35.0, 0.0, -6.0), Vec3::new(0.0, 40.0, -20.0)),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut z2 = [0.0; 3];
    let mut count = 0;
    for draw in 0..30 {
        let d = draw_survey(&g, &truth, &mut rng);
        let found = detect(&g, &d);
        let brief: Vec<String> = found
            .targets
            .iter()
            .map(|t| {
                format!(
                    "{:.2?} |m| {:.2} snr {:.1} {:?} own {:?} n {} group {:?}",
                    t.fit.source.position.as_slice(),
                    t.fit.source.moment.norm(),
                    t.snr,
                    t.status,
                    t.own,
                    t.own_samples,
                    t.group
                )
            })
            .collect();
        assert_eq!(found.targets.len(), 3, "draw {draw}: {brief:#?}");
        for t in &truth {
            let near: Vec<&Target> = found
                .targets
                .iter()
                .filter(|f| (f.fit.source.position - t.position).norm() < 2.0)
                .collect();
            assert_eq!(near.len(), 1, "draw {draw}: {t:?} in {:?}", found.targets);
            let f = near[0];
            assert_eq!(f.status, TargetStatus::Ok, "draw {draw}: {brief:#?}");
            assert!((f.depth_m + t.position.z).abs() < 1.0);
            for (a, z2) in z2.iter_mut().enumerate() {
                let z = (f.fit.source.position[a] - t.position[a]) / f.fit.position_std[a].unwrap();
                *z2 += z * z;
            }
            count += 1;
        }
    }
    for (a, s) in z2.iter().enumerate() {
        let rms = (s / count as f64).sqrt();
        assert!((0.8..1.25).contains(&rms), "axis {a}: RMS {rms}");
    }
}

/// A survey dense enough that every window is cut to its nearest [`MAX_WINDOW_SAMPLES`]
/// (lines 1 m apart, a sample every 0.2 m): two targets, 4 m and 7 m down, each found in
/// every one of 40 draws, and their position errors over the standard errors reported have
/// an RMS within 0.8–1.25 on every axis over the 80 targets.
#[test]
fn a_window_cut_to_its_nearest_samples_keeps_honest_positions() {
    let g = real_instrument();
    let truth = [
        Dipole::new(Vec3::new(-18.0, -3.0, -4.0), Vec3::new(6.0, -4.0, -8.0)),
        Dipole::new(Vec3::new(18.0, 2.0, -7.0), Vec3::new(-20.0, 15.0, 25.0)),
    ];
    let lines: Vec<f64> = (0..31).map(|l| -15.0 + l as f64).collect();
    let xs: Vec<f64> = (0..301).map(|i| -30.0 + 0.2 * i as f64).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let mut z2 = [0.0; 3];
    let mut count = 0;
    for draw in 0..40 {
        let d = draw_survey_on(&g, &truth, &lines, &xs, &mut rng);
        let found = detect(&g, &d);
        for t in &truth {
            let near: Vec<&Target> = found
                .targets
                .iter()
                .filter(|f| (f.fit.source.position - t.position).norm() < 1.0)
                .collect();
            assert_eq!(near.len(), 1, "draw {draw}: {t:?} in {:?}", found.targets);
            let f = near[0];
            assert_eq!(
                f.status,
                TargetStatus::Ok,
                "draw {draw}: {f:?} of {} candidates, {} merged: {:?}",
                found.candidates,
                found.merged,
                found
                    .targets
                    .iter()
                    .map(|t| (t.fit.source.position, t.status, t.group.samples))
                    .collect::<Vec<_>>()
            );
            // Its window was cut, and fitted alone.
            assert_eq!(f.group.samples, MAX_WINDOW_SAMPLES, "draw {draw}: {f:?}");
            for (a, z2) in z2.iter_mut().enumerate() {
                let z = (f.fit.source.position[a] - t.position[a]) / f.fit.position_std[a].unwrap();
                *z2 += z * z;
            }
            count += 1;
        }
    }
    for (a, s) in z2.iter().enumerate() {
        let rms = (s / count as f64).sqrt();
        assert!((0.8..1.25).contains(&rms), "axis {a}: RMS {rms}");
    }
}

/// No target where there is none: 20 draws of the same survey over nothing but the Earth's
/// drifting field and the noise.
#[test]
fn an_empty_survey_has_no_targets() {
    let g = real_instrument();
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    for draw in 0..20 {
        let d = draw_survey(&g, &[], &mut rng);
        let found = detect(&g, &d);
        assert!(found.targets.is_empty(), "draw {draw}: {:?}", found.targets);
        assert_eq!(found.candidates, 0);
    }
}

/// Two targets closer than their depth (3 m apart at 8 m, as strong as each other): in each
/// of 10 draws they are either resolved — two targets, each within a metre of one of them —
/// or reported as one target whose fit is `inconsistent`, never as one `ok` target.
#[test]
fn two_targets_closer_than_their_depth_are_resolved_or_inconsistent() {
    let g = real_instrument();
    let truth = [
        Dipole::new(Vec3::new(-1.5, 0.0, -8.0), Vec3::new(40.0, -30.0, -60.0)),
        Dipole::new(Vec3::new(1.5, 1.0, -8.0), Vec3::new(-50.0, 20.0, -50.0)),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(37);
    for draw in 0..10 {
        let d = draw_survey(&g, &truth, &mut rng);
        let found = detect(&g, &d);
        let resolved = found.targets.len() == 2
            && truth.iter().all(|t| {
                found
                    .targets
                    .iter()
                    .any(|f| (f.fit.source.position - t.position).norm() < 1.0)
            });
        let flagged =
            found.targets.len() == 1 && found.targets[0].status == TargetStatus::Inconsistent;
        assert!(resolved || flagged, "draw {draw}: {:?}", found.targets);
    }
}

/// The Kolmogorov–Smirnov distance of `p` from the uniform distribution on [0, 1].
fn ks_uniform(mut p: Vec<f64>) -> f64 {
    p.sort_by(f64::total_cmp);
    let n = p.len() as f64;
    p.iter()
        .enumerate()
        .map(|(i, &x)| (x - i as f64 / n).max((i + 1) as f64 / n - x))
        .fold(0.0, f64::max)
}

/// Two targets 10 m apart at 5 and 6 m, fitted together as one group: over 30 draws each
/// target's own p-value (over the samples it dominates, on its share of the group's degrees of
/// freedom) and the group's are uniform (Kolmogorov–Smirnov distance below the 1 % point,
/// 1.63/√n), the members' own degrees of freedom add up to the group's (to rounding) and their
/// samples to the window's, and both share one group.
#[test]
fn each_target_of_a_group_has_its_own_honest_fit_quality() {
    let g = real_instrument();
    let truth = [
        Dipole::new(Vec3::new(-5.0, 0.0, -5.0), Vec3::new(20.0, -10.0, -30.0)),
        Dipole::new(Vec3::new(5.0, 2.0, -6.0), Vec3::new(-15.0, 20.0, 25.0)),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(53);
    let (mut own, mut group) = (Vec::new(), Vec::new());
    for draw in 0..30 {
        let d = draw_survey(&g, &truth, &mut rng);
        let found = detect(&g, &d);
        assert_eq!(found.targets.len(), 2, "draw {draw}: {:?}", found.targets);
        let (a, b) = (&found.targets[0], &found.targets[1]);
        assert_eq!(a.group, b.group, "draw {draw}: one fit");
        let dof = a.group.chi2.expect("group χ²").dof;
        let (da, db) = (a.own.expect("own").dof, b.own.expect("own").dof);
        assert!((da + db).abs_diff(dof) <= 1, "{da} + {db} vs {dof}");
        assert_eq!(a.own_samples + b.own_samples, a.group.samples);
        for t in [a, b] {
            own.push(t.own.and_then(|c| c.p_value()).expect("own p"));
        }
        group.push(a.group.chi2.and_then(|c| c.p_value()).expect("group p"));
    }
    let (d_own, d_group) = (ks_uniform(own.clone()), ks_uniform(group.clone()));
    assert!(d_own < 1.63 / 60f64.sqrt(), "own: D {d_own} of {own:?}");
    assert!(
        d_group < 1.63 / 30f64.sqrt(),
        "group: D {d_group} of {group:?}"
    );
}

/// A survey of [`draw_survey`]'s lines whose reported positions carry a navigation error drawn
/// here as a first-order Gauss–Markov process (e_{k+1} = ρ e_k + √(1 − ρ²) σ ξ, ρ = e^(−Δt/τ),
/// Δt = 1 s a sample, the survey's clock running on across lines) and whose reported headings
/// are off by one bias `heading_deg` for the whole survey.
fn draw_navigated(
    g: &CrossGradiometer,
    targets: &[Dipole],
    sigma: Vec3,
    tau: f64,
    heading_deg: f64,
    rng: &mut ChaCha8Rng,
) -> Drawn {
    use rand_distr::{Distribution, StandardNormal};
    let mut d = draw_survey(g, targets, rng);
    let rho = (-1.0 / tau).exp();
    let mut gauss = || -> f64 { StandardNormal.sample(&mut *rng) };
    let mut e = Vec3::from_fn(|a, _| sigma[a] * gauss());
    for pose in &mut d.poses {
        let [roll, pitch, heading] = pose.attitude_deg();
        *pose = Pose::with_attitude(pose.centre + e, [roll, pitch, heading + heading_deg]);
        let step = Vec3::from_fn(|a, _| sigma[a] * gauss());
        e = e * rho + step * (1.0 - rho * rho).sqrt();
    }
    d
}

/// [`detect`] with the navigation's errors marginalised.
fn detect_navigated(g: &CrossGradiometer, d: &Drawn, nav: Option<Navigation>) -> Detection {
    detect_with(g, d, nav, &survey_noise())
}

/// [`detect_navigated`] under the noise model `noise`.
fn detect_with(
    g: &CrossGradiometer,
    d: &Drawn,
    nav: Option<Navigation>,
    noise: &NoiseModel,
) -> Detection {
    let correction = FirstOrderCorrection::new(g).unwrap();
    let survey = Survey {
        poses: &d.poses,
        readings: &d.readings,
        lines: &d.lines,
        times: Some(&d.times),
        navigation: nav,
        clock: Some(&d.times),
    };
    let ask = Detect {
        snr: 6.0,
        max_targets: 1000,
        min_p_value: 1e-3,
    };
    find_targets(g, &correction, &survey, noise, &ask, &|| true).unwrap()
}

/// GNSS-like position errors (2, 2, 3 cm, τ = 20 s) and a heading bias (σ 0.05°), drawn by the
/// test: with the navigation marginalised, the position errors over the standard errors have an
/// RMS within 0.8–1.25 on every axis over 300 targets (100 draws of three) and at most 10 % of
/// them are `inconsistent`; without it (the same draws' first 20), the RMS is past 2 on the
/// horizontal axes — the errors are centimetres and the σ millimetres.
#[test]
fn navigation_errors_marginalised_leave_honest_positions() {
    let g = real_instrument();
    let truth = [
        Dipole::new(Vec3::new(-30.0, -5.0, -5.0), Vec3::new(30.0, -20.0, -40.0)),
        Dipole::new(Vec3::new(0.0, 7.0, -8.0), Vec3::new(-20.0, 20.0, 30.0)),
        Dipole::new(Vec3::new(35.0, 0.0, -6.0), Vec3::new(0.0, 40.0, -20.0)),
    ];
    let sigma = Vec3::new(0.02, 0.02, 0.03);
    let (tau, heading_sigma) = (20.0, 0.05f64);
    let nav = Navigation {
        position_sigma: sigma,
        correlation: Some(tau),
        heading_sigma: heading_sigma.to_radians(),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(61);
    let (mut z2, mut bare) = ([0.0; 3], [0.0; 3]);
    let (mut count, mut bare_count, mut inconsistent) = (0, 0, 0);
    let z = |f: &Target, t: &Dipole, a: usize| {
        (f.fit.source.position[a] - t.position[a]) / f.fit.position_std[a].unwrap()
    };
    for draw in 0..100 {
        let bias: f64 = {
            use rand_distr::{Distribution, StandardNormal};
            let x: f64 = StandardNormal.sample(&mut rng);
            heading_sigma * x
        };
        let d = draw_navigated(&g, &truth, sigma, tau, bias, &mut rng);
        let found = detect_navigated(&g, &d, Some(nav));
        let plain = (draw < 20).then(|| detect_navigated(&g, &d, None));
        for t in &truth {
            let near = |list: &Detection| -> Option<Target> {
                list.targets
                    .iter()
                    .find(|f| (f.fit.source.position - t.position).norm() < 2.0)
                    .cloned()
            };
            let f = near(&found).unwrap_or_else(|| {
                let list: Vec<_> = found
                    .targets
                    .iter()
                    .map(|f| (f.fit.source, f.status, f.group.converged))
                    .collect();
                panic!(
                    "draw {draw}: {t:?} not found in {list:?} ({} candidates, {} merged)",
                    found.candidates, found.merged
                )
            });
            inconsistent += usize::from(f.status == TargetStatus::Inconsistent);
            for (a, s) in z2.iter_mut().enumerate() {
                *s += z(&f, t, a).powi(2);
            }
            count += 1;
            if let Some(f) = plain.as_ref().and_then(near) {
                for (a, s) in bare.iter_mut().enumerate() {
                    *s += z(&f, t, a).powi(2);
                }
                bare_count += 1;
            }
        }
    }
    let rms = z2.map(|s| (s / count as f64).sqrt());
    let rms_bare = bare.map(|s| (s / bare_count as f64).sqrt());
    eprintln!(
        "navigation: RMS {rms:?}, without {rms_bare:?}, {inconsistent} of {count} inconsistent"
    );
    for (a, r) in rms.iter().enumerate() {
        assert!(
            (0.8..1.25).contains(r),
            "axis {a}: RMS {r} ({rms:?}; without {rms_bare:?})"
        );
    }
    assert!(
        inconsistent * 10 <= count,
        "{inconsistent} of {count} inconsistent"
    );
    assert!(
        rms_bare[0] > 2.0 && rms_bare[1] > 2.0,
        "without: {rms_bare:?}"
    );
}

/// Strong shallow targets (80, 150 and 300 A·m², 2.3 m below the sensors, on lines 1 m apart
/// sampled every 0.2 m) under an attitude error of 0.02° a sample: the attitude term's lever
/// arm then sees a gradient that differs by tens of percent from sensor to sensor. Over 20
/// draws, at most one of the 60 targets is not `ok`, their own p-values are uniform
/// (Kolmogorov–Smirnov distance below the 1 % point, 1.63/√60) and the position errors over
/// the standard errors have an RMS within 0.8–1.25 on every axis.
#[test]
fn strong_shallow_targets_are_consistent() {
    let g = real_instrument();
    let truth = [
        Dipole::new(Vec3::new(-20.0, 0.3, -2.3), Vec3::new(40.0, -30.0, -60.0)),
        Dipole::new(Vec3::new(0.0, -0.4, -2.3), Vec3::new(-70.0, 60.0, 110.0)),
        Dipole::new(Vec3::new(20.0, 0.1, -2.3), Vec3::new(120.0, 150.0, -220.0)),
    ];
    let noise = NoiseModel {
        sigma: 0.05e-9,
        sigma_common: 0.1e-9,
        attitude_sigma: 0.02f64.to_radians(),
    };
    let lines: Vec<f64> = (0..13).map(|l| -6.0 + l as f64).collect();
    let xs: Vec<f64> = (0..301).map(|i| -30.0 + 0.2 * i as f64).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(67);
    let (mut p, mut z2, mut bad, mut brief) = (Vec::new(), [0.0; 3], 0, Vec::new());
    for draw in 0..20 {
        let d = draw_survey_under(&g, &truth, &lines, &xs, &noise, &mut rng);
        let found = detect_under(&g, &d, &noise);
        for t in &truth {
            let f = found
                .targets
                .iter()
                .find(|f| (f.fit.source.position - t.position).norm() < 0.5)
                .unwrap_or_else(|| panic!("draw {draw}: {t:?} not in {:?}", found.targets));
            let own = f.own.expect("own χ²");
            brief.push(format!(
                "{:.0} A·m²: {:?} χ²/ν {:.3}",
                t.moment.norm(),
                f.status,
                own.chi2 / own.dof as f64
            ));
            bad += usize::from(f.status != TargetStatus::Ok);
            p.push(own.p_value().expect("own p"));
            for (a, s) in z2.iter_mut().enumerate() {
                let z = (f.fit.source.position[a] - t.position[a]) / f.fit.position_std[a].unwrap();
                *s += z * z;
            }
        }
    }
    let rms = z2.map(|s| (s / p.len() as f64).sqrt());
    let d = ks_uniform(p.clone());
    eprintln!("strong shallow: {bad} not ok, KS D {d:.3}, RMS {rms:.2?}; {brief:#?}");
    assert!(bad <= 1, "{bad} not ok: {brief:#?}");
    assert!(d < 1.63 / 60f64.sqrt(), "D {d} of {p:?}");
    for (a, r) in rms.iter().enumerate() {
        assert!((0.8..1.25).contains(r), "axis {a}: RMS {r} ({rms:?})");
    }
}

/// Lines along x flown both ways (11 lines 1.5 m apart, east then west, 2 m/s, a sample every
/// 0.1 s, 5 s turns) over `targets`, the readings taken `lag` s before their stamps: drawn at
/// c(t) − v τ (v ±2 m/s along x, the test's own track) and reported at c(t).
fn draw_lagged(g: &CrossGradiometer, targets: &[Dipole], lag: f64, rng: &mut ChaCha8Rng) -> Drawn {
    let rate = Vec3::new(2e-11, -1e-11, 1e-11);
    let mut d = Drawn {
        poses: vec![],
        readings: vec![],
        lines: vec![],
        times: vec![],
    };
    let mut t = 0.0;
    for l in 0..11 {
        let y = -7.5 + 1.5 * l as f64;
        let dir = if l % 2 == 0 { 1.0 } else { -1.0 };
        for k in 0..301 {
            let x = dir * (-30.0 + 0.2 * k as f64);
            let model = FieldModel {
                dipoles: targets.to_vec(),
                background: Vec3::from(EARTH) + rate * t,
            };
            let heading = if dir > 0.0 { 0.0 } else { 180.0 };
            let taken =
                Pose::with_attitude(Vec3::new(x - dir * 2.0 * lag, y, 0.0), [1.0, -2.0, heading]);
            let (seen, r) = draw_survey_readings(g, &model, &taken, &survey_noise(), rng);
            d.poses.push(Pose {
                centre: Vec3::new(x, y, 0.0),
                ..seen
            });
            d.readings.push(r);
            d.lines.push(l);
            d.times.push(t);
            t += 0.1;
        }
        t += 5.0;
    }
    d
}

/// A lag of 80 ms (16 cm along the track at 2 m/s) on lines flown both ways, estimated with
/// three targets over 16 draws: the error of the lag over its reported σ has an RMS within
/// 0.6–1.5, the targets' position errors over their σ (the lag's share in them) within 0.7–1.35
/// on every axis; the same survey searched with no lag puts the targets centimetres off
/// their σ of millimetres.
#[test]
fn a_lag_is_estimated_from_lines_flown_both_ways() {
    let g = real_instrument();
    let truth = [
        Dipole::new(Vec3::new(-15.0, -2.0, -2.5), Vec3::new(10.0, -8.0, -15.0)),
        Dipole::new(Vec3::new(0.0, 3.0, -3.0), Vec3::new(-12.0, 10.0, 14.0)),
        Dipole::new(Vec3::new(16.0, -1.0, -2.2), Vec3::new(6.0, 12.0, -9.0)),
    ];
    let lag = 0.08;
    let correction = FirstOrderCorrection::new(&g).unwrap();
    let ask = Detect {
        snr: 6.0,
        max_targets: 1000,
        min_p_value: 1e-3,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(73);
    let (mut zl, mut z2, mut count, mut plain) = (0.0, [0.0; 3], 0, [0.0f64; 3]);
    let draws = 16;
    for draw in 0..draws {
        let d = draw_lagged(&g, &truth, lag, &mut rng);
        let survey = Survey {
            poses: &d.poses,
            readings: &d.readings,
            lines: &d.lines,
            times: Some(&d.times),
            navigation: None,
            clock: Some(&d.times),
        };
        let (found, est) = lag::find_targets_lagged(
            &g,
            &correction,
            &survey,
            &survey_noise(),
            &ask,
            0.0,
            &|| true,
        )
        .unwrap();
        let est = est.expect("targets, so a lag");
        zl += ((est.lag - lag) / est.std).powi(2);
        let bare = (draw == 0)
            .then(|| find_targets(&g, &correction, &survey, &survey_noise(), &ask, &|| true))
            .transpose()
            .unwrap();
        for t in &truth {
            let f = found
                .targets
                .iter()
                .find(|f| (f.fit.source.position - t.position).norm() < 0.5)
                .unwrap_or_else(|| panic!("draw {draw}: {t:?} not in {:?}", found.targets));
            for (a, s) in z2.iter_mut().enumerate() {
                *s += ((f.fit.source.position[a] - t.position[a]) / f.fit.position_std[a].unwrap())
                    .powi(2);
            }
            count += 1;
            if let Some(b) = bare.as_ref().and_then(|b| {
                b.targets
                    .iter()
                    .find(|f| (f.fit.source.position - t.position).norm() < 1.0)
            }) {
                let e = b.fit.source.position - t.position;
                plain[0] = plain[0].max((e.x / b.fit.position_std[0].unwrap()).abs());
            }
        }
        eprintln!("draw {draw}: lag {:.6} ± {:.6} s", est.lag, est.std);
    }
    let rms_lag = (zl / draws as f64).sqrt();
    let rms = z2.map(|s| (s / count as f64).sqrt());
    eprintln!(
        "lag: RMS {rms_lag:.2}, positions {rms:.2?}; without the lag, |z_x| up to {:.0}",
        plain[0]
    );
    assert!((0.6..1.5).contains(&rms_lag), "lag RMS {rms_lag}");
    for (a, r) in rms.iter().enumerate() {
        assert!((0.7..1.35).contains(r), "axis {a}: RMS {r} ({rms:?})");
    }
    assert!(plain[0] > 5.0, "without the lag: {plain:?}");
}

/// Candidates 1 m deep: a chain of 60, 2 m apart (every window overlaps the next: one
/// component), and two more 100 m away, 1 m apart. The chain is cut into runs of
/// neighbours (its members' ids consecutive along the chain) of at most [`MAX_GROUP`] and
/// more than a quarter of it, and the pair stays one group; every candidate is in exactly one
/// group.
#[test]
fn a_long_chain_of_overlapping_windows_is_split_into_runs() {
    let candidate = |id: usize, x: f64| Candidate {
        source: Dipole::new(Vec3::new(x, 0.0, -1.0), Vec3::new(0.0, 0.0, 1.0)),
        depth: 1.0,
        snr: 10.0,
        fit: None,
        dirty: true,
        id,
        group: None,
    };
    let mut found: Vec<Candidate> = (0..60).map(|k| candidate(k, 2.0 * k as f64)).collect();
    found.push(candidate(60, 300.0));
    found.push(candidate(61, 301.0));
    let groups = overlapping(&found);
    let mut seen = vec![0; found.len()];
    for g in &groups {
        assert!(g.len() <= MAX_GROUP, "{g:?}");
        for &m in g {
            seen[m] += 1;
        }
        let mut ids: Vec<usize> = g.iter().map(|&m| found[m].id).collect();
        ids.sort_unstable();
        assert!(ids.windows(2).all(|w| w[1] == w[0] + 1), "{ids:?}");
    }
    assert!(seen.iter().all(|&n| n == 1), "{seen:?}");
    assert!(groups.iter().any(|g| g.len() == 2 && g.contains(&60)));
    let chain: Vec<usize> = groups
        .iter()
        .filter(|g| !g.contains(&60))
        .map(Vec::len)
        .collect();
    assert!(chain.len() >= 60usize.div_ceil(MAX_GROUP), "{chain:?}");
    assert!(chain.iter().all(|&n| 4 * n > MAX_GROUP), "{chain:?}");
}

/// Targets of 88.8, 22, 7.1 and 2.1 A·m², the small ones 6.5–7.2 m from the large one, all
/// 3 m below the sensors (lines 1 m apart, a sample every 0.2 m): in every one of 10 draws
/// each is found once within 0.3 m, nothing else is listed, and the large one's fit
/// explains its samples (χ²/ν below 1.1) — a small target merged into it would leave its
/// anomaly in them.
#[test]
fn small_targets_beside_a_large_one_are_found() {
    let g = real_instrument();
    let truth = [
        Dipole::new(Vec3::new(0.0, 0.0, -3.0), Vec3::new(40.0, -30.0, -73.5)),
        Dipole::new(Vec3::new(6.5, 0.3, -3.0), Vec3::new(-10.0, 12.0, 15.0)),
        Dipole::new(Vec3::new(-3.6, 6.2, -3.0), Vec3::new(4.0, 3.0, -5.0)),
        Dipole::new(Vec3::new(-1.0, -6.8, -3.0), Vec3::new(-1.2, 1.0, 1.4)),
    ];
    let lines: Vec<f64> = (0..25).map(|l| -12.0 + l as f64).collect();
    let xs: Vec<f64> = (0..151).map(|i| -15.0 + 0.2 * i as f64).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(88);
    for draw in 0..10 {
        let d = draw_survey_on(&g, &truth, &lines, &xs, &mut rng);
        let found = detect(&g, &d);
        let brief: Vec<String> = found
            .targets
            .iter()
            .map(|t| {
                format!(
                    "{:.2?} |m| {:.2} {:?} own {:?}",
                    t.fit.source.position.as_slice(),
                    t.fit.source.moment.norm(),
                    t.status,
                    t.own
                )
            })
            .collect();
        assert_eq!(found.targets.len(), 4, "draw {draw}: {brief:#?}");
        for (k, t) in truth.iter().enumerate() {
            let near: Vec<&Target> = found
                .targets
                .iter()
                .filter(|f| (f.fit.source.position - t.position).norm() < 0.3)
                .collect();
            assert_eq!(near.len(), 1, "draw {draw}: target {k} in {brief:#?}");
            if k == 0 {
                let own = near[0].own.expect("its own χ²");
                let ratio = own.chi2 / own.dof as f64;
                assert!(ratio < 1.1, "draw {draw}: χ²/ν {ratio} in {brief:#?}");
            }
        }
    }
}
