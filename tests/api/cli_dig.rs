//! The command line's dig list: a survey given in UTM to a GeoJSON file and a picture, and the
//! files it cannot write refused. The references: the REST answer to the same body (GeoJSON
//! byte for byte), and the rules each refusal names.

use crate::cli::{args, run, stderr};
use crate::dig::{post_geojson, request, survey, utm};
use crate::helpers::*;

/// A targets body in UTM 33N written as `t.geojson` is the REST GeoJSON answer byte for byte,
/// and as `t.svg` a picture; `t.txt` is refused naming what targets writes, as is a picture
/// from localize; GeoJSON of a local survey is refused naming --crs.
#[tokio::test]
async fn targets_writes_geojson_and_pictures_and_refuses_what_it_cannot_write() {
    let app = spawn_app().await;
    let sim = survey(9);
    let answer = simulate(&app, &sim).await;
    let mut samples = samples_of(&answer);
    let local = serde_json::to_vec(&request(&sim, samples.clone())).unwrap();
    for s in &mut samples {
        let [e, n] = utm(s.position_m[0], s.position_m[1]);
        s.position_m = [e, n, s.position_m[2]];
    }
    let mut req = request(&sim, samples);
    req.crs = Some("EPSG:32633".to_string());
    let body = serde_json::to_vec(&req).unwrap();
    let rest = post_geojson(&app, "/v1/targets", &req)
        .await
        .bytes()
        .await
        .unwrap();
    let dir = std::env::temp_dir().join(format!("magtensor-cli-dig-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = |name: &str| dir.join(name).to_string_lossy().into_owned();
    let out = run(
        args(&["targets", "--output", &path("t.geojson")]),
        body.clone(),
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(std::fs::read(path("t.geojson")).unwrap(), rest.to_vec());
    let out = run(args(&["targets", "--output", &path("t.svg")]), body.clone()).await;
    assert!(out.status.success(), "{}", stderr(&out));
    let svg = std::fs::read_to_string(path("t.svg")).unwrap();
    assert!(
        svg.contains("<svg") && svg.contains("</svg>"),
        "{}",
        &svg[..200.min(svg.len())]
    );
    let out = run(args(&["targets", "--output", &path("t.txt")]), body.clone()).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("this command writes .json, .csv, .geojson or .svg, not .txt"),
        "{}",
        stderr(&out)
    );
    assert!(!std::path::Path::new(&path("t.txt")).exists());
    let out = run(args(&["targets", "--output", &path("l.geojson")]), local).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--crs EPSG:4326"), "{}", stderr(&out));
    let out = run(
        args(&["localize", "--output", &path("l.svg")]),
        std::fs::read("examples/localize.json").unwrap(),
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("this command writes .json or .csv, not .svg"),
        "{}",
        stderr(&out)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
