//! The batch command line: `magtensor simulate|localize|calibrate|targets --input PATH|- --output
//! PATH|-`.
//!
//! JSON in is the REST request body and JSON out the REST answer, byte for byte: the body goes
//! through the same decoder, job and encoder as `POST /v1/{job}`, with the same limits (on
//! stdout a newline follows it). A refused request prints the REST problem (RFC 9457 JSON) on
//! stderr and exits 1; a file that cannot be read or written exits 2.
//!
//! The answer's format is `--output-format`, or `--output`'s extension (`.csv`, `.json`), or
//! the input's. `localize` also reads CSV, one sample a row (`cli::csv`), and writes CSV, one
//! estimate a row; `simulate` writes its samples as that CSV; `targets` reads that CSV (the whole
//! file, one survey) and writes one target a row. An output file appears only when
//! the run has succeeded (`cli::output`).

mod csv;
pub mod job;
mod output;
mod samples;
mod targets;
mod xyz;

pub use job::CliJob;
pub use targets::{TargetsArgs, run_targets};

use std::fs::File;
use std::io::{Read, Write};
use std::path::PathBuf;

use bytes::Bytes;
use clap::{Args, ValueEnum};

use crate::codec::problem::{Problem, status_of};
use crate::codec::{self, Format};
use crate::config::LimitConfig;
use crate::jobs::columns::SampleColumns;
use crate::jobs::localize::Localize;
use crate::jobs::{Job, JobContext, JobError};
use crate::wire::{FromProto, ToProto};
use output::Output;

/// Exit status of a run that stopped on its input or its options (a refused request, a bad
/// row, flags that do not go together).
pub const EXIT_REFUSED: u8 = 1;
/// Exit status of a run that could not read or write its files.
pub const EXIT_IO: u8 = 2;

/// Where a batch job reads and writes, and the service's limits.
#[derive(Debug, Clone, Args)]
pub struct IoArgs {
    /// The request: a file, or - for stdin. JSON is the REST request body.
    #[arg(long, default_value = "-")]
    pub input: String,
    /// The answer: a file, or - for stdout. JSON is the REST answer. Written to a temporary
    /// file beside it and renamed onto it when the run succeeds.
    #[arg(long, default_value = "-")]
    pub output: String,
    /// json or csv; by default from --output's extension (.csv, .json; targets also writes
    /// .geojson and .svg), else the input's format (an extension of another format, .txt or
    /// .png, is refused). CSV is for localize (one estimate a row), targets (one target a row)
    /// and simulate (its samples, as localize reads them).
    #[arg(long, value_enum)]
    pub output_format: Option<FileFormat>,
    #[command(flatten)]
    pub limits: LimitConfig,
}

/// What `--input` holds or `--output` gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FileFormat {
    /// The REST request body or answer.
    Json,
    /// One sample (in) or estimate (out) a row, with a header.
    Csv,
}

impl FileFormat {
    /// The format a path's extension names, if any.
    fn of_path(path: &str) -> Option<Self> {
        let ext = std::path::Path::new(path).extension()?.to_str()?;
        // Geosoft XYZ is read as the CSV's samples are.
        if ext.eq_ignore_ascii_case("csv") || ext.eq_ignore_ascii_case("xyz") {
            Some(Self::Csv)
        } else if ext.eq_ignore_ascii_case("json") {
            Some(Self::Json)
        } else {
            None
        }
    }
}

/// Extensions that name a format no command writes as JSON or CSV: an `--output` with one is
/// refused, not filled with JSON or CSV (another extension, `.out`, takes the input's format).
const OTHER_FORMATS: [&str; 14] = [
    "svg", "geojson", "png", "pdf", "html", "xml", "xyz", "txt", "tsv", "xlsx", "kml", "shp",
    "gpkg", "dxf",
];

impl IoArgs {
    /// `--output-format`, else `--output`'s extension, else `input`; an extension of another
    /// format ([`OTHER_FORMATS`]) is refused, saying what the command `writes` (e.g. ".json or
    /// .csv"), rather than filled with JSON or CSV.
    fn output_format(&self, input: FileFormat, writes: &str) -> Result<FileFormat, Failure> {
        if let Some(f) = self.output_format {
            return Ok(f);
        }
        match self.extension() {
            Some(ext) if ext == "json" => Ok(FileFormat::Json),
            Some(ext) if ext == "csv" => Ok(FileFormat::Csv),
            Some(ext) if OTHER_FORMATS.contains(&ext.as_str()) => Err(Failure::refused(format!(
                "--output {}: this command writes {writes}, not .{ext} (or give --output-format)",
                self.output
            ))),
            _ => Ok(input),
        }
    }

    /// `--output`'s extension, lowercase (none for stdout).
    fn extension(&self) -> Option<String> {
        if self.output == "-" {
            return None;
        }
        let ext = std::path::Path::new(&self.output).extension()?.to_str()?;
        Some(ext.to_ascii_lowercase())
    }
}

/// The per-sample method, for `--method`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CliMethod {
    Euler,
    Nonlinear,
    /// CSV input is then one job (a window needs each sample's neighbours).
    EulerWindow,
    /// CSV input is then one job, as euler-window.
    Window,
}

/// The background mode, for `--background`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CliBackground {
    None,
    Known,
}

/// `magtensor localize` options.
#[derive(Debug, Clone, Args)]
pub struct LocalizeArgs {
    #[command(flatten)]
    pub io: IoArgs,
    /// The input's format, json or csv (a .xyz file, Geosoft XYZ, is read as CSV's samples);
    /// by default from --input's extension, json otherwise.
    #[arg(long, value_enum)]
    pub format: Option<FileFormat>,
    /// CSV: the rest of the request, a localize body without samples (gradiometer, method,
    /// sigma_nt, background_nt, max_relative_error), JSON. The flags below override it.
    #[arg(long)]
    pub request: Option<PathBuf>,
    /// CSV: the gradiometer's half baseline h, m (needed without --request).
    #[arg(long)]
    pub half_baseline_m: Option<f64>,
    /// CSV: the per-sample method.
    #[arg(long, value_enum)]
    pub method: Option<CliMethod>,
    /// CSV: reading noise σ, nT (standard errors for every estimate).
    #[arg(long)]
    pub sigma_nt: Option<f64>,
    /// CSV: the noise model's common-mode σ_c, nT per axis (with --sigma-nt).
    #[arg(long)]
    pub sigma_common_nt: Option<f64>,
    /// CSV: the noise model's attitude error σ_att, degrees per axis (with --sigma-nt).
    #[arg(long)]
    pub attitude_sigma_deg: Option<f64>,
    /// CSV: what the readings carry besides the anomaly: `none` (the background was removed)
    /// or `known` (with --background-nt). A per-sample method needs one, here or in --request.
    #[arg(long, value_enum)]
    pub background: Option<CliBackground>,
    /// CSV: the known background, nT, world: three numbers `x,y,z` (implies --background known).
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        value_name = "X,Y,Z"
    )]
    pub background_nt: Option<Vec<f64>>,
    /// CSV: the known background's σ, nT per axis.
    #[arg(long)]
    pub background_sigma_nt: Option<f64>,
    /// CSV: the fraction of the range above which a predicted error makes a sample uncertain.
    #[arg(long)]
    pub max_relative_error: Option<f64>,
    /// CSV: the readings were taken this many seconds before their time_s (the window
    /// methods; the CSV needs its line and time_s columns): each sample moved back along its
    /// line by the line's speed.
    #[arg(long, allow_negative_numbers = true)]
    pub lag_s: Option<f64>,
    /// CSV: rows read, localised and written at a time (a window method reads the whole file
    /// as one job: a window needs its neighbours).
    #[arg(long, default_value_t = 65_536, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub chunk_rows: u64,
}

/// Why a run stopped, and with what exit status.
#[derive(Debug)]
pub struct Failure {
    pub code: u8,
    pub message: String,
}

impl Failure {
    fn io(what: &str, e: impl std::fmt::Display) -> Self {
        Self {
            code: EXIT_IO,
            message: format!("{what}: {e}"),
        }
    }

    /// `values` of the comma-separated `flag` as three numbers (`names`, e.g. `x,y,z`), or
    /// refused saying so.
    pub(crate) fn three(flag: &str, names: &str, values: &[f64]) -> Result<[f64; 3], Self> {
        <[f64; 3]>::try_from(values).map_err(|_| {
            Self::refused(format!(
                "{flag} takes three numbers {names} separated by commas; {} given",
                values.len()
            ))
        })
    }

    pub(crate) fn refused(message: impl Into<String>) -> Self {
        Self {
            code: EXIT_REFUSED,
            message: message.into(),
        }
    }

    /// A refused request as the REST problem's JSON.
    fn problem(e: JobError) -> Self {
        let status = status_of(e.kind);
        let p = Problem::new(e, status);
        Self::refused(serde_json::to_string(&p).unwrap_or_else(|_| p.detail.clone()))
    }
}

impl CliJob for crate::jobs::simulate::Simulate {
    type Args = IoArgs;
    const ABOUT: &'static str = "Simulate a survey: the REST request body in (--input), the \
                                 REST answer out (--output)";
    fn run(args: &IoArgs) -> Result<(), Failure> {
        run_simulate(args)
    }
}

impl CliJob for Localize {
    type Args = LocalizeArgs;
    const ABOUT: &'static str = "Localise samples: a REST request body (JSON) or one sample a \
                                 row (CSV) in, the answer (JSON, or one estimate a row) out";
    fn run(args: &LocalizeArgs) -> Result<(), Failure> {
        run_localize(args)
    }
}

impl CliJob for crate::jobs::calibrate::Calibrate {
    type Args = IoArgs;
    const ABOUT: &'static str = "Calibrate the gradiometer: the REST request body in, the \
                                 REST answer out";
    fn run(args: &IoArgs) -> Result<(), Failure> {
        run_json::<Self>(args)
    }
}

/// One JSON request from `io.input` through job `J`, its REST answer to `io.output`.
pub fn run_json<J: Job>(io: &IoArgs) -> Result<(), Failure>
where
    J::Request: FromProto,
    J::Answer: ToProto,
{
    if io.output_format(FileFormat::Json, ".json")? == FileFormat::Csv {
        return Err(Failure::refused(format!(
            "--output {}: this command writes JSON (CSV is for localize and simulate); \
             name a .json file or give --output-format json",
            io.output
        )));
    }
    let req = decode_json::<J>(io)?;
    let ctx = JobContext::new(io.limits.limits());
    let chunks = codec::run::<J>(req, Format::Json, &ctx).map_err(Failure::problem)?;
    let mut out = Output::open(&io.output)?;
    for c in chunks {
        out.write_all(&c).map_err(|e| out.error(e))?;
    }
    if out.is_stdout() {
        out.write_all(b"\n").map_err(|e| out.error(e))?;
    }
    out.finish()
}

/// The JSON request of `io.input`, decoded as the service decodes a body.
fn decode_json<J: Job>(io: &IoArgs) -> Result<J::Request, Failure>
where
    J::Request: FromProto,
{
    io.limits
        .validate()
        .map_err(|e| Failure::refused(format!("limits: {e}")))?;
    let bytes = read_limited(&io.input, io.limits.max_body_bytes)?;
    codec::decode::<J>(bytes, Format::Json).map_err(Failure::problem)
}

/// `magtensor simulate`: the REST answer as JSON, or its samples as the CSV `localize` reads.
pub fn run_simulate(io: &IoArgs) -> Result<(), Failure> {
    use crate::jobs::simulate::Simulate;
    match io.output_format(FileFormat::Json, ".json or .csv")? {
        FileFormat::Json => run_json::<Simulate>(io),
        FileFormat::Csv => {
            let req = decode_json::<Simulate>(io)?;
            let ctx = JobContext::new(io.limits.limits());
            let answer = codec::answer::<Simulate>(req, &ctx).map_err(Failure::problem)?;
            csv::write_samples(&answer, Output::open(&io.output)?)
        }
    }
}

/// `magtensor localize`: JSON as the REST body, or CSV in chunks; the estimates as JSON or CSV.
pub fn run_localize(args: &LocalizeArgs) -> Result<(), Failure> {
    let input = args
        .format
        .or_else(|| FileFormat::of_path(&args.io.input))
        .unwrap_or(FileFormat::Json);
    let output = args.io.output_format(input, ".json or .csv")?;
    match (input, output) {
        (FileFormat::Json, _) => {
            let csv_only = args.request.is_some()
                || args.half_baseline_m.is_some()
                || args.method.is_some()
                || args.sigma_nt.is_some()
                || args.sigma_common_nt.is_some()
                || args.attitude_sigma_deg.is_some()
                || args.background.is_some()
                || args.background_nt.is_some()
                || args.background_sigma_nt.is_some()
                || args.max_relative_error.is_some()
                || args.lag_s.is_some();
            if csv_only {
                return Err(Failure::refused(
                    "--request, --half-baseline-m, --method, --sigma-nt, --sigma-common-nt, \
                     --attitude-sigma-deg, --background, --background-nt, --background-sigma-nt, \
                     --max-relative-error and --lag-s are for CSV input; a JSON body holds them \
                     itself",
                ));
            }
            if output == FileFormat::Json {
                return run_json::<Localize>(&args.io);
            }
            json_to_csv(args)
        }
        (FileFormat::Csv, _) => {
            let mut out = csv::Estimates::new(output, Output::open(&args.io.output)?);
            csv::run_csv(args, &mut out)?;
            out.finish()
        }
    }
}

/// A JSON localize body whose estimates are written as CSV rows: its samples are localised as
/// columns (the same numbers, bit for bit), and the joint fit, one source for the whole
/// survey, is not a row.
fn json_to_csv(args: &LocalizeArgs) -> Result<(), Failure> {
    let mut req = decode_json::<Localize>(&args.io)?;
    if req.joint {
        return Err(Failure::refused(
            "/joint: the joint fit's answer is one source, not one row a sample; write it as \
             JSON (--output-format json)",
        ));
    }
    if req.sample_columns.is_none() {
        req.sample_columns = Some(SampleColumns::from_samples(&req.samples));
        req.samples = Vec::new();
    }
    let ctx = JobContext::new(args.io.limits.limits());
    let answer = codec::answer::<Localize>(req, &ctx).map_err(Failure::problem)?;
    let cols = answer
        .estimate_columns
        .ok_or_else(|| Failure::refused("the localize job answered without estimate columns"))?;
    let mut out = csv::Estimates::new(FileFormat::Csv, Output::open(&args.io.output)?);
    out.push(cols, answer.noise_estimate, answer.warnings, 0)?;
    out.finish()
}

/// Read a whole input (a file or stdin), refusing more than `limit` bytes as the service does.
fn read_limited(input: &str, limit: usize) -> Result<Bytes, Failure> {
    let reader: Box<dyn Read> = if input == "-" {
        Box::new(std::io::stdin().lock())
    } else {
        Box::new(File::open(input).map_err(|e| Failure::io(input, e))?)
    };
    let mut buf = Vec::new();
    let n = reader
        .take(limit as u64 + 1)
        .read_to_end(&mut buf)
        .map_err(|e| Failure::io(input, e))?;
    if n > limit {
        return Err(Failure::problem(JobError::too_large()));
    }
    Ok(Bytes::from(buf))
}
