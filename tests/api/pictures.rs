//! Pictures: `Accept: image/svg+xml` on simulate, calibrate and targets, and `reproduce`'s figures.
//! Each SVG is rendered to a PNG (resvg, no fonts: the shapes only) and must not be blank;
//! its numbers are checked against the JSON answer of the same request.

use crate::helpers::*;

/// Fraction of the rendered picture's pixels that are not white; the picture is rendered to a
/// PNG on the way.
fn ink(svg: &str) -> f64 {
    let tree = resvg::usvg::Tree::from_str(svg, &resvg::usvg::Options::default())
        .unwrap_or_else(|e| panic!("not an SVG document: {e}"));
    let size = tree.size().to_int_size();
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).unwrap();
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pixmap.as_mut(),
    );
    let png = pixmap.encode_png().unwrap();
    assert!(
        png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 1000,
        "not a PNG"
    );
    let pixmap = resvg::tiny_skia::Pixmap::decode_png(&png).unwrap();
    let inked = pixmap
        .pixels()
        .iter()
        .filter(|p| p.alpha() > 0 && (p.red() < 240 || p.green() < 240 || p.blue() < 240))
        .count();
    inked as f64 / (size.width() * size.height()) as f64
}

async fn post_svg(app: &TestApp, path: &str, body: Vec<u8>) -> reqwest::Response {
    app.http
        .post(app.url(path))
        .header("content-type", "application/json")
        .header("accept", "image/svg+xml")
        .body(body)
        .send()
        .await
        .unwrap()
}

/// The number after `label` in `text` (e.g. the "1.234e-5" of "after 1.234e-5 nT").
fn number_after(text: &str, label: &str) -> f64 {
    let at = text.find(label).unwrap_or_else(|| panic!("no {label:?}")) + label.len();
    let tail: String = text[at..]
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit() || matches!(c, '.' | 'e' | '-' | '+'))
        .collect();
    tail.parse()
        .unwrap_or_else(|_| panic!("no number after {label:?}: {tail:?}"))
}

/// The number a picture writes after `label`: m×10ⁿ, 10ⁿ or plain (plots::tick_label).
fn pretty_number_after(text: &str, label: &str) -> f64 {
    let at = text.find(label).unwrap_or_else(|| panic!("no {label:?}")) + label.len();
    let tail: String = text[at..]
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit() || ".-×⁰¹²³⁴⁵⁶⁷⁸⁹⁻".contains(*c))
        .collect();
    let (mantissa, power) = match tail.split_once("10") {
        Some((m, p)) if !p.is_empty() && p.chars().all(|c| "⁰¹²³⁴⁵⁶⁷⁸⁹⁻".contains(c)) =>
        {
            let m = m.trim_end_matches('×');
            let m: f64 = match m {
                "" => 1.0,
                "-" => -1.0,
                m => m
                    .parse()
                    .unwrap_or_else(|_| panic!("mantissa {m:?} in {tail:?}")),
            };
            let digits: String = p
                .chars()
                .map(|c| match c {
                    '⁻' => '-',
                    c => char::from_digit(
                        "⁰¹²³⁴⁵⁶⁷⁸⁹".chars().position(|d| d == c).unwrap() as u32,
                        10,
                    )
                    .unwrap(),
                })
                .collect();
            (m, digits.parse::<i32>().unwrap())
        }
        _ => (
            tail.parse()
                .unwrap_or_else(|_| panic!("no number after {label:?}: {tail:?}")),
            0,
        ),
    };
    mantissa * 10f64.powi(power)
}

#[test]
fn the_picture_number_reader_reads_what_plots_writes() {
    for v in [8.5e5, 1e-7, 0.25, 1234.0, 3.21e-12, -2.5e-5] {
        let text = format!("x: {}", magtensor::plots::tick_label(v));
        let back = pretty_number_after(&text, "x:");
        assert!((back - v).abs() <= 1e-3 * v.abs(), "{v} → {text} → {back}");
    }
}

#[tokio::test]
async fn a_survey_s_picture_shows_its_errors_and_estimates() {
    let app = spawn_app().await;
    let body = std::fs::read("examples/simulate.json").unwrap();
    let json: serde_json::Value = app
        .post_raw("/v1/simulate", "application/json", body.clone())
        .await
        .json()
        .await
        .unwrap();
    let resp = post_svg(&app, "/v1/simulate", body).await;
    assert_eq!(resp.status(), 200);
    assert_eq!(resp.headers()["content-type"], "image/svg+xml");
    let svg = resp.text().await.unwrap();
    let ink = ink(&svg);
    assert!(ink > 0.02, "the picture is blank: {ink}");
    for label in [
        "location error (m)",
        "moment error (A·m²)",
        "distance along the survey (m)",
        "east, x (m)",
        "north, y (m)",
        "error against the true source",
        "predicted: offsets and response ignored",
        "true source",
    ] {
        assert!(svg.contains(label), "no {label:?} in the picture");
    }
    // The title's numbers are the JSON answer's.
    let max = json["summary"]["max_location_error_m"].as_f64().unwrap();
    let shown = number_after(&svg, "location error max");
    assert!((shown - max).abs() < 6e-4, "{shown} against {max}");
}

#[tokio::test]
async fn a_calibration_s_picture_shows_the_residual_fall() {
    let app = spawn_app().await;
    // Δh (exact model): the nominal instrument leaves ~0.1 nT, the fitted one ~1e-6 nT.
    let body = std::fs::read("examples/calibrate.json").unwrap();
    let json: serde_json::Value = app
        .post_raw("/v1/calibrate", "application/json", body.clone())
        .await
        .json()
        .await
        .unwrap();
    let svg = post_svg(&app, "/v1/calibrate", body)
        .await
        .text()
        .await
        .unwrap();
    assert!(ink(&svg) > 0.01, "blank");
    assert!(
        svg.contains("heading (deg)"),
        "level rotations: the heading"
    );
    let (before, after) = (
        pretty_number_after(&svg, "instrument): RMS"),
        pretty_number_after(&svg, "after the fit: RMS"),
    );
    assert!(before > 1e-2 && after < 1e-4, "{before} → {after}");
    // The caption states the answer's residual, in the answer's quantity.
    let stated = pretty_number_after(&svg, "residual_rms_nt_per_m (row 1 of the tensor):");
    let answered = json["residual_rms_nt_per_m"].as_f64().unwrap();
    assert!(
        (stated - answered).abs() <= 1e-3 * answered,
        "{stated} vs {answered}"
    );
    // Array, known field: hundreds of nT of gain and bias error before, noise after.
    let svg = post_svg(
        &app,
        "/v1/calibrate",
        std::fs::read("examples/calibrate-array.json").unwrap(),
    )
    .await
    .text()
    .await
    .unwrap();
    assert!(ink(&svg) > 0.01, "blank");
    // Tilted attitudes: named by their place, not by a heading that does not say where they are.
    assert!(
        svg.contains("rotation (its place in the request") && !svg.contains("heading (deg)"),
        "tilted rotations on the x axis"
    );
    let (before, after) = (
        pretty_number_after(&svg, "instrument): RMS"),
        pretty_number_after(&svg, "after the fit: RMS"),
    );
    assert!(before > 10.0 && after < 1e-2, "{before} → {after}");
    // Array, field magnitude only: the magnitude residual, before and after.
    let mut req: serde_json::Value =
        serde_json::from_slice(&std::fs::read("examples/calibrate-array.json").unwrap()).unwrap();
    let f = req.as_object_mut().unwrap().remove("field_nt").unwrap();
    let f: Vec<f64> = serde_json::from_value(f).unwrap();
    req["field_magnitude_nt"] = serde_json::json!(f.iter().map(|x| x * x).sum::<f64>().sqrt());
    let resp = post_svg(&app, "/v1/calibrate", serde_json::to_vec(&req).unwrap()).await;
    assert_eq!(resp.status(), 200);
    let svg = resp.text().await.unwrap();
    assert!(
        svg.contains("field magnitude only"),
        "the magnitude residual"
    );
    let (before, after) = (
        pretty_number_after(&svg, "instrument): RMS"),
        pretty_number_after(&svg, "after the fit: RMS"),
    );
    assert!(before > 10.0 && after < 0.1, "{before} → {after}");
}

#[tokio::test]
async fn pictures_only_where_they_mean_something() {
    let app = spawn_app().await;
    let mut req = paper_line(0.0, 10);
    req.skip_estimates = true;
    let resp = post_svg(&app, "/v1/simulate", serde_json::to_vec(&req).unwrap()).await;
    assert_eq!(resp.status(), 422);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(problem_pointers(&body), ["/skip_estimates"]);
    let resp = post_svg(
        &app,
        "/v1/localize",
        std::fs::read("examples/localize.json").unwrap(),
    )
    .await;
    assert_eq!(resp.status(), 406);
    // A bad request is refused as it is without the picture.
    let mut req = paper_line(0.0, 10);
    req.gradiometer.half_baseline_m = -1.0;
    let resp = post_svg(&app, "/v1/simulate", serde_json::to_vec(&req).unwrap()).await;
    assert_eq!(resp.status(), 422);
}

#[test]
fn reproduce_draws_the_paper_s_figures_beside_ours() {
    let report = magtensor::reproduce::run().unwrap();
    let figures = magtensor::reproduce::plots(&report).unwrap();
    let names: Vec<&str> = figures.iter().map(|f| f.0).collect();
    assert_eq!(names, ["fig4a.svg", "fig4b.svg", "fig5.svg", "fig6.svg"]);
    for (name, svg) in &figures {
        let ink = ink(svg);
        assert!(ink > 0.02, "{name} is blank: {ink}");
        assert!(
            svg.contains("station x along the line (m)"),
            "{name}: x label"
        );
        assert!(
            svg.contains("paper"),
            "{name}: the paper's statement beside ours"
        );
    }
    // Fig 4b's axis covers the 2 m the paper states and the 1.5 m we find.
    assert!(figures[1].1.contains("paper: location up to 2 m"));
}

#[tokio::test]
async fn the_figures_in_docs_are_what_the_code_draws() {
    let report = magtensor::reproduce::run().unwrap();
    let mut figures: Vec<(String, String)> = magtensor::reproduce::plots(&report)
        .unwrap()
        .into_iter()
        .map(|(n, s)| (n.to_string(), s))
        .collect();
    let app = spawn_app().await;
    for (name, path, example) in [
        ("survey.svg", "/v1/simulate", "simulate.json"),
        (
            "calibrate-array.svg",
            "/v1/calibrate",
            "calibrate-array.json",
        ),
    ] {
        let body = std::fs::read(format!("examples/{example}")).unwrap();
        let svg = post_svg(&app, path, body).await.text().await.unwrap();
        figures.push((name.to_string(), svg));
    }
    let bless = std::env::var_os("MAGTENSOR_BLESS").is_some();
    for (name, svg) in figures {
        let file = format!("docs/figures/{name}");
        if bless {
            std::fs::write(&file, &svg).unwrap();
        } else {
            let committed = std::fs::read_to_string(&file).unwrap_or_default();
            assert!(
                committed == svg,
                "{file} is not what the code draws: MAGTENSOR_BLESS=1 cargo test --release --test api pictures"
            );
        }
    }
}

/// A target list's plan view: not blank, each target's id and status, the ellipses' stated
/// enlargement (their true size, about 5 cm, would not show on 120 m of lines), and the
/// summary's numbers in the title.
#[tokio::test]
async fn a_target_list_is_drawn_with_every_id_and_its_ellipse() {
    use magtensor::jobs::targets::TargetsResponse;
    let app = spawn_app().await;
    let sim: magtensor::jobs::simulate::SimulateRequest =
        serde_json::from_str(include_str!("../../examples/survey.json")).unwrap();
    let answer = simulate(&app, &sim).await;
    let body = serde_json::json!({
        "gradiometer": {"half_baseline_m": 0.5},
        "samples": samples_of(&answer),
        "noise": {"sigma_nt": 0.05, "sigma_common_nt": 0.1, "attitude_sigma_deg": 0.005},
    });
    let list: TargetsResponse = app
        .post_json("/v1/targets", &body)
        .await
        .json()
        .await
        .unwrap();
    let resp = post_svg(&app, "/v1/targets", serde_json::to_vec(&body).unwrap()).await;
    assert_eq!(resp.status(), 200);
    assert_eq!(resp.headers()["content-type"], "image/svg+xml");
    let svg = resp.text().await.unwrap();
    assert!(ink(&svg) > 0.02, "blank picture");
    for t in &list.targets {
        assert!(
            svg.contains(&format!("{} ({})", t.id, t.status.as_str())),
            "id {}",
            t.id
        );
    }
    // The largest 2-σ half axis, enlarged to at least 2 % of the 120 m lines by a power of ten.
    let largest = list
        .targets
        .iter()
        .map(|t| {
            let c = t.source.position_covariance_m2.unwrap();
            let (a, b, d) = (c[0][0], c[0][1], c[1][1]);
            2.0 * (0.5 * (a + d) + (0.25 * (a - d).powi(2) + b * b).sqrt()).sqrt()
        })
        .fold(0.0, f64::max);
    let scale = 10f64.powf((2.4 / largest).log10().ceil());
    assert!(
        svg.contains(&format!("2-σ error ellipse (×{})", scale as u64)),
        "×{scale}"
    );
    assert!(svg.contains(&format!(
        "3 targets in 427 samples on 7 lines (noise floor {:.3} nT/m)",
        list.summary.noise_floor_nt_per_m
    )));
}
