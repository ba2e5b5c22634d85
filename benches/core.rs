//! Criterion benchmarks of the numerical core, one thread. Peers: magba's `dipole_B_batch` is
//! run beside ours in the same process on the same points.
//!
//! Run: `cargo bench --bench core`; numbers are recorded in BENCHMARKS.md.

/// The server's allocator and its options (src/main.rs): jemalloc, one arena, freed pages kept.
/// Under glibc's malloc a job's megabytes of answers were mapped afresh and faulted in on every
/// iteration of whichever job bench ran first in the process (3 ms of a 0.7 ms job).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[unsafe(export_name = "_rjem_malloc_conf")]
#[used]
static MALLOC_CONF: &[u8; 46] = b"narenas:1,dirty_decay_ms:-1,muzzy_decay_ms:-1\0";

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use magtensor::physics::calibration::{paper_headings, rotation_dataset};
use magtensor::physics::dipole::dipole_field_batch;
use magtensor::physics::euler::{FirstOrderCorrection, euler_from_readings};
use magtensor::physics::inversion::localize_nonlinear;
use magtensor::physics::{
    BackgroundMode, CalibrationModel, CrossGradiometer, Dipole, FieldModel, Noise, Vec3,
    calibrate_blind, calibrate_known_source, fit_joint, line_stations, simulate,
};
use nalgebra::{Point3, UnitQuaternion};
use std::hint::black_box;

fn source() -> Dipole {
    Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6))
}

/// `n` level stations of the paper's §4.1 line: (−300, 20, 100) to (300, 20, 100) m, heading 0.
fn paper_line(n: usize) -> Vec<magtensor::physics::Pose> {
    line_stations(
        Vec3::new(-300.0, 20.0, 100.0),
        Vec3::new(300.0, 20.0, 100.0),
        n,
        0.0,
    )
    .unwrap()
}

/// Sensors 1 % off in gain, biased by 50 nT: a real sensor response.
fn response() -> magtensor::physics::gradiometer::SensorResponse {
    magtensor::physics::gradiometer::SensorResponse::new(
        std::array::from_fn(|k| {
            nalgebra::Matrix3::from_fn(|i, j| {
                f64::from(u8::from(i == j)) + 0.01 * ((3 * i + j + k) as f64).sin()
            })
        }),
        [Vec3::new(50e-9, -50e-9, 20e-9); 4],
    )
    .unwrap()
}

fn points(n: usize) -> Vec<Vec3> {
    (0..n)
        .map(|i| {
            let t = i as f64 / n as f64;
            Vec3::new(-300.0 + 600.0 * t, 20.0 + 5.0 * (7.0 * t).sin(), 100.0 + t)
        })
        .collect()
}

fn field(c: &mut Criterion) {
    const N: usize = 4096;
    let pts = points(N);
    let src = source();
    let mut g = c.benchmark_group("dipole_field");
    g.throughput(Throughput::Elements(N as u64));
    let mut out = vec![Vec3::zeros(); N];
    g.bench_function("magtensor_batch", |b| {
        b.iter(|| {
            dipole_field_batch(black_box(&src), black_box(&pts), &mut out);
            black_box(&out);
        })
    });
    let mpts: Vec<Point3<f64>> = pts.iter().map(|p| Point3::from(*p)).collect();
    let mut mout = vec![Vec3::zeros(); N];
    g.bench_function("magba_dipole_B_batch", |b| {
        b.iter(|| {
            magba::fields::dipole_B_batch(
                black_box(&mpts),
                Point3::origin(),
                UnitQuaternion::identity(),
                black_box(src.moment),
                &mut mout,
            );
            black_box(&mout);
        })
    });
    g.finish();
}

fn euler(c: &mut Criterion) {
    const N: usize = 4096;
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let st = paper_line(N);
    let readings = simulate(&g, &FieldModel::single(source()), &st, None).unwrap();
    let mut grp = c.benchmark_group("euler");
    grp.throughput(Throughput::Elements(N as u64));
    grp.bench_function("from_readings_with_moment", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for r in black_box(&readings) {
                if let Ok(s) = euler_from_readings(r, 0.5, &Vec3::zeros()) {
                    acc += s.offset.x + s.moment.x;
                }
            }
            black_box(acc)
        })
    });
    let corr =
        FirstOrderCorrection::new(&CrossGradiometer::with_delta_h(0.5, 0.005).unwrap()).unwrap();
    grp.bench_function("corrected_with_moment", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for r in black_box(&readings) {
                let (t, f) = corr.apply(r);
                if let Ok(s) = magtensor::physics::euler::euler(&t, &f) {
                    acc += s.offset.x + s.moment.x;
                }
            }
            black_box(acc)
        })
    });
    // The plain route to an estimate's covariance (the 6×12 Jacobian, J Jᵀ σ², R·Rᵀ), after
    // the corrected Euler: what the lanes' closed form replaces.
    let images = magtensor::physics::uncertainty::ReadingImages::new(&corr, None);
    grp.bench_function("corrected_with_moment_and_plain_covariance", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for (p, r) in black_box(&st).iter().zip(black_box(&readings)) {
                let (t, f) = corr.apply(r);
                if let Ok(s) = magtensor::physics::euler::euler(&t, &f)
                    && let Some(c) = magtensor::physics::uncertainty::euler_covariance(
                        &images,
                        &t,
                        &f,
                        &s,
                        &p.rotation(),
                        1e-12,
                    )
                {
                    acc += s.offset.x + c.position[(0, 0)] + c.moment[(2, 2)];
                }
            }
            black_box(acc)
        })
    });
    // As the service does it for each sample: finiteness, the rotation of the pose, the
    // corrected Euler and the world-frame estimate.
    let g5 = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
    grp.bench_function("localize_euler_corrected_world", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for (p, r) in black_box(&st).iter().zip(black_box(&readings)) {
                if let Ok(e) = magtensor::physics::localize_euler(
                    &g5,
                    p,
                    r,
                    &Vec3::zeros(),
                    magtensor::physics::euler::OffsetHandling::FirstOrder(&corr),
                ) {
                    acc += e.position.x + e.moment.x;
                }
            }
            black_box(acc)
        })
    });
    // The same work, plus the readings' residual, four stations per call in vector lanes
    // (physics::lanes, the localize job's path): stations packed as the job packs them; and
    // the same with each estimate's covariances under 1 pT of reading noise.
    let plain = magtensor::physics::lanes::EulerLanes::new(&g5, &corr, &Vec3::zeros());
    let noisy = plain.with_noise(
        &magtensor::physics::uncertainty::ReadingImages::new(&corr, None),
        1e-12,
    );
    use magtensor::physics::lanes::{Level, Tilted, run_wide, run_wide_tilted};
    for (name, lanes) in [
        ("lanes_corrected_world_residual", plain),
        ("lanes_corrected_world_residual_covariance", noisy),
    ] {
        bench_lanes::<Level<WIDTH>>(&mut grp, name, &lanes, &st, &readings, run_wide);
    }
    // The real instrument: every sensor with a full response (gains 1 % off the identity,
    // biases 50 nT) undone in the lanes, level; and the same with every station tilted
    // (roll 8°, pitch −5°).
    let tilted: Vec<_> = st
        .iter()
        .map(|p| magtensor::physics::Pose::with_attitude(p.centre, [8.0, -5.0, p.heading_deg]))
        .collect();
    let real = g5.with_response(Some(response()));
    let real_readings = simulate(&real, &FieldModel::single(source()), &tilted, None).unwrap();
    let real_lanes = magtensor::physics::lanes::EulerLanes::new(&real, &corr, &Vec3::zeros());
    let level_readings = simulate(&real, &FieldModel::single(source()), &st, None).unwrap();
    bench_lanes::<Level<WIDTH>>(
        &mut grp,
        "lanes_response",
        &real_lanes,
        &st,
        &level_readings,
        run_wide,
    );
    bench_lanes::<Tilted<WIDTH>>(
        &mut grp,
        "lanes_tilted_response",
        &real_lanes,
        &tilted,
        &real_readings,
        run_wide_tilted,
    );
    grp.finish();
}

use magtensor::physics::lanes::{EulerLanes, EulerOut, Frame, StationLanes, WIDTH};

/// The lanes on every station, packed as the localize job packs them, `WIDTH` per call.
fn bench_lanes<F: Frame<WIDTH>>(
    grp: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    lanes: &EulerLanes,
    st: &[magtensor::physics::Pose],
    readings: &[magtensor::physics::Readings],
    run: fn(&EulerLanes, &StationLanes<WIDTH, F>) -> EulerOut<WIDTH>,
) {
    grp.bench_function(name, |b| {
        b.iter(|| {
            let mut acc = 0.0;
            let mut lane = StationLanes::<WIDTH, F>::default();
            let (st, readings) = (black_box(st), black_box(readings));
            for (ps, rs) in st.chunks_exact(WIDTH).zip(readings.chunks_exact(WIDTH)) {
                for (l, (p, r)) in ps.iter().zip(rs).enumerate() {
                    lane.set(l, p, r);
                }
                let out = run(lanes, &lane);
                for l in 0..WIDTH {
                    if out.ok[l] {
                        acc += out.position[0].0[l] + out.moment[0].0[l];
                        if let Some(c) = &out.covariance {
                            acc += c.position[0].0[l] + c.moment[2].0[l];
                        }
                    }
                }
            }
            black_box(acc)
        })
    });
}

fn calibration(c: &mut Criterion) {
    let centre = Vec3::new(20.0, 20.0, 100.0);
    let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
    let data = rotation_dataset(
        &g,
        &FieldModel::single(source()),
        &centre,
        &paper_headings(),
        Some(Noise {
            sigma: 1e-12,
            seed: 1,
        }),
    )
    .unwrap();
    let mut grp = c.benchmark_group("calibration_12_headings");
    grp.bench_function("exact", |b| {
        b.iter(|| {
            calibrate_known_source(
                0.5,
                &centre,
                black_box(&data),
                &source(),
                CalibrationModel::Exact,
            )
        })
    });
    grp.bench_function("linearized", |b| {
        b.iter(|| {
            calibrate_known_source(
                0.5,
                &centre,
                black_box(&data),
                &source(),
                CalibrationModel::Linearized,
            )
        })
    });
    grp.bench_function("blind", |b| {
        b.iter(|| calibrate_blind(0.5, &centre, black_box(&data), &Vec3::zeros()))
    });
    grp.finish();
    instrument_calibration(c);
}

/// The array calibration (24 attitudes within ±60° of tilt, the field known; 60 attitudes,
/// the magnitude only) and the offsets fit (12 tilted attitudes at (20, 20, 100) m), σ = 0.1 nT
/// and 1 pT, on a gradiometer whose sensors are 0.5 % off.
fn instrument_calibration(c: &mut Criterion) {
    use magtensor::physics::Pose;
    use magtensor::physics::array::{calibrate_array_known_field, calibrate_array_magnitude};
    use magtensor::physics::calibration::Rotation;
    use magtensor::physics::gradiometer::SensorResponse;
    use magtensor::physics::offsets::calibrate_offsets;
    let response = SensorResponse::new(
        std::array::from_fn(|k| {
            nalgebra::Matrix3::from_fn(|i, j| {
                f64::from(u8::from(i == j)) + 0.005 * ((3 * i + j + 4 * k) as f64).sin()
            })
        }),
        [Vec3::new(40e-9, -60e-9, 15e-9); 4],
    )
    .unwrap();
    let earth = Vec3::new(2e-5, -3e-6, 4.5e-5);
    let attitudes = |n: usize| -> Vec<Pose> {
        (0..n)
            .map(|i| {
                let t = i as f64;
                Pose::with_attitude(
                    Vec3::zeros(),
                    [60.0 * (0.77 * t).sin(), 60.0 * (1.31 * t).cos(), 15.0 * t],
                )
            })
            .collect()
    };
    let ideal = CrossGradiometer::nominal(0.5).unwrap();
    let real = ideal.with_response(Some(response));
    let uniform = FieldModel {
        dipoles: vec![],
        background: earth,
    };
    let noise = Some(Noise {
        sigma: 1e-10,
        seed: 4,
    });
    let mut grp = c.benchmark_group("instrument_calibration");
    let poses = attitudes(24);
    let readings = simulate(&real, &uniform, &poses, noise).unwrap();
    let fields: Vec<Vec3> = poses
        .iter()
        .map(|p| p.rotation().transpose() * earth)
        .collect();
    grp.bench_function("array_known_field_24", |b| {
        b.iter(|| calibrate_array_known_field(black_box(&fields), black_box(&readings)))
    });
    let poses = attitudes(60);
    let readings = simulate(&real, &uniform, &poses, noise).unwrap();
    grp.bench_function("array_magnitude_60", |b| {
        b.iter(|| calibrate_array_magnitude(black_box(&readings), earth.norm()))
    });
    let centre = Vec3::new(20.0, 20.0, 100.0);
    let with_offsets = CrossGradiometer::new(
        0.5,
        [
            Vec3::new(0.005, 0.001, -0.002),
            Vec3::new(-0.001, 0.003, 0.0005),
            Vec3::new(0.002, -0.0015, 0.001),
            Vec3::new(0.0, -0.004, 0.002),
        ],
    )
    .unwrap()
    .with_response(Some(response));
    let scene = FieldModel {
        dipoles: vec![source()],
        background: earth,
    };
    let tilted: Vec<Pose> = attitudes(12)
        .iter()
        .map(|p| Pose {
            centre,
            roll_deg: p.roll_deg / 2.0,
            pitch_deg: p.pitch_deg / 2.0,
            ..*p
        })
        .collect();
    let readings = simulate(
        &with_offsets,
        &scene,
        &tilted,
        Some(Noise {
            sigma: 1e-12,
            seed: 5,
        }),
    )
    .unwrap();
    let rotations: Vec<Rotation> = tilted
        .iter()
        .zip(&readings)
        .map(|(p, r)| Rotation {
            heading_deg: p.heading_deg,
            roll_deg: p.roll_deg,
            pitch_deg: p.pitch_deg,
            readings: *r,
        })
        .collect();
    grp.bench_function("offsets_12", |b| {
        b.iter(|| {
            calibrate_offsets(
                &real,
                &centre,
                black_box(&rotations),
                Some(&source()),
                &earth,
            )
        })
    });
    grp.finish();
}

fn inversion(c: &mut Criterion) {
    let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
    let model = FieldModel::single(source());
    let st = paper_line(100);
    let readings = simulate(
        &g,
        &model,
        &st,
        Some(Noise {
            sigma: 1e-12,
            seed: 2,
        }),
    )
    .unwrap();
    let corr = FirstOrderCorrection::new(&g).unwrap();
    let mut grp = c.benchmark_group("inversion");
    grp.bench_function("nonlinear_per_sample", |b| {
        b.iter(|| {
            localize_nonlinear(
                &g,
                &corr,
                &st[60],
                black_box(&readings[60]),
                &Vec3::zeros(),
                None,
            )
        })
    });
    grp.bench_function("joint_100_stations", |b| {
        b.iter_batched(
            || (),
            |_| {
                fit_joint(
                    &g,
                    &st,
                    black_box(&readings),
                    BackgroundMode::Known(Vec3::zeros()),
                    None,
                    None,
                )
            },
            BatchSize::SmallInput,
        )
    });
    grp.bench_function("joint_100_stations_with_background", |b| {
        b.iter(|| {
            fit_joint(
                &g,
                &st,
                black_box(&readings),
                BackgroundMode::Estimate {
                    initial: Vec3::zeros(),
                },
                None,
                None,
            )
        })
    });
    grp.finish();
}

/// Tensor Euler with a base level and a linear drift over a sliding window, the Earth's field in
/// the readings: 4096 samples of the §4.1 line, windows of 10, 30 and 100 samples (the cost a
/// sample should not depend on the window's length).
fn window(c: &mut Criterion) {
    use magtensor::physics::window::{Drift, euler_window};
    const N: usize = 4096;
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let model = FieldModel {
        dipoles: vec![source()],
        background: Vec3::new(2.1e-5, 1.5e-6, -4.4e-5),
    };
    let st = paper_line(N);
    let readings = simulate(
        &g,
        &model,
        &st,
        Some(Noise {
            sigma: 1e-11,
            seed: 3,
        }),
    )
    .unwrap();
    let samples: Vec<_> = st.iter().copied().zip(readings).collect();
    let times: Vec<f64> = (0..N).map(|i| i as f64 * 0.1).collect();
    let corr = FirstOrderCorrection::new(&g).unwrap();
    let mut grp = c.benchmark_group("window");
    grp.throughput(Throughput::Elements(N as u64));
    for len in [10, 30, 100] {
        grp.bench_function(format!("euler_window_linear_{len}"), |b| {
            b.iter(|| euler_window(&g, &corr, black_box(&samples), &times, len, Drift::Linear))
        });
    }
    grp.finish();
    // The `window` method's fit: one window of 30 samples of the line near the source,
    // position, moment, B0 and Ḃ0 (12 parameters) from euler_window's answer, by σ alone and
    // by the full noise model (each sample's Σ whitened once, as the job does).
    use magtensor::physics::inversion::{Weights, fit_window, inverse_factors};
    use magtensor::physics::noise::{NoiseModel, SampleCovariance, attitude_jacobian_at};
    // The §4.1 line in 30 samples (20 m apart): one window is the whole anomaly.
    let poses = paper_line(30);
    let reads = simulate(
        &g,
        &model,
        &poses,
        Some(Noise {
            sigma: 1e-11,
            seed: 4,
        }),
    )
    .unwrap();
    let line: Vec<_> = poses.iter().copied().zip(reads.iter().copied()).collect();
    let t30: Vec<f64> = (0..30).map(|i| i as f64).collect();
    let k = 15;
    let solved = euler_window(&g, &corr, &line, &t30, 30, Drift::Linear).unwrap();
    let sol = solved[k].as_ref().unwrap();
    let dt: Vec<f64> = t30.iter().map(|t| t - t30[k]).collect();
    let noise = NoiseModel {
        sigma: 1e-11,
        sigma_common: 0.0,
        attitude_sigma: 0.005f64.to_radians(),
    };
    let cov: Vec<SampleCovariance> = poses
        .iter()
        .map(|p| {
            let j = attitude_jacobian_at(&g, &model, p).unwrap();
            SampleCovariance::new(&noise, &j).unwrap()
        })
        .collect();
    let factors = inverse_factors(&cov).unwrap();
    let start = Dipole::new(sol.position, sol.moment);
    let mut grp = c.benchmark_group("window");
    grp.throughput(Throughput::Elements(1));
    for (name, weights) in [
        ("window_fit_30_linear", Weights::Sigma(Some(1e-11))),
        (
            "window_fit_30_linear_full_noise",
            Weights::Whitened {
                factors: &factors,
                sigma: 1e-11,
            },
        ),
    ] {
        grp.bench_function(name, |b| {
            b.iter(|| {
                fit_window(
                    &g,
                    &poses,
                    black_box(&reads),
                    &dt,
                    &start,
                    sol.background,
                    sol.drift,
                    weights,
                )
            })
        });
    }
    grp.finish();
}

/// The localize job's Euler on 4096 samples of the §4.1 line with the Earth's field known: the
/// covariance under white noise σ alone (the lanes) and under the whole noise model (σ, a
/// common-mode term and the attitude error: Σ = σ²I + UUᵀ propagated sample by sample).
fn euler_noise(c: &mut Criterion) {
    use magtensor::jobs::localize::{Rows, run};
    use magtensor::jobs::survey::{BackgroundSpec, Batch, Method, NoiseModelSpec, Setup, Terms};
    use magtensor::jobs::{GradiometerSpec, JobContext, Limits, SampleSpec};
    const N: usize = 4096;
    let g = CrossGradiometer::nominal(0.5).unwrap();
    let earth = [21000.0, 1500.0, -44000.0];
    let model = FieldModel {
        dipoles: vec![source()],
        background: Vec3::from(earth) * 1e-9,
    };
    let st = paper_line(N);
    let readings = simulate(&g, &model, &st, None).unwrap();
    let specs: Vec<SampleSpec> = st
        .iter()
        .zip(&readings)
        .map(|(p, r)| SampleSpec {
            position_m: p.centre.into(),
            heading_deg: Some(p.heading_deg),
            attitude_deg: None,
            readings_nt: r.map(|v| (v * 1e9).into()),
            line: None,
            time_s: None,
        })
        .collect();
    let ctx = JobContext::new(Limits::default());
    let background = Some(BackgroundSpec::Known {
        field_nt: earth,
        sigma_nt: None,
    });
    let mut grp = c.benchmark_group("euler_noise");
    grp.throughput(Throughput::Elements(N as u64));
    for (name, noise) in [
        ("job_sigma", None),
        ("job_full_noise_model", Some((0.01, 0.005))),
    ] {
        let terms = Terms {
            background,
            noise: Some(NoiseModelSpec {
                sigma_nt: 0.01,
                sigma_common_nt: noise.map(|n| n.0),
                attitude_sigma_deg: noise.map(|n| n.1),
                position_sigma_m: None,
                position_correlation_s: None,
                heading_bias_sigma_deg: None,
            }),
            ..Terms::default()
        };
        let setup = Setup::new(
            &GradiometerSpec::nominal(0.5),
            Method::Euler,
            &terms,
            "",
            "b",
        )
        .unwrap();
        let batch = Batch::rows(specs.clone(), "/samples", 0, "b");
        grp.bench_function(name, |b| {
            b.iter(|| run(&setup, black_box(&batch), Rows, &ctx, || Ok(None)).unwrap())
        });
    }
    grp.finish();
}

/// Detection for the target list: the tensor's amplitude over its noise floor at every sample
/// of 65,536 (the §4.1 line's source and the Earth's field, a real sensor response), and the
/// peaks of that ratio along the line — the part of the `targets` job that touches every sample.
fn detection(c: &mut Criterion) {
    use magtensor::physics::noise::NoiseModel;
    use magtensor::physics::targets::{amplitude, amplitude_floor, line_peaks};
    use magtensor::physics::uncertainty::ReadingImages;
    const N: usize = 65_536;
    let g = CrossGradiometer::nominal(0.5)
        .unwrap()
        .with_response(Some(response()));
    let corr = FirstOrderCorrection::new(&g).unwrap();
    let images = ReadingImages::new(&corr, g.response());
    let floor = amplitude_floor(&images, &NoiseModel::white(1e-11));
    let model = FieldModel {
        dipoles: vec![source()],
        background: Vec3::new(2.1e-5, 1.5e-6, -4.4e-5),
    };
    let readings = simulate(&g, &model, &paper_line(N), None).unwrap();
    let mut grp = c.benchmark_group("detection");
    grp.throughput(Throughput::Elements(N as u64));
    grp.bench_function("amplitude_and_peaks_65536", |b| {
        b.iter(|| {
            let snr: Vec<f64> = black_box(&readings)
                .iter()
                .map(|r| amplitude(&g, &corr, r).map_or(f64::NAN, |a| a / floor))
                .collect();
            line_peaks(&snr, 6.0, 3.0)
        })
    });
    grp.finish();
}

criterion_group!(
    benches,
    field,
    euler,
    euler_noise,
    calibration,
    inversion,
    window,
    detection
);
criterion_main!(benches);
