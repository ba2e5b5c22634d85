use super::*;
use crate::physics::Mat3;
use crate::physics::euler::{OffsetHandling, SourceEstimate, euler_at};
use crate::physics::gradiometer::SensorResponse;
use crate::physics::{Dipole, FieldModel, Pose, Readings};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A sensor response: gains within 1 % of the identity (scale, skew, misalignment), biases
/// up to 100 nT.
fn response(rng: &mut ChaCha8Rng) -> SensorResponse {
    let gains = std::array::from_fn(|_| {
        Mat3::identity() + Mat3::from_fn(|_, _| rng.random_range(-0.01..0.01))
    });
    let biases =
        std::array::from_fn(|_| Vec3::from_fn(|_, _| rng.random_range(-100.0..100.0)) * 1e-9);
    SensorResponse::new(gains, biases).unwrap()
}

/// A gradiometer with offsets (or none), a source 20–200 m away, a heading and a background:
/// the readings the forward model gives there, and the set-up. `real`: the gradiometer
/// tilted up to 60° in roll and pitch, its sensors with a response.
fn station(
    rng: &mut ChaCha8Rng,
    offsets: bool,
    real: bool,
) -> (EulerLanes, CrossGradiometer, Vec3, Pose, Readings) {
    let h = rng.random_range(0.1..1.0);
    let mut d = [Vec3::zeros(); 4];
    if offsets {
        for dk in &mut d {
            *dk = Vec3::new(
                rng.random_range(-0.01..0.01),
                rng.random_range(-0.01..0.01),
                rng.random_range(-0.01..0.01),
            ) * h;
        }
    }
    let g = CrossGradiometer::new(h, d)
        .unwrap()
        .with_response(real.then(|| response(rng)));
    let background = Vec3::new(
        rng.random_range(-5e-5..5e-5),
        rng.random_range(-5e-5..5e-5),
        rng.random_range(-5e-5..5e-5),
    );
    let unit = Vec3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    )
    .normalize();
    let centre = Vec3::new(
        rng.random_range(-500.0..500.0),
        rng.random_range(-500.0..500.0),
        10.0,
    );
    let source = Dipole::new(
        centre + unit * rng.random_range(20.0..200.0),
        Vec3::new(
            rng.random_range(-1e7..1e7),
            rng.random_range(-1e7..1e7),
            rng.random_range(-1e7..1e7),
        ),
    );
    let heading = rng.random_range(-360.0..360.0);
    let pose = if real {
        let tilt = rng.random_range(-60.0..60.0);
        Pose::with_attitude(centre, [tilt, rng.random_range(-60.0..60.0), heading])
    } else {
        Pose::new(centre, heading)
    };
    let model = FieldModel {
        dipoles: vec![source],
        background,
    };
    let readings = g.readings(&model, &pose).unwrap();
    let correction = FirstOrderCorrection::new(&g).unwrap();
    (
        EulerLanes::new(&g, &correction, &background),
        g,
        background,
        pose,
        readings,
    )
}

/// One station in one lane, in the form its pose needs.
fn one(lanes: &EulerLanes, pose: &Pose, readings: &Readings) -> EulerOut<1> {
    if pose.is_level() {
        let mut st = StationLanes::<1, Level<1>>::default();
        st.set(0, pose, readings);
        lanes.run(&st)
    } else {
        let mut st = StationLanes::<1, Tilted<1>>::default();
        st.set(0, pose, readings);
        lanes.run(&st)
    }
}

/// Each lane of a batch (run for this machine's vector unit) is the one-lane answer, bit for
/// bit, for fit and unfit stations alike (non-finite, all-zero, overflowing readings), level
/// or tilted, ideal sensors or not.
#[test]
fn every_lane_of_a_batch_is_the_one_lane_answer() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut unfit = 0;
    for trial in 0..1000 {
        let real = trial % 4 >= 2;
        let (lanes, g, ..) = station(&mut rng, trial % 2 == 0, real);
        // Every third trial with the covariances too.
        let lanes = if trial % 3 == 0 {
            lanes.with_noise(
                &ReadingImages::new(&FirstOrderCorrection::new(&g).unwrap(), g.response()),
                1e-12,
            )
        } else {
            lanes
        };
        let mut st = StationLanes::<WIDTH, Level<WIDTH>>::default();
        let mut tilted = StationLanes::<WIDTH, Tilted<WIDTH>>::default();
        let mut stations = vec![];
        for l in 0..WIDTH {
            let (_, _, _, pose, mut readings) = station(&mut rng, false, real);
            match rng.random_range(0..12) {
                0 => readings[l % 4][l % 3] = f64::NAN,
                1 => readings = [Vec3::zeros(); 4],
                2 => readings[1] *= 1e300,
                _ => {}
            }
            st.set(l, &pose, &readings);
            tilted.set(l, &pose, &readings);
            stations.push((pose, readings));
        }
        let out = if real {
            run_wide_tilted(&lanes, &tilted)
        } else {
            run_wide(&lanes, &st)
        };
        for (l, (pose, readings)) in stations.iter().enumerate() {
            let o = one(&lanes, pose, readings);
            // NaN is NaN whatever its sign and payload (the vector unit's may differ).
            let canon = |x: f64| {
                if x.is_nan() {
                    f64::NAN.to_bits()
                } else {
                    x.to_bits()
                }
            };
            let bits = |x: &Lane<1>| canon(x.0[0]);
            let lane_bits = |x: &Lane<WIDTH>| canon(x.0[l]);
            for i in 0..3 {
                assert_eq!(bits(&o.position[i]), lane_bits(&out.position[i]));
                assert_eq!(bits(&o.moment[i]), lane_bits(&out.moment[i]));
            }
            assert_eq!(bits(&o.range), lane_bits(&out.range));
            assert_eq!(bits(&o.condition_number), lane_bits(&out.condition_number));
            assert_eq!(bits(&o.residual_rms), lane_bits(&out.residual_rms));
            assert_eq!(o.covariance.is_some(), trial % 3 == 0);
            if let (Some(a), Some(b)) = (&o.covariance, &out.covariance) {
                for i in 0..6 {
                    assert_eq!(bits(&a.position[i]), lane_bits(&b.position[i]));
                }
                for i in 0..3 {
                    assert_eq!(bits(&a.moment[i]), lane_bits(&b.moment[i]));
                }
            }
            assert_eq!(o.ok[0], out.ok[l]);
            unfit += usize::from(!out.ok[l]);
        }
    }
    assert!((200..2000).contains(&unfit), "{unfit} unfit lanes");
}

/// A level station in the tilted form gives the level form's numbers (to rounding): the
/// two forms are one rotation written two ways.
#[test]
fn the_tilted_form_of_a_level_station_is_the_level_form() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for trial in 0..200 {
        let (lanes, g, _, pose, readings) = station(&mut rng, trial % 2 == 0, false);
        let lanes = lanes.with_noise(
            &ReadingImages::new(&FirstOrderCorrection::new(&g).unwrap(), None),
            1e-12,
        );
        let level = one(&lanes, &pose, &readings);
        let mut st = StationLanes::<1, Tilted<1>>::default();
        st.set(0, &pose, &readings);
        let tilted = lanes.run(&st);
        let close = |a: &Lane<1>, b: &Lane<1>| {
            (a.0[0] - b.0[0]).abs() <= 1e-12 * a.0[0].abs().max(b.0[0].abs()).max(1e-300)
        };
        for i in 0..3 {
            assert!(close(&level.position[i], &tilted.position[i]), "{trial}");
            assert!(close(&level.moment[i], &tilted.moment[i]), "{trial}");
        }
        assert!(close(&level.residual_rms, &tilted.residual_rms));
        let (a, b) = (level.covariance.unwrap(), tilted.covariance.unwrap());
        let (pa, ma) = a.lane(0);
        let (pb, mb) = b.lane(0);
        assert!((pa - pb).norm() <= 1e-10 * pa.norm(), "{trial}");
        assert!((ma - mb).norm() <= 1e-10 * ma.norm(), "{trial}");
    }
}

/// The lanes against the checked path (`euler_at`, the world estimate) and a residual taken
/// in the world frame: the same numbers to rounding, with and without offsets, level or
/// tilted, ideal sensors or not.
#[test]
fn the_lanes_give_the_checked_paths_numbers() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for trial in 0..800 {
        let real = trial % 4 >= 2;
        let (lanes, g, background, pose, readings) = station(&mut rng, trial % 2 == 1, real);
        let correction = FirstOrderCorrection::new(&g).unwrap();
        let sigma = 1e-11;
        let images = ReadingImages::new(&correction, g.response());
        let o = one(&lanes.with_noise(&images, sigma), &pose, &readings);
        assert!(o.ok[0], "{trial}");
        let (rot, sol, t, b) = checked(&g, &correction, &background, &pose, &readings);
        let want = SourceEstimate::from_euler_rotated(&sol, &pose, &rot);
        let (position, moment) = o.source(0);
        let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-10 * scale;
        for i in 0..3 {
            assert!(
                close(position[i], want.position[i], want.range.max(1.0)),
                "{trial}"
            );
            assert!(
                close(moment[i], want.moment[i], want.moment.norm()),
                "{trial}"
            );
        }
        assert!(close(o.range.0[0], want.range, want.range));
        assert!(close(
            o.condition_number.0[0],
            sol.condition_number,
            sol.condition_number
        ));
        // Residual, world frame: the estimate's field at c + R(s_k + δ_k), rotated back.
        let model = FieldModel {
            dipoles: vec![Dipole::new(want.position, want.moment)],
            background,
        };
        // Of what the sensors saw: C_k⁻¹ (reading − prediction).
        let predicted = g.readings(&model, &pose).unwrap();
        let sum: f64 = (0..4)
            .map(|k| {
                let d = readings[k] - predicted[k];
                match g.response() {
                    Some(r) => (r.inverse_gain(k) * d).norm_squared(),
                    None => d.norm_squared(),
                }
            })
            .sum();
        let world = (sum / 12.0).sqrt();
        let scale = readings.iter().map(|r| r.norm()).fold(0.0, f64::max);
        assert!(
            (o.residual_rms.0[0] - world).abs() <= 1e-12 * scale,
            "{trial}"
        );
        // Euler's first-order answer is not exact: the residual is there but small.
        assert!(o.residual_rms.0[0] > 0.0 && o.residual_rms.0[0] < 0.05 * scale);
        // The covariances: the plain route (the 6×12 Jacobian, J Jᵀ σ², R·Rᵀ).
        let plain =
            crate::physics::uncertainty::euler_covariance(&images, &t, &b, &sol, &rot, sigma)
                .unwrap();
        assert_covariance(&o, &plain, trial);
    }
}

/// The checked path's Euler at a station (`euler_at`): the rotation, the solution, and the
/// corrected tensor (T/m) and the anomaly's centre field (T) it solved, gradiometer frame.
fn checked(
    g: &CrossGradiometer,
    correction: &FirstOrderCorrection,
    background: &Vec3,
    pose: &Pose,
    readings: &Readings,
) -> (Mat3, crate::physics::euler::EulerSolution, Mat3, Vec3) {
    let rot = pose.rotation();
    let (sol, _) = euler_at(
        g,
        pose,
        &rot,
        readings,
        background,
        OffsetHandling::FirstOrder(correction),
    )
    .unwrap();
    let (t, b) = correction.apply(&g.undo_response(readings));
    (rot, sol, t, b - rot.transpose() * background)
}

/// Lane 0's covariances against the plain route's: the position's to 10⁻⁹, the moment's
/// variances to 10⁻⁸ (they sum terms that cancel to a part in ~10³ on some tilted stations,
/// where the two routes' rounding differs by a part in 10⁹).
fn assert_covariance(
    o: &EulerOut<1>,
    plain: &crate::physics::uncertainty::EulerCovariance,
    trial: usize,
) {
    let (pos, mom) = o.covariance.expect("asked for").lane(0);
    assert!(
        (pos - plain.position).norm() <= 1e-9 * plain.position.norm(),
        "{trial}: {pos} vs {}",
        plain.position
    );
    let plain_mom = plain.moment.diagonal();
    assert!(
        (mom - plain_mom).norm() <= 1e-8 * plain_mom.norm(),
        "{trial}: {mom} vs {plain_mom}"
    );
}

/// The lanes under the whole noise model (white, common-mode, attitude error with its lever
/// arm; each term alone and all three) against the plain route: the sample's Σ built as
/// `covariance_seen` builds it, its 6×12 Euler Jacobian J and J Σ Jᵀ rotated to the world
/// (`euler_covariance_under`) — the same to rounding, with and without offsets, level or
/// tilted, ideal sensors or not. The attitude term is large enough to dominate, so a lost
/// or mis-signed column shows.
#[test]
fn the_lanes_give_the_whole_noise_models_covariance() {
    use crate::physics::noise::covariance_seen;
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for trial in 0..800 {
        let real = trial % 4 >= 2;
        let (lanes, g, background, pose, readings) = station(&mut rng, trial % 2 == 1, real);
        let correction = FirstOrderCorrection::new(&g).unwrap();
        let images = ReadingImages::new(&correction, g.response());
        let (common, attitude) = match (trial / 4) % 3 {
            0 => (3e-9, 0.0),
            1 => (0.0, 0.02f64.to_radians()),
            _ => (2e-9, 0.01f64.to_radians()),
        };
        let noise = NoiseModel {
            sigma: 1e-11,
            sigma_common: common,
            attitude_sigma: attitude,
        };
        let o = one(&lanes.with_noise_model(&images, &noise), &pose, &readings);
        assert!(o.ok[0], "{trial}");
        let (rot, sol, t, b) = checked(&g, &correction, &background, &pose, &readings);
        let sigma = covariance_seen(&g, &g.undo_response(&readings), &t, &noise).unwrap();
        let plain = crate::physics::uncertainty::euler_covariance_under(
            &images, &t, &b, &sol, &rot, &sigma,
        )
        .unwrap();
        let white =
            crate::physics::uncertainty::euler_covariance(&images, &t, &b, &sol, &rot, noise.sigma)
                .unwrap();
        // The terms beyond white matter here: the checks below could not pass on σ alone.
        let beyond = (plain.position - white.position).norm() / plain.position.norm();
        assert!(beyond > 1e-4, "{trial}: {beyond:e}");
        assert_covariance(&o, &plain, trial);
    }
}

/// What the checked path refuses, the lanes do not call fit: a non-finite number anywhere,
/// no field at all, a singular tensor, a non-finite heading.
#[test]
fn unfit_stations_are_not_ok() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (lanes, _, _, pose, readings) = station(&mut rng, true, false);
    assert!(one(&lanes, &pose, &readings).ok[0]);
    for k in 0..4 {
        for i in 0..3 {
            for bad in [f64::NAN, f64::INFINITY] {
                let mut r = readings;
                r[k][i] = bad;
                assert!(!one(&lanes, &pose, &r).ok[0], "{k} {i} {bad}");
            }
        }
    }
    let mut p = pose;
    p.centre.y = f64::NAN;
    assert!(!one(&lanes, &p, &readings).ok[0]);
    p = pose;
    p.heading_deg = f64::INFINITY;
    assert!(!one(&lanes, &p, &readings).ok[0]);
    for bad in [f64::NAN, f64::INFINITY] {
        p = pose;
        p.pitch_deg = bad;
        assert!(!one(&lanes, &p, &readings).ok[0]);
        p = pose;
        p.roll_deg = 1.0;
        p.heading_deg = bad;
        assert!(!one(&lanes, &p, &readings).ok[0]);
    }
    // A uniform field: no gradient, the tensor is zero.
    assert!(!one(&lanes, &pose, &[Vec3::new(1e-6, 2e-6, 3e-6); 4]).ok[0]);
    // G = diag(a, −a(1 − ε), −εa) (zero trace), ε = 1e-14: κ ≈ 2/ε, over the limit; with
    // ε = 1e-6 the same tensor is fit.
    let nominal = EulerLanes::new(
        &CrossGradiometer::nominal(0.5).unwrap(),
        &FirstOrderCorrection::new(&CrossGradiometer::nominal(0.5).unwrap()).unwrap(),
        &Vec3::zeros(),
    );
    let diag = |eps: f64| {
        let mut r = [Vec3::new(1e-7, 2e-7, 3e-7); 4];
        r[0].x += 0.5e-6;
        r[2].x -= 0.5e-6;
        r[1].y -= 0.5e-6 * (1.0 - eps);
        r[3].y += 0.5e-6 * (1.0 - eps);
        r
    };
    let o = one(&nominal, &pose, &diag(1e-14));
    assert!(!o.ok[0]);
    assert!(o.condition_number.0[0] > MAX_CONDITION_NUMBER);
    assert!(one(&nominal, &pose, &diag(1e-6)).ok[0]);
}
