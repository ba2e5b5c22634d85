//! CSV for the batch commands: a CSV run's request from its flags, samples localised in chunks
//! (each chunk one localize job over columns; [`super::samples`] reads them), estimates out (one
//! a row), and simulated samples out in the form `localize` reads, so that a simulate answer can
//! be localised from a file.

use std::io::Write;

use super::output::Output;
pub(super) use super::samples::SampleReader;
use super::samples::{EXTRA_COLUMNS, Orientation, expected_header};
use super::{CliBackground, CliMethod, Failure, FileFormat, LocalizeArgs};
use crate::jobs::JobContext;
use crate::jobs::columns::EstimateColumns;
use crate::jobs::localize::{Localize, LocalizeRequest, LocalizeResponse};
use crate::jobs::simulate::SimulateResponse;
use crate::jobs::spec::LineId;
use crate::jobs::survey::{NoiseEstimate, NoisePool};

/// The rest of a CSV run's request, from `--request` and the flags; no samples.
pub(super) fn csv_template(args: &LocalizeArgs) -> Result<LocalizeRequest, Failure> {
    let mut body = request_body(&args.request)?;
    let from = |what: &str| match &args.request {
        Some(p) => format!("--request {}: {what}", p.display()),
        None => what.to_string(),
    };
    samples_and_gradiometer(&mut body, args.half_baseline_m, &from)?;
    if body.get("joint").and_then(|v| v.as_bool()) == Some(true) {
        return Err(Failure::refused(from(
            "/joint: the joint fit needs the whole survey in one job; send it as JSON",
        )));
    }
    if let Some(m) = args.method {
        let name = match m {
            CliMethod::Euler => "euler",
            CliMethod::Nonlinear => "nonlinear",
            CliMethod::EulerWindow => "euler_window",
            CliMethod::Window => "window",
        };
        body.insert("method".into(), serde_json::json!(name));
    }
    noise_flags(
        &mut body,
        args.sigma_nt,
        args.sigma_common_nt,
        args.attitude_sigma_deg,
    )?;
    let background = match (args.background, &args.background_nt) {
        (Some(CliBackground::None), Some(_)) => {
            return Err(Failure::refused(
                "--background none and --background-nt disagree: give one",
            ));
        }
        (Some(CliBackground::None), None) => Some(serde_json::json!({ "mode": "none" })),
        (Some(CliBackground::Known), None) => {
            return Err(Failure::refused(
                "--background known needs --background-nt x,y,z",
            ));
        }
        (_, Some(field)) => {
            let field = Failure::three("--background-nt", "x,y,z", field)?;
            let mut known = serde_json::json!({ "mode": "known", "field_nt": field });
            if let Some(s) = args.background_sigma_nt {
                known["sigma_nt"] = serde_json::json!(s);
            }
            Some(known)
        }
        (None, None) => None,
    };
    if args.background_sigma_nt.is_some() && args.background_nt.is_none() {
        return Err(Failure::refused(
            "--background-sigma-nt is the σ of a known background: give --background-nt too",
        ));
    }
    if let Some(b) = background {
        body.remove("background_nt");
        body.insert("background".into(), b);
    }
    if let Some(r) = args.max_relative_error {
        body.insert("max_relative_error".into(), serde_json::json!(r));
    }
    if let Some(lag) = args.lag_s {
        body.insert(
            "lag".into(),
            serde_json::json!({"mode": "known", "lag_s": lag}),
        );
    }
    body_into(body, from)
}

/// The CSV form's common checks of a request body: no samples in it (they come from the CSV),
/// and a gradiometer (`--half-baseline-m` sets its half baseline).
pub(super) fn samples_and_gradiometer(
    body: &mut serde_json::Map<String, serde_json::Value>,
    half_baseline_m: Option<f64>,
    from: &impl Fn(&str) -> String,
) -> Result<(), Failure> {
    for key in ["samples", "sample_columns"] {
        if body.contains_key(key) {
            return Err(Failure::refused(from(&format!(
                "/{key}: the samples come from the CSV; give a body without them"
            ))));
        }
    }
    if let Some(h) = half_baseline_m {
        let g = body
            .entry("gradiometer")
            .or_insert_with(|| serde_json::json!({}));
        match g.as_object_mut() {
            Some(g) => {
                g.insert("half_baseline_m".into(), serde_json::json!(h));
            }
            None => return Err(Failure::refused(from("/gradiometer: must be an object"))),
        }
    }
    if !body.contains_key("gradiometer") {
        return Err(Failure::refused(
            "the gradiometer is needed: --half-baseline-m, or --request with a gradiometer",
        ));
    }
    Ok(())
}

/// The noise flags (`--sigma-nt`, `--sigma-common-nt`, `--attitude-sigma-deg`) into a request
/// body: `sigma_nt` alone, or a `noise` model.
pub(super) fn noise_flags(
    body: &mut serde_json::Map<String, serde_json::Value>,
    sigma_nt: Option<f64>,
    sigma_common_nt: Option<f64>,
    attitude_sigma_deg: Option<f64>,
) -> Result<(), Failure> {
    match (sigma_nt, sigma_common_nt, attitude_sigma_deg) {
        (Some(s), None, None) => {
            body.insert("sigma_nt".into(), serde_json::json!(s));
        }
        (Some(s), common, attitude) => {
            body.remove("sigma_nt");
            let mut noise = serde_json::json!({ "sigma_nt": s });
            if let Some(c) = common {
                noise["sigma_common_nt"] = serde_json::json!(c);
            }
            if let Some(a) = attitude {
                noise["attitude_sigma_deg"] = serde_json::json!(a);
            }
            body.insert("noise".into(), noise);
        }
        (None, None, None) => {}
        (None, _, _) => {
            return Err(Failure::refused(
                "--sigma-common-nt and --attitude-sigma-deg are terms of a noise model: give \
                 --sigma-nt too",
            ));
        }
    }
    Ok(())
}

/// A JSON object from `--request`'s file, or an empty one.
pub(super) fn request_body(
    request: &Option<std::path::PathBuf>,
) -> Result<serde_json::Map<String, serde_json::Value>, Failure> {
    let Some(path) = request else {
        return Ok(serde_json::Map::new());
    };
    let text = std::fs::read(path).map_err(|e| Failure::io(&path.display().to_string(), e))?;
    match serde_json::from_slice::<serde_json::Value>(&text) {
        Ok(serde_json::Value::Object(m)) => Ok(m),
        Ok(_) => Err(Failure::refused(format!(
            "--request {}: must be a JSON object",
            path.display()
        ))),
        Err(e) => Err(Failure::refused(format!(
            "--request {}: not valid JSON: {e}",
            path.display()
        ))),
    }
}

/// A request body made of a template and flags, as the job's request type; its errors name
/// the field (`from` says where the body came from).
pub(super) fn body_into<T: serde::de::DeserializeOwned>(
    body: serde_json::Map<String, serde_json::Value>,
    from: impl Fn(&str) -> String,
) -> Result<T, Failure> {
    serde_path_to_error::deserialize(serde_json::Value::Object(body)).map_err(|e| {
        let path = e.path().to_string();
        let pointer = if path == "." {
            String::new()
        } else {
            format!("/{}", path.replace('.', "/"))
        };
        Failure::refused(from(&format!("{pointer}: {}", e.into_inner())))
    })
}

/// `magtensor localize` on CSV: read a chunk, localise it as columns, hand its estimates to
/// `out` (CSV rows at once, or JSON at the end), repeat.
pub(super) fn run_csv(args: &LocalizeArgs, out: &mut Estimates) -> Result<(), Failure> {
    args.io
        .limits
        .validate()
        .map_err(|e| Failure::refused(format!("limits: {e}")))?;
    let template = csv_template(args)?;
    let ctx = JobContext::new(args.io.limits.limits());
    let mut reader = SampleReader::open(&args.io.input)?;
    let mut first_index: u64 = 0;
    // A window method needs each sample's neighbours along its line: the whole file is one
    // job (up to --max-samples).
    let chunk_rows = if template.method.is_window() {
        usize::MAX
    } else {
        args.chunk_rows as usize
    };
    while let Some((columns, lines)) = reader.next_chunk(chunk_rows)? {
        let n = lines.len();
        let mut req = template.clone();
        req.sample_columns = Some(columns);
        let answer =
            crate::codec::answer::<Localize>(req, &ctx).map_err(|e| reader.failure(&lines, e))?;
        let cols = answer.estimate_columns.ok_or_else(|| {
            Failure::refused("the localize job answered without estimate columns")
        })?;
        out.push(cols, answer.noise_estimate, answer.warnings, first_index)?;
        first_index += n as u64;
    }
    Ok(())
}

/// Where the estimates of a run go: CSV rows as each chunk is done, or one JSON answer (the
/// REST answer to the samples as columns) once all are. One exists a run: the variants' sizes
/// do not matter.
#[allow(clippy::large_enum_variant)]
pub(super) enum Estimates {
    Csv {
        out: csv::Writer<Output>,
        layout: Option<OutputLayout>,
    },
    Json {
        out: Output,
        all: EstimateColumns,
        pool: NoisePool,
        warnings: Vec<String>,
    },
}

impl Estimates {
    pub(super) fn new(format: FileFormat, out: Output) -> Self {
        match format {
            FileFormat::Csv => Self::Csv {
                out: csv::WriterBuilder::new().from_writer(out),
                layout: None,
            },
            FileFormat::Json => Self::Json {
                out,
                all: EstimateColumns::default(),
                pool: NoisePool::default(),
                warnings: Vec::new(),
            },
        }
    }

    /// The estimates of samples `first_index..`, and the σ their chunk pooled.
    /// A chunk's estimates, its pooled σ and its warnings (written on stderr for CSV, once
    /// each; in the answer for JSON).
    pub(super) fn push(
        &mut self,
        cols: EstimateColumns,
        pooled: Option<NoiseEstimate>,
        warned: Vec<String>,
        first_index: u64,
    ) -> Result<(), Failure> {
        match self {
            Self::Csv { out, layout } => {
                if first_index == 0 {
                    for w in &warned {
                        eprintln!("magtensor: warning: {w}");
                    }
                }
                let layout = layout.get_or_insert_with(|| OutputLayout::of(&cols));
                if first_index == 0 {
                    out.write_record(layout.header())
                        .map_err(|e| out.get_ref().error(e))?;
                }
                write_rows(out, layout, &cols, first_index).map_err(|e| out.get_ref().error(e))
            }
            Self::Json {
                all,
                pool,
                warnings,
                ..
            } => {
                if warnings.is_empty() {
                    *warnings = warned;
                }
                all.append(cols);
                if let Some(p) = pooled {
                    pool.add_pooled(&p);
                }
                Ok(())
            }
        }
    }

    /// Every estimate is in: write what is left and move the file into place.
    pub(super) fn finish(self) -> Result<(), Failure> {
        match self {
            Self::Csv { mut out, layout } => {
                if layout.is_none() {
                    // No samples: the header alone, so that the output is still a CSV of
                    // estimates.
                    let layout = OutputLayout::of(&EstimateColumns::default());
                    out.write_record(layout.header())
                        .map_err(|e| out.get_ref().error(e))?;
                }
                out.flush().map_err(|e| out.get_ref().error(e))?;
                let out = out
                    .into_inner()
                    .map_err(|e| Failure::io("output", e.error()))?;
                out.finish()
            }
            Self::Json {
                mut out,
                all,
                pool,
                warnings,
            } => {
                let answer = LocalizeResponse {
                    estimates: vec![],
                    estimate_columns: Some(all),
                    joint: None,
                    noise_estimate: pool.estimate(),
                    warnings,
                };
                serde_json::to_writer(&mut out, &answer).map_err(|e| out.error(e))?;
                if out.is_stdout() {
                    out.write_all(b"\n").map_err(|e| out.error(e))?;
                }
                out.finish()
            }
        }
    }
}

/// Which optional columns the estimates have (the same for every chunk of a run).
pub(super) struct OutputLayout {
    uncertainty: bool,
    sigma_dof: bool,
    fit: bool,
    window: bool,
    background_std: bool,
    drift: bool,
    drift_std: bool,
    chi2: bool,
}

impl OutputLayout {
    fn of(c: &EstimateColumns) -> Self {
        Self {
            uncertainty: !c.position_std_m.is_empty(),
            sigma_dof: !c.sigma_dof.is_empty(),
            fit: !c.iterations.is_empty(),
            window: !c.window_samples.is_empty(),
            background_std: !c.background_std_nt.is_empty(),
            drift: !c.drift_nt_per_s.is_empty(),
            drift_std: !c.drift_std_nt_per_s.is_empty(),
            chi2: !c.chi2.is_empty(),
        }
    }

    fn header(&self) -> Vec<&'static str> {
        let mut h = vec![
            "index",
            "status",
            "source_x_m",
            "source_y_m",
            "source_z_m",
            "moment_x_am2",
            "moment_y_am2",
            "moment_z_am2",
            "range_m",
            "tensor_condition_number",
            "residual_rms_nt",
        ];
        if self.uncertainty {
            h.extend([
                "position_std_x_m",
                "position_std_y_m",
                "position_std_z_m",
                "moment_std_x_am2",
                "moment_std_y_am2",
                "moment_std_z_am2",
                "position_cov_xx_m2",
                "position_cov_xy_m2",
                "position_cov_xz_m2",
                "position_cov_yy_m2",
                "position_cov_yz_m2",
                "position_cov_zz_m2",
                "sigma_nt",
            ]);
        }
        if self.sigma_dof {
            h.push("sigma_dof");
        }
        if self.fit {
            h.extend(["iterations", "converged"]);
        }
        if self.window {
            h.extend([
                "window_samples",
                "window_first",
                "background_x_nt",
                "background_y_nt",
                "background_z_nt",
            ]);
        }
        if self.background_std {
            h.extend([
                "background_std_x_nt",
                "background_std_y_nt",
                "background_std_z_nt",
            ]);
        }
        if self.drift {
            h.extend(["drift_x_nt_per_s", "drift_y_nt_per_s", "drift_z_nt_per_s"]);
        }
        if self.drift_std {
            h.extend([
                "drift_std_x_nt_per_s",
                "drift_std_y_nt_per_s",
                "drift_std_z_nt_per_s",
            ]);
        }
        if self.chi2 {
            h.extend(["chi2", "dof", "p_value"]);
        }
        h.push("message");
        h
    }
}

/// A number for the CSV: the shortest text that reads back to the same f64; NaN is empty.
pub(super) fn number(buf: &mut String, v: f64) -> &str {
    use std::fmt::Write as _;
    buf.clear();
    if !v.is_nan() {
        let _ = write!(buf, "{v}");
    }
    buf.as_str()
}

/// Entry `i` of an optional column; NaN where it has none.
fn at(v: &[f64], i: usize) -> f64 {
    v.get(i).copied().unwrap_or(f64::NAN)
}

/// One CSV row per estimate of a chunk whose first sample is `first_index` in the file.
fn write_rows<W: Write>(
    out: &mut csv::Writer<W>,
    layout: &OutputLayout,
    c: &EstimateColumns,
    first_index: u64,
) -> csv::Result<()> {
    let mut messages = c.messages.iter().peekable();
    let mut buf = String::new();
    for i in 0..c.status.len() {
        let index = first_index + i as u64;
        out.write_field(index.to_string())?;
        out.write_field(c.status[i].as_str())?;
        for v in [
            at(&c.source_position_m, 3 * i),
            at(&c.source_position_m, 3 * i + 1),
            at(&c.source_position_m, 3 * i + 2),
            at(&c.moment_am2, 3 * i),
            at(&c.moment_am2, 3 * i + 1),
            at(&c.moment_am2, 3 * i + 2),
            at(&c.range_m, i),
            at(&c.tensor_condition_number, i),
            at(&c.residual_rms_nt, i),
        ] {
            out.write_field(number(&mut buf, v))?;
        }
        if layout.uncertainty {
            let std = |v: &[f64], k: usize| at(v, 3 * i + k);
            let cov = |k: usize| at(&c.position_covariance_m2, 9 * i + k);
            for v in [
                std(&c.position_std_m, 0),
                std(&c.position_std_m, 1),
                std(&c.position_std_m, 2),
                std(&c.moment_std_am2, 0),
                std(&c.moment_std_am2, 1),
                std(&c.moment_std_am2, 2),
                cov(0),
                cov(1),
                cov(2),
                cov(4),
                cov(5),
                cov(8),
                at(&c.sigma_nt, i),
            ] {
                out.write_field(number(&mut buf, v))?;
            }
        }
        if layout.sigma_dof {
            // 0 in the columns means σ was given: the JSON objects have no sigma_dof then.
            let dof = c.sigma_dof.get(i).filter(|d| **d > 0);
            out.write_field(dof.map_or(String::new(), u32::to_string))?;
        }
        if layout.fit {
            out.write_field(c.iterations.get(i).map_or(String::new(), u32::to_string))?;
            out.write_field(match c.converged.get(i) {
                Some(true) => "true",
                Some(false) => "false",
                None => "",
            })?;
        }
        if layout.window {
            out.write_field(
                c.window_samples
                    .get(i)
                    .map_or(String::new(), u32::to_string),
            )?;
            out.write_field(c.window_first.get(i).map_or(String::new(), u64::to_string))?;
        }
        for (on, col) in [
            (layout.window, &c.background_nt),
            (layout.background_std, &c.background_std_nt),
            (layout.drift, &c.drift_nt_per_s),
            (layout.drift_std, &c.drift_std_nt_per_s),
        ] {
            if on {
                for k in 0..3 {
                    out.write_field(number(&mut buf, at(col, 3 * i + k)))?;
                }
            }
        }
        if layout.chi2 {
            out.write_field(number(&mut buf, at(&c.chi2, i)))?;
            // 0 in the columns means there is no χ².
            let dof = c.dof.get(i).filter(|d| **d > 0);
            out.write_field(dof.map_or(String::new(), u32::to_string))?;
            out.write_field(number(&mut buf, at(&c.p_value, i)))?;
        }
        // Messages count from the chunk's first sample, in order.
        let message = match messages.peek() {
            Some(m) if m.index == i as u64 => messages.next().map(|m| m.message.as_str()),
            _ => None,
        };
        out.write_field(message.unwrap_or(""))?;
        out.write_record(None::<&[u8]>)?;
    }
    Ok(())
}

/// A simulate answer's samples as the CSV `magtensor localize` reads: the heading columns when
/// every sample has a heading, the attitude columns otherwise.
pub(super) fn write_samples(answer: &SimulateResponse, out: Output) -> Result<(), Failure> {
    let attitude = answer.samples.iter().any(|s| s.heading_deg.is_none());
    let orientation = if attitude {
        Orientation::Attitude
    } else {
        Orientation::Heading
    };
    // A survey's samples have their line and time: written as `line` and `time_s`.
    let line = answer.samples.iter().any(|s| s.line.is_some());
    let time = answer.samples.iter().any(|s| s.time_s.is_some());
    let mut header = expected_header(orientation);
    for (name, given) in EXTRA_COLUMNS.iter().zip([line, time]) {
        if given {
            header.push((*name).to_string());
        }
    }
    let mut w = csv::WriterBuilder::new().from_writer(out);
    w.write_record(&header).map_err(|e| w.get_ref().error(e))?;
    let mut buf = String::new();
    for s in &answer.samples {
        let angles: Vec<f64> = match (orientation, s.heading_deg, s.attitude_deg) {
            (Orientation::Heading, Some(h), _) => vec![h],
            (Orientation::Attitude, _, Some(a)) => a.to_vec(),
            (Orientation::Attitude, Some(h), None) => vec![0.0, 0.0, h],
            _ => vec![f64::NAN; orientation.columns()],
        };
        let line_number = match s.line {
            Some(LineId::Number(n)) => n as f64,
            // Simulate numbers its lines; a name has no number.
            _ => f64::NAN,
        };
        let values = s
            .position_m
            .iter()
            .copied()
            .chain(angles)
            .chain(s.readings_nt.iter().flatten().copied())
            .chain(line.then_some(line_number))
            .chain(time.then(|| s.time_s.unwrap_or(f64::NAN)));
        for v in values {
            w.write_field(number(&mut buf, v))
                .map_err(|e| w.get_ref().error(e))?;
        }
        w.write_record(None::<&[u8]>)
            .map_err(|e| w.get_ref().error(e))?;
    }
    w.flush().map_err(|e| w.get_ref().error(e))?;
    w.into_inner()
        .map_err(|e| Failure::io("output", e.error()))?
        .finish()
}
