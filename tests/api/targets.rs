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
        assert!((t.depth_m + source.position_m[2]).abs() < 4.0 * std[2]);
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
