//! The command line's dig list: a survey given in UTM to a GeoJSON file and a picture, and the
//! files it cannot write refused. The references: the REST answer to the same body (GeoJSON
//! byte for byte), and the rules each refusal names.

use crate::cli::{args, run, stderr};
use crate::dig::{post_geojson, request, survey, utm};
use crate::helpers::*;

/// The instrument and noise of `examples/survey.json` as a CSV or XYZ run's flags.
const SURVEY_FLAGS: [&str; 8] = [
    "--half-baseline-m",
    "0.5",
    "--sigma-nt",
    "0.05",
    "--sigma-common-nt",
    "0.1",
    "--attitude-sigma-deg",
    "0.005",
];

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

/// The README's survey written as CSV by `simulate`, and the same samples written by the test
/// as Geosoft XYZ (a comment naming the columns, `Line N` rows in place of the line column,
/// values separated by spaces, a blank line and a comment before each line, the first too): both give the same target
/// list, byte for byte; a `*` where a reading is needed is refused with its line in the file,
/// and so is a header naming a column the CSV does not have (the attitude's heading renamed:
/// its line and column named).
#[tokio::test]
async fn a_geosoft_xyz_file_gives_the_targets_its_csv_gives() {
    let dir = std::env::temp_dir().join(format!("magtensor-cli-xyz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = |name: &str| dir.join(name).to_string_lossy().into_owned();
    let sim = run(
        args(&[
            "simulate",
            "--input",
            "examples/survey.json",
            "--output",
            &path("s.csv"),
        ]),
        vec![],
    )
    .await;
    assert!(sim.status.success(), "{}", stderr(&sim));
    let csv = std::fs::read_to_string(path("s.csv")).unwrap();
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let line_col = header.iter().position(|h| *h == "line").unwrap();
    let names: Vec<&str> = header
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != line_col)
        .map(|(_, h)| *h)
        .collect();
    let mut xyz = format!("/ a survey, written by hand\n/ {}\n", names.join(" "));
    let mut last = String::new();
    let mut xyz_lines = Vec::new();
    for row in rows {
        let cells: Vec<&str> = row.split(',').collect();
        if cells[line_col] != last {
            last = cells[line_col].to_string();
            xyz.push_str("\n/ a line\n");
            xyz.push_str(&format!("Line {}\n", last.trim_end_matches(".0")));
        }
        let values: Vec<&str> = cells
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != line_col)
            .map(|(_, c)| *c)
            .collect();
        xyz.push_str(&values.join("  "));
        xyz.push('\n');
        xyz_lines.push(xyz.lines().count());
    }
    std::fs::write(path("s.xyz"), &xyz).unwrap();
    let targets = |input: String| {
        let mut a = args(&["targets", "--input", &input, "--output-format", "json"]);
        a.extend(args(&SURVEY_FLAGS));
        a
    };
    let from_csv = run(targets(path("s.csv")), vec![]).await;
    assert!(from_csv.status.success(), "{}", stderr(&from_csv));
    let from_xyz = run(targets(path("s.xyz")), vec![]).await;
    assert!(from_xyz.status.success(), "{}", stderr(&from_xyz));
    assert_eq!(from_xyz.stdout, from_csv.stdout);
    let list: serde_json::Value = serde_json::from_slice(&from_csv.stdout).unwrap();
    assert_eq!(list["summary"]["lines"], 7);
    assert_eq!(list["targets"].as_array().unwrap().len(), 3);
    // A dummy in the tenth sample's reading s1_z_nt (column 9 after x, y, z and the attitude).
    let mut broken: Vec<String> = xyz.lines().map(str::to_string).collect();
    let at = xyz_lines[9];
    let mut cells: Vec<String> = broken[at - 1]
        .split_whitespace()
        .map(str::to_string)
        .collect();
    cells[8] = "*".to_string();
    broken[at - 1] = cells.join(" ");
    std::fs::write(path("d.xyz"), broken.join("\n")).unwrap();
    let out = run(targets(path("d.xyz")), vec![]).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains(&format!(
            "line {at}: column 9 (s1_z_nt) is * (Geosoft's dummy"
        )),
        "{}",
        stderr(&out)
    );
    std::fs::write(path("h.xyz"), xyz.replacen("heading_deg", "yaw_deg", 1)).unwrap();
    let out = run(targets(path("h.xyz")), vec![]).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("line 2: column 6 should be `heading_deg`, and is `yaw_deg`"),
        "{}",
        stderr(&out)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The README's command from a Geosoft XYZ file in UTM 33N (`examples/survey-utm.xyz`, the
/// README's survey moved to 52° N, 18° E) to GeoJSON: three `ok` targets, each within 0.5 m of a
/// source of `examples/survey.json` at its latitude and longitude (through the ellipsoid's
/// radii of curvature at 52°), and the summary's CRS the file's.
#[tokio::test]
async fn the_readme_s_xyz_file_becomes_a_geojson_dig_list() {
    let dir = std::env::temp_dir().join(format!("magtensor-cli-readme-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out_path = dir.join("targets.geojson").to_string_lossy().into_owned();
    let out = run(
        args(&[
            "targets",
            "--input",
            "examples/survey-utm.xyz",
            "--crs",
            "EPSG:32633",
            "--output",
            &out_path,
        ])
        .into_iter()
        .chain(args(&SURVEY_FLAGS))
        .collect(),
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out_path).unwrap()).unwrap();
    assert_eq!(doc["summary"]["crs"], "EPSG:32633");
    let features = doc["features"].as_array().unwrap();
    assert_eq!(features.len(), 3);
    let survey: serde_json::Value =
        serde_json::from_str(include_str!("../../examples/survey.json")).unwrap();
    let (a, e2) = (6_378_137.0, 6.694_379_990_14e-3);
    let w = 1.0 - e2 * 52f64.to_radians().sin().powi(2);
    let (m, n) = (a * (1.0 - e2) / w.powf(1.5), a / w.sqrt());
    for source in survey["sources"].as_array().unwrap() {
        let p = &source["position_m"];
        let (x, y) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
        let lat = 52.0 + (y / m).to_degrees();
        let lon = 18.0 + (x / (n * 52f64.to_radians().cos())).to_degrees();
        let near = features.iter().find(|f| {
            let c = &f["geometry"]["coordinates"];
            let dy = (c[1].as_f64().unwrap() - lat).to_radians() * m;
            let dx = (c[0].as_f64().unwrap() - lon).to_radians() * n * 52f64.to_radians().cos();
            dx.hypot(dy) < 0.5
        });
        let f = near.unwrap_or_else(|| panic!("a target at {lat}, {lon}: {features:?}"));
        assert_eq!(f["properties"]["status"], "ok");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A CSV run's request is made of flags: a field it refuses is named by the flag that sets it
/// (and its pointer).
#[tokio::test]
async fn a_csv_run_s_refusal_names_the_flag() {
    let out = run(
        args(&[
            "targets",
            "--input",
            "examples/survey-utm.xyz",
            "--half-baseline-m",
            "0.5",
        ]),
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("--sigma-nt (/noise): is required"),
        "{}",
        stderr(&out)
    );
    let out = run(
        args(&[
            "targets",
            "--input",
            "examples/survey-utm.xyz",
            "--half-baseline-m",
            "0.5",
            "--sigma-nt",
            "0.05",
            "--crs",
            "EPSG:3857",
        ]),
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("--crs (/crs): must be"),
        "{}",
        stderr(&out)
    );
}
