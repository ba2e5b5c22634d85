//! What the pictures of a job show (`Accept: image/svg+xml` on simulate, calibrate and targets): drawn
//! with [`crate::plots`] from the request and the job's answer.
//!
//! - A survey: the location error along the survey beside its predictions (the first-order
//!   error of the offsets and response the estimates ignored, and the 1-σ error the reading
//!   noise gives), the moment error likewise, and the estimates against the true sources in
//!   plan view.
//! - A calibration: for each rotation, the RMS over the twelve readings of measured minus
//!   modelled (nT), against the rotation's heading (level rotations) or its place in the
//!   request (tilted ones), before the fit (the request's instrument) and after it (the fitted
//!   one), each series' overall RMS in its legend; for the magnitude-only array calibration, the
//!   RMS over the sensors of |C_k⁻¹(reading − b_k)| − |F| instead. The panel's caption states
//!   the answer's own residual, which is another quantity for Δh (row 1 of the tensor, nT/m).
//! - A target list: the lines and the targets (id, status, 2-σ horizontal error ellipse) in
//!   plan view, and each line's amplitude over the noise floor along it with the threshold.

use super::calibrate::{CalibrateRequest, CalibrateResponse, Model};
use super::check::Check;
use super::simulate::{SimulateRequest, SimulateResponse};
use super::spec::{GradiometerSpec, NT};
use super::{JobError, JobErrorKind};
use crate::physics::{CrossGradiometer, Dipole, FieldModel, Readings, Vec3};
use crate::plots::{Panel, Series, Style, figure, log_tick_label};

/// The SVG media type.
pub const SVG: &str = "image/svg+xml";

fn drawing_failed(e: impl std::fmt::Display) -> JobError {
    JobError::new(
        JobErrorKind::Internal,
        "the picture could not be drawn",
        e.to_string(),
    )
}

/// Distance along the survey from its first station, m: the path through the stations.
fn along(positions: &[[f64; 3]]) -> Vec<f64> {
    let mut d = 0.0;
    let mut out = Vec::with_capacity(positions.len());
    for (i, p) in positions.iter().enumerate() {
        if i > 0 {
            let q = positions[i - 1];
            d += ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        }
        out.push(d);
    }
    out
}

/// A simulate answer as a picture: errors along the survey with their predictions, and the
/// estimates in plan view (world x east, y north, m).
pub fn survey(req: &SimulateRequest, resp: &SimulateResponse) -> Result<String, JobError> {
    if req.skip_estimates || resp.samples.iter().all(|s| s.estimate.is_none()) {
        return Err(JobError::field(
            "invalid simulate request",
            "/skip_estimates",
            "a picture of a survey shows its estimates: leave skip_estimates false",
        ));
    }
    let positions: Vec<[f64; 3]> = resp.samples.iter().map(|s| s.position_m).collect();
    let x = along(&positions);
    let series = |f: &dyn Fn(&super::Estimate) -> Option<f64>| -> Vec<(f64, f64)> {
        resp.samples
            .iter()
            .zip(&x)
            .filter_map(|(s, &x)| Some((x, f(s.estimate.as_ref()?)?)))
            .collect()
    };
    let x_label = "distance along the survey (m)";
    let loc = series(&|e| e.location_error_m);
    let predicted = series(&|e| e.predicted_location_error_m);
    let noise_sigma = series(&|e| {
        let c = e.position_covariance_m2?;
        Some((c[0][0] + c[1][1] + c[2][2]).sqrt())
    });
    let mut a = Panel::new(
        "Location error along the survey",
        x_label,
        "location error (m)",
    )
    .log()
    .with(Series::new(
        "error against the true source",
        loc,
        Style::Line,
        0,
    ));
    if predicted.iter().any(|p| p.1 > 0.0) {
        a = a.with(Series::new(
            "predicted: offsets and response ignored",
            predicted,
            Style::Dashed,
            1,
        ));
    }
    // A series with no points (no σ in the request) is left out of the panel and its legend.
    a = a.with(Series::new(
        "predicted 1σ of the reading noise",
        noise_sigma,
        Style::Dotted,
        2,
    ));
    let moment = series(&|e| e.moment_error_am2);
    let moment_sigma = series(&|e| {
        let s = e.moment_std_am2?;
        Some((s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt())
    });
    let b = Panel::new(
        "Moment error along the survey",
        x_label,
        "moment error (A·m²)",
    )
    .log()
    .with(Series::new(
        "error against the true source",
        moment,
        Style::Line,
        0,
    ))
    .with(Series::new(
        "predicted 1σ of the reading noise",
        moment_sigma,
        Style::Dotted,
        2,
    ));
    let estimates: Vec<(f64, f64)> = resp
        .samples
        .iter()
        .filter_map(|s| s.estimate.as_ref()?.source_position_m)
        .map(|p| (p[0], p[1]))
        .collect();
    let sources: Vec<(f64, f64)> = req
        .source
        .iter()
        .chain(req.sources.iter().flatten())
        .map(|d| (d.position_m[0], d.position_m[1]))
        .collect();
    let c = Panel::new("Estimates in plan view", "east, x (m)", "north, y (m)")
        .plan()
        .with(Series::new("estimated source", estimates, Style::Points, 0))
        .with(Series::new("true source", sources, Style::Cross, 3));
    let title = match &resp.summary {
        Some(s) => format!(
            "Survey of {} stations: Euler with the nominal instrument — location error max {:.3} m, median {:.3} m",
            resp.samples.len(),
            s.max_location_error_m,
            s.median_location_error_m
        ),
        None => format!("Survey of {} stations", resp.samples.len()),
    };
    figure(&title, &[a, b, c], 3).map_err(drawing_failed)
}

/// RMS of the twelve components of `a − b`, nT (both in T).
fn rms_nt(a: &Readings, b: &Readings) -> f64 {
    let s: f64 = a.iter().zip(b).map(|(x, y)| (x - y).norm_squared()).sum();
    (s / 12.0).sqrt() / NT
}

/// The instrument a gradiometer spec describes (the job has checked it).
fn instrument(spec: &GradiometerSpec) -> Result<CrossGradiometer, JobError> {
    let mut c = Check::default();
    let g = c.gradiometer(|| "/gradiometer".into(), spec);
    c.finish("invalid calibrate request")?;
    g.ok_or_else(|| JobError::field("invalid calibrate request", "/gradiometer", "no instrument"))
}

/// A calibrate answer as a picture: each rotation's residual against its heading (or, when a
/// rotation is tilted, its place in the request), before the fit and after it.
pub fn calibration(req: &CalibrateRequest, resp: &CalibrateResponse) -> Result<String, JobError> {
    let mut c = Check::default();
    let centre = req.position_m.unwrap_or([0.0; 3]);
    let mut poses = Vec::with_capacity(req.rotations.len());
    let mut readings = Vec::with_capacity(req.rotations.len());
    for (i, r) in req.rotations.iter().enumerate() {
        let (pose, _) = c.pose(
            &|| format!("/rotations/{i}"),
            &centre,
            r.heading_deg,
            r.attitude_deg,
        );
        poses.push(pose);
        readings.push(r.readings_nt.map(|v| Vec3::from(v) * NT));
    }
    c.finish("invalid calibrate request")?;
    // A heading says where a level rotation is; a tilted one is named by its place.
    let level = poses.iter().all(|p| p.is_level());
    let (x_label, headings): (&str, Vec<f64>) = if level {
        (
            "heading (deg)",
            poses.iter().map(|p| p.heading_deg).collect(),
        )
    } else {
        (
            "rotation (its place in the request; the rotations are tilted)",
            (0..poses.len()).map(|i| i as f64).collect(),
        )
    };
    let background = Vec3::from(req.background_nt.unwrap_or([0.0; 3])) * NT;
    let h = req.gradiometer.half_baseline_m;

    // Before and after: the instruments, and the field model they are compared in.
    let (before, after, model, what): (
        CrossGradiometer,
        Option<CrossGradiometer>,
        FieldModel,
        String,
    ) = match req.model {
        Model::Exact | Model::Linearized => {
            let source = req.source.map(|d| (d.position_m, d.moment_am2)).or(resp
                .source
                .as_ref()
                .map(|s| (s.source_position_m, s.moment_am2)));
            let Some((p, m)) = source else {
                return Err(JobError::field(
                    "invalid calibrate request",
                    "/source",
                    "no source to compare with",
                ));
            };
            let dh = resp.delta_h_m.unwrap_or(0.0);
            let fitted = CrossGradiometer::with_delta_h(h, dh).map_err(drawing_failed)?;
            let model = FieldModel {
                dipoles: vec![Dipole::new(Vec3::from(p), Vec3::from(m))],
                background,
            };
            (
                instrument(&req.gradiometer)?,
                Some(fitted),
                model,
                format!("Δh = {dh:.7} m"),
            )
        }
        Model::Offsets => {
            let Some(d) = req.source else {
                return Err(JobError::field(
                    "invalid calibrate request",
                    "/source",
                    "no source to compare with",
                ));
            };
            let model = FieldModel {
                dipoles: vec![Dipole::new(
                    Vec3::from(d.position_m),
                    Vec3::from(d.moment_am2),
                )],
                background,
            };
            let after = match &resp.gradiometer {
                Some(g) if resp.sensor_offsets_m.is_some() => Some(instrument(g)?),
                _ => None,
            };
            let what = match resp.sensor_offsets_m {
                Some(o) => format!("δ₁ = ({:.6}, {:.6}, {:.6}) m", o[0][0], o[0][1], o[0][2]),
                None => format!(
                    "rank {} of 12: offsets undetermined",
                    resp.rank.unwrap_or(0)
                ),
            };
            (instrument(&req.gradiometer)?, after, model, what)
        }
        Model::Array | Model::Align => {
            let after = match &resp.gradiometer {
                Some(g) => Some(instrument(g)?),
                None => None,
            };
            let before = instrument(&req.gradiometer)?;
            if let (Model::Array, None, Some(f)) = (req.model, req.field_nt, req.field_magnitude_nt)
            {
                return array_magnitude(
                    &before,
                    after.as_ref(),
                    &readings,
                    (x_label, &headings),
                    f * NT,
                    answer_residual(resp),
                );
            }
            let field = Vec3::from(req.field_nt.unwrap_or([0.0; 3])) * NT;
            let model = FieldModel {
                dipoles: vec![],
                background: field,
            };
            let what = match resp.alignment_deg {
                Some(a) => format!(
                    "the gains turned by ({:.4}, {:.4}, {:.4}) deg in a uniform field",
                    a[0], a[1], a[2]
                ),
                None => "gains and biases in a uniform field".into(),
            };
            (before, after, model, what)
        }
    };
    let residuals = |g: &CrossGradiometer| -> Result<Vec<(f64, f64)>, JobError> {
        poses
            .iter()
            .zip(&readings)
            .zip(&headings)
            .map(|((pose, r), &hd)| {
                let modelled = g.readings(&model, pose).map_err(drawing_failed)?;
                Ok((hd, rms_nt(r, &modelled)))
            })
            .collect()
    };
    let before_pts = residuals(&before)?;
    let panel = Panel::new(
        format!(
            "Each rotation's RMS of measured − modelled readings; {}",
            answer_residual(resp)
        ),
        x_label,
        "RMS residual of the 12 readings (nT)",
    )
    .log();
    let after_pts = after.as_ref().map(residuals).transpose()?;
    let title = format!("Calibration, model {}: {what}", model_name(req.model));
    before_after(panel, title, before_pts, after_pts)
}

/// The answer's own residual, named as the answer names it.
fn answer_residual(resp: &CalibrateResponse) -> String {
    match (resp.residual_rms_nt_per_m, resp.residual_rms_nt) {
        (Some(r), _) if r.is_finite() => {
            format!(
                "the answer's residual_rms_nt_per_m (row 1 of the tensor): {} nT/m",
                log_tick_label(r)
            )
        }
        (_, Some(r)) if r.is_finite() => {
            format!("the answer's residual_rms_nt: {} nT", log_tick_label(r))
        }
        _ => "the answer has no finite residual".into(),
    }
}

/// The calibration picture: one panel of the per-rotation residuals before the fit and, when
/// there is a fit, after it, each series' overall RMS in its legend.
fn before_after(
    panel: Panel,
    title: String,
    before: Vec<(f64, f64)>,
    after: Option<Vec<(f64, f64)>>,
) -> Result<String, JobError> {
    let label = |what: &str, points: &[(f64, f64)]| {
        format!("{what}: RMS {} nT", log_tick_label(overall(points)))
    };
    let mut panel = panel.with(Series::new(
        label("before the fit (the request's instrument)", &before),
        before,
        Style::Points,
        3,
    ));
    if let Some(after) = after {
        panel = panel.with(Series::new(
            label("after the fit", &after),
            after,
            Style::Points,
            2,
        ));
    }
    figure(&title, &[panel], 1).map_err(drawing_failed)
}

/// The RMS of per-rotation RMS values.
fn overall(points: &[(f64, f64)]) -> f64 {
    (points.iter().map(|p| p.1 * p.1).sum::<f64>() / points.len().max(1) as f64).sqrt()
}

fn model_name(m: Model) -> &'static str {
    match m {
        Model::Exact => "exact",
        Model::Linearized => "linearized",
        Model::Array => "array",
        Model::Offsets => "offsets",
        Model::Align => "align",
    }
}

/// The magnitude-only array calibration: RMS over the sensors of |C_k⁻¹(r_k − b_k)| − |F|, nT.
fn array_magnitude(
    before: &CrossGradiometer,
    after: Option<&CrossGradiometer>,
    readings: &[Readings],
    (x_label, headings): (&str, &[f64]),
    magnitude_t: f64,
    answer_residual: String,
) -> Result<String, JobError> {
    let residuals = |g: &CrossGradiometer| -> Vec<(f64, f64)> {
        readings
            .iter()
            .zip(headings)
            .map(|(r, &hd)| {
                let undone = g.undo_response(r);
                let s: f64 = undone
                    .iter()
                    .map(|v| (v.norm() - magnitude_t).powi(2))
                    .sum();
                (hd, (s / 4.0).sqrt() / NT)
            })
            .collect()
    };
    let before_pts = residuals(before);
    let panel = Panel::new(
        format!("Each rotation's corrected field magnitude − |F|; {answer_residual}"),
        x_label,
        "RMS over the sensors of |C⁻¹(r − b)| − |F| (nT)",
    )
    .log();
    let title = "Calibration, model array (field magnitude only)".to_string();
    before_after(panel, title, before_pts, after.map(residuals))
}

/// The most points a picture's series hold: a larger survey is thinned, each line's samples in
/// runs of equal length, a run drawn by its strongest sample (no peak is lost).
const MAX_DRAWN: usize = 20_000;

/// A target list as a picture: in plan view (world x east, y north, m) the survey's lines, the
/// targets with their ids and their 2-σ horizontal error ellipses (enlarged by a power of ten
/// stated in the legend when they would be too small to see); beside it each line's
/// signal-to-noise ratio A/F along it, with the detection threshold.
pub fn targets(
    req: &super::targets::TargetsRequest,
    answer: &super::targets::TargetsResponse,
) -> Result<String, JobError> {
    use crate::physics::targets::amplitude;
    let ctx = super::JobContext::new(super::Limits {
        max_samples: usize::MAX,
        ..super::Limits::default()
    });
    let (plan, samples) = super::targets::survey(req.clone(), &ctx)?;
    let floor = answer.summary.noise_floor_nt_per_m * NT;
    let n = samples.len();
    let step = n.div_ceil(MAX_DRAWN).max(1);
    // Each line's samples in their order.
    let mut lines: Vec<Vec<usize>> = vec![Vec::new(); samples.line_count()];
    for (i, &l) in samples.lines.iter().enumerate() {
        lines[l].push(i);
    }
    let gap = (f64::NAN, f64::NAN);
    let mut paths = Vec::new();
    let mut profile = Vec::new();
    let mut longest: f64 = 0.0;
    for members in &lines {
        let positions: Vec<[f64; 3]> = members
            .iter()
            .map(|&i| {
                let c = samples.poses[i].centre;
                [c.x, c.y, c.z]
            })
            .collect();
        let x = along(&positions);
        longest = longest.max(x.last().copied().unwrap_or(0.0));
        let snr: Vec<f64> = members
            .iter()
            .map(|&i| {
                amplitude(&plan.gradiometer, &plan.correction, &samples.readings[i])
                    .map_or(f64::NAN, |a| a / floor)
            })
            .collect();
        for from in (0..members.len()).step_by(step) {
            let to = (from + step).min(members.len());
            let best = (from..to)
                .max_by(|&a, &b| snr[a].total_cmp(&snr[b]))
                .unwrap_or(from);
            paths.push((positions[from][0], positions[from][1]));
            profile.push((x[best], snr[best]));
        }
        if let Some(last) = positions.last() {
            paths.push((last[0], last[1]));
        }
        paths.push(gap);
        profile.push(gap);
    }
    // The ellipses: 2 √λ along each eigenvector of the horizontal covariance.
    let half_axes: Vec<Option<(f64, f64, f64)>> = answer
        .targets
        .iter()
        .map(|t| {
            let c = t.source.position_covariance_m2?;
            let (a, b, d) = (c[0][0], c[0][1], c[1][1]);
            let mean = 0.5 * (a + d);
            let spread = (0.25 * (a - d).powi(2) + b * b).sqrt();
            let angle = 0.5 * (2.0 * b).atan2(a - d);
            let (l1, l2) = (mean + spread, (mean - spread).max(0.0));
            (l1.is_finite() && l1 > 0.0).then(|| (2.0 * l1.sqrt(), 2.0 * l2.sqrt(), angle))
        })
        .collect();
    let largest = half_axes.iter().flatten().map(|h| h.0).fold(0.0, f64::max);
    // Enlarged by a power of ten until the largest is at least 2 % of the longest line.
    let visible = 0.02 * longest.max(1.0);
    let scale = if largest > 0.0 && largest < visible {
        10f64.powi((visible / largest).log10().ceil() as i32)
    } else {
        1.0
    };
    let mut ellipses = Vec::new();
    for (t, h) in answer.targets.iter().zip(&half_axes) {
        let Some((r1, r2, angle)) = h else { continue };
        let [cx, cy, _] = t.source.source_position_m;
        for k in 0..=48 {
            let th = std::f64::consts::TAU * f64::from(k) / 48.0;
            let (u, v) = (scale * r1 * th.cos(), scale * r2 * th.sin());
            ellipses.push((
                cx + u * angle.cos() - v * angle.sin(),
                cy + u * angle.sin() + v * angle.cos(),
            ));
        }
        ellipses.push(gap);
    }
    let crosses: Vec<(f64, f64)> = answer
        .targets
        .iter()
        .map(|t| (t.source.source_position_m[0], t.source.source_position_m[1]))
        .collect();
    let ids: Vec<String> = answer
        .targets
        .iter()
        .map(|t| format!("{} ({})", t.id, t.status.as_str()))
        .collect();
    let ellipse_label = if scale > 1.0 {
        format!("2-σ error ellipse (×{})", scale as u64)
    } else {
        "2-σ error ellipse".to_string()
    };
    let plan_view = Panel::new("Targets in plan view", "east, x (m)", "north, y (m)")
        .plan()
        .with(Series::new("survey line", paths, Style::Paths, 7))
        .with(Series::new("target (id, status)", crosses, Style::Cross, 3).labelled(ids))
        .with(Series::new(ellipse_label, ellipses, Style::Paths, 0));
    let x1 = longest.max(1.0);
    let profile = Panel::new(
        "Amplitude along each line",
        "distance along the line (m)",
        "amplitude / noise floor, A/F",
    )
    .log()
    .with(Series::new("A/F, each line", profile, Style::Paths, 0))
    .with(Series::level(
        format!("detection threshold {}", answer.summary.detect_snr),
        answer.summary.detect_snr,
        0.0,
        x1,
        3,
    ));
    let title = format!(
        "{} targets in {} samples on {} lines (noise floor {:.3} nT/m)",
        answer.targets.len(),
        answer.summary.samples,
        answer.summary.lines,
        answer.summary.noise_floor_nt_per_m
    );
    figure(&title, &[plan_view, profile], 2).map_err(drawing_failed)
}
