//! `simulate` of a real survey: parallel lines with their times, a drifting Earth's field, a
//! common-mode error and an INS attitude error, and the estimates by the method and background
//! the request names. The references: the same survey simulated without the added terms (the
//! difference is the field added, exactly), the truth of each draw (the turn between the
//! reported and the true attitude), and many noise draws for the honesty of the estimates.
use crate::helpers::*;
use magtensor::jobs::Status;
use magtensor::jobs::simulate::{LinesSpec, NoiseSpec, SimulateRequest, StationSpec};
use magtensor::jobs::spec::LineId;
use magtensor::jobs::survey::{BackgroundSpec, Method};
use magtensor::wire::client::request;
use magtensor::wire::pb;

const EARTH: [f64; 3] = [21000.0, 1500.0, -44000.0];
const DRIFT: [f64; 3] = [0.5, -0.2, 0.3];

fn survey() -> SimulateRequest {
    SimulateRequest {
        gradiometer: nominal_gradiometer(),
        line: None,
        lines: Some(LinesSpec {
            start_m: [-300.0, 20.0, 100.0],
            end_m: [300.0, 20.0, 100.0],
            count: 3,
            spacing_m: 50.0,
            points: 61,
            heading_deg: None,
            attitude_deg: None,
        }),
        speed_m_s: Some(10.0),
        background_nt: Some(EARTH),
        background_drift_nt_per_s: Some(DRIFT),
        skip_estimates: true,
        ..paper_line(0.0, 1)
    }
}

/// Lines side by side to the left of their direction, each sample with its line and its time
/// (distance over speed, the transit between lines included), and readings that are those of
/// the anomaly plus the drifting field — the same survey simulated without the field is the
/// reference, the difference B0 + t Ḃ0 exactly (level, heading 0: sensor axes are world axes).
#[tokio::test]
async fn a_survey_of_lines_carries_lines_times_and_the_drifting_field() {
    let app = spawn_app().await;
    let raw = simulate(&app, &survey()).await;
    let anomaly = simulate(
        &app,
        &SimulateRequest {
            background_nt: None,
            background_drift_nt_per_s: None,
            ..survey()
        },
    )
    .await;
    assert_eq!(raw.samples.len(), 183);
    let transit = (600.0f64.powi(2) + 50.0f64.powi(2)).sqrt() / 10.0;
    for (i, (s, a)) in raw.samples.iter().zip(&anomaly.samples).enumerate() {
        let (j, k) = (i / 61, i % 61);
        assert_eq!(s.line, Some(LineId::Number(j as i64)), "{i}");
        let want = [-300.0 + 10.0 * k as f64, 20.0 + 50.0 * j as f64, 100.0];
        assert!(norm(&s.position_m, &want) < 1e-9, "{i}: {:?}", s.position_m);
        let t = (j * 60 + k) as f64 + j as f64 * transit;
        let got = s.time_s.expect("time");
        assert!((got - t).abs() < 1e-9, "{i}: {got} vs {t}");
        for sensor in 0..4 {
            for axis in 0..3 {
                let added = s.readings_nt[sensor][axis] - a.readings_nt[sensor][axis];
                let field = EARTH[axis] + DRIFT[axis] * t;
                assert!((added - field).abs() < 1e-7, "{i} {sensor} {axis}");
            }
        }
    }
    // The same over protobuf: lines as decimals, times, the same readings.
    let pb: pb::SimulateResponse = app
        .post_protobuf("/v1/simulate", &request::simulate(&survey()))
        .await;
    for (s, p) in raw.samples.iter().zip(&pb.samples) {
        assert_eq!(
            p.line,
            match s.line {
                Some(LineId::Number(n)) => n.to_string(),
                _ => String::new(),
            }
        );
        assert_eq!(p.time_s, s.time_s);
        assert_eq!(p.readings_nt[2].y.to_bits(), s.readings_nt[2][1].to_bits());
    }
}

/// Many samples at one true station: the reported attitudes are the true one turned by draws
/// whose spread is σ_att per axis; the four sensors share a common error of σ_c; and the
/// estimates simulate reports — the nonlinear fit with the known field and the request's whole
/// noise model — have errors whose RMS over their reported σ is near 1 on every axis.
#[tokio::test]
async fn the_attitude_error_and_the_common_mode_error_are_drawn_and_the_estimates_honest() {
    let app = spawn_app().await;
    let n = 400;
    let (sigma, common, att) = (0.01, 0.05, 0.01);
    let req = SimulateRequest {
        gradiometer: nominal_gradiometer(),
        line: None,
        lines: None,
        stations: Some(vec![
            StationSpec {
                position_m: [20.0, 20.0, 100.0],
                heading_deg: Some(30.0),
                attitude_deg: None,
            };
            n
        ]),
        noise: Some(NoiseSpec {
            sigma_nt: sigma,
            seed: 11,
            sigma_common_nt: Some(common),
            attitude_sigma_deg: Some(att),
            ..NoiseSpec::default()
        }),
        background_nt: Some(EARTH),
        method: Method::Nonlinear,
        skip_estimates: false,
        ..paper_line(0.0, 1)
    };
    let sim = simulate(&app, &req).await;
    // The turns: reported minus true angles, degrees (small: the angles' differences are the
    // turn's components to first order at roll = pitch = 0).
    let mut spread = [0.0; 3];
    let mut mean_field = vec![[0.0; 3]; n];
    for (i, s) in sim.samples.iter().enumerate() {
        let reported = s.attitude_deg.expect("reported attitude");
        let truth = s.true_attitude_deg.expect("true attitude");
        assert_eq!(truth, [0.0, 0.0, 30.0]);
        assert!(s.heading_deg.is_none());
        for a in 0..3 {
            spread[a] += (reported[a] - truth[a]).powi(2);
        }
        mean_field[i] =
            std::array::from_fn(|axis| (0..4).map(|k| s.readings_nt[k][axis]).sum::<f64>() / 4.0);
    }
    for (a, s) in spread.iter().enumerate() {
        let rms = (s / n as f64).sqrt();
        assert!((rms / att - 1.0).abs() < 0.12, "axis {a}: {rms}");
    }
    // The true pose is the same for every sample: the centre field's spread about its mean is
    // the common error and a quarter of the white noise (the turn moves nothing of the truth).
    for axis in 0..3 {
        let m = mean_field.iter().map(|f| f[axis]).sum::<f64>() / n as f64;
        let var = mean_field
            .iter()
            .map(|f| (f[axis] - m).powi(2))
            .sum::<f64>()
            / (n - 1) as f64;
        let want = common * common + sigma * sigma / 4.0;
        assert!(
            (var / want - 1.0).abs() < 0.2,
            "axis {axis}: {var} vs {want}"
        );
    }
    let mut z = [0.0; 3];
    for s in &sim.samples {
        let e = s.estimate.as_ref().expect("estimate");
        assert!(
            matches!(e.status, Status::Ok | Status::Inconsistent),
            "{e:?}"
        );
        assert!(e.diagnostics.fit.p_value.is_some());
        let err = e.location_error_vector_m.expect("error");
        let std = e.position_std_m.expect("std");
        for a in 0..3 {
            z[a] += (err[a] / std[a]).powi(2);
        }
    }
    for (a, z) in z.iter().enumerate() {
        let z = (z / n as f64).sqrt();
        assert!((0.85..=1.2).contains(&z), "axis {a}: {z:.3}");
    }
}

/// The estimates follow the request's method and background: `window` over the drifting
/// survey finds the source and the field; Euler told `none` is kilometres off; a per-sample
/// method with a drift, and a drift without times, are refused naming the field.
#[tokio::test]
async fn simulate_estimates_by_the_named_method_and_background() {
    let app = spawn_app().await;
    let windowed = simulate(
        &app,
        &SimulateRequest {
            method: Method::Window,
            noise: Some(NoiseSpec {
                sigma_nt: 0.01,
                seed: 2,
                ..Default::default()
            }),
            skip_estimates: false,
            ..survey()
        },
    )
    .await;
    for (i, s) in windowed.samples.iter().enumerate() {
        if !(20..41).contains(&(i % 61)) {
            continue;
        }
        let e = s.estimate.as_ref().expect("estimate");
        assert_eq!(e.status, Status::Ok, "{i}: {e:?}");
        assert!(e.location_error_m.unwrap() < 0.05, "{i}");
        let w = e.window.as_ref().expect("window");
        let t = s.time_s.unwrap();
        for a in 0..3 {
            assert!((w.background_nt[a] - EARTH[a] - DRIFT[a] * t).abs() < 0.05);
        }
    }
    assert!(windowed.summary.unwrap().median_location_error_m < 0.05);
    let none = simulate(
        &app,
        &SimulateRequest {
            background_drift_nt_per_s: None,
            background: Some(BackgroundSpec::None),
            skip_estimates: false,
            ..survey()
        },
    )
    .await;
    assert!(none.summary.unwrap().median_location_error_m > 100.0);
    for (req, at) in [
        (
            SimulateRequest {
                skip_estimates: false,
                ..survey()
            },
            "/background_drift_nt_per_s",
        ),
        (
            SimulateRequest {
                speed_m_s: None,
                ..survey()
            },
            "/background_drift_nt_per_s",
        ),
        (
            SimulateRequest {
                speed_m_s: Some(-1.0),
                ..survey()
            },
            "/speed_m_s",
        ),
        (
            SimulateRequest {
                lines: Some(LinesSpec {
                    spacing_m: 0.0,
                    ..survey().lines.unwrap()
                }),
                ..survey()
            },
            "/lines/spacing_m",
        ),
        (
            SimulateRequest {
                method: Method::Euler,
                background: Some(BackgroundSpec::Estimate { drift: None }),
                skip_estimates: false,
                ..survey()
            },
            "/background",
        ),
        (
            SimulateRequest {
                noise: Some(NoiseSpec {
                    sigma_nt: 0.01,
                    seed: 0,
                    sigma_common_nt: None,
                    attitude_sigma_deg: Some(-1.0),
                    ..NoiseSpec::default()
                }),
                ..survey()
            },
            "/noise/attitude_sigma_deg",
        ),
    ] {
        let resp = app.post_json("/v1/simulate", &req).await;
        assert_eq!(resp.status(), 422, "{at}");
        let body: serde_json::Value = resp.json().await.unwrap();
        let pointers = problem_pointers(&body);
        assert!(pointers.iter().any(|p| p == at), "{at}: {pointers:?}");
    }
}
