//! `magtensor targets`: a survey in (the REST body as JSON, or one sample a row as the CSV
//! `localize` reads, with `line` and `time_s` columns), the target list out (the REST answer as
//! JSON, or one target a row as CSV). A CSV survey is read whole: the search needs every line.

use std::io::Write;
use std::path::PathBuf;

use clap::Args;

use super::csv::{
    SampleReader, body_into, noise_flags, number, request_body, samples_and_gradiometer,
};
use super::output::Output;
use super::{Failure, FileFormat, IoArgs, decode_json, run_json};
use crate::codec;
use crate::jobs::JobContext;
use crate::jobs::targets::{Target, Targets, TargetsRequest, TargetsResponse};

/// `magtensor targets` options.
#[derive(Debug, Clone, Args)]
pub struct TargetsArgs {
    #[command(flatten)]
    pub io: IoArgs,
    /// The input's format, json or csv (a .xyz file, Geosoft XYZ, is read as CSV's samples);
    /// by default from --input's extension, json otherwise.
    #[arg(long, value_enum)]
    pub format: Option<FileFormat>,
    /// CSV: the rest of the request, a targets body without samples (gradiometer, noise,
    /// detect_snr, max_targets, min_p_value, background), JSON. The flags below override it.
    #[arg(long)]
    pub request: Option<PathBuf>,
    /// CSV: the gradiometer's half baseline h, m (needed without --request).
    #[arg(long)]
    pub half_baseline_m: Option<f64>,
    /// CSV: reading noise σ, nT (needed here or in --request: it sets the detection floor).
    #[arg(long)]
    pub sigma_nt: Option<f64>,
    /// CSV: the noise model's common-mode σ_c, nT per axis (with --sigma-nt).
    #[arg(long)]
    pub sigma_common_nt: Option<f64>,
    /// CSV: the noise model's attitude error σ_att, degrees per axis (with --sigma-nt).
    #[arg(long)]
    pub attitude_sigma_deg: Option<f64>,
    /// CSV: the reported positions' error σ, m, as east,north,up (a GNSS's: 0.02,0.02,0.03):
    /// marginalised in every fit.
    #[arg(long, value_delimiter = ',', value_name = "E,N,U")]
    pub position_sigma_m: Option<Vec<f64>>,
    /// CSV: that error's correlation time, s (the CSV needs its time_s column).
    #[arg(long)]
    pub position_correlation_s: Option<f64>,
    /// CSV: σ of a heading bias constant over the survey, degrees.
    #[arg(long)]
    pub heading_bias_sigma_deg: Option<f64>,
    /// CSV: the detection ratio, amplitude over noise floor (default 6).
    #[arg(long)]
    pub detect_snr: Option<f64>,
    /// CSV: the false candidates accepted over the survey; sets the detection ratio instead of
    /// --detect-snr.
    #[arg(long)]
    pub false_alarms: Option<f64>,
    /// CSV: the most targets the list holds (default 1000).
    #[arg(long)]
    pub max_targets: Option<u32>,
    /// CSV: the readings were taken this many seconds before their time_s (the CSV needs its
    /// time_s column): each sample moved back along its line by the line's speed.
    #[arg(long, conflicts_with = "estimate_lag", allow_negative_numbers = true)]
    pub lag_s: Option<f64>,
    /// CSV: estimate one lag for the survey with its targets (lines flown both ways); the
    /// summary gives it with its standard error.
    #[arg(long)]
    pub estimate_lag: bool,
    /// CSV: the CRS of the positions: local (the default), EPSG:4326 (columns x, y, z are
    /// latitude, longitude, height) or a WGS 84 UTM zone, EPSG:326zz or EPSG:327zz (easting,
    /// northing, height). Each target then has its easting, northing, latitude and longitude.
    #[arg(long)]
    pub crs: Option<String>,
    /// CSV: the sensors' height above the ground, m: each target then has its depth below
    /// the ground.
    #[arg(long)]
    pub sensor_height_m: Option<f64>,
}

impl super::CliJob for Targets {
    type Args = TargetsArgs;
    const ABOUT: &'static str = "Make a target list of a survey: a REST request body (JSON) or \
                                 one sample a row (CSV) in, the target list (JSON, or one \
                                 target a row) out";
    fn run(args: &TargetsArgs) -> Result<(), Failure> {
        run_targets(args)
    }
}

/// `magtensor targets`: the list as JSON (the REST answer) or CSV (one target a row).
pub fn run_targets(args: &TargetsArgs) -> Result<(), Failure> {
    let input = args
        .format
        .or_else(|| FileFormat::of_path(&args.io.input))
        .unwrap_or(FileFormat::Json);
    let written = match args.io.extension().as_deref() {
        _ if args.io.output_format.is_some() => None,
        Some("geojson") => Some(crate::jobs::picture::GEOJSON),
        Some("svg") => Some(crate::jobs::picture::SVG),
        _ => None,
    };
    let output = match written {
        Some(_) => FileFormat::Json,
        None => args
            .io
            .output_format(input, ".json, .csv, .geojson or .svg")?,
    };
    let ctx = JobContext::new(args.io.limits.limits());
    // The request, kept for the picture.
    let mut kept: Option<TargetsRequest> = None;
    let answer = match input {
        FileFormat::Json => {
            let flags = args.request.is_some()
                || args.half_baseline_m.is_some()
                || args.sigma_nt.is_some()
                || args.sigma_common_nt.is_some()
                || args.attitude_sigma_deg.is_some()
                || args.detect_snr.is_some()
                || args.false_alarms.is_some()
                || args.max_targets.is_some()
                || args.position_sigma_m.is_some()
                || args.position_correlation_s.is_some()
                || args.heading_bias_sigma_deg.is_some()
                || args.lag_s.is_some()
                || args.estimate_lag
                || args.crs.is_some()
                || args.sensor_height_m.is_some();
            if flags {
                return Err(Failure::refused(
                    "--request, --half-baseline-m, --sigma-nt, --sigma-common-nt, \
                     --attitude-sigma-deg, --position-sigma-m, --position-correlation-s, \
                     --heading-bias-sigma-deg, --detect-snr, --false-alarms, --max-targets, \
                     --lag-s, --estimate-lag, --crs and --sensor-height-m are for CSV input; a \
                     JSON body holds them itself",
                ));
            }
            if output == FileFormat::Json && written.is_none() {
                return run_json::<Targets>(&args.io);
            }
            let req = decode_json::<Targets>(&args.io)?;
            if written == Some(crate::jobs::picture::SVG) {
                kept = Some(req.clone());
            }
            codec::answer::<Targets>(req, &ctx).map_err(Failure::problem)?
        }
        FileFormat::Csv => {
            args.io
                .limits
                .validate()
                .map_err(|e| Failure::refused(format!("limits: {e}")))?;
            let mut req = template(args)?;
            let mut reader = SampleReader::open(&args.io.input)?;
            let (columns, lines) = reader.next_chunk(usize::MAX)?.ok_or_else(|| {
                Failure::refused(format!("{}: no samples after the header", args.io.input))
            })?;
            req.sample_columns = Some(columns);
            if written == Some(crate::jobs::picture::SVG) {
                kept = Some(req.clone());
            }
            codec::answer::<Targets>(req, &ctx).map_err(|e| reader.failure(&lines, e))?
        }
    };
    if let Some(media) = written {
        if media == crate::jobs::picture::GEOJSON && answer.summary.crs.is_none() {
            return Err(Failure::refused(format!(
                "--output {}: GeoJSON needs the survey's place on the Earth: give the CRS of \
                 its positions (--crs EPSG:4326 or a UTM zone such as EPSG:32633, or crs in a \
                 JSON body)",
                args.io.output
            )));
        }
        let document = match &kept {
            Some(req) => crate::jobs::targets::picture::targets(req, &answer),
            None => crate::jobs::targets::geojson::feature_collection(&answer),
        }
        .map_err(Failure::problem)?;
        let mut out = Output::open(&args.io.output)?;
        out.write_all(document.as_bytes())
            .map_err(|e| out.error(e))?;
        return out.finish();
    }
    let mut out = Output::open(&args.io.output)?;
    match output {
        FileFormat::Json => {
            let body = serde_json::to_vec(&answer)
                .map_err(|e| Failure::refused(format!("encoding the answer: {e}")))?;
            out.write_all(&body).map_err(|e| out.error(e))?;
            if out.is_stdout() {
                out.write_all(b"\n").map_err(|e| out.error(e))?;
            }
        }
        FileFormat::Csv => write_targets(&answer, &mut out)?,
    }
    out.finish()
}

/// The navigation flags into the body's noise model (a `sigma_nt` shorthand made a model).
fn navigation_flags(
    body: &mut serde_json::Map<String, serde_json::Value>,
    args: &TargetsArgs,
) -> Result<(), Failure> {
    let position = match &args.position_sigma_m {
        Some(v) => Some(Failure::three("--position-sigma-m", "east,north,up", v)?),
        None => None,
    };
    let flags = [
        ("position_sigma_m", position.map(|v| serde_json::json!(v))),
        (
            "position_correlation_s",
            args.position_correlation_s.map(|v| serde_json::json!(v)),
        ),
        (
            "heading_bias_sigma_deg",
            args.heading_bias_sigma_deg.map(|v| serde_json::json!(v)),
        ),
    ];
    if flags.iter().all(|(_, v)| v.is_none()) {
        return Ok(());
    }
    if let Some(s) = body.remove("sigma_nt") {
        body.insert("noise".into(), serde_json::json!({ "sigma_nt": s }));
    }
    let Some(serde_json::Value::Object(noise)) = body.get_mut("noise") else {
        return Err(Failure::refused(
            "--position-sigma-m, --position-correlation-s and --heading-bias-sigma-deg are terms \
             of a noise model: give --sigma-nt too (or a noise model in --request)",
        ));
    };
    for (name, value) in flags {
        if let Some(v) = value {
            noise.insert(name.into(), v);
        }
    }
    Ok(())
}

/// The CSV form's request: `--request`'s body and the flags.
fn template(args: &TargetsArgs) -> Result<TargetsRequest, Failure> {
    let mut body = request_body(&args.request)?;
    let from = |what: &str| match &args.request {
        Some(p) => format!("--request {}: {what}", p.display()),
        None => what.to_string(),
    };
    samples_and_gradiometer(&mut body, args.half_baseline_m, &from)?;
    noise_flags(
        &mut body,
        args.sigma_nt,
        args.sigma_common_nt,
        args.attitude_sigma_deg,
    )?;
    navigation_flags(&mut body, args)?;
    if let Some(s) = args.detect_snr {
        body.insert("detect_snr".into(), serde_json::json!(s));
    }
    if let Some(f) = args.false_alarms {
        body.insert("false_alarms".into(), serde_json::json!(f));
    }
    if let Some(m) = args.max_targets {
        body.insert("max_targets".into(), serde_json::json!(m));
    }
    if let Some(lag) = args.lag_s {
        body.insert(
            "lag".into(),
            serde_json::json!({"mode": "known", "lag_s": lag}),
        );
    }
    if args.estimate_lag {
        body.insert("lag".into(), serde_json::json!({"mode": "estimate"}));
    }
    if let Some(crs) = &args.crs {
        body.insert("crs".into(), serde_json::json!(crs));
    }
    if let Some(h) = args.sensor_height_m {
        body.insert("sensor_height_m".into(), serde_json::json!(h));
    }
    body_into(body, from)
}

/// The columns of a target row.
pub const TARGET_HEADER: [&str; 50] = [
    "id",
    "status",
    "source_x_m",
    "source_y_m",
    "source_z_m",
    "depth_below_sensors_m",
    "moment_x_am2",
    "moment_y_am2",
    "moment_z_am2",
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
    "snr",
    "model_snr",
    "chi2",
    "dof",
    "p_value",
    "samples",
    "lines",
    "iterations",
    "group",
    "own_chi2",
    "own_dof",
    "own_p_value",
    "own_samples",
    "depth_below_ground_m",
    "depth_below_ground_std_m",
    "moment_magnitude_am2",
    "moment_magnitude_std_am2",
    "moment_inclination_deg",
    "moment_inclination_std_deg",
    "moment_declination_deg",
    "moment_declination_std_deg",
    "remanence_angle_deg",
    "remanence_angle_std_deg",
    "sphere_radius_m",
    "sphere_radius_std_m",
    "ambient_x_nt",
    "ambient_y_nt",
    "ambient_z_nt",
    "message",
];

/// One target a row, in the list's order: the JSON answer's numbers, each written so that it
/// reads back to the same double (an absent value is an empty cell).
fn write_targets(answer: &TargetsResponse, out: &mut Output) -> Result<(), Failure> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let fail = |e: csv::Error| Failure::refused(format!("writing CSV: {e}"));
    w.write_record(TARGET_HEADER).map_err(fail)?;
    let mut buf = String::new();
    for t in &answer.targets {
        let mut row: Vec<String> = vec![t.id.to_string(), t.status.as_str().to_string()];
        let mut put = |v: f64| row.push(number(&mut buf, v).to_string());
        for v in numbers(t) {
            put(v);
        }
        row.push(t.message.clone().unwrap_or_default());
        w.write_record(&row).map_err(fail)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| Failure::refused(format!("writing CSV: {e}")))?;
    out.write_all(&bytes).map_err(|e| out.error(e))
}

/// A target's numbers in the order of [`TARGET_HEADER`] after `status` (NaN for one absent).
fn numbers(t: &Target) -> Vec<f64> {
    let s = &t.source;
    let three = |v: Option<[f64; 3]>| v.unwrap_or([f64::NAN; 3]);
    let cov = s.position_covariance_m2.unwrap_or([[f64::NAN; 3]; 3]);
    let d = &t.diagnostics;
    let mut v = Vec::with_capacity(TARGET_HEADER.len());
    v.extend(s.source_position_m);
    v.push(t.depth_below_sensors_m);
    v.extend(s.moment_am2);
    v.extend(three(s.position_std_m));
    v.extend(three(s.moment_std_am2));
    v.extend([
        cov[0][0], cov[0][1], cov[0][2], cov[1][1], cov[1][2], cov[2][2],
    ]);
    v.extend([
        t.snr,
        t.model_snr,
        d.fit.chi2.unwrap_or(f64::NAN),
        d.fit.dof.map_or(f64::NAN, f64::from),
        d.fit.p_value.unwrap_or(f64::NAN),
        d.samples as f64,
        d.lines as f64,
        f64::from(d.iterations),
        f64::from(t.group),
        t.own.fit.chi2.unwrap_or(f64::NAN),
        t.own.fit.dof.map_or(f64::NAN, f64::from),
        t.own.fit.p_value.unwrap_or(f64::NAN),
        t.own.samples as f64,
    ]);
    let o = &t.object;
    let or_nan = |x: Option<f64>| x.unwrap_or(f64::NAN);
    v.extend([
        or_nan(o.depth_below_ground_m),
        or_nan(o.depth_below_ground_std_m),
        o.moment_magnitude_am2,
        or_nan(o.moment_magnitude_std_am2),
        o.moment_inclination_deg,
        or_nan(o.moment_inclination_std_deg),
        or_nan(o.moment_declination_deg),
        or_nan(o.moment_declination_std_deg),
        or_nan(o.remanence_angle_deg),
        or_nan(o.remanence_angle_std_deg),
        or_nan(o.sphere_radius_m),
        or_nan(o.sphere_radius_std_m),
    ]);
    v.extend(o.ambient_field_nt);
    v
}
