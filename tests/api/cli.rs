//! The batch command line (`magtensor simulate|localize|calibrate`): its JSON is the REST API's
//! byte for byte, its CSV carries the same numbers as the REST answer, and a bad row names its
//! line and column. The reference is always the running server.

use crate::helpers::*;
use magtensor::jobs::localize::LocalizeResponse;
use magtensor::jobs::survey::Method;
use magtensor::jobs::{Estimate, SampleSpec};
use std::io::Write;
use std::process::{Command, Output, Stdio};

pub(crate) fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_magtensor"))
}

/// Run the binary with `args`, `stdin` on its standard input.
pub(crate) async fn run(args: Vec<String>, stdin: Vec<u8>) -> Output {
    tokio::task::spawn_blocking(move || {
        let mut child = bin()
            .args(&args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut input = child.stdin.take().unwrap();
        // Written from its own thread: the child may answer before it has read everything.
        let writer = std::thread::spawn(move || {
            let _ = input.write_all(&stdin);
        });
        let out = child.wait_with_output().unwrap();
        writer.join().unwrap();
        out
    })
    .await
    .unwrap()
}

pub(crate) fn args(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

pub(crate) fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[tokio::test]
async fn the_json_commands_answer_what_rest_answers_byte_for_byte() {
    let app = spawn_app().await;
    let dir = std::env::temp_dir().join(format!("magtensor-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (job, example) in [
        ("simulate", "simulate.json"),
        ("localize", "localize.json"),
        ("calibrate", "calibrate.json"),
        ("calibrate", "calibrate-array.json"),
    ] {
        let body = std::fs::read(format!("examples/{example}")).unwrap();
        let rest = app
            .post_raw(&format!("/v1/{job}"), "application/json", body.clone())
            .await;
        assert_eq!(rest.status(), 200, "{example}");
        let rest = rest.bytes().await.unwrap();
        // Through stdin and stdout.
        let out = run(args(&[job]), body).await;
        assert!(out.status.success(), "{example}: {}", stderr(&out));
        // On stdout a newline ends the answer, for a terminal's prompt.
        let mut line = rest.to_vec();
        line.push(b'\n');
        assert_eq!(out.stdout, line, "{example} through stdout");
        // Through files.
        let output = dir.join(format!("{example}.out"));
        let out = run(
            args(&[
                job,
                "--input",
                &format!("examples/{example}"),
                "--output",
                output.to_str().unwrap(),
            ]),
            vec![],
        )
        .await;
        assert!(out.status.success(), "{example}: {}", stderr(&out));
        assert_eq!(
            std::fs::read(&output).unwrap(),
            rest.as_ref(),
            "{example} file"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test]
async fn a_refused_json_request_prints_the_rest_problem_and_exits_1() {
    let app = spawn_app().await;
    let mut req = paper_line(0.0, 10);
    req.gradiometer.half_baseline_m = 1e9;
    let body = serde_json::to_vec(&req).unwrap();
    let rest = app
        .post_raw("/v1/simulate", "application/json", body.clone())
        .await;
    assert_eq!(rest.status(), 422);
    let problem: serde_json::Value = rest.json().await.unwrap();
    let out = run(args(&["simulate"]), body.clone()).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(out.stdout.is_empty());
    let printed: serde_json::Value = serde_json::from_slice(&out.stderr).unwrap();
    assert_eq!(printed, problem);
    assert_eq!(problem_pointers(&printed), ["/gradiometer/half_baseline_m"]);
    // The service's body limit, the same flag.
    let out = run(args(&["simulate", "--max-body-bytes", "1024"]), {
        let mut big = body;
        big.resize(4096, b' ');
        big
    })
    .await;
    assert_eq!(out.status.code(), Some(1));
    let printed: serde_json::Value = serde_json::from_slice(&out.stderr).unwrap();
    assert_eq!(printed["status"], 413, "{printed}");
    // Not JSON at all: 400, as the service says.
    let out = run(args(&["calibrate"]), b"{\"rotations\": [".to_vec()).await;
    assert_eq!(out.status.code(), Some(1));
    let printed: serde_json::Value = serde_json::from_slice(&out.stderr).unwrap();
    assert_eq!(printed["status"], 400, "{printed}");
}

/// Samples as the CSV the command reads: heading or attitude columns, numbers as Rust prints
/// them (the shortest text that reads back to the same f64).
fn csv_of(samples: &[SampleSpec], attitude: bool) -> String {
    let mut s = String::from("x_m,y_m,z_m,");
    s += if attitude {
        "roll_deg,pitch_deg,heading_deg"
    } else {
        "heading_deg"
    };
    for k in 1..=4 {
        for a in ["x", "y", "z"] {
            s += &format!(",s{k}_{a}_nt");
        }
    }
    s.push('\n');
    for p in samples {
        let mut row: Vec<f64> = p.position_m.to_vec();
        if attitude {
            row.extend(p.attitude_deg.unwrap());
        } else {
            row.push(p.heading_deg.unwrap_or(0.0));
        }
        row.extend(p.readings_nt.iter().flatten());
        let text: Vec<String> = row.iter().map(|v| v.to_string()).collect();
        s += &text.join(",");
        s.push('\n');
    }
    s
}

/// The CSV answer's rows as maps from column to text.
fn rows(csv_text: &[u8]) -> (Vec<String>, Vec<Vec<String>>) {
    let text = String::from_utf8(csv_text.to_vec()).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let body = lines
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>())
        .collect();
    (header, body)
}

/// The CSV row `row` says what the REST estimate `e` says, to the bit.
fn assert_row_is(header: &[String], row: &[String], index: usize, e: &Estimate) {
    let col = |name: &str| {
        let i = header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no {name}"));
        row[i].clone()
    };
    let num = |name: &str| col(name).parse::<f64>().unwrap();
    assert_eq!(col("index"), index.to_string());
    assert_eq!(
        col("status"),
        serde_json::to_value(e.status).unwrap().as_str().unwrap()
    );
    let p = e.source_position_m.unwrap();
    let m = e.moment_am2.unwrap();
    for (a, k) in ["x", "y", "z"].iter().zip(0..3) {
        assert_eq!(
            num(&format!("source_{a}_m")),
            p[k],
            "row {index} source {a}"
        );
        assert_eq!(
            num(&format!("moment_{a}_am2")),
            m[k],
            "row {index} moment {a}"
        );
        if let Some(s) = e.position_std_m {
            assert_eq!(
                num(&format!("position_std_{a}_m")),
                s[k],
                "row {index} std {a}"
            );
        }
    }
    assert_eq!(num("range_m"), e.range_m.unwrap());
    assert_eq!(
        Some(num("tensor_condition_number")),
        e.diagnostics.tensor_condition_number
    );
    if let Some(c) = e.position_covariance_m2 {
        assert_eq!(num("position_cov_xy_m2"), c[0][1]);
        assert_eq!(num("position_cov_zz_m2"), c[2][2]);
    }
    if let Some(it) = e.diagnostics.iterations {
        assert_eq!(col("iterations"), it.to_string());
        assert_eq!(
            col("converged"),
            e.diagnostics.converged.unwrap().to_string()
        );
    }
}

/// Run the binary with `a` and `--output output`; it succeeds, and the CSV it writes has one
/// row per estimate of `rest`, each saying what the REST estimate says.
async fn csv_run_answers(a: &[&str], output: &std::path::Path, rest: &[Estimate]) {
    let mut a = args(a);
    a.extend(["--output".to_string(), output.to_str().unwrap().to_string()]);
    let out = run(a, vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    let (header, body) = rows(&std::fs::read(output).unwrap());
    assert_eq!(body.len(), rest.len());
    for (i, (row, e)) in body.iter().zip(rest).enumerate() {
        assert_row_is(&header, row, i, e);
    }
}

#[tokio::test]
async fn a_csv_survey_is_localised_in_chunks_with_the_service_s_numbers() {
    let app = spawn_app().await;
    let samples = app.line_samples(0.005, 40).await;
    // Euler with σ, in chunks of 7 rows (40 = 5 × 7 + 5), against one REST job of objects.
    let mut req = localize_request(samples.clone(), nominal_gradiometer(), Method::Euler, false);
    req.sigma_nt = Some(0.001);
    let rest: LocalizeResponse = localize(&app, &req).await;
    let out = run(
        args(&[
            "localize",
            "--format",
            "csv",
            "--half-baseline-m",
            "0.5",
            "--background",
            "none",
            "--sigma-nt",
            "0.001",
            "--chunk-rows",
            "7",
        ]),
        csv_of(&samples, false).into_bytes(),
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let (header, body) = rows(&out.stdout);
    assert_eq!(body.len(), 40);
    assert!(
        header.contains(&"position_cov_yz_m2".to_string()),
        "{header:?}"
    );
    for (i, (row, e)) in body.iter().zip(&rest.estimates).enumerate() {
        assert_row_is(&header, row, i, e);
    }

    // Tilted, with offsets in the instrument, the nonlinear fit, the rest of the request from
    // --request, from a file.
    let mut sim_req = paper_line(0.005, 12);
    sim_req.line.as_mut().unwrap().attitude_deg = Some([2.0, -3.0, 30.0]);
    let sim = simulate(&app, &sim_req).await;
    let tilted = samples_of(&sim);
    let req = localize_request(
        tilted.clone(),
        delta_h_gradiometer(0.005),
        Method::Nonlinear,
        false,
    );
    let rest: LocalizeResponse = localize(&app, &req).await;
    let dir = std::env::temp_dir().join(format!("magtensor-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (input, output, request) = (
        dir.join("tilted.csv"),
        dir.join("estimates.csv"),
        dir.join("request.json"),
    );
    std::fs::write(&input, csv_of(&tilted, true)).unwrap();
    std::fs::write(
        &request,
        serde_json::to_vec(&serde_json::json!({
            "gradiometer": delta_h_gradiometer(0.005), "method": "nonlinear",
            "background": {"mode": "none"}
        }))
        .unwrap(),
    )
    .unwrap();
    let out = run(
        args(&[
            "localize",
            "--input",
            input.to_str().unwrap(),
            "--output",
            output.to_str().unwrap(),
            "--request",
            request.to_str().unwrap(),
            "--chunk-rows",
            "5",
        ]),
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let (header, body) = rows(&std::fs::read(&output).unwrap());
    assert_eq!(body.len(), 12);
    for (i, (row, e)) in body.iter().zip(&rest.estimates).enumerate() {
        assert_row_is(&header, row, i, e);
        // The fit with the offset known finds the source.
        let p = e.source_position_m.unwrap();
        assert!(norm(&p, &[0.0; 3]) < 1e-5, "row {i}: {p:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test]
async fn a_bad_csv_stops_with_its_line_and_column() {
    let app = spawn_app().await;
    let samples = app.line_samples(0.0, 10).await;
    let good = csv_of(&samples, false);
    let edit = |line: usize, field: usize, text: &str| -> Vec<u8> {
        let mut lines: Vec<String> = good.lines().map(str::to_string).collect();
        let mut fields: Vec<String> = lines[line - 1].split(',').map(str::to_string).collect();
        fields[field - 1] = text.to_string();
        lines[line - 1] = fields.join(",");
        (lines.join("\n") + "\n").into_bytes()
    };
    let localize_csv = |body: Vec<u8>| {
        run(
            args(&[
                "localize",
                "--format",
                "csv",
                "--half-baseline-m",
                "0.5",
                "--background",
                "none",
                "--chunk-rows",
                "4",
            ]),
            body,
        )
    };
    // Not a number: line 6 (the 5th sample), column 10 (s2_z_nt).
    let out = localize_csv(edit(6, 10, "abc")).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("line 6, column 10 (s2_z_nt): not a number: \"abc\""),
        "{}",
        stderr(&out)
    );
    // A number the service refuses, in the third chunk: line 10, column 11 (s3_x_nt).
    let out = localize_csv(edit(10, 11, "inf")).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("line 10, column 11 (s3_x_nt): must be a finite number"),
        "{}",
        stderr(&out)
    );
    // A position: line 3, column 2 (y_m).
    let out = localize_csv(edit(3, 2, "NaN")).await;
    assert!(
        stderr(&out).contains("line 3, column 2 (y_m): must be a finite number"),
        "{}",
        stderr(&out)
    );
    // A row one field short, and a header that is not ours.
    let mut short: Vec<String> = good.lines().map(str::to_string).collect();
    short[4] = short[4].rsplit_once(',').unwrap().0.to_string();
    let out = localize_csv((short.join("\n") + "\n").into_bytes()).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("line 5: 15 fields, the header has 16"),
        "{}",
        stderr(&out)
    );
    let out = localize_csv(good.replacen("heading_deg", "yaw_deg", 1).into_bytes()).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out)
            .contains("line 1: column 4 should be `heading_deg` or `roll_deg`, and is `yaw_deg`"),
        "{}",
        stderr(&out)
    );
    // The service's limit applies to each chunk, and names its flag.
    let out = run(
        args(&[
            "localize",
            "--format",
            "csv",
            "--half-baseline-m",
            "0.5",
            "--background",
            "none",
            "--max-samples",
            "3",
            "--chunk-rows",
            "4",
        ]),
        good.clone().into_bytes(),
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--max-samples"), "{}", stderr(&out));
    // Without a background the readings' Earth's field would be taken for a source: refused,
    // naming the field; a known field needs its value.
    let out = run(
        args(&["localize", "--format", "csv", "--half-baseline-m", "0.5"]),
        good.clone().into_bytes(),
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("/background"), "{}", stderr(&out));
    let out = run(
        args(&[
            "localize",
            "--format",
            "csv",
            "--half-baseline-m",
            "0.5",
            "--background",
            "known",
        ]),
        good.clone().into_bytes(),
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--background-nt"), "{}", stderr(&out));
    // The known field as --help writes it, x,y,z (these readings carry none); two numbers are
    // refused naming the flag.
    let known = |field: &str| {
        args(&[
            "localize",
            "--format",
            "csv",
            "--half-baseline-m",
            "0.5",
            "--background-nt",
            field,
        ])
    };
    let out = run(known("0,0,-0"), good.clone().into_bytes()).await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let out = run(known("1,2"), good.clone().into_bytes()).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out)
            .contains("--background-nt takes three numbers x,y,z separated by commas; 2 given"),
        "{}",
        stderr(&out)
    );
    // A gradiometer the service refuses; and no gradiometer at all.
    let out = run(
        args(&["localize", "--format", "csv", "--half-baseline-m=-1"]),
        good.clone().into_bytes(),
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("/gradiometer/half_baseline_m"),
        "{}",
        stderr(&out)
    );
    let out = run(args(&["localize", "--format", "csv"]), good.into_bytes()).await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("--half-baseline-m"),
        "{}",
        stderr(&out)
    );
}

/// A scratch directory of this test's own.
fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("magtensor-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `--output`'s extension picks the answer's format: a JSON body's estimates as CSV rows, a
/// CSV survey's as the JSON columns answer; both carry what the server answers.
#[tokio::test]
async fn the_answer_s_format_follows_the_output_s_extension() {
    let app = spawn_app().await;
    let dir = scratch("format");
    let samples = app.line_samples(0.005, 12).await;
    let mut req = localize_request(
        samples.clone(),
        nominal_gradiometer(),
        Method::Nonlinear,
        false,
    );
    req.sigma_nt = Some(0.001);
    let rest: LocalizeResponse = localize(&app, &req).await;
    // JSON in, CSV out.
    let body = dir.join("survey.json");
    std::fs::write(&body, serde_json::to_vec(&req).unwrap()).unwrap();
    let est = dir.join("est.csv");
    csv_run_answers(
        &["localize", "--input", body.to_str().unwrap()],
        &est,
        &rest.estimates,
    )
    .await;
    // CSV in, JSON out: the columns the server answers to the same samples as columns.
    let survey = dir.join("survey.csv");
    std::fs::write(&survey, csv_of(&samples, false)).unwrap();
    let est_json = dir.join("est.json");
    let out = run(
        args(&[
            "localize",
            "--input",
            survey.to_str().unwrap(),
            "--output",
            est_json.to_str().unwrap(),
            "--half-baseline-m",
            "0.5",
            "--background",
            "none",
            "--method",
            "nonlinear",
            "--sigma-nt",
            "0.001",
            "--chunk-rows",
            "5",
        ]),
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let ours: LocalizeResponse = serde_json::from_slice(&std::fs::read(&est_json).unwrap())
        .expect("the .json output is a localize answer");
    let mut as_columns = req.clone();
    as_columns.sample_columns = Some(magtensor::jobs::columns::SampleColumns::from_samples(
        &req.samples,
    ));
    as_columns.samples = vec![];
    let rest_columns: LocalizeResponse = localize(&app, &as_columns).await;
    let (a, b) = (
        ours.estimate_columns.expect("columns"),
        rest_columns.estimate_columns.expect("columns"),
    );
    assert_eq!(a.status, b.status);
    assert_eq!(a.source_position_m.to_vec(), b.source_position_m.to_vec());
    assert_eq!(a.position_std_m.to_vec(), b.position_std_m.to_vec());
    assert_eq!(a.iterations, b.iterations);
    // --output-format overrides the extension.
    let odd = dir.join("est.txt");
    let out = run(
        args(&[
            "localize",
            "--input",
            body.to_str().unwrap(),
            "--output",
            odd.to_str().unwrap(),
            "--output-format",
            "csv",
        ]),
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        std::fs::read_to_string(&odd)
            .unwrap()
            .starts_with("index,status,")
    );
    // A joint fit is one source, not rows.
    let mut joint = req.clone();
    joint.joint = true;
    std::fs::write(&body, serde_json::to_vec(&joint).unwrap()).unwrap();
    let out = run(
        args(&[
            "localize",
            "--input",
            body.to_str().unwrap(),
            "--output",
            est.to_str().unwrap(),
        ]),
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("/joint"), "{}", stderr(&out));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A run that fails leaves the output file as it was, and no temporary file beside it; exit 2
/// is for files alone.
#[tokio::test]
async fn a_failed_run_leaves_the_output_as_it_was() {
    let dir = scratch("atomic");
    let dest = dir.join("est.csv");
    std::fs::write(&dest, "what was there\n").unwrap();
    // Row 3 is not a number: the first chunk (2 rows) has been written before it is read.
    let bad = "x_m,y_m,z_m,heading_deg,s1_x_nt,s1_y_nt,s1_z_nt,s2_x_nt,s2_y_nt,s2_z_nt,s3_x_nt,s3_y_nt,s3_z_nt,s4_x_nt,s4_y_nt,s4_z_nt\n\
        -300,20,100,0,237,-25,-129,235,-26,-128,235,-25,-128,236,-24,-129\n\
        -290,20,100,0,237,-25,-129,235,-26,-128,235,-25,-128,236,-24,-129\n\
        -280,20,100,0,abc,-25,-129,235,-26,-128,235,-25,-128,236,-24,-129\n";
    let out = run(
        args(&[
            "localize",
            "--format",
            "csv",
            "--half-baseline-m",
            "0.5",
            "--background",
            "none",
            "--chunk-rows",
            "2",
            "--output",
            dest.to_str().unwrap(),
        ]),
        bad.as_bytes().to_vec(),
    )
    .await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("line 4"), "{}", stderr(&out));
    assert_eq!(std::fs::read_to_string(&dest).unwrap(), "what was there\n");
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, [std::ffi::OsString::from("est.csv")], "{left:?}");
    // A file that cannot be read: 2. Flags that do not go together: 1.
    let out = run(
        args(&[
            "localize",
            "--input",
            dir.join("absent.json").to_str().unwrap(),
        ]),
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let out = run(
        args(&[
            "localize",
            "--input",
            "examples/localize.json",
            "--half-baseline-m",
            "0.5",
        ]),
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `simulate --output survey.csv` writes the samples as `localize` reads them: localising that
/// file gives what the server gives for the simulated samples; `examples/survey.csv` is that
/// file for `examples/simulate.json`.
#[tokio::test]
async fn simulate_writes_the_csv_that_localize_reads() {
    let app = spawn_app().await;
    let dir = scratch("survey");
    let survey = dir.join("survey.csv");
    let out = run(
        args(&[
            "simulate",
            "--input",
            "examples/simulate.json",
            "--output",
            survey.to_str().unwrap(),
        ]),
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let written = std::fs::read_to_string(&survey).unwrap();
    assert_eq!(
        written,
        std::fs::read_to_string("examples/survey.csv").unwrap(),
        "examples/survey.csv is not what simulate writes for examples/simulate.json"
    );
    // The server's simulate answer, localised by the server as objects.
    let body = std::fs::read("examples/simulate.json").unwrap();
    let sim: magtensor::jobs::simulate::SimulateResponse = app
        .post_raw("/v1/simulate", "application/json", body)
        .await
        .json()
        .await
        .unwrap();
    let samples: Vec<SampleSpec> = sim
        .samples
        .iter()
        .map(|s| SampleSpec {
            position_m: s.position_m,
            heading_deg: s.heading_deg,
            attitude_deg: None,
            readings_nt: s.readings_nt,
            line: None,
            time_s: None,
        })
        .collect();
    let req = localize_request(samples, nominal_gradiometer(), Method::Euler, false);
    let rest: LocalizeResponse = localize(&app, &req).await;
    assert_eq!(rest.estimates.len(), 100);
    let est = dir.join("est.csv");
    csv_run_answers(
        &[
            "localize",
            "--input",
            survey.to_str().unwrap(),
            "--half-baseline-m",
            "0.5",
            "--background",
            "none",
        ],
        &est,
        &rest.estimates,
    )
    .await;
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A survey of two lines with the Earth's field drifting: `simulate --output survey.csv` writes
/// each sample's `line` and `time_s`, and `localize --method window` on that file (one job: a
/// window needs its neighbours) answers what the server answers for the same samples as
/// objects, the background of each window in its `background_*` columns.
#[tokio::test]
async fn a_csv_survey_with_lines_and_times_is_localised_by_window() {
    let app = spawn_app().await;
    let dir = scratch("window");
    let request = dir.join("survey.json");
    let body = serde_json::json!({
        "gradiometer": {"half_baseline_m": 0.5},
        "source": {"position_m": [0, 0, 0], "moment_am2": [4.5e7, 1e5, 1e6]},
        "lines": {"start_m": [-300, -20, 100], "end_m": [300, -20, 100], "count": 2,
                  "spacing_m": 40, "points": 31},
        "speed_m_s": 5,
        "background_nt": [21000, 1500, -44000],
        "background_drift_nt_per_s": [0.01, -0.005, 0.002],
        "noise": {"sigma_nt": 0.01, "seed": 3},
        "skip_estimates": true
    });
    std::fs::write(&request, serde_json::to_vec(&body).unwrap()).unwrap();
    let survey = dir.join("survey.csv");
    let out = run(
        args(&[
            "simulate",
            "--input",
            request.to_str().unwrap(),
            "--output",
            survey.to_str().unwrap(),
        ]),
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let (header, rows_in) = rows(&std::fs::read(&survey).unwrap());
    assert_eq!(header[header.len() - 2..], ["line", "time_s"]);
    assert_eq!(rows_in.len(), 62);
    let sim: magtensor::jobs::simulate::SimulateResponse = app
        .post_json("/v1/simulate", &body)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(rows_in[31][header.len() - 2], "1");
    assert_eq!(
        rows_in[31][header.len() - 1].parse::<f64>().unwrap(),
        sim.samples[31].time_s.unwrap()
    );
    let mut req = localize_request(
        samples_of(&sim),
        nominal_gradiometer(),
        Method::Window,
        false,
    );
    req.background = None;
    req.sigma_nt = Some(0.01);
    let rest: LocalizeResponse = localize(&app, &req).await;
    assert!(rest.estimates.iter().all(|e| e.window.is_some()));
    let est = dir.join("est.csv");
    csv_run_answers(
        &[
            "localize",
            "--input",
            survey.to_str().unwrap(),
            "--half-baseline-m",
            "0.5",
            "--method",
            "window",
            "--sigma-nt",
            "0.01",
            "--chunk-rows",
            "10",
        ],
        &est,
        &rest.estimates,
    )
    .await;
    let (header, body) = rows(&std::fs::read(&est).unwrap());
    let bx = header
        .iter()
        .position(|h| h == "background_x_nt")
        .expect("window columns");
    for (row, e) in body.iter().zip(&rest.estimates) {
        let b = e.window.as_ref().unwrap().background_nt;
        assert_eq!(row[bx].parse::<f64>().unwrap(), b[0]);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Logs written to a pipe (a file, a collector) carry no ANSI colour codes.
#[test]
fn logs_to_a_pipe_have_no_colour_codes() {
    use std::io::BufRead;
    let mut child = bin()
        .args(["serve", "--listen", "127.0.0.1:0", "--log-format", "text"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    let read = std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut line);
    let _ = child.kill();
    let _ = child.wait();
    assert!(read.unwrap() > 0, "the server logged nothing");
    assert!(line.contains("listening"), "{line}");
    assert!(!line.contains('\u{1b}'), "{line:?}");
}

/// `magtensor targets` on a survey simulated to CSV: its CSV rows and its JSON hold the numbers
/// of the REST answer to the same samples, each read back to the same double (an absent one an
/// empty cell); a JSON body's answer is the REST answer byte for byte.
#[tokio::test]
async fn the_targets_command_writes_the_rest_list_as_csv_and_json() {
    use magtensor::jobs::targets::{TargetsRequest, TargetsResponse};
    let app = spawn_app().await;
    let dir = std::env::temp_dir().join(format!("magtensor-targets-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = |name: &str| dir.join(name).display().to_string();
    let sim = run(
        args(&[
            "simulate",
            "--input",
            "examples/survey.json",
            "--output",
            &path("survey.csv"),
        ]),
        vec![],
    )
    .await;
    assert!(sim.status.success(), "{}", stderr(&sim));
    let flags = [
        "--half-baseline-m",
        "0.5",
        "--sigma-nt",
        "0.05",
        "--sigma-common-nt",
        "0.1",
        "--attitude-sigma-deg",
        "0.005",
    ];
    for out in ["targets.csv", "targets.json"] {
        let mut a = args(&[
            "targets",
            "--input",
            &path("survey.csv"),
            "--output",
            &path(out),
        ]);
        a.extend(args(&flags));
        let o = run(a, vec![]).await;
        assert!(o.status.success(), "{out}: {}", stderr(&o));
    }
    // The REST answer to the samples the CSV holds: the simulate answer's, as JSON.
    let answer = simulate(
        &app,
        &serde_json::from_str(include_str!("../../examples/survey.json")).unwrap(),
    )
    .await;
    let req: TargetsRequest = serde_json::from_value(serde_json::json!({
        "gradiometer": {"half_baseline_m": 0.5},
        "samples": samples_of(&answer),
        "noise": {"sigma_nt": 0.05, "sigma_common_nt": 0.1, "attitude_sigma_deg": 0.005},
    }))
    .unwrap();
    let rest: TargetsResponse = app
        .post_json("/v1/targets", &req)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(rest.targets.len(), 3);
    let json: TargetsResponse =
        serde_json::from_slice(&std::fs::read(path("targets.json")).unwrap()).unwrap();
    assert_eq!(json, rest);
    let text = std::fs::read_to_string(path("targets.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 50);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), rest.targets.len());
    let cell = |row: &[&str], name: &str| -> f64 {
        let c = header.iter().position(|h| *h == name).unwrap();
        if row[c].is_empty() {
            f64::NAN
        } else {
            row[c].parse().unwrap()
        }
    };
    for (row, t) in rows.iter().zip(&rest.targets) {
        assert_eq!(row[0], t.id.to_string());
        assert_eq!(row[1], t.status.as_str());
        let s = &t.source;
        let std = s.position_std_m.unwrap();
        let cov = s.position_covariance_m2.unwrap();
        let mstd = s.moment_std_am2.unwrap();
        for (name, want) in [
            ("source_x_m", s.source_position_m[0]),
            ("source_y_m", s.source_position_m[1]),
            ("source_z_m", s.source_position_m[2]),
            ("depth_below_sensors_m", t.depth_below_sensors_m),
            ("moment_x_am2", s.moment_am2[0]),
            ("moment_z_am2", s.moment_am2[2]),
            ("position_std_y_m", std[1]),
            ("moment_std_z_am2", mstd[2]),
            ("position_cov_xy_m2", cov[0][1]),
            ("position_cov_zz_m2", cov[2][2]),
            ("snr", t.snr),
            ("model_snr", t.model_snr),
            ("chi2", t.diagnostics.fit.chi2.unwrap()),
            ("dof", f64::from(t.diagnostics.fit.dof.unwrap())),
            ("p_value", t.diagnostics.fit.p_value.unwrap()),
            ("samples", t.diagnostics.samples as f64),
            ("lines", t.diagnostics.lines as f64),
            ("iterations", f64::from(t.diagnostics.iterations)),
            ("group", f64::from(t.group)),
            ("own_chi2", t.own.fit.chi2.unwrap()),
            ("own_dof", f64::from(t.own.fit.dof.unwrap())),
            ("own_p_value", t.own.fit.p_value.unwrap()),
            ("own_samples", t.own.samples as f64),
            ("moment_magnitude_am2", t.object.moment_magnitude_am2),
            ("remanence_angle_deg", t.object.remanence_angle_deg.unwrap()),
            ("ambient_z_nt", t.object.ambient_field_nt[2]),
        ] {
            assert_eq!(
                cell(row, name).to_bits(),
                want.to_bits(),
                "{name} of {}",
                t.id
            );
        }
    }
    // A JSON body: the REST answer, byte for byte.
    let body = serde_json::to_vec(&req).unwrap();
    let rest_bytes = app
        .post_raw("/v1/targets", "application/json", body.clone())
        .await
        .bytes()
        .await
        .unwrap();
    let o = run(args(&["targets"]), body).await;
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(o.stdout.strip_suffix(b"\n").unwrap(), &rest_bytes[..]);
    std::fs::remove_dir_all(&dir).unwrap();
}
