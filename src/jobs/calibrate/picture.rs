//! The picture of a calibration: for each rotation, the RMS over the twelve readings of
//! measured minus modelled (nT), against the rotation's heading (level rotations) or its place
//! in the request (tilted ones), before the fit (the request's instrument) and after it (the
//! fitted one), each series' overall RMS in its legend; for the magnitude-only array
//! calibration, the RMS over the sensors of |C_k⁻¹(reading − b_k)| − |F| instead. The panel's
//! caption states the answer's own residual, which is another quantity for Δh (row 1 of the
//! tensor, nT/m).

use super::{CalibrateRequest, CalibrateResponse, Model};
use crate::jobs::JobError;
use crate::jobs::check::Check;
use crate::jobs::picture::drawing_failed;
use crate::jobs::spec::{GradiometerSpec, T_PER_NT};
use crate::physics::{CrossGradiometer, Dipole, FieldModel, Readings, Vec3};
use crate::plots::{Panel, Series, Style, figure, log_tick_label};

/// RMS of the twelve components of `a − b`, nT (both in T).
fn rms_nt(a: &Readings, b: &Readings) -> f64 {
    let s: f64 = a.iter().zip(b).map(|(x, y)| (x - y).norm_squared()).sum();
    (s / 12.0).sqrt() / T_PER_NT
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
        readings.push(r.readings_nt.map(|v| Vec3::from(v) * T_PER_NT));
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
    let background = Vec3::from(req.background_nt.unwrap_or([0.0; 3])) * T_PER_NT;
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
                    f * T_PER_NT,
                    answer_residual(resp),
                );
            }
            let field = Vec3::from(req.field_nt.unwrap_or([0.0; 3])) * T_PER_NT;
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
                (hd, (s / 4.0).sqrt() / T_PER_NT)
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
