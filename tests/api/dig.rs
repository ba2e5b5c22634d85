//! The dig list: what each target is (its moment's size and direction, its angle to the
//! Earth's field, its depth below the ground). The references: the moments and positions the
//! surveys were simulated from, over many noise draws.

use crate::helpers::*;
use magtensor::jobs::simulate::SimulateRequest;
use magtensor::jobs::targets::{Target, TargetStatus, TargetsRequest, TargetsResponse};

/// The Earth's field of `examples/survey.json`, nT.
const B0: [f64; 3] = [21000.0, 1500.0, -44000.0];

/// The README's survey with its three sources replaced: two magnetised along B0 (induced) and
/// one across it (east-west and horizontal: B0 has no part along (1.5, -21, 0)), the sensors
/// 1.5 m above the ground, noise drawn with `seed`.
fn survey(seed: u64) -> SimulateRequest {
    let mut s: serde_json::Value =
        serde_json::from_str(include_str!("../../examples/survey.json")).unwrap();
    let b = (B0[0] * B0[0] + B0[1] * B0[1] + B0[2] * B0[2]).sqrt();
    let along = |m: f64| B0.map(|c| m * c / b);
    let across = {
        let v = [1.5, -21.0, 0.0];
        let n = f64::hypot(v[0], v[1]);
        v.map(|c| 40.0 * c / n)
    };
    s["sources"] = serde_json::json!([
        {"position_m": [-30.0, -5.0, -5.0], "moment_am2": along(45.0)},
        {"position_m": [0.0, 7.0, -6.0], "moment_am2": across},
        {"position_m": [35.0, 0.0, -5.5], "moment_am2": along(30.0)},
    ]);
    s["noise"]["seed"] = serde_json::json!(seed);
    serde_json::from_value(s).unwrap()
}

fn request(sim: &SimulateRequest, samples: Vec<magtensor::jobs::SampleSpec>) -> TargetsRequest {
    serde_json::from_value(serde_json::json!({
        "gradiometer": sim.gradiometer,
        "samples": samples,
        "noise": {"sigma_nt": 0.05, "sigma_common_nt": 0.1, "attitude_sigma_deg": 0.005},
        "sensor_height_m": 1.5,
    }))
    .unwrap()
}

/// Over ten noise draws of three targets: the moment's size, inclination and declination and
/// the depth below the ground are within their standard errors of the truth (RMS of error over
/// σ in 0.6–1.45 over the thirty of each, measured 0.90–1.09); the object across B0 has a
/// remanence angle whose error over σ from 90° has an RMS in 0.4–1.7 over its ten (0.95), and
/// the induced ones angles below four of their σ; the sphere of the 45 A·m² object is the one
/// the equation gives; the ambient field is the survey's.
#[tokio::test]
async fn each_target_says_what_its_object_is_within_its_errors() {
    let app = spawn_app().await;
    let mut z: std::collections::BTreeMap<&str, Vec<f64>> = Default::default();
    for seed in 0..10 {
        let sim = survey(100 + seed);
        let answer = simulate(&app, &sim).await;
        let resp = app
            .post_json("/v1/targets", &request(&sim, samples_of(&answer)))
            .await;
        assert_eq!(resp.status(), 200);
        let list: TargetsResponse = resp.json().await.unwrap();
        let truth = sim.sources.clone().unwrap();
        assert_eq!(list.targets.len(), 3, "{:?}", list.targets);
        for (k, source) in truth.iter().enumerate() {
            let t: &Target = list
                .targets
                .iter()
                .find(|t| norm(&t.source.source_position_m, &source.position_m) < 1.0)
                .expect("a target at each source");
            assert_eq!(t.status, TargetStatus::Ok, "{t:?}");
            let o = &t.object;
            let m = source.moment_am2;
            let size = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
            let h = m[0].hypot(m[1]);
            let inclination = (-m[2]).atan2(h).to_degrees();
            let declination = m[0].atan2(m[1]).to_degrees().rem_euclid(360.0);
            let mut put = |name, error: f64, std: Option<f64>| {
                z.entry(name).or_default().push(error / std.expect("σ"));
            };
            put(
                "moment",
                o.moment_magnitude_am2 - size,
                o.moment_magnitude_std_am2,
            );
            put(
                "inclination",
                o.moment_inclination_deg - inclination,
                o.moment_inclination_std_deg,
            );
            put(
                "declination",
                o.moment_declination_deg.unwrap() - declination,
                o.moment_declination_std_deg,
            );
            put(
                "depth below ground",
                o.depth_below_ground_m.unwrap() - (-1.5 - source.position_m[2]),
                o.depth_below_ground_std_m,
            );
            let angle = o.remanence_angle_deg.unwrap();
            let angle_std = o.remanence_angle_std_deg.unwrap();
            if k == 1 {
                put("across", angle - 90.0, Some(angle_std));
            } else {
                assert!(
                    angle < 4.0 * angle_std,
                    "induced at {angle}° ± {angle_std}°"
                );
            }
            if k == 0 {
                // a = (μ0|m| / (4π|B0|))^⅓ with μ0/4π = 1e-7, B0 the ambient field in T.
                let b = o.ambient_field_nt.iter().map(|c| c * c).sum::<f64>().sqrt() * 1e-9;
                let a = (1e-7 * o.moment_magnitude_am2 / b).cbrt();
                let r = o.sphere_radius_m.unwrap();
                assert!((r - a).abs() < 1e-9 * a, "{r} vs {a}");
            }
            for (c, want) in o.ambient_field_nt.iter().zip(B0) {
                assert!((c - want).abs() < 10.0, "{:?}", o.ambient_field_nt);
            }
        }
    }
    for (name, v) in &z {
        let rms = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let (lo, hi) = if *name == "across" {
            (0.4, 1.8)
        } else {
            (0.5, 1.6)
        };
        assert!(
            rms > lo && rms < hi,
            "{name}: RMS of error/σ {rms} over {v:?}"
        );
    }
}
