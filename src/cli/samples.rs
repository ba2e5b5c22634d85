//! CSV (and Geosoft XYZ) samples in, one a row, read in chunks as columns: the header and its
//! checks, the reader, and a refused chunk's pointers made the file's lines, columns and flags.

use std::fs::File;
use std::io::{BufRead, BufReader, IsTerminal, Read};

use super::Failure;
use crate::jobs::columns::SampleColumns;
use crate::jobs::{JobError, JobErrorKind};

/// The columns of a CSV sample row after the position: a heading, or an attitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Orientation {
    Heading,
    Attitude,
}

impl Orientation {
    /// How many columns the orientation takes.
    pub(super) fn columns(self) -> usize {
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
pub(super) const EXTRA_COLUMNS: [&str; 2] = ["line", "time_s"];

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
pub(super) fn expected_header(o: Orientation) -> Vec<String> {
    let mut h: Vec<String> = POSITION_COLUMNS.iter().map(|s| s.to_string()).collect();
    match o {
        Orientation::Heading => h.push("heading_deg".into()),
        Orientation::Attitude => h.extend(ATTITUDE_COLUMNS.iter().map(|s| s.to_string())),
    }
    h.extend(reading_columns());
    h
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

/// A refused chunk: each pointer into the columns becomes the row's line and column.
pub(super) fn row_failure(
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
