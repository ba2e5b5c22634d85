//! Readings that hold the Earth's field: a per-sample method must be told what the readings
//! carry (`background`), on every transport; a known field is subtracted, an estimated one is
//! the joint fit's; and the noise model's common-mode and attitude terms make the reported
//! uncertainty honest where white noise alone would not (the reference: many noise draws).
use crate::helpers::*;
use magtensor::jobs::localize::LocalizeRequest;
use magtensor::jobs::simulate::{SimulateRequest, StationSpec};
use magtensor::jobs::survey::{BackgroundSpec, Method, NoiseModelSpec};
use magtensor::jobs::{Estimate, SampleSpec};
use magtensor::wire::client::request;
use magtensor::wire::pb;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The Earth's field of the example, nT, world.
const EARTH: [f64; 3] = [21000.0, 1500.0, -44000.0];

/// The paper's line (61 stations) with the Earth's field in every reading, noise-free.
async fn earth_line(app: &TestApp) -> Vec<SampleSpec> {
    let req = SimulateRequest {
        background_nt: Some(EARTH),
        skip_estimates: true,
        ..paper_line(0.0, 61)
    };
    samples_of(&simulate(app, &req).await)
}

fn request(samples: Vec<SampleSpec>, method: Method) -> LocalizeRequest {
    LocalizeRequest {
        background: None,
        ..localize_request(samples, nominal_gradiometer(), method, false)
    }
}

/// The pointers of a refused JSON request, and its status.
async fn refused(app: &TestApp, req: &LocalizeRequest) -> (u16, Vec<String>) {
    let resp = app.post_json("/v1/localize", req).await;
    let status = resp.status().as_u16();
    let body: serde_json::Value = resp.json().await.unwrap();
    (status, problem_pointers(&body))
}

#[tokio::test]
async fn a_per_sample_method_without_a_background_is_refused_on_every_transport() {
    let app = spawn_app().await;
    let samples = earth_line(&app).await;
    for method in [Method::Euler, Method::Nonlinear] {
        let req = request(samples.clone(), method);
        assert_eq!(refused(&app, &req).await, (422, vec!["/background".into()]));
        let body = app
            .post_raw(
                "/v1/localize",
                "application/x-protobuf",
                prost::Message::encode_to_vec(&request::localize(&req)),
            )
            .await;
        assert_eq!(body.status(), 422);
        let problem: serde_json::Value = body.json().await.unwrap();
        assert_eq!(problem_pointers(&problem), ["/background"]);
        let err = app
            .grpc()
            .await
            .localize(request::localize(&req))
            .await
            .unwrap_err();
        assert_eq!(err.code(), tonic::Code::InvalidArgument);
        assert!(err.message().contains("/background"), "{}", err.message());
    }
    // A stream's config without one ends the stream, naming /config/background.
    let mut cfg = request::stream_config(
        &nominal_gradiometer(),
        Method::Euler,
        &BackgroundSpec::None,
        None,
    );
    if let Some(pb::localize_stream_request::Kind::Config(c)) = cfg.kind.as_mut() {
        c.background = None;
    }
    let msgs = vec![cfg, request::batch(&samples[..3])];
    let mut out = app
        .grpc()
        .await
        .localize_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let err = out.message().await.unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    assert!(
        err.message().contains("/config/background"),
        "{}",
        err.message()
    );
}

#[tokio::test]
async fn shorthands_that_contradict_the_background_are_refused_naming_the_field() {
    let app = spawn_app().await;
    let samples = earth_line(&app).await;
    let known = BackgroundSpec::Known {
        field_nt: EARTH,
        sigma_nt: None,
    };
    let cases: Vec<(LocalizeRequest, &str)> = vec![
        (
            LocalizeRequest {
                background: Some(known),
                background_nt: Some(EARTH),
                ..request(samples.clone(), Method::Euler)
            },
            "/background_nt",
        ),
        (
            LocalizeRequest {
                background_nt: Some(EARTH),
                estimate_background: true,
                joint: true,
                ..request(samples.clone(), Method::Euler)
            },
            "/estimate_background",
        ),
        (
            LocalizeRequest {
                background: Some(known),
                noise: Some(NoiseModelSpec {
                    sigma_nt: 0.01,
                    sigma_common_nt: None,
                    attitude_sigma_deg: None,
                    position_sigma_m: None,
                    position_correlation_s: None,
                    heading_bias_sigma_deg: None,
                }),
                sigma_nt: Some(0.01),
                ..request(samples.clone(), Method::Euler)
            },
            "/sigma_nt",
        ),
        (
            LocalizeRequest {
                background: Some(BackgroundSpec::Estimate { drift: None }),
                ..request(samples.clone(), Method::Euler)
            },
            "/background",
        ),
        (
            LocalizeRequest {
                background: Some(BackgroundSpec::Estimate {
                    drift: Some(magtensor::jobs::survey::DriftSpec::Linear),
                }),
                joint: true,
                ..request(samples.clone(), Method::Euler)
            },
            "/background/drift",
        ),
        (
            LocalizeRequest {
                background: Some(BackgroundSpec::Known {
                    field_nt: EARTH,
                    sigma_nt: Some(-1.0),
                }),
                ..request(samples.clone(), Method::Euler)
            },
            "/background/sigma_nt",
        ),
        (
            LocalizeRequest {
                background: Some(known),
                noise: Some(NoiseModelSpec {
                    sigma_nt: 0.01,
                    sigma_common_nt: Some(-1.0),
                    attitude_sigma_deg: Some(0.01),
                    position_sigma_m: None,
                    position_correlation_s: None,
                    heading_bias_sigma_deg: None,
                }),
                ..request(samples.clone(), Method::Euler)
            },
            "/noise/sigma_common_nt",
        ),
        (
            LocalizeRequest {
                background: Some(known),
                noise: Some(NoiseModelSpec {
                    sigma_nt: 0.0,
                    sigma_common_nt: None,
                    attitude_sigma_deg: Some(-0.01),
                    position_sigma_m: None,
                    position_correlation_s: None,
                    heading_bias_sigma_deg: None,
                }),
                ..request(samples.clone(), Method::Euler)
            },
            "/noise/attitude_sigma_deg",
        ),
        (
            LocalizeRequest {
                background: Some(known),
                noise: Some(NoiseModelSpec {
                    sigma_nt: 0.0,
                    sigma_common_nt: None,
                    attitude_sigma_deg: None,
                    position_sigma_m: None,
                    position_correlation_s: None,
                    heading_bias_sigma_deg: None,
                }),
                ..request(samples.clone(), Method::Euler)
            },
            "/noise/sigma_nt",
        ),
    ];
    for (req, at) in cases {
        let (status, pointers) = refused(&app, &req).await;
        assert_eq!(status, 422, "{at}");
        assert!(pointers.iter().any(|p| p == at), "{at}: {pointers:?}");
    }
    // A JSON body with an unknown mode, or a known field without its field, is a 422 too.
    let mut body = serde_json::to_value(request(samples, Method::Euler)).unwrap();
    for bad in [
        serde_json::json!({"mode": "guess"}),
        serde_json::json!({"mode": "known"}),
        serde_json::json!({"mode": "none", "field_nt": [1, 2, 3]}),
    ] {
        body["background"] = bad.clone();
        let resp = app.post_json("/v1/localize", &body).await;
        assert_eq!(resp.status(), 422, "{bad}");
    }
}

#[tokio::test]
async fn a_known_background_is_subtracted_an_estimated_one_is_the_joint_fits() {
    let app = spawn_app().await;
    let samples = earth_line(&app).await;
    let positions = |e: &[Estimate]| -> Vec<f64> {
        e.iter()
            .map(|e| norm(&e.source_position_m.expect("located"), &[0.0; 3]))
            .collect()
    };
    // The same line without the Earth's field: what a known field's subtraction must give.
    let anomaly = samples_of(&simulate(&app, &paper_line(0.0, 61)).await);
    for method in [Method::Euler, Method::Nonlinear] {
        let req = LocalizeRequest {
            background: Some(BackgroundSpec::Known {
                field_nt: EARTH,
                sigma_nt: None,
            }),
            ..request(samples.clone(), method)
        };
        let known = localize(&app, &req).await.estimates;
        let plain = LocalizeRequest {
            background: Some(BackgroundSpec::None),
            ..request(anomaly.clone(), method)
        };
        let plain = localize(&app, &plain).await.estimates;
        for (k, p) in known.iter().zip(&plain) {
            let d = norm(
                &k.source_position_m.expect("located"),
                &p.source_position_m.expect("located"),
            );
            // Subtracting 49,000 nT leaves the anomaly to rounding (~10⁻¹¹ relative).
            assert!(d < 1e-6, "{method:?}: {d} m apart");
        }
        // The nonlinear fit is exact; Euler within Eq 4's finite-difference error.
        let worst = positions(&known).into_iter().fold(0.0, f64::max);
        let bound = if method == Method::Nonlinear {
            1e-4
        } else {
            0.05
        };
        assert!(worst < bound, "{method:?}: {worst} m");
        // Told the readings hold the anomaly alone, the same readings put it far away.
        let none = LocalizeRequest {
            background: Some(BackgroundSpec::None),
            ..request(samples.clone(), method)
        };
        let mut far = positions(&localize(&app, &none).await.estimates);
        far.sort_by(f64::total_cmp);
        assert!(
            far[far.len() / 2] > 100.0,
            "{method:?}: {}",
            far[far.len() / 2]
        );
    }
    // The joint fit defaults to estimating the background; the per-sample estimates use it.
    let joint = LocalizeRequest {
        joint: true,
        ..request(samples, Method::Euler)
    };
    let answer = localize(&app, &joint).await;
    let fit = answer.joint.expect("joint");
    assert!(
        norm(&fit.background_nt, &EARTH) < 1e-3,
        "{:?}",
        fit.background_nt
    );
    assert!(norm(&fit.source.source_position_m, &[0.0; 3]) < 1e-4);
    let worst = positions(&answer.estimates).into_iter().fold(0.0, f64::max);
    assert!(
        worst < 0.05,
        "per-sample with the joint fit's background: {worst} m"
    );
}

/// `n` samples at one level station over the paper's source with the Earth's field, each with
/// its own draws: white σ on every reading, and an attitude error (σ_att per axis) — the
/// readings are the truth's, the reported heading, roll and pitch are off by the draw (at a
/// level station these are turns about the gradiometer's x, y and z axes, to first order).
async fn attitude_draws(app: &TestApp, n: usize, sigma: f64, att_deg: f64) -> Vec<SampleSpec> {
    let station = StationSpec {
        position_m: [20.0, 20.0, 100.0],
        heading_deg: Some(30.0),
        attitude_deg: None,
    };
    let req = SimulateRequest {
        line: None,
        stations: Some(vec![station]),
        background_nt: Some(EARTH),
        skip_estimates: true,
        gradiometer: nominal_gradiometer(),
        ..paper_line(0.0, 1)
    };
    let truth = samples_of(&simulate(app, &req).await)[0];
    let mut rng = ChaCha8Rng::seed_from_u64(26);
    let white = Normal::new(0.0, sigma).unwrap();
    let turn = Normal::new(0.0, att_deg).unwrap();
    (0..n)
        .map(|_| {
            let mut s = truth;
            for r in &mut s.readings_nt {
                for x in r.iter_mut() {
                    *x += white.sample(&mut rng);
                }
            }
            s.heading_deg = None;
            s.attitude_deg = Some([
                turn.sample(&mut rng),
                turn.sample(&mut rng),
                30.0 + turn.sample(&mut rng),
            ]);
            s
        })
        .collect()
}

/// RMS per world axis of (estimate − truth)/σ over the estimates.
fn z_rms(estimates: &[Estimate]) -> [f64; 3] {
    let mut sum = [0.0; 3];
    for e in estimates {
        let p = e.source_position_m.expect("located");
        let s = e.position_std_m.expect("std");
        for k in 0..3 {
            sum[k] += (p[k] / s[k]).powi(2);
        }
    }
    sum.map(|x| (x / estimates.len() as f64).sqrt())
}

#[tokio::test]
async fn the_attitude_term_makes_the_uncertainty_honest_where_white_noise_alone_is_not() {
    let app = spawn_app().await;
    // σ_att = 0.01°: about 8.6 nT on every sensor at once, far above σ = 0.01 nT.
    let (sigma, att) = (0.01, 0.01);
    let samples = attitude_draws(&app, 400, sigma, att).await;
    let known = Some(BackgroundSpec::Known {
        field_nt: EARTH,
        sigma_nt: None,
    });
    for method in [Method::Euler, Method::Nonlinear] {
        let full = LocalizeRequest {
            background: known,
            noise: Some(NoiseModelSpec {
                sigma_nt: sigma,
                sigma_common_nt: None,
                attitude_sigma_deg: Some(att),
                position_sigma_m: None,
                position_correlation_s: None,
                heading_bias_sigma_deg: None,
            }),
            ..request(samples.clone(), method)
        };
        let z = z_rms(&localize(&app, &full).await.estimates);
        for (k, z) in z.iter().enumerate() {
            assert!(
                (0.85..=1.2).contains(z),
                "{method:?} axis {k}: RMS z {z:.3}"
            );
        }
        // σ alone says the errors are many times smaller than they are.
        let white = LocalizeRequest {
            background: known,
            sigma_nt: Some(sigma),
            ..request(samples.clone(), method)
        };
        let z = z_rms(&localize(&app, &white).await.estimates);
        assert!(
            z.iter().any(|z| *z > 3.0),
            "{method:?}: white-only RMS z {z:?}"
        );
    }
}

#[tokio::test]
async fn a_known_backgrounds_sigma_joins_the_common_mode_term() {
    let app = spawn_app().await;
    // The background is known to 2 nT: each sample's true field is off from the told one by
    // its own draw, the same on every sensor (heading 0: sensor and world axes agree).
    let station = StationSpec {
        position_m: [20.0, 20.0, 100.0],
        heading_deg: Some(0.0),
        attitude_deg: None,
    };
    let req = SimulateRequest {
        line: None,
        stations: Some(vec![station]),
        skip_estimates: true,
        gradiometer: nominal_gradiometer(),
        ..paper_line(0.0, 1)
    };
    let anomaly = samples_of(&simulate(&app, &req).await)[0];
    let (sigma, sigma_b) = (0.005, 2.0);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let white = Normal::new(0.0, sigma).unwrap();
    let common = Normal::new(0.0, sigma_b).unwrap();
    let samples: Vec<SampleSpec> = (0..400)
        .map(|_| {
            let mut s = anomaly;
            let off: [f64; 3] = std::array::from_fn(|k| EARTH[k] + common.sample(&mut rng));
            for r in &mut s.readings_nt {
                for (k, x) in r.iter_mut().enumerate() {
                    *x += off[k] + white.sample(&mut rng);
                }
            }
            s
        })
        .collect();
    let told = |sigma_nt| LocalizeRequest {
        background: Some(BackgroundSpec::Known {
            field_nt: EARTH,
            sigma_nt,
        }),
        sigma_nt: Some(sigma),
        ..request(samples.clone(), Method::Euler)
    };
    let z = z_rms(&localize(&app, &told(Some(sigma_b))).await.estimates);
    for (k, z) in z.iter().enumerate() {
        assert!((0.85..=1.2).contains(z), "axis {k}: RMS z {z:.3}");
    }
    let z = z_rms(&localize(&app, &told(None)).await.estimates);
    assert!(
        z.iter().any(|z| *z > 3.0),
        "without the background's σ: {z:?}"
    );
}

/// Raw readings under `background: none` (the README's CLI flag copied onto a real survey) are
/// answered, with a warning naming the field it found and what to send instead — over JSON
/// rows, JSON columns, protobuf over REST and gRPC; readings of the anomaly alone get none.
#[tokio::test]
async fn earth_sized_readings_under_background_none_are_answered_with_a_warning() {
    let app = spawn_app().await;
    let raw = earth_line(&app).await;
    let mut req = request(raw.clone(), Method::Euler);
    req.background = Some(BackgroundSpec::None);
    let rows = localize(&app, &req).await;
    assert_eq!(rows.estimates.len(), 61);
    assert_eq!(rows.warnings.len(), 1, "{:?}", rows.warnings);
    let w = &rows.warnings[0];
    assert!(w.contains("61 of 61") && w.contains("Earth-sized"), "{w}");
    assert!(w.contains("window") && w.contains("known"), "{w}");
    // |B̄| is the Earth's field plus the anomaly: the largest within the anomaly's nT of it.
    let earth = (EARTH[0].powi(2) + EARTH[1].powi(2) + EARTH[2].powi(2)).sqrt();
    let largest: f64 = w
        .split("up to ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|t| t.parse().ok())
        .expect("the largest field");
    assert!((largest - earth).abs() < 5_000.0, "{largest} vs {earth}");
    let mut cols = req.clone();
    cols.sample_columns = Some(magtensor::jobs::columns::SampleColumns::from_samples(&raw));
    cols.samples = vec![];
    assert_eq!(localize(&app, &cols).await.warnings, rows.warnings);
    let pb: pb::LocalizeResponse = app
        .post_protobuf("/v1/localize", &request::localize(&req))
        .await;
    assert_eq!(pb.warnings, rows.warnings);
    let mut client = pb::magtensor_service_client::MagtensorServiceClient::new(app.channel().await);
    let g = client
        .localize(request::localize(&req))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(g.warnings, rows.warnings);
    // The anomaly alone: no warning, and none in the JSON.
    let quiet = SimulateRequest {
        skip_estimates: true,
        ..paper_line(0.0, 61)
    };
    let mut clean = request(samples_of(&simulate(&app, &quiet).await), Method::Euler);
    clean.background = Some(BackgroundSpec::None);
    let resp = app.post_json("/v1/localize", &clean).await;
    let body: serde_json::Value = resp.json().await.unwrap();
    assert!(body.get("warnings").is_none(), "{body}");
}
