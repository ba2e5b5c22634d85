//! The picture of a simulation: the location error along the survey beside its predictions
//! (the first-order error of the offsets and response the estimates ignored, and the 1-σ error
//! the reading noise gives), the moment error likewise, and the estimates against the true
//! sources in plan view.

use super::{SimulateRequest, SimulateResponse};
use crate::jobs::JobError;
use crate::jobs::picture::{along, drawing_failed};
use crate::plots::{Panel, Series, Style, figure};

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
