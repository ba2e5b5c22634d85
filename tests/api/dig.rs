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
pub(crate) fn survey(seed: u64) -> SimulateRequest {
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

pub(crate) fn request(
    sim: &SimulateRequest,
    samples: Vec<magtensor::jobs::SampleSpec>,
) -> TargetsRequest {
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

/// pyproj 3 (PROJ 9), WGS 84 / UTM 33N (EPSG:32633) at 52° N, 18° E: the point's easting and
/// northing, the grid convergence γ and the scale factor k there (`Proj.get_factors`). Over
/// the survey's ±60 m the grid is this point's affine map of true east and north to 0.1 mm
/// (pyproj gives 705899.1472, 5765282.0205 for the point 30 m west and 5 m south along the
/// geodesic; the map 705899.1471, 5765282.0205).
const E0: f64 = 705_928.918_947;
const N0: f64 = 5_765_288.254_857;
const GAMMA_DEG: f64 = 2.364_857_471_215_574;
const K: f64 = 1.000_120_623_696_294;

/// True east and north of (52° N, 18° E), m, as UTM 33N easting and northing.
pub(crate) fn utm(x: f64, y: f64) -> [f64; 2] {
    let (s, c) = GAMMA_DEG.to_radians().sin_cos();
    [E0 + K * (c * x - s * y), N0 + K * (s * x + c * y)]
}

/// A survey flown in a true-north frame at 52° N, 18° E (3° east of zone 33's central
/// meridian, where grid north is 2.36° off true north) and given to the service in UTM 33N:
/// every target's easting and northing is within its standard errors of the truth's (RMS of
/// error over σ in 0.5–1.6 over three draws of three targets; turning the readings by the grid
/// instead of true north would put them a metre off), its latitude and longitude are its
/// easting and northing's to 10⁻⁷° (through the ellipsoid's radii of curvature at 52°, an
/// independent route), and protobuf and GeoJSON carry the same.
#[tokio::test]
async fn a_survey_in_utm_gives_its_targets_on_the_grid_and_in_latitude_and_longitude() {
    let app = spawn_app().await;
    let mut z = Vec::new();
    for seed in 0..3 {
        let sim = survey(200 + seed);
        let answer = simulate(&app, &sim).await;
        let mut samples = samples_of(&answer);
        for s in &mut samples {
            let [e, n] = utm(s.position_m[0], s.position_m[1]);
            s.position_m = [e, n, s.position_m[2]];
        }
        let mut req = request(&sim, samples);
        req.crs = Some("EPSG:32633".to_string());
        let resp = app.post_json("/v1/targets", &req).await;
        assert_eq!(resp.status(), 200);
        let list: TargetsResponse = resp.json().await.unwrap();
        assert_eq!(list.summary.crs.as_deref(), Some("EPSG:32633"));
        let origin = list.summary.local_origin_deg.expect("the local origin");
        assert!((origin[0] - 52.0).abs() < 1e-3 && (origin[1] - 18.0).abs() < 1e-3);
        assert_eq!(list.targets.len(), 3, "{:?}", list.targets);
        // WGS 84's meridional and prime-vertical radii of curvature at 52°.
        let (a, e2) = (6_378_137.0, 6.694_379_990_14e-3);
        let w = 1.0 - e2 * 52f64.to_radians().sin().powi(2);
        let (m, n) = (a * (1.0 - e2) / w.powf(1.5), a / w.sqrt());
        for source in sim.sources.as_ref().unwrap() {
            let [e, nn] = utm(source.position_m[0], source.position_m[1]);
            let t = list
                .targets
                .iter()
                .find_map(|t| {
                    t.place
                        .filter(|p| (p.easting_m - e).hypot(p.northing_m - nn) < 1.0)
                })
                .expect("a target on the grid at each source");
            z.push((t.easting_m - e) / t.easting_std_m.unwrap());
            z.push((t.northing_m - nn) / t.northing_std_m.unwrap());
            // Back to true east and north of (52°, 18°) by the map's inverse, then degrees.
            let (s, c) = GAMMA_DEG.to_radians().sin_cos();
            let (de, dn) = ((t.easting_m - E0) / K, (t.northing_m - N0) / K);
            let (x, y) = (c * de + s * dn, -s * de + c * dn);
            let lat = 52.0 + (y / m).to_degrees();
            let lon = 18.0 + (x / (n * 52f64.to_radians().cos())).to_degrees();
            assert!((t.lat_deg - lat).abs() < 1e-7, "{} vs {lat}", t.lat_deg);
            assert!((t.lon_deg - lon).abs() < 1e-7, "{} vs {lon}", t.lon_deg);
        }
        let pb: magtensor::wire::pb::TargetsResponse = app
            .post_protobuf(
                "/v1/targets",
                &magtensor::wire::client::request::targets(&req),
            )
            .await;
        assert_eq!(TargetsResponse::from(pb), list);
        if seed == 0 {
            geojson_is_the_list(&app, &req, &list).await;
        }
    }
    let rms = (z.iter().map(|x| x * x).sum::<f64>() / z.len() as f64).sqrt();
    assert!(rms > 0.5 && rms < 1.6, "RMS of error/σ {rms} over {z:?}");
}

/// `req` asked for as GeoJSON: a FeatureCollection of Points whose coordinates are the JSON
/// answer's [lon_deg, lat_deg] exactly, whose properties are the JSON targets, and the summary.
async fn geojson_is_the_list(app: &TestApp, req: &TargetsRequest, list: &TargetsResponse) {
    let resp = post_geojson(app, "/v1/targets", req).await;
    assert_eq!(resp.status(), 200);
    assert_eq!(resp.headers()["content-type"], "application/geo+json");
    let doc: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(doc["type"], "FeatureCollection");
    let features = doc["features"].as_array().unwrap();
    assert_eq!(features.len(), list.targets.len());
    for (f, t) in features.iter().zip(&list.targets) {
        let p = t.place.unwrap();
        assert_eq!(f["type"], "Feature");
        assert_eq!(f["geometry"]["type"], "Point");
        assert_eq!(
            f["geometry"]["coordinates"],
            serde_json::json!([p.lon_deg, p.lat_deg])
        );
        let properties: Target = serde_json::from_value(f["properties"].clone()).unwrap();
        assert_eq!(&properties, t);
    }
    assert_eq!(doc["summary"], serde_json::to_value(&list.summary).unwrap());
}

pub(crate) async fn post_geojson(
    app: &TestApp,
    path: &str,
    body: &impl serde::Serialize,
) -> reqwest::Response {
    app.http
        .post(app.url(path))
        .header("content-type", "application/json")
        .header("accept", "application/geo+json")
        .body(serde_json::to_vec(body).unwrap())
        .send()
        .await
        .unwrap()
}

/// GeoJSON of a survey with no place on the Earth is refused naming `crs`; a job that has no
/// GeoJSON is 406 saying what it answers.
#[tokio::test]
async fn geojson_only_where_there_is_a_place() {
    let app = spawn_app().await;
    let sim = survey(3);
    let answer = simulate(&app, &sim).await;
    let resp = post_geojson(&app, "/v1/targets", &request(&sim, samples_of(&answer))).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(problem_pointers(&body), ["/crs"]);
    let resp = post_geojson(&app, "/v1/simulate", &sim).await;
    assert_eq!(resp.status(), 406);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert!(
        body.to_string()
            .contains("answers application/json, application/x-protobuf or image/svg+xml, not application/geo+json"),
        "{body}"
    );
}

/// A CRS the service does not take, and a latitude off the Earth, are refused naming the
/// field and the rule.
#[tokio::test]
async fn a_crs_it_cannot_take_is_refused_naming_it() {
    let app = spawn_app().await;
    let sim = survey(1);
    let answer = simulate(&app, &sim).await;
    let mut req = request(&sim, samples_of(&answer));
    req.crs = Some("EPSG:3857".to_string());
    let resp = app.post_json("/v1/targets", &req).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(problem_pointers(&body), ["/crs"]);
    assert!(body.to_string().contains("EPSG:32601"), "{body}");
    // Latitude and longitude near 52° N, 18° E, and one latitude off the Earth.
    for s in &mut req.samples {
        s.position_m = [
            52.0 + s.position_m[1] / 111_000.0,
            18.0 + s.position_m[0] / 68_000.0,
            s.position_m[2],
        ];
    }
    req.samples[5].position_m[0] = 95.0;
    req.crs = Some("EPSG:4326".to_string());
    let resp = app.post_json("/v1/targets", &req).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(problem_pointers(&body), ["/samples/5/position_m"]);
    assert!(body.to_string().contains("EPSG:4326"), "{body}");
}
