//! The search: candidates from the lines' peaks, the rounds of fits, the targets taken out of
//! the readings before the next search.

use rayon::prelude::*;
use std::sync::Arc;
use std::sync::atomic::AtomicUsize;

use crate::physics::dipole::Dipole;
use crate::physics::euler::FirstOrderCorrection;
use crate::physics::inversion::inverse_factor;
use crate::physics::noise::{Mat12, NoiseModel, covariance_from_readings};
use crate::physics::uncertainty::ReadingImages;
use crate::physics::window::{Drift, euler_window};
use crate::physics::{CrossGradiometer, FieldModel, PhysicsError, Pose, Readings, Vec3};

use super::*;

/// A candidate: where a peak's Euler (then its last fit) puts its source, the peak's strength,
/// its last fit, and whether its group must be fitted again (it is new, or something that
/// reaches its window has moved).
#[derive(Debug, Clone)]
pub(super) struct Candidate {
    pub(super) source: Dipole,
    pub(super) depth: f64,
    pub(super) snr: f64,
    pub(super) fit: Option<Target>,
    pub(super) dirty: bool,
    /// Its number in the search.
    pub(super) id: usize,
    /// What the last fit of its group leaves to fit again from.
    pub(super) group: Option<Arc<GroupState>>,
}

impl Candidate {
    /// Whether a change of `other` matters to this candidate's fit: `other` is within
    /// [`OTHERS_DEPTHS`] of its depths of this one's window, where a fit takes it out of the
    /// readings at its last estimate.
    pub(super) fn reached_by(&self, other: &Candidate) -> bool {
        let d = horizontal(&self.source.position, &other.source.position);
        let reach = WINDOW_DEPTHS * self.depth + OTHERS_DEPTHS * other.depth;
        // A distance or depth that is not finite reaches everything.
        d <= reach || d.is_nan() || reach.is_nan()
    }
}

impl Candidate {
    /// Whether this candidate's field still varies across `member`'s window by more than a
    /// tenth of the white noise `sigma` (T): its gradient there, at most 15 · 10⁻⁷ |m| / r⁴ T/m
    /// (r from this source to the window's nearest edge, its depth included), times the
    /// window's radius. What a uniform background and its drift cannot absorb, left in the
    /// window's readings, adds about 12 n (ε/σ)² to its χ²: at ε = σ/10, 1 % of ν. A strong
    /// shallow source is felt well past [`OTHERS_DEPTHS`] of its depths, and on a dense site
    /// the many sources just past it add up. Only a candidate whose last fit settled (any
    /// status but `Unconverged`: a dense site's targets are often `Inconsistent` until their
    /// neighbours are fitted) and sits below the sensors counts.
    pub(super) fn felt_in(&self, member: &Candidate, sigma: f64) -> bool {
        let Some(fit) = self
            .fit
            .as_ref()
            .filter(|t| t.status != TargetStatus::Unconverged && t.depth_m > 0.0)
        else {
            return false;
        };
        let radius = WINDOW_DEPTHS * member.depth;
        let edge = (horizontal(&self.source.position, &member.source.position) - radius).max(0.0);
        let r2 = edge * edge + fit.depth_m * fit.depth_m;
        let gradient = 15e-7 * self.source.moment.norm() / (r2 * r2);
        gradient * radius > 0.1 * sigma
    }
}

/// Mark dirty every candidate of `found` that one of `moved` (candidates that changed, where
/// they are now) reaches, but itself.
pub(super) fn dirty_near(found: &mut [Candidate], moved: &[Candidate]) {
    for c in found.iter_mut() {
        if moved.iter().any(|m| m.id != c.id && c.reached_by(m)) {
            c.dirty = true;
        }
    }
}

/// Whether `noise` has a term beyond white (each sample's Σ is then its own).
pub(super) fn full_noise(noise: &NoiseModel) -> bool {
    noise.sigma_common > 0.0 || noise.attitude_sigma > 0.0
}

/// A sample's whitening (L⁻¹ of its Σ, 1/nT) from its own readings, the whole field in them
/// (the attitude term), made when a window needs it.
pub(super) fn readings_whitening<'a>(
    gradiometer: &'a CrossGradiometer,
    survey: &'a Survey<'_>,
    noise: &'a NoiseModel,
) -> impl Fn(usize) -> Result<Mat12, PhysicsError> + Sync + 'a {
    move |i| {
        covariance_from_readings(gradiometer, &survey.readings[i], noise)
            .as_ref()
            .and_then(inverse_factor)
            .ok_or(PhysicsError::InvalidSigma(noise.sigma))
    }
}

/// The target list of `survey` (module docs) under `noise`, through `correction` (made of
/// `gradiometer`). `go_on` is asked before each search and each pass of fits; when it says no,
/// the work stops with [`PhysicsError::Stopped`].
pub fn find_targets(
    gradiometer: &CrossGradiometer,
    correction: &FirstOrderCorrection,
    survey: &Survey<'_>,
    noise: &NoiseModel,
    detect: &Detect,
    go_on: &dyn Fn() -> bool,
) -> Result<Detection, PhysicsError> {
    let n = survey.poses.len();
    if n == 0 || survey.readings.len() != n || survey.lines.len() != n {
        return Err(PhysicsError::NoSamples);
    }
    if survey.times.is_some_and(|t| t.len() != n) {
        return Err(PhysicsError::NoSamples);
    }
    let images = ReadingImages::new(correction, gradiometer.response());
    let floor = amplitude_floor(&images, noise);
    if !(floor.is_finite() && floor > 0.0) {
        return Err(PhysicsError::InvalidSigma(noise.sigma));
    }
    let lines = line_members(survey.lines);
    // Each window sample's Σ from its own readings, the whole field in them (the attitude
    // term), made when a window needs it.
    let full = full_noise(noise);
    let make = readings_whitening(gradiometer, survey, noise);
    let grid = Grid::new(survey.poses);
    // Window samples whose whitening the candidates' groups keep.
    let kept = Arc::new(AtomicUsize::new(0));
    let mut residual: Vec<Readings> = survey.readings.to_vec();
    let mut found: Vec<Candidate> = Vec::new();
    let mut targets: Vec<Target> = Vec::new();
    let mut candidates = 0;
    let mut merged = 0;
    // Where every search's candidates were found, and how deep; the targets (with their
    // candidates' ids) the last search's residual was made without.
    let mut peaks: Vec<(Vec3, f64)> = Vec::new();
    let mut last: Vec<(usize, Target)> = Vec::new();
    for _ in 0..=MAX_ROUNDS {
        if !go_on() {
            return Err(PhysicsError::Stopped);
        }
        let snr: Vec<f64> = residual
            .par_iter()
            .with_min_len(4096)
            .map(|r| amplitude(gradiometer, correction, r).map_or(f64::NAN, |a| a / floor))
            .collect();
        let fresh = line_candidates(
            gradiometer,
            correction,
            survey,
            &residual,
            &lines,
            &snr,
            detect,
        );
        // A peak where a target already is: what is left of it, not a new one; nor one where
        // an earlier search's candidate was (within a depth of it), which its fits judged.
        let fresh: Vec<Candidate> = fresh
            .into_iter()
            .filter(|c| {
                let apart =
                    |at: &Vec3, depth: f64| horizontal(at, &c.source.position) > depth.max(c.depth);
                found.iter().all(|f| apart(&f.source.position, f.depth))
                    && peaks.iter().all(|(at, depth)| apart(at, *depth))
            })
            .collect();
        peaks.extend(fresh.iter().map(|c| (c.source.position, c.depth)));
        if fresh.is_empty() {
            break;
        }
        let mut fresh = fresh;
        for (k, c) in fresh.iter_mut().enumerate() {
            c.id = candidates + k;
        }
        candidates += fresh.len();
        // The fresh ones change the groups and the readings around them.
        dirty_near(&mut found, &fresh);
        found.extend(fresh);
        if found.len() > detect.max_targets {
            found.sort_by(|a, b| b.snr.total_cmp(&a.snr));
            let dropped: Vec<Candidate> = found.split_off(detect.max_targets);
            dirty_near(&mut found, &dropped);
        }
        let weights: Option<&SampleWhitening<'_>> = full.then_some(&make);
        // Fit the groups that have a dirty member, then again from those fits until they
        // settle: a group's window sees the other groups' targets, taken out of its readings at
        // their last fit, so a fit that moves (by more than a tenth of a standard error) makes
        // the groups it reaches dirty. A candidate whose fit cannot be made (its start
        // degenerate, a sensor on its source) is not a target: dropped with it. A candidate
        // the fits show to be another's (the same source, a flank of a stronger one, or
        // nothing detectable of its own) goes into it, and what it reached is fitted again.
        let mut passes = 0;
        loop {
            if !go_on() {
                return Err(PhysicsError::Stopped);
            }
            let fitted = fit_groups(
                gradiometer,
                survey,
                &grid,
                &found,
                noise,
                floor,
                detect,
                weights,
                &kept,
            )?;
            let mut changed: Vec<Candidate> = Vec::new();
            let mut kept: Vec<Candidate> = Vec::with_capacity(found.len());
            for (mut c, t) in found.into_iter().zip(fitted) {
                let Some((t, group)) = t else {
                    changed.push(c);
                    continue;
                };
                let moved = !(0..3).all(|a| {
                    t.fit.position_std[a].is_some_and(|s| {
                        (t.fit.source.position[a] - c.source.position[a]).abs() <= 0.1 * s
                    })
                });
                let depth = t.depth_m.max(c.depth * 0.5);
                // Its own window moves with it: fitted again when that changes it (by a
                // twentieth of its reach or its depth).
                let shift = horizontal(&t.fit.source.position, &c.source.position);
                let window_moved = !(shift <= 0.05 * WINDOW_DEPTHS * c.depth
                    && (depth - c.depth).abs() <= 0.05 * c.depth);
                c.source = t.fit.source;
                c.depth = depth;
                c.fit = Some(t);
                c.group = Some(group);
                c.dirty = window_moved;
                if moved {
                    changed.push(c.clone());
                }
                kept.push(c);
            }
            found = kept;
            passes += 1;
            let fits: Vec<Target> = found.iter().filter_map(|c| c.fit.clone()).collect();
            let absorbed = absorbed(&fits, detect.snr);
            if !absorbed.is_empty() {
                merged += absorbed.len();
                let mut k = 0;
                let mut gone = Vec::new();
                found.retain(|c| {
                    k += 1;
                    let keep = !absorbed.contains(&(k - 1));
                    if !keep {
                        gone.push(c.clone());
                    }
                    keep
                });
                changed.extend(gone);
            }
            dirty_near(&mut found, &changed);
            if found.iter().all(|c| !c.dirty) || passes >= MAX_PASSES {
                break;
            }
        }
        let now: Vec<(usize, Target)> = found
            .iter()
            .filter_map(|c| c.fit.clone().map(|t| (c.id, t)))
            .collect();
        // The same targets as the last search took out, none moved by a tenth of its standard
        // error: what is left is what that search saw, and its peaks have been judged.
        let same = now.len() == last.len()
            && now.iter().zip(&last).all(|((a, t), (b, u))| {
                a == b
                    && (0..3).all(|k| {
                        u.fit.position_std[k].is_some_and(|s| {
                            (t.fit.source.position[k] - u.fit.source.position[k]).abs() <= 0.1 * s
                        })
                    })
            });
        targets = now.iter().map(|(_, t)| t.clone()).collect();
        if same {
            break;
        }
        last = now;
        // Search what the fits leave: each target taken out where it reaches.
        residual_without(gradiometer, survey, &targets, floor, &mut residual);
    }
    Ok(Detection {
        targets,
        floor,
        candidates,
        merged,
    })
}

/// The targets (indices into `fits`) that are not targets of their own, once fitted: one
/// whose dipole alone would not reach the detection ratio `snr` anywhere in its window (its
/// peak was another's flank, or what an earlier round's fit left); one within half a depth of
/// a stronger one (the same source found twice); one that is not `Ok` or sits above the
/// sensors within the window of one that is (a flank of that one's anomaly, which its dipole
/// already explains).
pub(super) fn absorbed(fits: &[Target], snr: f64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..fits.len()).collect();
    order.sort_by(|&a, &b| fits[b].snr.total_cmp(&fits[a].snr));
    let weak = |t: &Target| t.status != TargetStatus::Ok || t.depth_m <= 0.0;
    let mut kept: Vec<usize> = Vec::new();
    let mut gone = Vec::new();
    for i in order {
        let t = &fits[i];
        let twice = kept.iter().any(|&k| {
            let s = &fits[k];
            horizontal(&s.fit.source.position, &t.fit.source.position)
                < 0.5 * s.depth_m.max(t.depth_m)
        });
        let flank = weak(t)
            && !stands_out(t)
            && fits.iter().any(|s| {
                !weak(s)
                    && horizontal(&s.fit.source.position, &t.fit.source.position)
                        < WINDOW_DEPTHS * s.depth_m
            });
        // A NaN model ratio (a fit that overflowed) is no detection either.
        let detectable = t.model_snr >= snr;
        if twice || flank || !detectable {
            gone.push(i);
        } else {
            kept.push(i);
        }
    }
    gone
}

/// How far a target's moment must stand out of its errors ([`stands_out`]) for it not to be
/// taken for a flank of another's anomaly: χ² of 3 degrees of freedom above 25 (p ≈ 10⁻⁵).
pub(super) const FLANK_WALD: f64 = 25.0;

/// Whether `t`'s moment stands out of its standard errors, its fit's misfit allowed for: the
/// Wald statistic Σ_i (m_i/σ_mi)² over the moment's axes (correlations left out), over the
/// own fit's χ²/ν where that is above 1 (a misfit widens every error by its root), at least
/// [`FLANK_WALD`]. A flank a neighbour's dipole explains leaves its own moment within its
/// errors; an object beside a larger one, found from the residuals, does not.
pub(super) fn stands_out(t: &Target) -> bool {
    let wald: Option<f64> = t
        .fit
        .moment_std
        .iter()
        .zip(t.fit.source.moment.iter())
        .map(|(s, m)| s.filter(|s| *s > 0.0).map(|s| (m / s).powi(2)))
        .sum();
    let misfit = t
        .own
        .map_or(1.0, |c| (c.chi2 / c.dof.max(1) as f64).max(1.0));
    wald.is_some_and(|w| w / misfit >= FLANK_WALD)
}

/// `readings` (T, sensor frame, at `pose`) less what `model`'s field (its dipoles: its
/// background is zero) adds to them; the readings as they are where the model cannot be
/// evaluated (a sensor on a source).
pub(super) fn without(
    gradiometer: &CrossGradiometer,
    model: &FieldModel,
    pose: &Pose,
    readings: &Readings,
) -> Readings {
    match gradiometer.field_readings(model, pose) {
        Ok(added) => std::array::from_fn(|k| readings[k] - added[k]),
        _ => *readings,
    }
}

/// Each line's samples, in the order given; lines by their number.
pub(super) fn line_members(lines: &[usize]) -> Vec<Vec<usize>> {
    let count = lines.iter().max().map_or(0, |m| m + 1);
    let mut members = vec![Vec::new(); count];
    for (i, &l) in lines.iter().enumerate() {
        members[l].push(i);
    }
    members.retain(|m| !m.is_empty());
    members
}

/// Horizontal distance, m.
pub(super) fn horizontal(a: &Vec3, b: &Vec3) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

/// The candidates of one search: every line's peaks, each located by Euler with a base level
/// over its own anomaly (the samples on either side down to a tenth of its peak's ratio, at
/// least five each way), then those of neighbouring lines within half a depth of a stronger
/// one merged into it.
pub(super) fn line_candidates(
    gradiometer: &CrossGradiometer,
    correction: &FirstOrderCorrection,
    survey: &Survey<'_>,
    readings: &[Readings],
    lines: &[Vec<usize>],
    snr: &[f64],
    detect: &Detect,
) -> Vec<Candidate> {
    let line = |members: &Vec<usize>| {
        let mut located = Vec::new();
        let line_snr: Vec<f64> = members.iter().map(|&i| snr[i]).collect();
        let prominence = (0.5 * detect.snr).max(3.0);
        for peak in line_peaks(&line_snr, detect.snr, prominence) {
            let edge = peak.snr * 0.1;
            let mut lo = peak.index;
            while lo > 0 && (line_snr[lo - 1] >= edge || peak.index - lo < 5) {
                lo -= 1;
            }
            let mut hi = peak.index + 1;
            while hi < members.len() && (line_snr[hi] >= edge || hi - peak.index <= 5) {
                hi += 1;
            }
            let span: Vec<(Pose, Readings)> = members[lo..hi]
                .iter()
                .map(|&i| (survey.poses[i], readings[i]))
                .collect();
            let times: Vec<f64> = (lo..hi).map(|i| i as f64).collect();
            let Ok(solved) = euler_window(
                gradiometer,
                correction,
                &span,
                &times,
                span.len(),
                Drift::Constant,
            ) else {
                continue;
            };
            let Some(Ok(sol)) = solved.get(peak.index - lo) else {
                continue;
            };
            let height = span.iter().map(|(p, _)| p.centre.z).sum::<f64>() / span.len() as f64;
            let depth = height - sol.position.z;
            if !(depth.is_finite() && depth > 0.0) {
                continue;
            }
            located.push(Candidate {
                source: Dipole::new(sol.position, sol.moment),
                depth,
                snr: peak.snr,
                fit: None,
                dirty: true,
                id: 0,
                group: None,
            });
        }
        located
    };
    let mut located: Vec<Candidate> = lines.par_iter().flat_map_iter(line).collect();
    // The strongest first; a weaker one within a depth of a kept one is the same target
    // (Euler from a line off to the side of a source places it to a fraction of its depth).
    located.sort_by(|a, b| b.snr.total_cmp(&a.snr));
    let mut kept: Vec<Candidate> = Vec::new();
    for c in located {
        if kept
            .iter()
            .all(|k| horizontal(&k.source.position, &c.source.position) > k.depth.max(c.depth))
        {
            kept.push(c);
        }
    }
    kept
}

/// The window of a candidate: the samples within [`WINDOW_DEPTHS`] of its depths,
/// horizontally (the nearest [`MAX_WINDOW_SAMPLES`]).
pub(super) fn window_of(grid: &Grid, c: &Candidate) -> Vec<usize> {
    let mut near = grid.near(&c.source.position, WINDOW_DEPTHS * c.depth);
    if near.len() > MAX_WINDOW_SAMPLES {
        near.select_nth_unstable_by(MAX_WINDOW_SAMPLES, |a, b| a.0.total_cmp(&b.0));
        near.truncate(MAX_WINDOW_SAMPLES);
    }
    let mut idx: Vec<usize> = near.into_iter().map(|(_, i)| i).collect();
    idx.sort_unstable();
    idx
}

/// How far from a target its dipole still matters to a search, m: where the gradient it can
/// give (‖∇B‖_F ≤ 15 · 10⁻⁷ |m| / r⁴, T/m) falls to a tenth of the floor (what it leaves
/// beyond moves a sample's ratio A/F by at most 0.1, against a threshold of 3 or more), and at
/// least its window ([`WINDOW_DEPTHS`] of its depths).
pub(super) fn reach_of(t: &Target, floor: f64) -> f64 {
    let m = t.fit.source.moment.norm();
    let r = (15e-7 * m / (0.1 * floor)).powf(0.25);
    if r.is_finite() {
        r.max(WINDOW_DEPTHS * t.depth_m.abs())
    } else {
        f64::INFINITY
    }
}

/// `residual` made again from the survey's readings with every target's dipole taken out of
/// the samples within its reach ([`reach_of`]), in parallel over runs of samples.
pub(super) fn residual_without(
    gradiometer: &CrossGradiometer,
    survey: &Survey<'_>,
    targets: &[Target],
    floor: f64,
    residual: &mut [Readings],
) {
    let reaches: Vec<f64> = targets.iter().map(|t| reach_of(t, floor)).collect();
    // Runs short enough (6.4 m at 0.1 m sampling) that few samples beyond a reach are taken.
    const RESIDUAL_RUN: usize = 64;
    residual
        .par_chunks_mut(RESIDUAL_RUN)
        .enumerate()
        .for_each(|(k, run)| {
            let from = k * RESIDUAL_RUN;
            let poses = &survey.poses[from..from + run.len()];
            // The run's horizontal extent, and the targets that reach into it.
            let (mut lo, mut hi) = (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY));
            for p in poses {
                lo = lo.inf(&p.centre);
                hi = hi.sup(&p.centre);
            }
            let dipoles: Vec<Dipole> = targets
                .iter()
                .zip(&reaches)
                .filter(|(t, r)| {
                    let p = t.fit.source.position;
                    let dx = (lo.x - p.x).max(p.x - hi.x).max(0.0);
                    let dy = (lo.y - p.y).max(p.y - hi.y).max(0.0);
                    // Not finite (a run's positions or a reach): taken out everywhere.
                    let d = dx.hypot(dy);
                    d <= **r || d.is_nan() || r.is_nan()
                })
                .map(|(t, _)| t.fit.source)
                .collect();
            let model = FieldModel {
                dipoles,
                background: Vec3::zeros(),
            };
            for (i, r) in run.iter_mut().enumerate() {
                let raw = &survey.readings[from + i];
                *r = if model.dipoles.is_empty() {
                    *raw
                } else {
                    without(gradiometer, &model, &poses[i], raw)
                };
            }
        });
}
