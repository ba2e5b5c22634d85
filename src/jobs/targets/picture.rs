//! The picture of a target list: the lines and the targets (id, status, 2-σ horizontal error
//! ellipse) in plan view, and each line's amplitude over the noise floor along it with the
//! threshold.

use super::{TargetsRequest, TargetsResponse};
use crate::jobs::picture::{along, drawing_failed};
use crate::jobs::spec::T_PER_NT;
use crate::jobs::{JobContext, JobError, Limits};
use crate::plots::{Panel, Series, Style, figure};

/// The most points a picture's series hold: a larger survey is thinned, each line's samples in
/// runs of equal length, a run drawn by its strongest sample (no peak is lost).
const MAX_DRAWN: usize = 20_000;

/// A target list as a picture: in plan view (world x east, y north, m) the survey's lines, the
/// targets with their ids and their 2-σ horizontal error ellipses (enlarged by a power of ten
/// stated in the legend when they would be too small to see); beside it each line's
/// signal-to-noise ratio A/F along it, with the detection threshold.
pub fn targets(req: &TargetsRequest, answer: &TargetsResponse) -> Result<String, JobError> {
    use crate::physics::targets::amplitude;
    let ctx = JobContext::new(Limits {
        max_samples: usize::MAX,
        ..Limits::default()
    });
    let (plan, samples) = super::survey(req.clone(), &ctx)?;
    let floor = answer.summary.noise_floor_nt_per_m * T_PER_NT;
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
