//! `magtensor reproduce`: the paper's simulations (Yan, Ma & Liu 2020, §4) run through our core,
//! side by side with the paper's published numbers — Table 1 (Δh estimates at two stations) and
//! the summaries of Fig 4a, Fig 4b and Fig 6 — each noise-free and with σ = 1 pT at a fixed
//! seed. Where our numbers differ from the paper's, the report says so and why.

mod notes;
pub use notes::notes;

use serde::Serialize;

use crate::jobs::simulate::Summary;

use crate::physics::calibration::{paper_headings, rotation_dataset};
use crate::physics::euler::{FirstOrderCorrection, OffsetHandling, localize_euler};
use crate::physics::inversion::{BackgroundMode, fit_joint, localize_nonlinear};
use crate::physics::{
    CalibrationModel, CrossGradiometer, Dipole, FieldModel, Noise, PhysicsError, Pose, Vec3,
    calibrate_blind, calibrate_known_source, line_stations, simulate,
};

/// The paper's Table 1: preset Δh and the published estimates at (20, 20, 100) m and
/// (−300, 20, 100) m.
pub const TABLE1_PRESET: [f64; 8] = [0.001, 0.002, 0.003, 0.004, 0.005, 0.007, 0.008, 0.01];
pub const TABLE1_PAPER_NEAR: [f64; 8] = [
    0.0007, 0.0017, 0.0027, 0.0036, 0.0045, 0.0062, 0.0071, 0.0089,
];
pub const TABLE1_PAPER_FAR: [f64; 8] = [
    0.001, 0.0019, 0.0029, 0.0039, 0.0049, 0.0068, 0.0077, 0.0096,
];
/// σ of the noisy runs: the paper's "precision of 1 pT", in T.
pub const SIGMA: f64 = 1e-12;
/// The fixed seed of the noisy runs.
pub const SEED: u64 = 2020;
/// h = 0.5 m.
pub const HALF_BASELINE: f64 = 0.5;

/// The paper's target: at the origin, M = (4.5e7, 1e5, 1e6) A·m².
pub fn paper_source() -> Dipole {
    Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6))
}

/// The §4.1 line: 100 stations from (−300, 20, 100) to (300, 20, 100) m, heading 0.
pub fn paper_line() -> Vec<Pose> {
    line_stations(
        Vec3::new(-300.0, 20.0, 100.0),
        Vec3::new(300.0, 20.0, 100.0),
        100,
        0.0,
    )
    .unwrap_or_default()
}

#[derive(Debug, Clone, Serialize)]
pub struct Table1Row {
    pub preset_m: f64,
    pub paper_m: f64,
    pub linearized_m: f64,
    pub exact_m: f64,
    pub blind_m: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Table1Station {
    pub station_m: [f64; 3],
    pub noise_free: Vec<Table1Row>,
    pub sigma_1pt: Vec<Table1Row>,
}

/// Max and median location and moment errors over a line: the same summary `simulate` gives.
pub type ErrorSummary = crate::jobs::simulate::Summary;

#[derive(Debug, Clone, Serialize)]
pub struct FigureSummary {
    /// Stable name of the row: fig4a, fig4b, fig6_paper_sign, fig6_paper_delta_h,
    /// fig6_linearized, fig6_exact, nonlinear, joint.
    pub key: &'static str,
    pub figure: &'static str,
    pub what: String,
    pub paper: &'static str,
    pub noise_free: ErrorSummary,
    pub sigma_1pt: ErrorSummary,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub sigma_t: f64,
    pub seed: u64,
    pub table1: Vec<Table1Station>,
    pub figures: Vec<FigureSummary>,
    /// Δh estimated at (20, 20, 100) m with σ = 1 pT, by each model: what Fig 6 corrects with.
    pub fig6_delta_h_m: Fig6DeltaH,
    /// Beyond the paper: a misaligned sensor, and the calibrations that see it.
    pub instrument: Instrument,
    pub notes: Vec<String>,
}

/// Beyond the paper: sensor 1 misaligned by [`MISALIGNMENT_DEG`] about its z axis, in the
/// Earth's field [`EARTH_FIELD_NT`], at the paper's near station with Δh = 0.005 m and
/// σ = 1 pT. The paper's Δh-only fit (both row-1 models) folds the misalignment into Δh; the
/// array calibration (24 attitudes within ±60° of tilt in the same uniform field, far from the
/// source) followed by the offsets fit (the paper's 12 headings at the station, the fitted
/// response applied) recovers Δh.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Instrument {
    pub misalignment_deg: f64,
    pub true_delta_h_m: f64,
    /// The paper's fit on the misaligned instrument's readings.
    pub delta_h_linearized_m: f64,
    pub delta_h_exact_m: f64,
    /// Array calibration: the largest error of a gain entry, and of a bias (nT).
    pub array_gain_error: f64,
    pub array_bias_error_nt: f64,
    /// Offsets fit after it: δ_1x, its standard error, and the largest error of any of the
    /// twelve offset numbers (m).
    pub offsets_delta_h_m: f64,
    pub offsets_delta_h_std_m: f64,
    pub offsets_max_error_m: f64,
}

/// The misalignment of sensor 1, degrees about its z axis.
pub const MISALIGNMENT_DEG: f64 = 0.05;
/// The uniform (Earth's) field of the beyond-the-paper section, nT, world.
pub const EARTH_FIELD_NT: [f64; 3] = [2.0e4, -3.0e3, 4.5e4];

fn instrument() -> Result<Instrument, PhysicsError> {
    use crate::physics::array::calibrate_array_known_field;
    use crate::physics::calibration::Rotation;
    use crate::physics::gradiometer::SensorResponse;
    use crate::physics::offsets::calibrate_offsets;
    let dh = 0.005;
    let a = MISALIGNMENT_DEG.to_radians();
    let mut gains = [crate::physics::Mat3::identity(); 4];
    gains[0] = *nalgebra::Rotation3::from_axis_angle(&Vec3::z_axis(), a).matrix();
    let response = SensorResponse::new(gains, [Vec3::zeros(); 4])
        .map_err(|_| PhysicsError::BadStart("the misaligned response"))?;
    let real = CrossGradiometer::with_delta_h(HALF_BASELINE, dh)?.with_response(Some(response));
    let earth = Vec3::from(EARTH_FIELD_NT) * 1e-9;
    let centre = Vec3::new(20.0, 20.0, 100.0);
    let scene = FieldModel {
        dipoles: vec![paper_source()],
        background: earth,
    };
    let noise = |seed| Some(Noise { sigma: SIGMA, seed });
    let data = rotation_dataset(&real, &scene, &centre, &paper_headings(), noise(SEED))?;
    let fit = |m| calibrate_known_source(HALF_BASELINE, &centre, &data, &paper_source(), m);
    let delta_h_linearized_m = fit(CalibrationModel::Linearized)?.delta_h;
    let delta_h_exact_m = fit(CalibrationModel::Exact)?.delta_h;
    // The array calibration: the uniform field alone, 24 tilted attitudes.
    let uniform = FieldModel {
        dipoles: vec![],
        background: earth,
    };
    let poses: Vec<Pose> = (0..24)
        .map(|i| {
            let t = i as f64;
            Pose::with_attitude(
                Vec3::zeros(),
                [60.0 * (0.77 * t).sin(), 60.0 * (1.31 * t).cos(), 15.0 * t],
            )
        })
        .collect();
    let readings = simulate(&real, &uniform, &poses, noise(SEED + 1))?;
    let fields: Vec<Vec3> = poses
        .iter()
        .map(|p| p.rotation().transpose() * earth)
        .collect();
    let array = calibrate_array_known_field(&fields, &readings)
        .map_err(|_| PhysicsError::BadStart("the array calibration failed"))?;
    let array_gain_error = (0..4)
        .map(|k| (array.gains[k] - gains[k]).abs().max())
        .fold(0.0, f64::max);
    let array_bias_error_nt = array
        .biases
        .iter()
        .map(|b| b.abs().max())
        .fold(0.0, f64::max)
        * 1e9;
    let fitted = SensorResponse::new(array.gains, array.biases)
        .map_err(|_| PhysicsError::BadStart("the fitted response"))?;
    let calibrated = CrossGradiometer::nominal(HALF_BASELINE)?.with_response(Some(fitted));
    let rotations: Vec<Rotation> = data.to_vec();
    let off = calibrate_offsets(
        &calibrated,
        &centre,
        &rotations,
        Some(&paper_source()),
        &earth,
    )?;
    let d = off
        .offsets
        .ok_or(PhysicsError::BadStart("the offsets are undetermined"))?;
    let std = off
        .offsets_std
        .ok_or(PhysicsError::BadStart("the offsets are undetermined"))?;
    let truth = real.offsets();
    let offsets_max_error_m = (0..4)
        .map(|k| (d[k] - truth[k]).abs().max())
        .fold(0.0, f64::max);
    Ok(Instrument {
        misalignment_deg: MISALIGNMENT_DEG,
        true_delta_h_m: dh,
        delta_h_linearized_m,
        delta_h_exact_m,
        array_gain_error,
        array_bias_error_nt,
        offsets_delta_h_m: d[0].x,
        offsets_delta_h_std_m: std[0].x,
        offsets_max_error_m,
    })
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Fig6DeltaH {
    pub paper: f64,
    pub linearized: f64,
    pub exact: f64,
}

fn table1_station(centre: Vec3, paper: &[f64; 8]) -> Result<Table1Station, PhysicsError> {
    let model = FieldModel::single(paper_source());
    let run = |noise: Option<Noise>| -> Result<Vec<Table1Row>, PhysicsError> {
        TABLE1_PRESET
            .iter()
            .zip(paper)
            .enumerate()
            .map(|(i, (&dh, &paper_m))| {
                let g = CrossGradiometer::with_delta_h(HALF_BASELINE, dh)?;
                let noise = noise.map(|n| Noise {
                    seed: n.seed + i as u64,
                    ..n
                });
                let data = rotation_dataset(&g, &model, &centre, &paper_headings(), noise)?;
                let fit =
                    |m| calibrate_known_source(HALF_BASELINE, &centre, &data, &paper_source(), m);
                Ok(Table1Row {
                    preset_m: dh,
                    paper_m,
                    linearized_m: fit(CalibrationModel::Linearized)?.delta_h,
                    exact_m: fit(CalibrationModel::Exact)?.delta_h,
                    blind_m: calibrate_blind(HALF_BASELINE, &centre, &data, &Vec3::zeros())?
                        .calibration
                        .delta_h,
                })
            })
            .collect()
    };
    Ok(Table1Station {
        station_m: centre.into(),
        noise_free: run(None)?,
        sigma_1pt: run(Some(Noise {
            sigma: SIGMA,
            seed: SEED,
        }))?,
    })
}

/// How the line is localised for one figure.
#[derive(Clone, Copy)]
enum Method {
    /// Euler with the nominal geometry.
    Nominal,
    /// Euler with the first-order correction of this Δh.
    Corrected(f64),
    /// Per-sample nonlinear fit with the true offsets.
    Nonlinear,
    /// Joint fit of one source to the whole line with the true offsets.
    Joint,
}

/// Location and moment errors (m, A·m²) at each station of the paper's line, in order; None
/// where the method gives no estimate. The joint fit gives one pair for the whole line.
fn line_error_series(
    true_dh: f64,
    method: Method,
    noise: Option<Noise>,
) -> Result<Vec<Option<(f64, f64)>>, PhysicsError> {
    let src = paper_source();
    let model = FieldModel::single(src);
    let real = CrossGradiometer::with_delta_h(HALF_BASELINE, true_dh)?;
    let stations = paper_line();
    let readings = simulate(&real, &model, &stations, noise)?;
    let zero = Vec3::zeros();
    Ok(match method {
        Method::Joint => {
            let fit = fit_joint(
                &real,
                &stations,
                &readings,
                BackgroundMode::Known(zero),
                None,
                None,
            )?;
            vec![Some((
                (fit.source.position - src.position).norm(),
                (fit.source.moment - src.moment).norm(),
            ))]
        }
        Method::Nonlinear => {
            let corr = FirstOrderCorrection::new(&real)?;
            stations
                .iter()
                .zip(&readings)
                .map(|(p, r)| localize_nonlinear(&real, &corr, p, r, &zero, None).ok())
                .map(|fit| {
                    fit.map(|(_, f)| {
                        (
                            (f.source.position - src.position).norm(),
                            (f.source.moment - src.moment).norm(),
                        )
                    })
                })
                .collect()
        }
        Method::Nominal | Method::Corrected(_) => {
            let dh = if let Method::Corrected(d) = method {
                d
            } else {
                0.0
            };
            let used = CrossGradiometer::with_delta_h(HALF_BASELINE, dh)?;
            let corr = FirstOrderCorrection::new(&used)?;
            let handling = if matches!(method, Method::Nominal) {
                OffsetHandling::Ignore
            } else {
                OffsetHandling::FirstOrder(&corr)
            };
            stations
                .iter()
                .zip(&readings)
                .map(|(p, r)| localize_euler(&used, p, r, &zero, handling).ok())
                .map(|e| {
                    e.map(|e| {
                        let err = e.error_against(&src);
                        (err.location_norm(), err.moment_norm())
                    })
                })
                .collect()
        }
    })
}

fn line_errors(
    true_dh: f64,
    method: Method,
    noise: Option<Noise>,
) -> Result<ErrorSummary, PhysicsError> {
    let errs: Vec<(f64, f64)> = line_error_series(true_dh, method, noise)?
        .into_iter()
        .flatten()
        .collect();
    Summary::from_errors(&errs).ok_or(PhysicsError::NoSamples)
}

fn figure(
    key: &'static str,
    figure: &'static str,
    what: String,
    paper: &'static str,
    true_dh: f64,
    method: Method,
) -> Result<FigureSummary, PhysicsError> {
    Ok(FigureSummary {
        key,
        figure,
        what,
        paper,
        noise_free: line_errors(true_dh, method, None)?,
        sigma_1pt: line_errors(
            true_dh,
            method,
            Some(Noise {
                sigma: SIGMA,
                seed: SEED,
            }),
        )?,
    })
}

/// Run every simulation of the report.
pub fn run() -> Result<Report, PhysicsError> {
    let near = Vec3::new(20.0, 20.0, 100.0);
    let far = Vec3::new(-300.0, 20.0, 100.0);
    let table1 = vec![
        table1_station(near, &TABLE1_PAPER_NEAR)?,
        table1_station(far, &TABLE1_PAPER_FAR)?,
    ];
    // Fig 6 corrects the line with the Δh = 0.005 m estimate from the near station (noisy).
    let row5 = &table1[0].sigma_1pt[4];
    let fig6 = Fig6DeltaH {
        paper: row5.paper_m,
        linearized: row5.linearized_m,
        exact: row5.exact_m,
    };
    let figures = vec![
        figure(
            "fig4a",
            "4a",
            "Euler, Δh = 0".into(),
            "location < 0.2 m, moment < 5e4 A·m²",
            0.0,
            Method::Nominal,
        )?,
        figure(
            "fig4b",
            "4b",
            "Euler, Δh = 0.005 m, nominal geometry".into(),
            "location up to 2 m, moment up to 6e5 A·m²",
            0.005,
            Method::Nominal,
        )?,
        figure(
            "fig6_paper_sign",
            "6",
            format!(
                "Eq 17 with the paper's sign (as −Δh), paper's Δh = {}",
                fig6.paper
            ),
            "about Fig 4a's errors",
            0.005,
            Method::Corrected(-fig6.paper),
        )?,
        figure(
            "fig6_paper_delta_h",
            "6",
            format!("Eq 17, sign fixed, with the paper's Δh = {}", fig6.paper),
            "-",
            0.005,
            Method::Corrected(fig6.paper),
        )?,
        figure(
            "fig6_linearized",
            "6",
            format!(
                "Eq 17, sign fixed, with our linearized Δh = {:.6}",
                fig6.linearized
            ),
            "-",
            0.005,
            Method::Corrected(fig6.linearized),
        )?,
        figure(
            "fig6_exact",
            "6",
            format!("Eq 17, sign fixed, with our exact Δh = {:.6}", fig6.exact),
            "-",
            0.005,
            Method::Corrected(fig6.exact),
        )?,
        figure(
            "nonlinear",
            "ours",
            "Nonlinear per-sample fit with the true offsets".into(),
            "-",
            0.005,
            Method::Nonlinear,
        )?,
        figure(
            "joint",
            "ours",
            "Joint fit of one source to the whole line".into(),
            "-",
            0.005,
            Method::Joint,
        )?,
    ];
    let instrument = instrument()?;
    let notes = notes(&table1, &figures);
    Ok(Report {
        sigma_t: SIGMA,
        seed: SEED,
        table1,
        figures,
        fig6_delta_h_m: fig6,
        instrument,
        notes,
    })
}

/// The beyond-the-paper section in a sentence, numbers from the report.
pub fn instrument_text(i: &Instrument) -> String {
    let earth = Vec3::from(EARTH_FIELD_NT).norm();
    format!(
        "Sensor 1 misaligned by {}° about its z axis, in the Earth's field ({:.0} nT), reads up to {:.0} nT wrong; at (20, 20, 100) m with Δh = {} m and σ = 1 pT the paper's Δh-only fit takes that for an offset: Δh = {:.5} m (Eq 7) or {:.5} m (exact model). The array calibration (24 attitudes within ±60° of tilt in the same field, no source, σ = 1 pT) finds every gain entry to {:.1e} and every bias to {:.1e} nT; the offsets fit after it (the paper's 12 headings, the fitted response applied) gives Δh = {:.6} ± {:.1e} m, and every one of the twelve offset numbers within {:.1e} m.",
        i.misalignment_deg,
        earth,
        i.misalignment_deg.to_radians() * earth,
        i.true_delta_h_m,
        i.delta_h_linearized_m,
        i.delta_h_exact_m,
        i.array_gain_error,
        i.array_bias_error_nt,
        i.offsets_delta_h_m,
        i.offsets_delta_h_std_m,
        i.offsets_max_error_m,
    )
}

/// The report as aligned text.
pub fn render_text(r: &Report) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "magtensor reproduce — Yan, Ma & Liu, Sensors 2020, 20, 1290, §4"
    );
    let _ = writeln!(
        s,
        "target at the origin, M = (4.5e7, 1e5, 1e6) A·m², h = 0.5 m, 12 headings every 30°; noisy runs σ = {} pT, seed {}",
        r.sigma_t * 1e12,
        r.seed
    );
    for st in &r.table1 {
        for (label, rows) in [("noise-free", &st.noise_free), ("σ = 1 pT", &st.sigma_1pt)] {
            let _ = writeln!(
                s,
                "\nTable 1 at ({}, {}, {}) m, {label}: estimated Δh (m)",
                st.station_m[0], st.station_m[1], st.station_m[2]
            );
            let _ = writeln!(
                s,
                "{:>8} {:>8} {:>12} {:>12} {:>12}   {:>9} {:>9} {:>9}",
                "preset",
                "paper",
                "linearized",
                "exact",
                "blind",
                "err lin",
                "err exact",
                "err blind"
            );
            for row in rows.iter() {
                let _ = writeln!(
                    s,
                    "{:>8} {:>8} {:>12.7} {:>12.7} {:>12.7}   {:>9.1e} {:>9.1e} {:>9.1e}",
                    row.preset_m,
                    row.paper_m,
                    row.linearized_m,
                    row.exact_m,
                    row.blind_m,
                    (row.linearized_m - row.preset_m).abs(),
                    (row.exact_m - row.preset_m).abs(),
                    (row.blind_m - row.preset_m).abs()
                );
            }
        }
    }
    let _ = writeln!(
        s,
        "\nThe §4.1 line, 100 stations from (−300, 20, 100) to (300, 20, 100) m: location (m) and moment (A·m²) errors"
    );
    let _ = writeln!(
        s,
        "{:<4} {:<70} {:>9} {:>9} {:>9} {:>9} | {:>9} {:>9} {:>9} {:>9}",
        "fig",
        "what",
        "max loc",
        "med loc",
        "max mom",
        "med mom",
        "max loc",
        "med loc",
        "max mom",
        "med mom"
    );
    let _ = writeln!(
        s,
        "{:<4} {:<70} {:^39} | {:^39}",
        "", "", "noise-free", "σ = 1 pT"
    );
    for f in &r.figures {
        let a = &f.noise_free;
        let b = &f.sigma_1pt;
        let _ = writeln!(
            s,
            "{:<4} {:<70} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} | {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e}",
            f.figure,
            f.what,
            a.max_location_error_m,
            a.median_location_error_m,
            a.max_moment_error_am2,
            a.median_moment_error_am2,
            b.max_location_error_m,
            b.median_location_error_m,
            b.max_moment_error_am2,
            b.median_moment_error_am2
        );
        if f.paper != "-" {
            let _ = writeln!(s, "{:<4}   paper: {}", "", f.paper);
        }
    }
    let _ = writeln!(s, "\nBeyond the paper, the instrument as it is:");
    let _ = writeln!(s, "- {}", instrument_text(&r.instrument));
    let _ = writeln!(s, "\nWhere we differ from the paper, and why:");
    for note in &r.notes {
        let _ = writeln!(s, "- {note}");
    }
    s
}

/// The paper's figures beside ours, as SVG documents named `fig4a.svg`, `fig4b.svg`,
/// `fig5.svg` and `fig6.svg`: our curves along the §4.1 line (x of the station, m), with the
/// bounds the paper's text states drawn as dashed levels (the paper publishes no data).
///
/// - Fig 4a / 4b: Euler's location error (m) and moment error (A·m²), noise-free and with
///   σ = 1 pT, Δh = 0 / 0.005 m, the nominal geometry.
/// - Fig 5: (a) the location error of Δh = 0.005 m, Euler noise-free against its first-order
///   prediction (Eq 8–10); (b) the tensor error ‖ΔG‖ (Frobenius, nT/m) the offset makes,
///   beside ‖G‖ Δh/2h (Eq 12) and ‖G‖; (c) their ratio ‖ΔG‖/‖G‖ against Δh/2h = 0.5 %.
/// - Fig 6: the line corrected with Eq 17 — as printed (the paper's sign) and with the sign
///   fixed, with our exact Δh — and our nonlinear fit with the offset, against the uncorrected
///   Fig 4b; noise-free.
pub fn plots(report: &Report) -> Result<Vec<(&'static str, String)>, String> {
    use crate::plots::{Panel, Series, Style, figure};
    let e = |e: PhysicsError| e.to_string();
    let xs: Vec<f64> = paper_line().iter().map(|p| p.centre.x).collect();
    let (x0, x1) = (xs[0], xs[xs.len() - 1]);
    let pick = |v: &[Option<(f64, f64)>], moment: bool| -> Vec<(f64, f64)> {
        xs.iter()
            .zip(v)
            .filter_map(|(&x, e)| e.map(|(l, m)| (x, if moment { m } else { l })))
            .collect()
    };
    let noisy = Some(Noise {
        sigma: SIGMA,
        seed: SEED,
    });
    let x_label = "station x along the line (m)";

    let errors_figure = |title: &str, dh: f64, paper_loc: (f64, &str), paper_mom: (f64, &str)| {
        let clean = line_error_series(dh, Method::Nominal, None).map_err(e)?;
        let noise = line_error_series(dh, Method::Nominal, noisy).map_err(e)?;
        let loc = Panel::new("Location error", x_label, "location error (m)")
            .log()
            .with(Series::new(
                "ours, noise-free",
                pick(&clean, false),
                Style::Line,
                0,
            ))
            .with(Series::new(
                "ours, σ = 1 pT",
                pick(&noise, false),
                Style::Line,
                1,
            ))
            .with(Series::level(paper_loc.1, paper_loc.0, x0, x1, 6));
        let mom = Panel::new("Moment error", x_label, "moment error (A·m²)")
            .log()
            .with(Series::new(
                "ours, noise-free",
                pick(&clean, true),
                Style::Line,
                0,
            ))
            .with(Series::new(
                "ours, σ = 1 pT",
                pick(&noise, true),
                Style::Line,
                1,
            ))
            .with(Series::level(paper_mom.1, paper_mom.0, x0, x1, 6));
        figure(title, &[loc, mom], 2).map_err(|e| e.to_string())
    };
    let fig4a = errors_figure(
        "Fig 4a: Euler along the line, no position error (Δh = 0)",
        0.0,
        (0.2, "paper: location < 0.2 m"),
        (5e4, "paper: moment < 5×10⁴ A·m²"),
    )?;
    let fig4b = errors_figure(
        "Fig 4b: Euler along the line, Δh = 0.005 m, nominal geometry",
        0.005,
        (2.0, "paper: location up to 2 m"),
        (6e5, "paper: moment up to 6e5 A·m²"),
    )?;

    // Fig 5: the first-order analysis of Δh = 0.005 m.
    let dh = FIG5_DELTA_H;
    let clean = line_error_series(dh, Method::Nominal, None).map_err(e)?;
    let Fig5 {
        predicted,
        delta_g,
        simplified,
        g_norm,
        ratio_percent: ratio,
    } = fig5().map_err(e)?;
    let a = Panel::new(
        "(a) location error of the offset",
        x_label,
        "location error (m)",
    )
    .log()
    .with(Series::new(
        "Euler, noise-free",
        pick(&clean, false),
        Style::Line,
        0,
    ))
    .with(Series::new(
        "first-order prediction (Eq 8–10)",
        predicted,
        Style::Dashed,
        1,
    ))
    .with(Series::level(
        "paper Fig 5a: as Fig 4b, up to 2 m",
        2.0,
        x0,
        x1,
        6,
    ));
    let b = Panel::new(
        "(b, c) tensor error and tensor",
        x_label,
        "Frobenius norm (nT/m)",
    )
    .log()
    .with(Series::new("‖G‖", g_norm, Style::Line, 7))
    .with(Series::new("‖ΔG‖ of Δh = 5 mm", delta_g, Style::Line, 0))
    .with(Series::new(
        "‖G‖ Δh/2h (Eq 12)",
        simplified,
        Style::Dashed,
        1,
    ));
    let c = Panel::new(
        "(d) ratio of tensor error to tensor",
        x_label,
        "‖ΔG‖ / ‖G‖ (%)",
    )
    .with(Series::new("ours", ratio, Style::Line, 0))
    .with(Series::level(
        "paper: almost Δh/2h = 0.5 %",
        100.0 * dh / (2.0 * HALF_BASELINE),
        x0,
        x1,
        6,
    ));
    let fig5 = figure(
        "Fig 5: influence of the position error Δh = 0.005 m along the line",
        &[a, b, c],
        3,
    )
    .map_err(|e| e.to_string())?;

    // Fig 6: the line after calibration, noise-free.
    let d6 = report.fig6_delta_h_m;
    let runs = [
        ("uncorrected (Fig 4b)", Method::Nominal, Style::Dotted, 7),
        (
            "Eq 17 as printed, the paper's Δh",
            Method::Corrected(-d6.paper),
            Style::Line,
            3,
        ),
        (
            "Eq 17 with the sign fixed, our exact Δh",
            Method::Corrected(d6.exact),
            Style::Line,
            0,
        ),
        (
            "ours: nonlinear fit with the offset",
            Method::Nonlinear,
            Style::Line,
            2,
        ),
    ];
    let mut loc = Panel::new(
        "Location error after calibration",
        x_label,
        "location error (m)",
    )
    .log();
    let mut mom = Panel::new(
        "Moment error after calibration",
        x_label,
        "moment error (A·m²)",
    )
    .log();
    for (label, method, style, color) in runs {
        let v = line_error_series(dh, method, None).map_err(e)?;
        loc = loc.with(Series::new(label, pick(&v, false), style, color));
        mom = mom.with(Series::new(label, pick(&v, true), style, color));
    }
    loc = loc.with(Series::level(
        "paper: about Fig 4a's < 0.2 m",
        0.2,
        x0,
        x1,
        6,
    ));
    mom = mom.with(Series::level(
        "paper: about Fig 4a's < 5×10⁴ A·m²",
        5e4,
        x0,
        x1,
        6,
    ));
    let fig6 = figure(
        "Fig 6: the noise-free line corrected with the Δh fitted at (20, 20, 100) m with σ = 1 pT",
        &[loc, mom],
        2,
    )
    .map_err(|e| e.to_string())?;
    Ok(vec![
        ("fig4a.svg", fig4a),
        ("fig4b.svg", fig4b),
        ("fig5.svg", fig5),
        ("fig6.svg", fig6),
    ])
}

/// Δh of Fig 5, m.
pub const FIG5_DELTA_H: f64 = 0.005;

/// Fig 5's curves along the §4.1 line, each (station x m, value): the first-order location
/// error of Δh = [`FIG5_DELTA_H`] (m, Eq 8–10 through [`instrument_location_error`]), the
/// tensor error it makes ‖ΔG‖ = ‖G(readings with Δh) − G(readings without)‖ (Frobenius of
/// the measured tensors, nT/m, Eq 4), the paper's simplification ‖G‖ Δh/2h (Eq 12), the
/// true ‖G‖ at the centre (nT/m), and ‖ΔG‖/‖G‖ in percent.
///
/// [`instrument_location_error`]: crate::physics::sensitivity::instrument_location_error
pub struct Fig5 {
    pub predicted: Vec<(f64, f64)>,
    pub delta_g: Vec<(f64, f64)>,
    pub simplified: Vec<(f64, f64)>,
    pub g_norm: Vec<(f64, f64)>,
    pub ratio_percent: Vec<(f64, f64)>,
}

pub fn fig5() -> Result<Fig5, PhysicsError> {
    let dh = FIG5_DELTA_H;
    let real = CrossGradiometer::with_delta_h(HALF_BASELINE, dh)?;
    let nominal = CrossGradiometer::nominal(HALF_BASELINE)?;
    let model = FieldModel::single(paper_source());
    let stations = paper_line();
    let with = simulate(&real, &model, &stations, None)?;
    let without = simulate(&nominal, &model, &stations, None)?;
    let n = stations.len();
    let mut f = Fig5 {
        predicted: Vec::with_capacity(n),
        delta_g: Vec::with_capacity(n),
        simplified: Vec::with_capacity(n),
        g_norm: Vec::with_capacity(n),
        ratio_percent: Vec::with_capacity(n),
    };
    let t = |r: &crate::physics::Readings| {
        crate::physics::gradiometer::tensor_from_readings(r, HALF_BASELINE)
    };
    for ((pose, a), b) in stations.iter().zip(&with).zip(&without) {
        let x = pose.centre.x;
        if let Ok(v) = crate::physics::sensitivity::instrument_location_error(&real, &model, pose) {
            f.predicted.push((x, v.norm()));
        }
        let d = (t(a) - t(b)).norm() / NT_PER_M;
        let g = model.gradient(&pose.centre).norm() / NT_PER_M;
        f.delta_g.push((x, d));
        f.simplified.push((x, g * dh / (2.0 * HALF_BASELINE)));
        f.g_norm.push((x, g));
        f.ratio_percent.push((x, 100.0 * d / g));
    }
    Ok(f)
}

/// nT/m in T/m.
const NT_PER_M: f64 = 1e-9;

#[cfg(test)]
mod tests {

    #[test]
    fn fig5_the_offset_s_tensor_error_and_its_first_order_location_error() {
        let f = fig5().unwrap();
        assert_eq!(f.ratio_percent.len(), 100);
        // The ratio is not "almost Δh/2h = 0.5 %" everywhere: it spans 0.36–0.54 %.
        let (lo, hi) = f
            .ratio_percent
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), p| {
                (lo.min(p.1), hi.max(p.1))
            });
        assert!(
            (0.35..0.38).contains(&lo) && (0.52..0.55).contains(&hi),
            "{lo}..{hi}"
        );
        // Eq 8–10's first-order error against the error Euler makes (Fig 4b, noise-free).
        let actual = line_error_series(FIG5_DELTA_H, Method::Nominal, None).unwrap();
        assert_eq!(f.predicted.len(), 100);
        for ((x, p), a) in f.predicted.iter().zip(&actual) {
            let (a, _) = a.unwrap();
            assert!((p - a).abs() < 0.03 * a + 0.02, "x = {x}: {p} against {a}");
        }
    }
    use super::*;

    #[test]
    fn report_reproduces_the_papers_shape() {
        let r = run().unwrap();
        // Noise-free exact calibration is exact; linearised is biased low by 4–6e-5 m near.
        for row in &r.table1[0].noise_free {
            assert!((row.exact_m - row.preset_m).abs() < 1e-9);
            assert!((4e-5..6e-5).contains(&(row.preset_m - row.linearized_m)));
            assert!((row.blind_m - row.preset_m).abs() < 1e-9);
        }
        let fig = |k: &str| r.figures.iter().find(|f| f.key == k).unwrap();
        // Fig 4b noise-free: about 1.5 m at the ends; Fig 6 corrected below 0.25 m.
        assert!((1.3..1.7).contains(&fig("fig4b").noise_free.max_location_error_m));
        assert!(fig("fig6_paper_sign").noise_free.max_location_error_m > 2.5);
        assert!(fig("fig6_exact").noise_free.max_location_error_m < 0.25);
        assert!(fig("nonlinear").noise_free.max_location_error_m < 1e-6);
        assert!(fig("joint").sigma_1pt.max_location_error_m < 1e-3);
        let text = render_text(&r);
        assert!(text.contains("Table 1 at (20, 20, 100) m, noise-free"));
        assert_eq!(r.notes.len(), 6);
        assert!(text.contains("Beyond the paper"));
        // A 0.05° misalignment moves the Δh-only fit by far more than its noise; the array
        // calibration and the offsets fit bring Δh back to micrometres.
        let i = &r.instrument;
        assert!((i.delta_h_exact_m - 0.005).abs() > 1e-4, "{i:?}");
        assert!((i.offsets_delta_h_m - 0.005).abs() < 1e-5, "{i:?}");
        assert!(
            i.offsets_max_error_m < 5e-5 && i.array_gain_error < 1e-6,
            "{i:?}"
        );
    }
}
