//! `euler_window`: raw readings with the Earth's field and a drift, localised by tensor Euler
//! with a base level over each sample's window along its line. The references: the truth of
//! the simulation (the source, the field added, its drift), and many noise draws for the
//! reported uncertainty.
use crate::helpers::*;
use magtensor::jobs::localize::LocalizeRequest;
use magtensor::jobs::simulate::{NoiseSpec, SimulateRequest, StationSpec};
use magtensor::jobs::spec::LineId;
use magtensor::jobs::survey::{BackgroundSpec, DriftSpec, Method, NoiseModelSpec, WindowSpec};
use magtensor::jobs::{Estimate, SampleSpec, Status};
use magtensor::wire::client::request;
use magtensor::wire::pb;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The Earth's field at the first sample, nT, world, and its drift, nT/s.
const EARTH: [f64; 3] = [21000.0, 1500.0, -44000.0];
const DRIFT: [f64; 3] = [0.5, -0.2, 0.3];

/// `readings` (heading 0, level: sensor axes are world axes) with the drifting field added at
/// time `t`.
fn with_field(mut s: SampleSpec, t: f64) -> SampleSpec {
    for r in &mut s.readings_nt {
        for k in 0..3 {
            r[k] += EARTH[k] + DRIFT[k] * t;
        }
    }
    s.time_s = Some(t);
    s
}

fn window_request(samples: Vec<SampleSpec>) -> LocalizeRequest {
    LocalizeRequest {
        background: None,
        ..localize_request(samples, nominal_gradiometer(), Method::EulerWindow, false)
    }
}

/// A simulated straight line of `points` stations from `start` to `end` (heading 0) over
/// `source`, noise-free, the drifting Earth's field added, one second a sample.
async fn drifting_line(
    app: &TestApp,
    source: magtensor::jobs::DipoleSpec,
    start: [f64; 3],
    end: [f64; 3],
    points: u64,
) -> Vec<SampleSpec> {
    let mut req = paper_line(0.0, points);
    req.gradiometer = nominal_gradiometer();
    req.source = Some(source);
    if let Some(l) = req.line.as_mut() {
        l.start_m = start;
        l.end_m = end;
    }
    req.skip_estimates = true;
    samples_of(&simulate(app, &req).await)
        .into_iter()
        .enumerate()
        .map(|(k, s)| with_field(s, k as f64))
        .collect()
}

fn error(e: &Estimate, truth: [f64; 3]) -> f64 {
    norm(&e.source_position_m.expect("located"), &truth)
}

#[tokio::test]
async fn the_earth_s_field_and_its_drift_are_fitted_with_the_source() {
    let app = spawn_app().await;
    let samples = drifting_line(
        &app,
        paper_source(),
        [-300.0, 20.0, 100.0],
        [300.0, 20.0, 100.0],
        61,
    )
    .await;
    // Euler told nothing of the field is kilometres off; the window finds the source.
    let none = LocalizeRequest {
        background: Some(BackgroundSpec::None),
        ..localize_request(samples.clone(), nominal_gradiometer(), Method::Euler, false)
    };
    let euler = localize(&app, &none).await.estimates;
    assert!(error(&euler[30], [0.0; 3]) > 500.0);
    for window in [None, Some(41)] {
        let req = LocalizeRequest {
            window: window.map(|k| WindowSpec {
                samples: Some(k),
                length_m: None,
            }),
            ..window_request(samples.clone())
        };
        let est = localize(&app, &req).await.estimates;
        for (k, e) in est.iter().enumerate().skip(10).take(41) {
            assert_eq!(e.status, Status::Ok, "{window:?} {k}");
            // Eq 4's finite differences over a 1 m cross at 100 m: centimetres.
            assert!(
                error(e, [0.0; 3]) < 0.05,
                "{window:?} {k}: {} m",
                error(e, [0.0; 3])
            );
            let w = e.window.as_ref().expect("window");
            for a in 0..3 {
                let truth = EARTH[a] + DRIFT[a] * k as f64;
                assert!((w.background_nt[a] - truth).abs() < 0.05, "{k} B0 {a}");
                let d = w.drift_nt_per_s.expect("drift")[a];
                assert!((d - DRIFT[a]).abs() < 1e-3, "{k} drift {a}: {d}");
            }
        }
    }
}

#[tokio::test]
async fn the_default_window_works_on_a_small_shallow_target_too() {
    let app = spawn_app().await;
    // A 50 A·m² object 3 m below a line 20 m long, a sample every 25 cm, 0.5 m to its side.
    let source = magtensor::jobs::DipoleSpec {
        position_m: [0.0, 0.0, -3.0],
        moment_am2: [30.0, 10.0, -40.0],
    };
    // A gradiometer 20 cm across, the size for such a target.
    let small = magtensor::jobs::GradiometerSpec::nominal(0.1);
    let mut req = paper_line(0.0, 81);
    req.gradiometer = small.clone();
    req.source = Some(source);
    if let Some(l) = req.line.as_mut() {
        l.start_m = [-10.0, 0.5, 0.0];
        l.end_m = [10.0, 0.5, 0.0];
    }
    req.skip_estimates = true;
    let samples: Vec<SampleSpec> = samples_of(&simulate(&app, &req).await)
        .into_iter()
        .enumerate()
        .map(|(k, s)| with_field(s, k as f64))
        .collect();
    let req = LocalizeRequest {
        gradiometer: small,
        ..window_request(samples)
    };
    let est = localize(&app, &req).await.estimates;
    // Over the object (the samples within 3 m of it), the default window is within 5 cm.
    for (k, e) in est.iter().enumerate().take(53).skip(28) {
        assert_eq!(e.status, Status::Ok, "{k}");
        let d = error(e, source.position_m);
        assert!(d < 0.05, "{k}: {d} m");
    }
}

/// Several lines at once: each line fitted alone, in the order its samples came, whatever
/// order the job interleaves them in; lines named by numbers and by strings.
#[tokio::test]
async fn lines_are_fitted_apart_whatever_their_order_in_the_job() {
    let app = spawn_app().await;
    let a = drifting_line(
        &app,
        paper_source(),
        [-300.0, 20.0, 100.0],
        [300.0, 20.0, 100.0],
        61,
    )
    .await;
    let b = drifting_line(
        &app,
        paper_source(),
        [-300.0, -30.0, 90.0],
        [300.0, -30.0, 90.0],
        61,
    )
    .await;
    let window = Some(WindowSpec {
        samples: Some(31),
        length_m: None,
    });
    let alone = |s: Vec<SampleSpec>| LocalizeRequest {
        window,
        ..window_request(s)
    };
    let ea = localize(&app, &alone(a.clone())).await.estimates;
    let eb = localize(&app, &alone(b.clone())).await.estimates;
    let mut mixed = Vec::new();
    for (x, y) in a.iter().zip(&b) {
        mixed.push(SampleSpec {
            line: Some(LineId::Number(7)),
            ..*x
        });
        mixed.push(SampleSpec {
            line: magtensor::jobs::spec::LineName::new("north").map(LineId::Name),
            ..*y
        });
    }
    let em = localize(&app, &alone(mixed.clone())).await.estimates;
    // The same estimates, the window's first sample named by its index in the mixed job.
    let renumbered = |e: &Estimate, to: fn(u64) -> u64| {
        let mut e = e.clone();
        if let Some(w) = e.window.as_mut() {
            w.first = to(w.first);
        }
        e
    };
    for k in 0..61 {
        assert_eq!(
            em[2 * k],
            renumbered(&ea[k], |f| 2 * f),
            "line 7, sample {k}"
        );
        assert_eq!(
            em[2 * k + 1],
            renumbered(&eb[k], |f| 2 * f + 1),
            "line north, sample {k}"
        );
    }
    // The same job as columns (line ids as numbers) and over protobuf: the same numbers.
    let cols = LocalizeRequest {
        sample_columns: Some(magtensor::jobs::columns::SampleColumns::from_samples(
            &mixed,
        )),
        samples: vec![],
        ..alone(vec![])
    };
    let json = localize(&app, &cols).await;
    let c = json.estimate_columns.expect("columns");
    for (k, e) in em.iter().enumerate() {
        let p = e.source_position_m.unwrap();
        for (a, x) in p.iter().enumerate() {
            assert_eq!(c.source_position_m[3 * k + a].to_bits(), x.to_bits(), "{k}");
        }
        let w = e.window.as_ref().unwrap();
        assert_eq!(c.window_samples[k], w.samples);
        assert_eq!(c.window_first[k], w.first);
        for (a, x) in w.background_nt.iter().enumerate() {
            assert_eq!(c.background_nt[3 * k + a].to_bits(), x.to_bits(), "{k}");
        }
    }
    let pb: pb::LocalizeResponse = app
        .post_protobuf("/v1/localize", &request::localize(&alone(mixed)))
        .await;
    for (k, e) in em.iter().enumerate() {
        let w = pb.estimates[k].window.as_ref().expect("window");
        assert_eq!(w.samples, e.window.as_ref().unwrap().samples);
        let b = w.background_nt.as_ref().unwrap();
        assert_eq!(
            b.x.to_bits(),
            e.window.as_ref().unwrap().background_nt[0].to_bits()
        );
    }
}

/// `draws` copies of one short line (the same stations), each its own line with its own noise:
/// white σ on every reading and an attitude error (σ_att per axis drawn into each sample's
/// reported roll, pitch and heading), the Earth's field in the readings.
async fn noisy_lines(app: &TestApp, draws: usize, sigma: f64, att_deg: f64) -> Vec<SampleSpec> {
    let points = 31;
    let stations: Vec<StationSpec> = (0..draws * points)
        .map(|i| StationSpec {
            position_m: [-150.0 + 10.0 * (i % points) as f64, 20.0, 100.0],
            heading_deg: Some(0.0),
            attitude_deg: None,
        })
        .collect();
    let req = SimulateRequest {
        gradiometer: nominal_gradiometer(),
        line: None,
        stations: Some(stations),
        noise: Some(NoiseSpec {
            sigma_nt: sigma,
            seed: 26,
            ..Default::default()
        }),
        background_nt: Some(EARTH),
        skip_estimates: true,
        ..paper_line(0.0, 1)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(27);
    let turn = Normal::new(0.0, att_deg).unwrap();
    samples_of(&simulate(app, &req).await)
        .into_iter()
        .enumerate()
        .map(|(i, mut s)| {
            s.line = Some(LineId::Number((i / points) as i64));
            s.heading_deg = None;
            s.attitude_deg = Some([
                turn.sample(&mut rng),
                turn.sample(&mut rng),
                turn.sample(&mut rng),
            ]);
            s
        })
        .collect()
}

#[tokio::test]
async fn euler_window_uncertainties_are_honest_under_the_full_noise_model() {
    let app = spawn_app().await;
    let (sigma, att) = (0.02, 0.005);
    let draws = 300;
    let samples = noisy_lines(&app, draws, sigma, att).await;
    let req = LocalizeRequest {
        window: Some(WindowSpec {
            samples: Some(31),
            length_m: None,
        }),
        background: Some(BackgroundSpec::Estimate {
            drift: Some(DriftSpec::Constant),
        }),
        noise: Some(NoiseModelSpec {
            sigma_nt: sigma,
            sigma_common_nt: None,
            attitude_sigma_deg: Some(att),
            position_sigma_m: None,
            position_correlation_s: None,
            heading_bias_sigma_deg: None,
        }),
        ..window_request(samples)
    };
    let est = localize(&app, &req).await.estimates;
    // Each draw's middle sample and one off-centre: error over σ, per axis.
    for at in [15, 5] {
        let mut z_pos = [0.0; 3];
        let mut z_bg = [0.0; 3];
        for d in 0..draws {
            let e = &est[d * 31 + at];
            let p = e.source_position_m.expect("located");
            let s = e.position_std_m.expect("std");
            let w = e.window.as_ref().expect("window");
            let bs = w.background_std_nt.expect("background std");
            for a in 0..3 {
                z_pos[a] += (p[a] / s[a]).powi(2);
                z_bg[a] += ((w.background_nt[a] - EARTH[a]) / bs[a]).powi(2);
            }
        }
        for a in 0..3 {
            let zp = (z_pos[a] / draws as f64).sqrt();
            let zb = (z_bg[a] / draws as f64).sqrt();
            assert!(
                (0.85..=1.2).contains(&zp),
                "sample {at} position axis {a}: {zp:.3}"
            );
            assert!(
                (0.85..=1.2).contains(&zb),
                "sample {at} background axis {a}: {zb:.3}"
            );
        }
    }
}

#[tokio::test]
async fn window_requests_that_cannot_work_are_refused_naming_the_field() {
    let app = spawn_app().await;
    let samples = drifting_line(
        &app,
        paper_source(),
        [-300.0, 20.0, 100.0],
        [300.0, 20.0, 100.0],
        21,
    )
    .await;
    let cases: Vec<(LocalizeRequest, &str)> = vec![
        (
            LocalizeRequest {
                background: Some(BackgroundSpec::None),
                ..window_request(samples.clone())
            },
            "/background",
        ),
        (
            LocalizeRequest {
                background_nt: Some(EARTH),
                ..window_request(samples.clone())
            },
            "/background_nt",
        ),
        (
            LocalizeRequest {
                window: Some(WindowSpec {
                    samples: Some(4),
                    length_m: None,
                }),
                ..window_request(samples.clone())
            },
            "/window/samples",
        ),
        (
            LocalizeRequest {
                window: Some(WindowSpec {
                    samples: Some(9),
                    length_m: Some(100.0),
                }),
                ..window_request(samples.clone())
            },
            "/window",
        ),
        (
            LocalizeRequest {
                window: Some(WindowSpec {
                    samples: None,
                    length_m: Some(-1.0),
                }),
                ..window_request(samples.clone())
            },
            "/window/length_m",
        ),
        (
            LocalizeRequest {
                window: Some(WindowSpec {
                    samples: Some(9),
                    length_m: None,
                }),
                background: Some(BackgroundSpec::None),
                ..localize_request(samples.clone(), nominal_gradiometer(), Method::Euler, false)
            },
            "/window",
        ),
        (
            LocalizeRequest {
                method: Method::Window,
                min_p_value: Some(0.0),
                ..window_request(samples.clone())
            },
            "/min_p_value",
        ),
        (
            LocalizeRequest {
                method: Method::Window,
                min_p_value: Some(1.0),
                ..window_request(samples.clone())
            },
            "/min_p_value",
        ),
    ];
    for (req, at) in cases {
        let resp = app.post_json("/v1/localize", &req).await;
        assert_eq!(resp.status(), 422, "{at}");
        let body: serde_json::Value = resp.json().await.unwrap();
        let pointers = problem_pointers(&body);
        assert!(pointers.iter().any(|p| p == at), "{at}: {pointers:?}");
    }
    // time_s for some samples and not others.
    let mut partial = samples.clone();
    partial[7].time_s = None;
    let resp = app
        .post_json("/v1/localize", &window_request(partial))
        .await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(problem_pointers(&body), ["/samples/7/time_s"]);
    // A stream cannot wait for a sample's neighbours: its config is refused, naming the method.
    let cfg = request::stream_config(
        &nominal_gradiometer(),
        Method::EulerWindow,
        &BackgroundSpec::Estimate { drift: None },
        None,
    );
    let mut out = app
        .grpc()
        .await
        .localize_stream(tokio_stream::iter(vec![cfg]))
        .await
        .unwrap()
        .into_inner();
    let err = out.message().await.unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    assert!(
        err.message().contains("/config/method"),
        "{}",
        err.message()
    );
}

/// `noisy_lines` with the Earth's field drifting by `DRIFT`, one second a sample along each
/// line (the truth is level at heading 0: sensor axes are world axes).
async fn noisy_drifting_lines(
    app: &TestApp,
    draws: usize,
    sigma: f64,
    att_deg: f64,
) -> Vec<SampleSpec> {
    noisy_lines(app, draws, sigma, att_deg)
        .await
        .into_iter()
        .enumerate()
        .map(|(i, mut s)| {
            let t = (i % 31) as f64;
            for r in &mut s.readings_nt {
                for k in 0..3 {
                    r[k] += DRIFT[k] * t;
                }
            }
            s.time_s = Some(t);
            s
        })
        .collect()
}

/// The Kolmogorov–Smirnov distance of `p` from the uniform distribution on [0, 1].
fn ks_uniform(mut p: Vec<f64>) -> f64 {
    p.sort_by(f64::total_cmp);
    let n = p.len() as f64;
    p.iter()
        .enumerate()
        .map(|(i, x)| (x - i as f64 / n).abs().max(((i + 1) as f64 / n - x).abs()))
        .fold(0.0, f64::max)
}

/// `window` over raw readings with the Earth's field, its drift, white noise and an attitude
/// error: over 300 draws the error over the reported σ has an RMS near 1 for the position and
/// the background, and the χ² of the right model is uniform in p (Kolmogorov–Smirnov at 1 %).
#[tokio::test]
async fn window_uncertainties_are_honest_and_its_chi2_uniform_in_p() {
    let app = spawn_app().await;
    let (sigma, att) = (0.02, 0.005);
    let draws = 300;
    let samples = noisy_drifting_lines(&app, draws, sigma, att).await;
    let req = LocalizeRequest {
        method: Method::Window,
        window: Some(WindowSpec {
            samples: Some(31),
            length_m: None,
        }),
        noise: Some(NoiseModelSpec {
            sigma_nt: sigma,
            sigma_common_nt: None,
            attitude_sigma_deg: Some(att),
            position_sigma_m: None,
            position_correlation_s: None,
            heading_bias_sigma_deg: None,
        }),
        ..window_request(samples)
    };
    let est = localize(&app, &req).await.estimates;
    let at = 15;
    let (mut z_pos, mut z_bg, mut z_drift) = ([0.0; 3], [0.0; 3], [0.0; 3]);
    let mut p_values = Vec::new();
    let mut inconsistent = 0;
    for d in 0..draws {
        let e = &est[d * 31 + at];
        assert!(
            matches!(e.status, Status::Ok | Status::Inconsistent),
            "{d}: {e:?}"
        );
        inconsistent += usize::from(e.status == Status::Inconsistent);
        let p = e.source_position_m.expect("located");
        let s = e.position_std_m.expect("std");
        let w = e.window.as_ref().expect("window");
        let bs = w.background_std_nt.expect("background std");
        let dr = w.drift_nt_per_s.expect("drift");
        let ds = w.drift_std_nt_per_s.expect("drift std");
        for a in 0..3 {
            z_pos[a] += (p[a] / s[a]).powi(2);
            z_bg[a] += ((w.background_nt[a] - EARTH[a] - DRIFT[a] * at as f64) / bs[a]).powi(2);
            z_drift[a] += ((dr[a] - DRIFT[a]) / ds[a]).powi(2);
        }
        let diag = &e.diagnostics;
        assert_eq!(diag.fit.dof, Some(12 * 31 - 12));
        assert!(diag.fit.chi2.expect("chi2") > 0.0);
        p_values.push(diag.fit.p_value.expect("p"));
    }
    for a in 0..3 {
        for (name, z) in [
            ("position", z_pos),
            ("background", z_bg),
            ("drift", z_drift),
        ] {
            let z = (z[a] / draws as f64).sqrt();
            assert!((0.85..=1.2).contains(&z), "{name} axis {a}: {z:.3}");
        }
    }
    let d = ks_uniform(p_values);
    assert!(d < 1.63 / (draws as f64).sqrt(), "KS distance {d:.3}");
    // p < 0.001 by chance: at most a few of 300.
    assert!(inconsistent <= 3, "{inconsistent} inconsistent");
}

/// Two sources closer than their range seen as one: the one-dipole window fit's χ² is far
/// beyond its degrees of freedom, and every sample near them is `inconsistent` with a message
/// — on JSON objects, columns and protobuf. The same line over one of them is not.
#[tokio::test]
async fn two_overlapping_sources_are_inconsistent_one_is_not() {
    let app = spawn_app().await;
    let line = |sources: Vec<magtensor::jobs::DipoleSpec>| {
        let mut req = paper_line(0.0, 61);
        req.gradiometer = nominal_gradiometer();
        req.source = None;
        req.sources = Some(sources);
        req.noise = Some(NoiseSpec {
            sigma_nt: 0.01,
            seed: 5,
            ..Default::default()
        });
        req.background_nt = Some(EARTH);
        req.skip_estimates = true;
        req
    };
    let second = magtensor::jobs::DipoleSpec {
        position_m: [40.0, -10.0, -20.0],
        moment_am2: [-2e7, 3e7, 1e7],
    };
    let window_of = |samples: Vec<SampleSpec>| LocalizeRequest {
        method: Method::Window,
        window: Some(WindowSpec {
            samples: Some(21),
            length_m: None,
        }),
        background: Some(BackgroundSpec::Estimate {
            drift: Some(DriftSpec::Constant),
        }),
        sigma_nt: Some(0.01),
        ..window_request(samples)
    };
    let one = samples_of(&simulate(&app, &line(vec![paper_source()])).await);
    let two = samples_of(&simulate(&app, &line(vec![paper_source(), second])).await);
    let single = localize(&app, &window_of(one)).await.estimates;
    let double = localize(&app, &window_of(two.clone())).await.estimates;
    let middle = 20..41;
    let ok = single[middle.clone()]
        .iter()
        .filter(|e| e.status == Status::Ok)
        .count();
    assert!(ok >= middle.len() - 1, "{ok} of {} ok", middle.len());
    for (k, e) in double
        .iter()
        .enumerate()
        .take(middle.end)
        .skip(middle.start)
    {
        assert_eq!(e.status, Status::Inconsistent, "{k}: {e:?}");
        let d = &e.diagnostics;
        assert!(
            d.fit.chi2.unwrap() > 10.0 * d.fit.dof.unwrap() as f64,
            "{k}"
        );
        assert!(d.fit.p_value.unwrap() < 1e-3);
        assert!(
            d.message.as_deref().unwrap().contains("do not explain"),
            "{k}"
        );
    }
    // The same numbers as columns and over protobuf.
    let cols = LocalizeRequest {
        sample_columns: Some(magtensor::jobs::columns::SampleColumns::from_samples(&two)),
        samples: vec![],
        ..window_of(vec![])
    };
    let c = localize(&app, &cols)
        .await
        .estimate_columns
        .expect("columns");
    let pb: pb::LocalizeResponse = app
        .post_protobuf("/v1/localize", &request::localize(&window_of(two)))
        .await;
    for (k, e) in double.iter().enumerate() {
        assert_eq!(c.status[k], e.status, "{k}");
        let d = &e.diagnostics;
        assert_eq!(c.chi2[k].to_bits(), d.fit.chi2.unwrap().to_bits(), "{k}");
        assert_eq!(c.dof[k], d.fit.dof.unwrap());
        assert_eq!(c.p_value[k].to_bits(), d.fit.p_value.unwrap().to_bits());
        let pd = pb.estimates[k].diagnostics.as_ref().unwrap();
        assert_eq!(
            pb::EstimateStatus::status_of(pb.estimates[k].status),
            e.status
        );
        assert_eq!(pd.chi2, d.fit.chi2);
        assert_eq!(pd.p_value, d.fit.p_value);
    }
}

/// `window` over the same lines with GNSS-like position errors the test draws itself (a
/// first-order Gauss–Markov process, σ = 1, 1, 1.5 cm, τ = 10 s, one a line, a sample a
/// second): with `position_sigma_m` and `position_correlation_s` the errors over the reported
/// σ have an RMS within 0.8–1.25 on every axis over 300 draws and at most 10 % are
/// `inconsistent`; the same fits without them report σ far below the errors (RMS past 2
/// horizontally).
#[tokio::test]
async fn window_fits_marginalise_the_navigation_errors() {
    let app = spawn_app().await;
    let (sigma, att) = (0.02, 0.005);
    let draws = 300;
    let nav = [0.01, 0.01, 0.015];
    let tau = 10.0f64;
    let mut samples = noisy_drifting_lines(&app, draws, sigma, att).await;
    let mut rng = ChaCha8Rng::seed_from_u64(71);
    let unit = Normal::new(0.0, 1.0).unwrap();
    let rho = (-1.0 / tau).exp();
    for line in samples.chunks_mut(31) {
        let mut e: [f64; 3] = std::array::from_fn(|a| nav[a] * unit.sample(&mut rng));
        for s in line {
            for a in 0..3 {
                s.position_m[a] += e[a];
                e[a] = rho * e[a] + (1.0 - rho * rho).sqrt() * nav[a] * unit.sample(&mut rng);
            }
        }
    }
    let noise = |with: bool| NoiseModelSpec {
        sigma_nt: sigma,
        sigma_common_nt: None,
        attitude_sigma_deg: Some(att),
        position_sigma_m: with.then_some(nav),
        position_correlation_s: with.then_some(tau),
        heading_bias_sigma_deg: None,
    };
    let mut rms = Vec::new();
    for with in [true, false] {
        let req = LocalizeRequest {
            method: Method::Window,
            window: Some(WindowSpec {
                samples: Some(31),
                length_m: None,
            }),
            noise: Some(noise(with)),
            ..window_request(samples.clone())
        };
        let est = localize(&app, &req).await.estimates;
        let (mut z, mut inconsistent) = ([0.0; 3], 0);
        for d in 0..draws {
            let e = &est[d * 31 + 15];
            inconsistent += usize::from(e.status == Status::Inconsistent);
            let p = e.source_position_m.expect("located");
            let s = e.position_std_m.expect("std");
            for a in 0..3 {
                z[a] += (p[a] / s[a]).powi(2);
            }
        }
        let z = z.map(|z| (z / draws as f64).sqrt());
        if with {
            assert!(inconsistent * 10 <= draws, "{inconsistent} inconsistent");
        }
        rms.push(z);
    }
    eprintln!(
        "window with the navigation: RMS {:?}; without: {:?}",
        rms[0], rms[1]
    );
    for a in 0..3 {
        assert!((0.8..1.25).contains(&rms[0][a]), "axis {a}: {rms:?}");
    }
    assert!(rms[1][0] > 2.0 && rms[1][1] > 2.0, "without: {:?}", rms[1]);
}

/// A known lag undoes what it did: the same lines with every position stamped 0.3 s late (the
/// platform 3 m further along at 10 m/s), fitted by `window` with `lag` known 0.3 s, give the
/// estimates of the lines as they were taken (to a micrometre); without it every estimate
/// moves 3 m along the line. A lag estimated by a window method, one on `euler` and one
/// without time_s are refused naming `/lag`.
#[tokio::test]
async fn a_known_lag_moves_the_samples_back_along_their_lines() {
    use magtensor::jobs::survey::LagSpec;
    let app = spawn_app().await;
    let draws = 4;
    let taken = noisy_drifting_lines(&app, draws, 0.05, 0.0).await;
    let lag = 0.3;
    let stamped: Vec<SampleSpec> = taken
        .iter()
        .map(|s| {
            let mut s = *s;
            s.position_m[0] += 10.0 * lag;
            s
        })
        .collect();
    let req = |samples: Vec<SampleSpec>, lag: Option<LagSpec>| LocalizeRequest {
        method: Method::Window,
        window: Some(WindowSpec {
            samples: Some(31),
            length_m: None,
        }),
        sigma_nt: Some(0.05),
        lag,
        ..window_request(samples)
    };
    let truth = localize(&app, &req(taken.clone(), None)).await.estimates;
    let known = localize(
        &app,
        &req(stamped.clone(), Some(LagSpec::Known { lag_s: lag })),
    )
    .await;
    let plain = localize(&app, &req(stamped.clone(), None)).await.estimates;
    for d in 0..draws {
        let k = d * 31 + 15;
        let (a, b) = (
            truth[k].source_position_m.expect("located"),
            known.estimates[k].source_position_m.expect("located"),
        );
        for axis in 0..3 {
            assert!((a[axis] - b[axis]).abs() < 1e-6, "{k}: {a:?} vs {b:?}");
        }
        let c = plain[k].source_position_m.expect("located");
        assert!(
            (c[0] - a[0] - 10.0 * lag).abs() < 0.5,
            "{k}: {c:?} vs {a:?}"
        );
    }
    let refused = |r: LocalizeRequest| {
        let app = &app;
        async move {
            let resp = app.post_json("/v1/localize", &r).await;
            assert_eq!(resp.status(), 422);
            let body: serde_json::Value = resp.json().await.unwrap();
            problem_pointers(&body)
        }
    };
    assert_eq!(
        refused(req(stamped.clone(), Some(LagSpec::Estimate))).await,
        ["/lag"]
    );
    let euler = LocalizeRequest {
        method: Method::Euler,
        background: Some(BackgroundSpec::Known {
            field_nt: EARTH,
            sigma_nt: None,
        }),
        window: None,
        ..req(stamped.clone(), Some(LagSpec::Known { lag_s: lag }))
    };
    assert_eq!(refused(euler).await, ["/lag"]);
    let mut untimed = req(stamped, Some(LagSpec::Known { lag_s: lag }));
    for s in &mut untimed.samples {
        s.time_s = None;
    }
    untimed.background = Some(BackgroundSpec::Estimate {
        drift: Some(magtensor::jobs::survey::DriftSpec::Constant),
    });
    assert_eq!(refused(untimed).await, ["/lag"]);
}
