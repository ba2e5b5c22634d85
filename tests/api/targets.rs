//! `targets`: a simulated survey of seven lines over three targets (the Earth's field drifting,
//! white, common-mode and attitude noise) through every wire. The references: the truth the
//! survey was simulated from, the JSON answer for the other wires (protobuf over REST, gRPC,
//! the stream once it has ended, the command line's CSV), and the rules each refusal names.

use crate::helpers::*;
use magtensor::jobs::columns::SampleColumns;
use magtensor::jobs::simulate::SimulateRequest;
use magtensor::jobs::survey::{BackgroundSpec, NoiseModelSpec};
use magtensor::jobs::targets::{Target, TargetStatus, TargetsRequest, TargetsResponse};
use magtensor::wire::client::{request, target_from_proto, targets_summary_from_proto};
use magtensor::wire::pb;

/// The README's survey: `examples/survey.json`.
fn survey() -> SimulateRequest {
    serde_json::from_str(include_str!("../../examples/survey.json")).unwrap()
}

fn noise() -> NoiseModelSpec {
    NoiseModelSpec {
        sigma_nt: 0.05,
        sigma_common_nt: Some(0.1),
        attitude_sigma_deg: Some(0.005),
        position_sigma_m: None,
        position_correlation_s: None,
        heading_bias_sigma_deg: None,
    }
}

async fn targets_request(app: &TestApp) -> (TargetsRequest, SimulateRequest) {
    let sim = survey();
    let answer = simulate(app, &sim).await;
    let req = TargetsRequest {
        gradiometer: sim.gradiometer.clone(),
        samples: samples_of(&answer),
        sample_columns: None,
        background: None,
        noise: Some(noise()),
        sigma_nt: None,
        detect_snr: None,
        false_alarms: None,
        max_targets: None,
        min_p_value: None,
        lag: None,
        sensor_height_m: None,
        crs: None,
    };
    (req, sim)
}

async fn targets_json(app: &TestApp, req: &TargetsRequest) -> TargetsResponse {
    let resp = app.post_json("/v1/targets", req).await;
    assert_eq!(resp.status(), 200);
    resp.json().await.unwrap()
}

/// Every source simulated is one `ok` target within four standard errors on each axis, and
/// nothing else is in the list; the summary counts the survey.
#[tokio::test]
async fn a_survey_over_three_targets_lists_each_once_within_its_errors() {
    let app = spawn_app().await;
    let (req, sim) = targets_request(&app).await;
    let list = targets_json(&app, &req).await;
    let truth = sim.sources.clone().unwrap();
    assert_eq!(list.targets.len(), truth.len(), "{:?}", list.targets);
    assert_eq!(list.summary.samples, 427);
    assert_eq!(list.summary.lines, 7);
    assert_eq!(list.summary.targets, 3);
    assert_eq!(list.summary.detect_snr, 6.0);
    // F² = σ² Σ_j ‖T_j‖²_F on the ideal cross (the common mode cancels, the attitude does not
    // reach ‖T‖): by Eq 4 a unit reading of a sensor on the x arm reaches G_xx and G_zz along
    // it, G_xy across it, and G_xz and G_zx vertically, five squares of 1/2h; twenty over the
    // four sensors, so F = σ √20 / 2h = 0.2236 nT/m.
    let floor = 0.05 * 20f64.sqrt() / (2.0 * 0.5);
    assert!((list.summary.noise_floor_nt_per_m - floor).abs() < 1e-12);
    for source in &truth {
        let near: Vec<&Target> = list
            .targets
            .iter()
            .filter(|t| norm(&t.source.source_position_m, &source.position_m) < 1.0)
            .collect();
        assert_eq!(near.len(), 1, "one target at {:?}", source.position_m);
        let t = near[0];
        assert_eq!(t.status, TargetStatus::Ok, "{t:?}");
        let std = t.source.position_std_m.expect("standard errors");
        for (a, s) in std.iter().enumerate() {
            let z = (t.source.source_position_m[a] - source.position_m[a]) / s;
            assert!(z.abs() < 4.0, "{:?} axis {a}: {z} σ", source.position_m);
        }
        assert!((t.depth_below_sensors_m + source.position_m[2]).abs() < 4.0 * std[2]);
        assert!(t.own.fit.p_value.expect("own p-value") > 1e-3);
        // Its group's members share the window: their own samples, χ² and degrees of freedom
        // add up to the group's (the degrees of freedom to rounding).
        let members: Vec<&Target> = list.targets.iter().filter(|m| m.group == t.group).collect();
        let own = |f: fn(&Target) -> f64| members.iter().map(|m| f(m)).sum::<f64>();
        let group = &t.diagnostics;
        assert_eq!(own(|m| m.own.samples as f64), group.samples as f64);
        let (chi2, all) = (own(|m| m.own.fit.chi2.unwrap()), group.fit.chi2.unwrap());
        assert!(
            (chi2 - all).abs() <= 1e-6 * all,
            "own χ² {chi2} vs group {all}"
        );
        let dof = own(|m| f64::from(m.own.fit.dof.unwrap()));
        let group_dof = f64::from(group.fit.dof.unwrap());
        assert!(
            (dof - group_dof).abs() <= members.len() as f64,
            "{dof} vs {group_dof}"
        );
        assert!(t.diagnostics.lines >= 3 && t.diagnostics.samples > 50);
    }
    // Strongest first, ids in that order.
    let ids: Vec<u32> = list.targets.iter().map(|t| t.id).collect();
    assert_eq!(ids, [1, 2, 3]);
    assert!(list.targets.windows(2).all(|w| w[0].snr >= w[1].snr));
    // The job's size is in the metrics, under its name: 427 samples.
    let m = metrics_text(&app).await;
    assert!(
        m.contains("magtensor_job_samples_bucket{job=\"targets\",le=\"1000\"}"),
        "{m}"
    );
}

/// Protobuf over REST, gRPC, and the samples as columns all answer the JSON list's numbers.
#[tokio::test]
async fn every_wire_and_form_answers_the_same_list() {
    let app = spawn_app().await;
    let (req, _) = targets_request(&app).await;
    let json = targets_json(&app, &req).await;
    let pb: pb::TargetsResponse = app
        .post_protobuf("/v1/targets", &request::targets(&req))
        .await;
    assert_eq!(TargetsResponse::from(pb), json);
    let mut client = app.grpc().await;
    let grpc = client
        .targets(request::targets(&req))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(TargetsResponse::from(grpc), json);
    let columns = TargetsRequest {
        sample_columns: Some(SampleColumns::from_samples(&req.samples)),
        samples: vec![],
        ..req.clone()
    };
    assert_eq!(targets_json(&app, &columns).await, json);
    let pb_columns: pb::TargetsResponse = app
        .post_protobuf("/v1/targets", &request::targets(&columns))
        .await;
    assert_eq!(TargetsResponse::from(pb_columns), json);
}

/// A noise model with the navigation's errors: JSON, protobuf and gRPC give the same list, its
/// position standard errors at least the navigation's own (σ² ≥ σ_fit² + σ_e² for an error
/// correlated longer than a window); localize, which does not model them, refuses them naming
/// the field.
#[tokio::test]
async fn the_navigation_errors_reach_every_wire_and_widen_the_errors() {
    let app = spawn_app().await;
    let (req, _) = targets_request(&app).await;
    let nav = TargetsRequest {
        noise: Some(NoiseModelSpec {
            position_sigma_m: Some([0.02, 0.02, 0.03]),
            position_correlation_s: Some(200.0),
            heading_bias_sigma_deg: Some(0.05),
            ..noise()
        }),
        ..req.clone()
    };
    let plain = targets_json(&app, &req).await;
    let json = targets_json(&app, &nav).await;
    assert_eq!(json.targets.len(), plain.targets.len());
    for t in &json.targets {
        let std = t.source.position_std_m.expect("standard errors");
        // With τ ten times a line's pass, most of the error is one shift of the window.
        assert!(std[0] > 0.015 && std[1] > 0.015 && std[2] > 0.02, "{std:?}");
        assert!(std.iter().all(|s| *s < 0.05), "{std:?}");
    }
    let pb: pb::TargetsResponse = app
        .post_protobuf("/v1/targets", &request::targets(&nav))
        .await;
    assert_eq!(TargetsResponse::from(pb), json);
    let mut client = app.grpc().await;
    let grpc = client
        .targets(request::targets(&nav))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(TargetsResponse::from(grpc), json);
    let mut localize: serde_json::Value =
        serde_json::from_str(include_str!("../../examples/localize.json")).unwrap();
    localize["noise"] =
        serde_json::json!({"sigma_nt": 0.05, "position_sigma_m": [0.02, 0.02, 0.03]});
    localize.as_object_mut().unwrap().remove("sigma_nt");
    let resp = app.post_json("/v1/localize", &localize).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(
        problem_pointers(&body),
        ["/noise/position_sigma_m"],
        "{body}"
    );
}

/// The stream, fed a line a batch: targets go out as the instrument passes them, ids kept;
/// once the client ends its side, the last answer is the unary list (ids aside) and its
/// summary, every id sent before is in it or withdrawn.
#[tokio::test]
async fn the_stream_ends_with_the_unary_list() {
    let app = spawn_app().await;
    let (req, _) = targets_request(&app).await;
    let unary = targets_json(&app, &req).await;
    let mut msgs = vec![request::targets_config(&req)];
    for line in req.samples.chunks(61) {
        msgs.push(request::targets_batch(line));
    }
    let mut client = app.grpc().await;
    let mut stream = client
        .targets_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let mut answers = vec![];
    while let Some(r) = stream.message().await.unwrap() {
        answers.push(r);
    }
    // One answer a batch, then the last.
    assert_eq!(answers.len(), 8);
    let firsts: Vec<u64> = answers.iter().map(|a| a.first_index).collect();
    assert_eq!(firsts, [0, 61, 122, 183, 244, 305, 366, 427]);
    assert!(answers.iter().all(|a| a.error.is_none()));
    let (last, early) = answers.split_last().unwrap();
    assert!(early.iter().all(|a| a.summary.is_none()));
    let mut sent = std::collections::BTreeSet::new();
    for a in early {
        for t in &a.targets {
            let (_, revised) = target_from_proto(t);
            assert_eq!(
                revised,
                sent.contains(&t.id),
                "id {} revised {revised}",
                t.id
            );
            sent.insert(t.id);
        }
        for id in &a.withdrawn {
            assert!(sent.remove(id), "withdrawn {id} was sent");
        }
    }
    assert!(
        !sent.is_empty(),
        "some target went out before the survey ended"
    );
    let summary = targets_summary_from_proto(last.summary.as_ref().expect("summary"));
    assert_eq!(summary, unary.summary);
    let final_list: Vec<Target> = last
        .targets
        .iter()
        .map(|t| {
            let (mut t, revised) = target_from_proto(t);
            assert_eq!(revised, sent.contains(&t.id));
            t.id = 0;
            t
        })
        .collect();
    let unary_list: Vec<Target> = unary
        .targets
        .iter()
        .map(|t| Target { id: 0, ..t.clone() })
        .collect();
    assert_eq!(final_list, unary_list);
    for id in &last.withdrawn {
        assert!(sent.contains(id));
    }
}

/// Refusals name the field and the rule: no noise model, a background that is not estimated,
/// a threshold below 3, too many targets, both sample forms.
#[tokio::test]
async fn a_survey_without_what_detection_needs_is_refused_naming_the_field() {
    let app = spawn_app().await;
    let (req, _) = targets_request(&app).await;
    let cases: Vec<(TargetsRequest, &str)> = vec![
        (
            TargetsRequest {
                noise: None,
                ..req.clone()
            },
            "/noise",
        ),
        (
            TargetsRequest {
                background: Some(BackgroundSpec::None),
                ..req.clone()
            },
            "/background",
        ),
        (
            TargetsRequest {
                detect_snr: Some(2.0),
                false_alarms: None,
                ..req.clone()
            },
            "/detect_snr",
        ),
        (
            TargetsRequest {
                max_targets: Some(20_000),
                ..req.clone()
            },
            "/max_targets",
        ),
        (
            TargetsRequest {
                detect_snr: Some(6.0),
                false_alarms: Some(1.0),
                ..req.clone()
            },
            "/false_alarms",
        ),
        (
            TargetsRequest {
                false_alarms: Some(0.0),
                ..req.clone()
            },
            "/false_alarms",
        ),
        (
            TargetsRequest {
                sample_columns: Some(SampleColumns::from_samples(&req.samples)),
                ..req.clone()
            },
            "/sample_columns",
        ),
        (
            TargetsRequest {
                background: Some(BackgroundSpec::Estimate {
                    drift: Some(magtensor::jobs::survey::DriftSpec::Linear),
                }),
                samples: req
                    .samples
                    .iter()
                    .map(|s| magtensor::jobs::SampleSpec { time_s: None, ..*s })
                    .collect(),
                ..req.clone()
            },
            "/background/drift",
        ),
        (
            TargetsRequest {
                noise: Some(NoiseModelSpec {
                    position_sigma_m: Some([0.02, -0.01, 0.03]),
                    ..noise()
                }),
                ..req.clone()
            },
            "/noise/position_sigma_m",
        ),
        (
            TargetsRequest {
                noise: Some(NoiseModelSpec {
                    position_correlation_s: Some(20.0),
                    ..noise()
                }),
                ..req.clone()
            },
            "/noise/position_correlation_s",
        ),
        (
            TargetsRequest {
                noise: Some(NoiseModelSpec {
                    position_sigma_m: Some([0.02, 0.02, 0.03]),
                    position_correlation_s: Some(20.0),
                    ..noise()
                }),
                samples: req
                    .samples
                    .iter()
                    .map(|s| magtensor::jobs::SampleSpec { time_s: None, ..*s })
                    .collect(),
                ..req.clone()
            },
            "/noise/position_correlation_s",
        ),
    ];
    for (bad, pointer) in cases {
        let resp = app.post_json("/v1/targets", &bad).await;
        assert_eq!(resp.status(), 422, "{pointer}");
        let body: serde_json::Value = resp.json().await.unwrap();
        assert_eq!(problem_pointers(&body), [pointer], "{body}");
        assert_eq!(body["title"], "invalid targets request");
    }
    // Half the samples timed: refused at the first without a time.
    let mut half = req.clone();
    for s in half.samples.iter_mut().skip(200) {
        s.time_s = None;
    }
    let resp = app.post_json("/v1/targets", &half).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(problem_pointers(&body), ["/samples/200/time_s"]);
}

/// The stream fed each line as columns, with a batch holding a reading that is not a number
/// after the third: that batch gets its problem (its sample counted in the indices, not in the
/// survey) and the stream goes on to the unary list of the whole survey.
#[tokio::test]
async fn a_stream_of_column_batches_refuses_a_bad_batch_and_goes_on() {
    let app = spawn_app().await;
    let (req, _) = targets_request(&app).await;
    let unary = targets_json(&app, &req).await;
    let columns = |samples: &[magtensor::jobs::SampleSpec]| pb::TargetsStreamRequest {
        kind: Some(pb::targets_stream_request::Kind::Batch(pb::SampleBatch {
            input: Some(pb::sample_batch::Input::Columns(
                SampleColumns::from_samples(samples),
            )),
        })),
    };
    let mut bad = req.samples[200];
    bad.readings_nt[1][2] = f64::NAN;
    let mut msgs = vec![request::targets_config(&req)];
    for (k, line) in req.samples.chunks(61).enumerate() {
        msgs.push(columns(line));
        if k == 2 {
            msgs.push(request::targets_batch(&[bad]));
        }
    }
    let mut client = app.grpc().await;
    let mut stream = client
        .targets_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let mut answers = vec![];
    while let Some(r) = stream.message().await.unwrap() {
        answers.push(r);
    }
    let firsts: Vec<u64> = answers.iter().map(|a| a.first_index).collect();
    assert_eq!(firsts, [0, 61, 122, 183, 184, 245, 306, 367, 428]);
    let refused = answers[3].error.as_ref().expect("the bad batch's problem");
    let pointers: Vec<&str> = refused
        .field_violations
        .iter()
        .map(|v| v.pointer.as_str())
        .collect();
    assert_eq!(pointers, ["/samples/183/readings_nt/1/2"]);
    assert!(answers[3].targets.is_empty());
    assert!(
        answers
            .iter()
            .enumerate()
            .all(|(i, a)| i == 3 || a.error.is_none())
    );
    let last = answers.last().unwrap();
    let summary = targets_summary_from_proto(last.summary.as_ref().expect("summary"));
    assert_eq!(summary, unary.summary);
    let strip = |t: &Target| Target { id: 0, ..t.clone() };
    let streamed: Vec<Target> = last
        .targets
        .iter()
        .map(|t| strip(&target_from_proto(t).0))
        .collect();
    let want: Vec<Target> = unary.targets.iter().map(strip).collect();
    assert_eq!(streamed, want);
}

/// `false_alarms` sets the threshold: the summary's `detect_snr` is the ratio noise alone
/// passes that many times over the survey (its `expected_false_alarms` back), below the
/// default; and on surveys of noise alone (the Earth's field drifting, every noise of the
/// model, no target) the candidates and targets over 12 draws stay within that bound (the
/// Poisson count's 4σ above it). At the default threshold the figure is far below one.
#[tokio::test]
async fn false_alarms_set_the_threshold_and_bound_the_false_candidates() {
    let app = spawn_app().await;
    let mut sim = survey();
    // No target: one dipole a kilometre away, whose field at the lines is far below the noise.
    sim.sources = None;
    sim.source = Some(magtensor::jobs::DipoleSpec {
        position_m: [0.0, 0.0, -1000.0],
        moment_am2: [1.0, 0.0, 0.0],
    });
    let mut total_candidates = 0u64;
    let mut total_targets = 0u64;
    let draws = 12u64;
    let accepted = 0.3;
    for seed in 0..draws {
        if let Some(n) = sim.noise.as_mut() {
            n.seed = 100 + seed;
        }
        let out = simulate(&app, &sim).await;
        let mut req = TargetsRequest {
            gradiometer: sim.gradiometer.clone(),
            samples: samples_of(&out),
            sample_columns: None,
            background: None,
            noise: Some(noise()),
            sigma_nt: None,
            detect_snr: None,
            false_alarms: Some(accepted),
            max_targets: None,
            min_p_value: None,
            lag: None,
            sensor_height_m: None,
            crs: None,
        };
        let list = targets_json(&app, &req).await;
        let s = &list.summary;
        assert!(
            (s.expected_false_alarms / accepted - 1.0).abs() < 1e-6,
            "{s:?}"
        );
        assert!(s.detect_snr < 6.0 && s.detect_snr >= 2.0, "{s:?}");
        total_candidates += s.candidates;
        total_targets += s.targets;
        if seed == 0 {
            req.false_alarms = None;
            let default = targets_json(&app, &req).await.summary;
            assert_eq!(default.detect_snr, 6.0);
            assert!(default.expected_false_alarms < 1e-12, "{default:?}");
        }
    }
    let bound = accepted * draws as f64;
    assert!(
        (total_candidates as f64) <= bound + 4.0 * bound.sqrt(),
        "{total_candidates} candidates, at most {bound} expected"
    );
    assert!(total_targets <= total_candidates);
}

/// simulate draws the navigation's errors: the reported centres less the true ones have the
/// asked σ on each axis (within 25 % over the 427 samples of a process of τ = 5 s at 2.5 s a
/// sample) and the reported headings are the true ones plus the bias; the samples sent to
/// targets with the same noise model give the three sources, each within four of its
/// standard errors; a correlation without a clock is refused naming the field.
#[tokio::test]
async fn simulate_draws_the_navigation_errors_that_targets_marginalises() {
    let app = spawn_app().await;
    let mut sim: serde_json::Value =
        serde_json::from_str(include_str!("../../examples/survey.json")).unwrap();
    let sigma = [0.02, 0.02, 0.03];
    sim["noise"]["position_sigma_m"] = serde_json::json!(sigma);
    sim["noise"]["position_correlation_s"] = serde_json::json!(5.0);
    sim["noise"]["heading_bias_deg"] = serde_json::json!(0.05);
    let resp = app.post_json("/v1/simulate", &sim).await;
    assert_eq!(resp.status(), 200);
    let answer: magtensor::jobs::simulate::SimulateResponse = resp.json().await.unwrap();
    let n = answer.samples.len() as f64;
    for (a, sigma) in sigma.iter().enumerate() {
        let var = answer
            .samples
            .iter()
            .map(|s| (s.position_m[a] - s.true_position_m.expect("true position")[a]).powi(2))
            .sum::<f64>()
            / n;
        let ratio = var.sqrt() / sigma;
        assert!((0.75..1.25).contains(&ratio), "axis {a}: {ratio}");
    }
    // The attitude error (0.005° a gradiometer axis) turns each heading a little too; the
    // bias is their mean.
    let bias = answer
        .samples
        .iter()
        .map(|s| s.attitude_deg.unwrap()[2] - s.true_attitude_deg.unwrap()[2])
        .sum::<f64>()
        / n;
    assert!((bias - 0.05).abs() < 0.002, "heading bias {bias}");
    let sources: Vec<magtensor::jobs::DipoleSpec> =
        serde_json::from_value(sim["sources"].clone()).unwrap();
    let req = TargetsRequest {
        gradiometer: serde_json::from_value(sim["gradiometer"].clone()).unwrap(),
        samples: samples_of(&answer),
        sample_columns: None,
        background: None,
        noise: Some(NoiseModelSpec {
            position_sigma_m: Some(sigma),
            position_correlation_s: Some(5.0),
            heading_bias_sigma_deg: Some(0.05),
            ..noise()
        }),
        sigma_nt: None,
        detect_snr: None,
        false_alarms: None,
        max_targets: None,
        min_p_value: None,
        lag: None,
        sensor_height_m: None,
        crs: None,
    };
    let list = targets_json(&app, &req).await;
    assert_eq!(list.targets.len(), 3, "{:?}", list.targets);
    for source in &sources {
        let t = list
            .targets
            .iter()
            .find(|t| norm(&t.source.source_position_m, &source.position_m) < 1.0)
            .expect("found");
        let std = t.source.position_std_m.expect("standard errors");
        for (a, s) in std.iter().enumerate() {
            let z = (t.source.source_position_m[a] - source.position_m[a]) / s;
            assert!(z.abs() < 4.0, "{:?} axis {a}: {z}", source.position_m);
        }
    }
    let mut untimed = sim.clone();
    untimed.as_object_mut().unwrap().remove("speed_m_s");
    untimed
        .as_object_mut()
        .unwrap()
        .remove("background_drift_nt_per_s");
    let resp = app.post_json("/v1/simulate", &untimed).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(
        problem_pointers(&body),
        ["/noise/position_correlation_s"],
        "{body}"
    );
}

/// The README's sources under seven lines 5 m apart flown both ways (east, then west, 2 m/s,
/// a station every 2 m), simulated with a lag of 0.1 s: as stations with each sample's line
/// given after.
async fn lagged_survey(
    app: &TestApp,
    lag: f64,
) -> (
    Vec<magtensor::jobs::SampleSpec>,
    Vec<magtensor::jobs::DipoleSpec>,
    serde_json::Value,
) {
    let base: serde_json::Value =
        serde_json::from_str(include_str!("../../examples/survey.json")).unwrap();
    let mut stations = Vec::new();
    for l in 0..7 {
        let y = -15.0 + 5.0 * l as f64;
        for k in 0..61 {
            let (x, heading) = if l % 2 == 0 {
                (-60.0 + 2.0 * k as f64, 0.0)
            } else {
                (60.0 - 2.0 * k as f64, 180.0)
            };
            stations.push(serde_json::json!({"position_m": [x, y, 0.0], "attitude_deg": [1.0, -2.0, heading]}));
        }
    }
    let mut sim = base.clone();
    let o = sim.as_object_mut().unwrap();
    o.remove("lines");
    o.insert("stations".into(), serde_json::json!(stations));
    sim["noise"]["lag_s"] = serde_json::json!(lag);
    let resp = app.post_json("/v1/simulate", &sim).await;
    assert_eq!(resp.status(), 200);
    let answer: magtensor::jobs::simulate::SimulateResponse = resp.json().await.unwrap();
    let mut samples = samples_of(&answer);
    for (i, s) in samples.iter_mut().enumerate() {
        s.line = Some(magtensor::jobs::spec::LineId::Number((i / 61) as i64));
    }
    // Each reading taken 0.2 m back along its own line's direction; a line's first (the
    // stations are one track) 0.2 m back along the turn from the line before.
    for (i, s) in answer.samples.iter().enumerate() {
        let back = match (i / 61, i % 61) {
            (0, _) | (_, 1..) if (i / 61) % 2 == 0 => [-0.2, 0.0],
            (_, 1..) => [0.2, 0.0],
            _ => [0.0, -0.2],
        };
        let taken = s.true_position_m.expect("where it was taken");
        for a in 0..2 {
            let moved = taken[a] - s.position_m[a];
            assert!((moved - back[a]).abs() < 1e-9, "{i}: {taken:?}");
        }
    }
    let sources = serde_json::from_value(base["sources"].clone()).unwrap();
    (samples, sources, base)
}

/// A lag of 0.1 s on lines flown both ways: estimated, the summary's `lag_s` is within three
/// of its `lag_std_s` of 0.1 and every source is a target within four standard errors; told
/// the lag, the same; told nothing, a target is off by more than ten of its standard errors
/// (the lag moves its anomaly 0.2 m along each line, in opposite directions). Protobuf gives
/// the JSON's summary; a lag without time_s, one out of range and a mode known without lag_s
/// are refused naming the field.
#[tokio::test]
async fn a_lag_is_estimated_or_applied_and_reaches_every_wire() {
    let app = spawn_app().await;
    let lag = 0.1;
    let (samples, sources, base) = lagged_survey(&app, lag).await;
    let req = |lag: Option<magtensor::jobs::survey::LagSpec>| TargetsRequest {
        gradiometer: serde_json::from_value(base["gradiometer"].clone()).unwrap(),
        samples: samples.clone(),
        sample_columns: None,
        background: None,
        noise: Some(noise()),
        sigma_nt: None,
        detect_snr: None,
        false_alarms: None,
        max_targets: None,
        min_p_value: None,
        lag,
        sensor_height_m: None,
        crs: None,
    };
    use magtensor::jobs::survey::LagSpec;
    let worst = |list: &TargetsResponse| -> f64 {
        assert_eq!(list.targets.len(), 3, "{:?}", list.targets);
        sources
            .iter()
            .map(|source| {
                let t = list
                    .targets
                    .iter()
                    .find(|t| norm(&t.source.source_position_m, &source.position_m) < 1.0)
                    .expect("found");
                let std = t.source.position_std_m.expect("standard errors");
                (0..3)
                    .map(|a| {
                        ((t.source.source_position_m[a] - source.position_m[a]) / std[a]).abs()
                    })
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max)
    };
    let estimated = req(Some(LagSpec::Estimate));
    let list = targets_json(&app, &estimated).await;
    let (got, std) = (list.summary.lag_s.unwrap(), list.summary.lag_std_s.unwrap());
    assert!(
        std > 0.0 && (got - lag).abs() < 3.0 * std,
        "lag {got} ± {std}"
    );
    assert!(worst(&list) < 4.0, "{:?}", list.targets);
    let pb: pb::TargetsResponse = app
        .post_protobuf("/v1/targets", &request::targets(&estimated))
        .await;
    let summary = targets_summary_from_proto(pb.summary.as_ref().unwrap());
    assert_eq!(summary.lag_s.map(f64::to_bits), Some(got.to_bits()));
    assert_eq!(summary.lag_std_s.map(f64::to_bits), Some(std.to_bits()));
    let known = targets_json(&app, &req(Some(LagSpec::Known { lag_s: lag }))).await;
    assert_eq!(known.summary.lag_s, Some(lag));
    assert_eq!(known.summary.lag_std_s, None);
    assert!(worst(&known) < 4.0, "{:?}", known.targets);
    let plain = targets_json(&app, &req(None)).await;
    eprintln!(
        "lag {got:.5} ± {std:.5} s; worst |z| estimated {:.2}, known {:.2}, none {:.0}",
        worst(&list),
        worst(&known),
        worst(&plain)
    );
    assert!(worst(&plain) > 10.0, "{:?}", plain.targets);
    assert_eq!(plain.summary.lag_s, None);
    // Refusals.
    let mut untimed = req(Some(LagSpec::Known { lag_s: lag }));
    for s in &mut untimed.samples {
        s.time_s = None;
    }
    let resp = app.post_json("/v1/targets", &untimed).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(problem_pointers(&body), ["/lag"], "{body}");
    let far = req(Some(LagSpec::Known { lag_s: 11.0 }));
    let resp = app.post_json("/v1/targets", &far).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(problem_pointers(&body), ["/lag/lag_s"], "{body}");
    let mut body = serde_json::to_value(req(None)).unwrap();
    body["lag"] = serde_json::json!({"mode": "known"});
    let resp = app.post_json("/v1/targets", &body).await;
    assert!(resp.status().is_client_error());
    let text = resp.text().await.unwrap();
    assert!(text.contains("lag_s"), "{text}");
}
