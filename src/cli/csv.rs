//! CSV for the batch commands: samples in (one a row, streamed in chunks, each chunk one
//! localize job over columns), estimates out (one a row), and simulated samples out in the form
//! `localize` reads, so that a simulate answer can be localised from a file.

use std::fs::File;
use std::io::{BufRead, BufReader, IsTerminal, Read, Write};

use super::output::Output;
use super::{CliBackground, CliMethod, Failure, FileFormat, LocalizeArgs};
use crate::jobs::columns::{EstimateColumns, SampleColumns};
use crate::jobs::localize::{Localize, LocalizeRequest, LocalizeResponse};
use crate::jobs::simulate::SimulateResponse;
use crate::jobs::spec::LineId;
use crate::jobs::survey::{NoiseEstimate, NoisePool};
use crate::jobs::{JobContext, JobError, JobErrorKind};

/// The columns of a CSV sample row after the position: a heading, or an attitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Orientation {
    Heading,
    Attitude,
}

impl Orientation {
    /// How many columns the orientation takes.
    fn columns(self) -> usize {
        match self {
            Orientation::Heading => 1,
            Orientation::Attitude => 3,
        }
    }
}

const POSITION_COLUMNS: [&str; 3] = ["x_m", "y_m", "z_m"];
const ATTITUDE_COLUMNS: [&str; 3] = ["roll_deg", "pitch_deg", "heading_deg"];

/// `s1_x_nt, s1_y_nt, s1_z_nt, …, s4_z_nt`.
fn reading_columns() -> Vec<String> {
    (1..=4)
        .flat_map(|k| ["x", "y", "z"].map(move |a| format!("s{k}_{a}_nt")))
        .collect()
}

/// The optional columns after the readings, in this order: each sample's line (a whole
/// number) and time (s), as a sample's `line` and `time_s`.
const EXTRA_COLUMNS: [&str; 2] = ["line", "time_s"];

/// The header's orientation and which of [`EXTRA_COLUMNS`] follow the readings, when it is a
/// header of samples.
fn parse_header(header: &[String]) -> Option<(Orientation, [bool; 2])> {
    [Orientation::Heading, Orientation::Attitude]
        .into_iter()
        .find_map(|o| {
            let fixed = expected_header(o);
            let rest = header.strip_prefix(fixed.as_slice())?;
            let rest: Vec<&str> = rest.iter().map(String::as_str).collect();
            let extras = match rest.as_slice() {
                [] => [false, false],
                ["line"] => [true, false],
                ["time_s"] => [false, true],
                ["line", "time_s"] => [true, true],
                _ => return None,
            };
            Some((o, extras))
        })
}

/// Where `header` first departs from every header of samples: the column, what it may be
/// there and what it is.
fn header_mismatch(header: &[String]) -> String {
    let heading = expected_header(Orientation::Heading);
    let attitude = expected_header(Orientation::Attitude);
    // The orientation whose columns the header follows the longer.
    let agree = |h: &[String]| header.iter().zip(h).take_while(|(a, b)| a == b).count();
    let fixed = if agree(&attitude) > agree(&heading) {
        attitude
    } else {
        heading
    };
    let c = agree(&fixed);
    let allowed: Vec<String> = match c {
        3 => vec!["heading_deg".into(), "roll_deg".into()],
        c if c < fixed.len() => vec![fixed[c].clone()],
        _ => EXTRA_COLUMNS.iter().map(|s| s.to_string()).collect(),
    };
    let wanted = allowed
        .iter()
        .map(|a| format!("`{a}`"))
        .collect::<Vec<_>>()
        .join(" or ");
    match header.get(c) {
        Some(found) if c < fixed.len() => {
            format!("column {} should be {wanted}, and is `{found}`", c + 1)
        }
        Some(found) => format!(
            "column {} after the readings may be {wanted} (in that order), and is `{found}`",
            c + 1
        ),
        None => format!("the header ends at column {c}, before {wanted}"),
    }
}

/// The header a CSV of samples must have, for an orientation (the optional `line` and
/// `time_s` may follow).
fn expected_header(o: Orientation) -> Vec<String> {
    let mut h: Vec<String> = POSITION_COLUMNS.iter().map(|s| s.to_string()).collect();
    match o {
        Orientation::Heading => h.push("heading_deg".into()),
        Orientation::Attitude => h.extend(ATTITUDE_COLUMNS.iter().map(|s| s.to_string())),
    }
    h.extend(reading_columns());
    h
}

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

/// One chunk of CSV samples, and the line each row came from.
#[derive(Default)]
struct Chunk {
    position_m: Vec<f64>,
    orientation: Vec<f64>,
    readings_nt: Vec<f64>,
    /// The samples' `line` and `time_s`, when the header has them.
    line: Vec<f64>,
    time_s: Vec<f64>,
    lines: Vec<u64>,
}

impl Chunk {
    fn len(&self) -> usize {
        self.lines.len()
    }
}

/// CSV samples read chunk by chunk, as columns, each row's line in the file kept so that a
/// refused chunk's pointers become a line and a column.
pub(super) struct SampleReader {
    input: String,
    rows: Rows,
    header: Vec<String>,
    orientation: Orientation,
    record: csv::StringRecord,
    progress: indicatif::ProgressBar,
    read: u64,
    /// Bytes of the input read.
    bytes: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// Where a reader's rows come from: CSV, or Geosoft XYZ.
enum Rows {
    Csv(csv::Reader<Box<dyn Read>>),
    Xyz(super::xyz::XyzRows),
}

/// The bytes read so far, counted for the progress bar.
struct Counted<R> {
    inner: R,
    read: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl<R: Read> Read for Counted<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read
            .fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
        Ok(n)
    }
}

impl SampleReader {
    /// `input` (a file, or - for stdin) opened, its header read and checked: Geosoft XYZ when
    /// its extension is `.xyz` (or, on stdin, when its first byte is `/`, a comment), CSV
    /// otherwise.
    pub(super) fn open(input: &str) -> Result<Self, Failure> {
        let (reader, total): (Box<dyn BufRead>, Option<u64>) = if input == "-" {
            (Box::new(BufReader::new(std::io::stdin().lock())), None)
        } else {
            let f = File::open(input).map_err(|e| Failure::io(input, e))?;
            let len = f.metadata().ok().map(|m| m.len());
            (Box::new(BufReader::with_capacity(1 << 16, f)), len)
        };
        let mut reader = reader;
        let xyz = if input == "-" {
            let first = reader.fill_buf().map_err(|e| Failure::io(input, e))?;
            first.first() == Some(&b'/')
        } else {
            std::path::Path::new(input)
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| e.eq_ignore_ascii_case("xyz"))
        };
        let read = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let reader: Box<dyn BufRead> = Box::new(BufReader::new(Counted {
            inner: reader,
            read: read.clone(),
        }));
        let (rows, header, header_line) = if xyz {
            let (rows, header, line) = super::xyz::XyzRows::open(input, reader)?;
            (Rows::Xyz(rows), header, line)
        } else {
            let mut csv_in = csv::ReaderBuilder::new()
                .trim(csv::Trim::All)
                .has_headers(true)
                // Rows of the wrong length are reported below, with the header's length.
                .flexible(true)
                .from_reader(reader as Box<dyn Read>);
            let header: Vec<String> = csv_in
                .headers()
                .map_err(|e| Failure::refused(format!("{input}: line 1: {e}")))?
                .iter()
                .map(str::to_string)
                .collect();
            (Rows::Csv(csv_in), header, 1)
        };
        let (orientation, _) = parse_header(&header).ok_or_else(|| {
            Failure::refused(format!(
                "{input}: line {header_line}: {}; the header must be `{}` or `{}`, optionally \
                 followed by `line`, `time_s` or both",
                header_mismatch(&header),
                expected_header(Orientation::Heading).join(","),
                expected_header(Orientation::Attitude).join(","),
            ))
        })?;
        let progress = if std::io::stderr().is_terminal() {
            match total {
                Some(n) => indicatif::ProgressBar::new(n).with_style(
                    indicatif::ProgressStyle::with_template(
                        "{bar:40} {bytes}/{total_bytes} {msg} ({eta} left)",
                    )
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                ),
                None => indicatif::ProgressBar::new_spinner(),
            }
        } else {
            indicatif::ProgressBar::hidden()
        };
        Ok(Self {
            input: input.to_string(),
            rows,
            bytes: read,
            header,
            orientation,
            record: csv::StringRecord::new(),
            progress,
            read: 0,
        })
    }

    /// The next `rows` samples (fewer at the end of the file) as columns, with the file's line
    /// of each; `None` at the end.
    pub(super) fn next_chunk(
        &mut self,
        rows: usize,
    ) -> Result<Option<(SampleColumns, Vec<u64>)>, Failure> {
        let input = &self.input;
        let width = self.header.len();
        let per_orientation = self.orientation.columns();
        let mut chunk = Chunk::default();
        while chunk.len() < rows {
            let line = match &mut self.rows {
                Rows::Csv(csv_in) => {
                    let more = csv_in.read_record(&mut self.record).map_err(|e| {
                        let line = e.position().map_or(0, |p| p.line());
                        Failure::refused(format!("{input}: line {line}: {e}"))
                    })?;
                    more.then(|| self.record.position().map_or(0, |p| p.line()))
                }
                Rows::Xyz(xyz) => xyz.next(&self.header, &mut self.record)?,
            };
            let Some(line) = line else {
                break;
            };
            if self.record.len() != width {
                return Err(Failure::refused(format!(
                    "{input}: line {line}: {} fields, the header has {width}",
                    self.record.len()
                )));
            }
            for (c, field) in self.record.iter().enumerate() {
                let v: f64 = field.parse().map_err(|_| {
                    Failure::refused(format!(
                        "{input}: line {line}, column {} ({}): not a number: {field:?}",
                        c + 1,
                        self.header[c]
                    ))
                })?;
                if c < 3 {
                    chunk.position_m.push(v);
                } else if c < 3 + per_orientation {
                    chunk.orientation.push(v);
                } else if c < 15 + per_orientation {
                    chunk.readings_nt.push(v);
                } else if self.header[c] == "line" {
                    chunk.line.push(v);
                } else {
                    chunk.time_s.push(v);
                }
            }
            chunk.lines.push(line);
        }
        if chunk.len() == 0 {
            self.progress.finish_and_clear();
            return Ok(None);
        }
        self.read += chunk.len() as u64;
        self.progress
            .set_position(self.bytes.load(std::sync::atomic::Ordering::Relaxed));
        self.progress.set_message(format!("{} samples", self.read));
        let (heading_deg, attitude_deg) = match self.orientation {
            Orientation::Heading => (chunk.orientation, Vec::new()),
            Orientation::Attitude => (Vec::new(), chunk.orientation),
        };
        let columns = SampleColumns {
            position_m: chunk.position_m.into(),
            heading_deg: heading_deg.into(),
            attitude_deg: attitude_deg.into(),
            readings_nt: chunk.readings_nt.into(),
            line: chunk.line.into(),
            time_s: chunk.time_s.into(),
        };
        Ok(Some((columns, chunk.lines)))
    }

    /// A job's refusal of a chunk whose rows came from `lines`: its pointers as the file's
    /// lines and columns.
    pub(super) fn failure(&self, lines: &[u64], e: JobError) -> Failure {
        row_failure(&self.input, &self.header, self.orientation, lines, e)
    }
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

/// A refused chunk: each pointer into the columns becomes the row's line and column.
/// The command-line flag that sets the request's field at `pointer` (a CSV run's request is
/// made of flags and `--request`), the most specific first.
fn flag_of(pointer: &str) -> Option<&'static str> {
    const FLAGS: [(&str, &str); 19] = [
        ("/gradiometer/half_baseline_m", "--half-baseline-m"),
        ("/noise/sigma_common_nt", "--sigma-common-nt"),
        ("/noise/attitude_sigma_deg", "--attitude-sigma-deg"),
        ("/noise/position_sigma_m", "--position-sigma-m"),
        ("/noise/position_correlation_s", "--position-correlation-s"),
        ("/noise/heading_bias_sigma_deg", "--heading-bias-sigma-deg"),
        ("/noise/sigma_nt", "--sigma-nt"),
        ("/noise", "--sigma-nt"),
        ("/sigma_nt", "--sigma-nt"),
        ("/background/field_nt", "--background-nt"),
        ("/background/sigma_nt", "--background-sigma-nt"),
        ("/background", "--background"),
        ("/detect_snr", "--detect-snr"),
        ("/false_alarms", "--false-alarms"),
        ("/max_targets", "--max-targets"),
        ("/lag", "--lag-s or --estimate-lag"),
        ("/crs", "--crs"),
        ("/sensor_height_m", "--sensor-height-m"),
        ("/method", "--method"),
    ];
    FLAGS
        .iter()
        .find(|(p, _)| pointer == *p || pointer.starts_with(&format!("{p}/")))
        .map(|(_, flag)| *flag)
}

fn row_failure(
    input: &str,
    header: &[String],
    orientation: Orientation,
    lines: &[u64],
    e: JobError,
) -> Failure {
    if e.kind != JobErrorKind::Invalid || e.errors.is_empty() {
        return Failure::problem(e);
    }
    let per = orientation.columns();
    let located: Vec<String> = e
        .errors
        .iter()
        .map(|f| {
            let cell = f
                .pointer
                .strip_prefix("/sample_columns/")
                .and_then(|rest| rest.split_once('/'))
                .and_then(|(column, i)| Some((column, i.parse::<usize>().ok()?)))
                .and_then(|(column, i)| {
                    let (row, c) = match column {
                        "position_m" => (i / 3, i % 3),
                        "heading_deg" | "attitude_deg" => (i / per, 3 + i % per),
                        "readings_nt" => (i / 12, 3 + per + i % 12),
                        "line" | "time_s" => (i, header.iter().position(|h| h == column)?),
                        _ => return None,
                    };
                    Some((*lines.get(row)?, c))
                });
            // The detail's "(sample i, …)" counts from the chunk's first row; the line and
            // column say it better.
            let detail = f.detail.split(" (sample ").next().unwrap_or(&f.detail);
            match cell {
                Some((line, c)) => format!(
                    "{input}: line {line}, column {} ({}): {detail}",
                    c + 1,
                    header[c],
                ),
                None => match flag_of(&f.pointer) {
                    Some(flag) => format!("{flag} ({}): {}", f.pointer, f.detail),
                    None => format!("{}: {}", f.pointer, f.detail),
                },
            }
        })
        .collect();
    Failure::refused(format!("{}: {}", e.title, located.join("; ")))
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
