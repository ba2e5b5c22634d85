//! Detection for a target list (PHYSICS.md, "Detecting targets"): a rotation-invariant
//! amplitude of the tensor at every sample, its noise floor from the noise model, and the peaks
//! of their ratio along each line.
//!
//! Units and frames: readings T, sensor frame; the amplitude A = ‖T‖_F, T/m, of the corrected
//! tensor T (Eq 4 with the first-order offset correction, the response undone), which is the
//! same in every frame: ‖R T Rᵀ‖_F = ‖T‖_F. It needs no attitude, so the INS's error does not
//! reach it, and the Earth's field and its drift do not either (uniform fields cancel in the
//! differences).
//!
//! The floor is the amplitude noise alone gives, F = √E‖δT‖²_F: a unit raw reading j reaches
//! the tensor as its image T_j ([`ReadingImages`]), so white noise σ gives σ² Σ_j ‖T_j‖²_F, and
//! the common-mode error σ_c per axis (the same on the four sensors) gives
//! σ_c² Σ_i ‖Σ_k T_{3k+i}‖²_F — zero on an ideal cross, where it cancels in the differences.
//! Away from every source, A²/F² averages to 1; the signal-to-noise ratio of a sample is A/F.
//!
//! [`find_targets`] makes the list: the peaks of every line; around each, tensor Euler with a
//! base level over the peak's own anomaly ([`euler_window`], one window) for where the source
//! is and how deep; peaks of neighbouring lines within a depth of each other gathered as one
//! candidate; its window, the samples of every line within [`WINDOW_DEPTHS`] depths of it;
//! candidates whose windows overlap fitted together — one dipole each, the background and its
//! drift shared ([`fit_sources`]), weighted by the noise model — and the fitted targets taken
//! out of the readings before the search runs again on what is left, until no peak remains.

use rayon::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::dipole::Dipole;
use super::euler::FirstOrderCorrection;
use super::inversion::{SourceFit, Weights, fit_sources, inverse_factor};
use super::noise::{Mat12, NoiseModel, chi2_p_value, covariance_from_readings};
use super::uncertainty::ReadingImages;
use super::window::{Drift, euler_window};
use super::{CrossGradiometer, FieldModel, PhysicsError, Pose, Readings, Vec3};

/// A target's window reaches this many of its depths from it, horizontally.
pub const WINDOW_DEPTHS: f64 = 3.0;

/// A window holds at most this many samples (the nearest to its target are kept).
pub const MAX_WINDOW_SAMPLES: usize = 1500;

/// A fit takes out of its window's readings every other target within this many of that
/// target's depths of the window, at its last estimate (its field there can still be above the
/// noise summed over the window's samples).
pub const OTHERS_DEPTHS: f64 = 10.0;

/// Searches after the first, on the readings with the targets found so far taken out.
pub const MAX_ROUNDS: usize = 4;

/// The most fits of one search's candidates, each from the last (the fits settle sooner).
pub const MAX_PASSES: usize = 8;

/// The floor F (T/m) of the amplitude under `noise`: √(σ² Σ_j ‖T_j‖²_F + σ_c² Σ_i ‖Σ_k
/// T_{3k+i}‖²_F), `images` those of the raw readings through the response and correction.
pub fn amplitude_floor(images: &ReadingImages, noise: &NoiseModel) -> f64 {
    let white: f64 = images.tensor.iter().map(|t| t.norm_squared()).sum();
    let common: f64 = (0..3)
        .map(|i| {
            (0..4)
                .map(|k| images.tensor[3 * k + i])
                .sum::<super::Mat3>()
                .norm_squared()
        })
        .sum();
    (noise.sigma * noise.sigma * white + noise.sigma_common * noise.sigma_common * common).sqrt()
}

/// The amplitude A = ‖T‖_F (T/m) of one sample's corrected tensor, from its raw readings (T,
/// sensor frame); `None` when a reading is not finite.
pub fn amplitude(
    gradiometer: &CrossGradiometer,
    correction: &FirstOrderCorrection,
    readings: &Readings,
) -> Option<f64> {
    let seen = gradiometer.undo_response(readings);
    let (t, _) = correction.apply(&seen);
    let a = t.norm();
    a.is_finite().then_some(a)
}

/// A peak of the signal-to-noise ratio along a line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// The sample's index within the line.
    pub index: usize,
    /// Its signal-to-noise ratio A/F.
    pub snr: f64,
}

/// The peaks of `snr` (one line, its samples in order; NaN where a sample has none): samples
/// at or above `threshold` that are the highest between the nearest higher samples on either
/// side — or the line's end — by at least `prominence` (the drop to the higher of the two
/// lowest points between them and those higher samples). A plateau's first sample stands for
/// it. Noise on the top of one anomaly makes small bumps; the prominence keeps them from being
/// targets of their own.
pub fn line_peaks(snr: &[f64], threshold: f64, prominence: f64) -> Vec<Peak> {
    let n = snr.len();
    let value = |i: usize| {
        if snr[i].is_nan() {
            f64::NEG_INFINITY
        } else {
            snr[i]
        }
    };
    let mut peaks = Vec::new();
    let mut i = 0;
    while i < n {
        let v = value(i);
        if v < threshold {
            i += 1;
            continue;
        }
        // The plateau i..end of equal values.
        let mut end = i + 1;
        while end < n && value(end) == v {
            end += 1;
        }
        let left_lower = i == 0 || value(i - 1) < v;
        let right_lower = end == n || value(end) < v;
        if left_lower && right_lower {
            // The lowest point on each side before a higher sample (or the end).
            let mut left_min = v;
            let mut j = i;
            while j > 0 && value(j - 1) <= v {
                j -= 1;
                left_min = left_min.min(value(j));
            }
            let left_higher = j > 0;
            let mut right_min = v;
            let mut j = end;
            while j < n && value(j) <= v {
                right_min = right_min.min(value(j));
                j += 1;
            }
            let right_higher = j < n;
            // Against the higher ground on each side: a side without any is no constraint.
            let base = match (left_higher, right_higher) {
                (true, true) => left_min.max(right_min),
                (true, false) => left_min,
                (false, true) => right_min,
                (false, false) => left_min.min(right_min),
            };
            if v - base >= prominence || !(left_higher || right_higher) {
                peaks.push(Peak { index: i, snr: v });
            }
        }
        i = end;
    }
    peaks
}

/// A survey as detection takes it: each sample's pose and raw readings (T, sensor frame), its
/// line (a number 0..L, L the count of lines: the caller numbers its line ids densely; the
/// samples of one line in the order they were recorded) and time (s; `None`: no drift is
/// fitted).
#[derive(Debug, Clone, Copy)]
pub struct Survey<'a> {
    pub poses: &'a [Pose],
    pub readings: &'a [Readings],
    pub lines: &'a [usize],
    pub times: Option<&'a [f64]>,
}

/// What detection is asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detect {
    /// The signal-to-noise ratio A/F a peak must reach.
    pub snr: f64,
    /// The most targets the list holds (the strongest are kept).
    pub max_targets: usize,
    /// Below this χ² p-value a target is `Inconsistent`.
    pub min_p_value: f64,
}

/// How far to trust a target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetStatus {
    /// The fit explains its window and the moment stands out of its error.
    Ok,
    /// The moment is within three standard errors of zero (|m| < 3 √trace C_m), or a
    /// position's standard error is not known.
    Uncertain,
    /// The fit does not explain its window's readings (p-value below `min_p_value`): another
    /// source, or a model that is not a dipole.
    Inconsistent,
}

/// One target of the list.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// The fitted dipole (m, A·m², world) with its standard errors and position covariance.
    pub fit: SourceFit,
    /// Depth below the mean sensor height of its window, m.
    pub depth_m: f64,
    /// The highest signal-to-noise ratio of the peaks it was found from.
    pub snr: f64,
    /// The highest A/F its fitted dipole alone gives at a sample of its window (the analytic
    /// gradient's norm over the floor).
    pub model_snr: f64,
    pub status: TargetStatus,
    /// χ², its degrees of freedom and p-value of the fit its window was part of.
    pub chi2: f64,
    pub dof: usize,
    pub p_value: Option<f64>,
    /// Samples and lines in that fit's window.
    pub samples: usize,
    pub lines: usize,
    pub iterations: usize,
}

/// The target list and what it was made from.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    pub targets: Vec<Target>,
    /// The amplitude's noise floor F, T/m.
    pub floor: f64,
    /// Candidates the searches found (peaks gathered across lines), over every round.
    pub candidates: usize,
    /// Candidates that their fits showed to be part of another target, and went into it.
    pub merged: usize,
}

/// A candidate: where a peak's Euler (then its last fit) puts its source, the peak's strength,
/// its last fit, and whether its group must be fitted again (it is new, or something that
/// reaches its window has moved).
#[derive(Debug, Clone)]
struct Candidate {
    source: Dipole,
    depth: f64,
    snr: f64,
    fit: Option<Target>,
    dirty: bool,
    /// Its number in the search.
    id: usize,
    /// What the last fit of its group leaves to fit again from.
    group: Option<Arc<GroupState>>,
}

/// What a group's fit leaves its members: the members' ids, the background found, and the
/// window's samples with their whitening (L⁻¹ of each Σ, 1/nT; kept while the job's
/// [`WHITENING_KEPT`] allows), for the group's next fit.
#[derive(Debug)]
struct GroupState {
    ids: Vec<usize>,
    level: Level,
    window: Option<KeptWindow>,
}

/// A window's samples (sorted) and their whitening, counted in the job's `kept` samples while
/// it lives.
#[derive(Debug)]
struct KeptWindow {
    idx: Vec<usize>,
    factors: Vec<Mat12>,
    kept: Arc<AtomicUsize>,
}

impl KeptWindow {
    /// The window kept, if the job's kept samples stay within [`WHITENING_KEPT`] with it.
    fn new(idx: Vec<usize>, factors: Vec<Mat12>, kept: &Arc<AtomicUsize>) -> Option<Self> {
        let n = idx.len();
        let room = kept
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |k| {
                (k + n <= WHITENING_KEPT).then_some(k + n)
            })
            .is_ok();
        room.then(|| Self {
            idx,
            factors,
            kept: kept.clone(),
        })
    }
}

impl Drop for KeptWindow {
    fn drop(&mut self) {
        self.kept.fetch_sub(self.idx.len(), Ordering::Relaxed);
    }
}

/// A window's background as its fit found it: B0 (T, world) at `time` (the survey's clock,
/// s; 0 without times) and its drift Ḃ0 (T/s; zero without times).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Level {
    b0: Vec3,
    drift: Vec3,
    time: f64,
}

impl Candidate {
    /// Whether a change of `other` matters to this candidate's fit: `other` is within
    /// [`OTHERS_DEPTHS`] of its depths of this one's window, where a fit takes it out of the
    /// readings at its last estimate.
    fn reached_by(&self, other: &Candidate) -> bool {
        let d = horizontal(&self.source.position, &other.source.position);
        let reach = WINDOW_DEPTHS * self.depth + OTHERS_DEPTHS * other.depth;
        // A distance or depth that is not finite reaches everything.
        d <= reach || d.is_nan() || reach.is_nan()
    }
}

/// Mark dirty every candidate of `found` that one of `moved` (candidates that changed, where
/// they are now) reaches, but itself.
fn dirty_near(found: &mut [Candidate], moved: &[Candidate]) {
    for c in found.iter_mut() {
        if moved.iter().any(|m| m.id != c.id && c.reached_by(m)) {
            c.dirty = true;
        }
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
    let full = noise.sigma_common > 0.0 || noise.attitude_sigma > 0.0;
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
        let make = |i: usize| -> Result<Mat12, PhysicsError> {
            covariance_from_readings(gradiometer, &survey.readings[i], noise)
                .as_ref()
                .and_then(inverse_factor)
                .ok_or(PhysicsError::InvalidSigma(noise.sigma))
        };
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
fn absorbed(fits: &[Target], snr: f64) -> Vec<usize> {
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

/// `readings` (T, sensor frame, at `pose`) less what `model`'s field (its dipoles: its
/// background is zero) adds to them; the readings as they are where the model cannot be
/// evaluated (a sensor on a source).
fn without(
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
fn line_members(lines: &[usize]) -> Vec<Vec<usize>> {
    let count = lines.iter().max().map_or(0, |m| m + 1);
    let mut members = vec![Vec::new(); count];
    for (i, &l) in lines.iter().enumerate() {
        members[l].push(i);
    }
    members.retain(|m| !m.is_empty());
    members
}

/// Horizontal distance, m.
fn horizontal(a: &Vec3, b: &Vec3) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

/// The candidates of one search: every line's peaks, each located by Euler with a base level
/// over its own anomaly (the samples on either side down to a tenth of its peak's ratio, at
/// least five each way), then those of neighbouring lines within half a depth of a stronger
/// one merged into it.
fn line_candidates(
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
fn window_of(grid: &Grid, c: &Candidate) -> Vec<usize> {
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
fn reach_of(t: &Target, floor: f64) -> f64 {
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
fn residual_without(
    gradiometer: &CrossGradiometer,
    survey: &Survey<'_>,
    targets: &[Target],
    floor: f64,
    residual: &mut [Readings],
) {
    let reaches: Vec<f64> = targets.iter().map(|t| reach_of(t, floor)).collect();
    // Runs short enough (6.4 m at 0.1 m sampling) that few samples beyond a reach are taken.
    const RUN: usize = 64;
    residual
        .par_chunks_mut(RUN)
        .enumerate()
        .for_each(|(k, run)| {
            let from = k * RUN;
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

/// A candidate's target, the ids of the group it was fitted in and that group's background.
type GroupFit = (Target, Arc<GroupState>);
/// A group's fits: each member's index and target, and the background found.
type MemberFits = (Vec<(usize, Target)>, Option<Arc<GroupState>>);

/// A sample's whitening, L⁻¹ of its Σ (1/nT), or why it cannot be made.
type SampleWhitening<'a> = dyn Fn(usize) -> Result<Mat12, PhysicsError> + Sync + 'a;

/// The most window samples whose whitening a job keeps for its later fits (1,152 bytes
/// each: 150 MB); past that, a window's whitening is made for each fit.
const WHITENING_KEPT: usize = 1 << 17;

/// The survey's sample centres in square cells, for the samples near a point.
struct Grid {
    cell: f64,
    /// Each cell's samples: a range of `order`.
    cells: std::collections::HashMap<(i64, i64), std::ops::Range<usize>>,
    /// The samples' indices by cell.
    order: Vec<usize>,
    centres: Vec<Vec3>,
}

impl Grid {
    /// Cells of a size that holds about 32 samples each, over the samples' horizontal extent.
    fn new(poses: &[Pose]) -> Self {
        let centres: Vec<Vec3> = poses.iter().map(|p| p.centre).collect();
        let (mut lo, mut hi) = (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY));
        for c in &centres {
            lo = lo.inf(c);
            hi = hi.sup(c);
        }
        let area = ((hi.x - lo.x).max(1.0) * (hi.y - lo.y).max(1.0)).max(1.0);
        let cell = (32.0 * area / centres.len().max(1) as f64).sqrt();
        let cell = if cell.is_finite() && cell > 0.0 {
            cell
        } else {
            1.0
        };
        // The samples by cell (in their order within one), each cell a range of them: a
        // counting sort, one look-up a run of samples in the same cell (a line's consecutive
        // samples mostly are).
        let mut id_of: std::collections::HashMap<(i64, i64), usize> =
            std::collections::HashMap::new();
        let mut counts: Vec<usize> = Vec::new();
        let mut last: Option<((i64, i64), usize)> = None;
        let cell_of: Vec<usize> = centres
            .iter()
            .map(|c| {
                let key = Self::key(cell, c);
                let id = match last {
                    Some((k, id)) if k == key => id,
                    _ => {
                        let next = counts.len();
                        let id = *id_of.entry(key).or_insert(next);
                        if id == next {
                            counts.push(0);
                        }
                        last = Some((key, id));
                        id
                    }
                };
                counts[id] += 1;
                id
            })
            .collect();
        let mut starts = Vec::with_capacity(counts.len() + 1);
        let mut total = 0;
        starts.push(0);
        for c in &counts {
            total += c;
            starts.push(total);
        }
        let mut fill = starts.clone();
        let mut order = vec![0; cell_of.len()];
        for (i, &id) in cell_of.iter().enumerate() {
            order[fill[id]] = i;
            fill[id] += 1;
        }
        let cells = id_of
            .into_iter()
            .map(|(key, id)| (key, starts[id]..starts[id + 1]))
            .collect();
        Self {
            cell,
            cells,
            order,
            centres,
        }
    }

    fn key(cell: f64, c: &Vec3) -> (i64, i64) {
        ((c.x / cell).floor() as i64, (c.y / cell).floor() as i64)
    }

    /// The samples within `reach` (m) of `at` horizontally, with their distances.
    fn near(&self, at: &Vec3, reach: f64) -> Vec<(f64, usize)> {
        let mut out = Vec::new();
        if !(reach.is_finite() && reach >= 0.0) {
            return out;
        }
        let (x0, y0) = Self::key(self.cell, &(at - Vec3::new(reach, reach, 0.0)));
        let (x1, y1) = Self::key(self.cell, &(at + Vec3::new(reach, reach, 0.0)));
        // A reach of more cells than the grid holds: every cell, once.
        let span = |a: i64, b: i64| b.saturating_sub(a).saturating_add(1);
        if span(x0, x1).saturating_mul(span(y0, y1)) as f64 > self.cells.len() as f64 {
            for members in self.order.chunks(1 << 12) {
                self.push_near(members, at, reach, &mut out);
            }
            return out;
        }
        for x in x0..=x1 {
            for y in y0..=y1 {
                if let Some(members) = self.cells.get(&(x, y)) {
                    self.push_near(&self.order[members.clone()], at, reach, &mut out);
                }
            }
        }
        out
    }

    fn push_near(&self, members: &[usize], at: &Vec3, reach: f64, out: &mut Vec<(f64, usize)>) {
        for &i in members {
            let d = horizontal(&self.centres[i], at);
            if d <= reach {
                out.push((d, i));
            }
        }
    }
}

/// Fit every group of candidates whose windows overlap, the groups in parallel (a group whose
/// members are clean and together as at their last fit keeps its fits): one target per
/// candidate with what its group's fit leaves (`GroupState`), in the candidates' order
/// (`None` where its group's fit could not be made); `floor` the amplitude's, T/m. `weights`
/// makes a sample's whitening (none: σ alone); `kept` counts the window samples whose
/// whitening the groups keep.
#[allow(clippy::too_many_arguments)]
fn fit_groups(
    gradiometer: &CrossGradiometer,
    survey: &Survey<'_>,
    grid: &Grid,
    found: &[Candidate],
    noise: &NoiseModel,
    floor: f64,
    detect: &Detect,
    weights: Option<&SampleWhitening<'_>>,
    kept: &Arc<AtomicUsize>,
) -> Result<Vec<Option<GroupFit>>, PhysicsError> {
    // Union–find over overlapping windows (two windows overlap when their reaches do).
    let mut group: Vec<usize> = (0..found.len()).collect();
    fn root(g: &mut [usize], mut i: usize) -> usize {
        while g[i] != i {
            g[i] = g[g[i]];
            i = g[i];
        }
        i
    }
    for a in 0..found.len() {
        for b in a + 1..found.len() {
            let reach = WINDOW_DEPTHS * (found[a].depth + found[b].depth);
            if horizontal(&found[a].source.position, &found[b].source.position) < reach {
                let (ra, rb) = (root(&mut group, a), root(&mut group, b));
                group[ra] = rb;
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = vec![Vec::new(); found.len()];
    for i in 0..found.len() {
        let r = root(&mut group, i);
        groups[r].push(i);
    }
    groups.retain(|g| !g.is_empty());
    // The costliest first (a fit of n sources costs about n³ of one: n windows, n² blocks),
    // one group a task, so that no large fit is left to run alone at the end.
    groups.sort_by_key(|g| {
        let dirty = g.iter().any(|&m| found[m].dirty || found[m].fit.is_none());
        std::cmp::Reverse((dirty, g.len()))
    });
    let fitted: Vec<MemberFits> = groups
        .par_iter()
        .with_max_len(1)
        .map(|members| {
            // A group with nothing new in or around it keeps its fits.
            let mut ids: Vec<usize> = members.iter().map(|&m| found[m].id).collect();
            ids.sort_unstable();
            if members
                .iter()
                .all(|&m| !found[m].dirty && found[m].group.as_ref().is_some_and(|g| g.ids == ids))
                && let Some(fits) = members
                    .iter()
                    .map(|&m| found[m].fit.clone().map(|t| (m, t)))
                    .collect::<Option<Vec<_>>>()
            {
                return Ok((fits, found[members[0]].group.clone()));
            }
            fit_group(
                gradiometer,
                survey,
                grid,
                found,
                members,
                noise,
                floor,
                detect,
                weights,
                ids,
                kept,
            )
        })
        .collect::<Result<_, PhysicsError>>()?;
    let mut out: Vec<Option<GroupFit>> = vec![None; found.len()];
    for (fits, group) in fitted {
        let Some(group) = group else { continue };
        for (m, t) in fits {
            out[m] = Some((t, group.clone()));
        }
    }
    Ok(out)
}

/// The fit of one group of candidates (`members` of `found`) over their windows' samples,
/// the other candidates that reach the windows taken out at their last estimate, started from
/// the members' last fits (the background from the first's that has one): each member's
/// target and the background found, none when the fit could not be made (its start
/// degenerate, a sensor on a source).
#[allow(clippy::too_many_arguments)]
fn fit_group(
    gradiometer: &CrossGradiometer,
    survey: &Survey<'_>,
    grid: &Grid,
    found: &[Candidate],
    members: &[usize],
    noise: &NoiseModel,
    floor: f64,
    detect: &Detect,
    weights: Option<&SampleWhitening<'_>>,
    ids: Vec<usize>,
    kept: &Arc<AtomicUsize>,
) -> Result<MemberFits, PhysicsError> {
    let mut idx: Vec<usize> = members
        .iter()
        .flat_map(|&m| window_of(grid, &found[m]))
        .collect();
    idx.sort_unstable();
    idx.dedup();
    if idx.is_empty() {
        return Ok((Vec::new(), None));
    }
    let poses: Vec<Pose> = idx.iter().map(|&i| survey.poses[i]).collect();
    // The other groups' targets that reach a member's window ([`OTHERS_DEPTHS`] of their
    // depths beyond it: a fit weighs every sample, a search only its peaks), at their last
    // estimate, taken out: those whose change makes the group dirty ([`Candidate::reached_by`]).
    let others = FieldModel {
        dipoles: (0..found.len())
            .filter(|i| !members.contains(i))
            .filter(|&i| members.iter().any(|&m| found[m].reached_by(&found[i])))
            .map(|i| found[i].source)
            .collect(),
        background: Vec3::zeros(),
    };
    let readings: Vec<Readings> = idx
        .iter()
        .map(|&i| {
            if others.dipoles.is_empty() {
                survey.readings[i]
            } else {
                without(gradiometer, &others, &survey.poses[i], &survey.readings[i])
            }
        })
        .collect();
    // Times about the window's mean, so that B0 is the window's middle level.
    let mean = survey.times.map_or(0.0, |t| {
        idx.iter().map(|&i| t[i]).sum::<f64>() / idx.len() as f64
    });
    let times: Vec<f64> = match survey.times {
        Some(t) => idx.iter().map(|&i| t[i] - mean).collect(),
        None => vec![0.0; idx.len()],
    };
    let starts: Vec<Dipole> = members.iter().map(|&m| found[m].source).collect();
    // The background's start: a member's last fit's, at this window's middle time; or the
    // window's mean centre field less the sources' there, not drifting.
    let last = |m: &usize| found[*m].group.as_ref();
    let (background, drift) = match members.iter().find_map(|m| last(m).map(|g| g.level)) {
        Some(l) => (l.b0 + l.drift * (mean - l.time), l.drift),
        None => (
            start_background(gradiometer, &poses, &readings, &starts),
            Vec3::zeros(),
        ),
    };
    let drift = survey.times.map(|_| drift);
    // The window's whitening: each sample's from a member's last fit whose window held it,
    // made otherwise.
    let white = match weights {
        Some(make) => {
            let before = members
                .iter()
                .filter_map(last)
                .find_map(|g| g.window.as_ref());
            Some(whitening_of(&idx, before, make)?)
        }
        None => None,
    };
    let w = match &white {
        Some(factors) => Weights::Whitened {
            factors,
            sigma: noise.sigma,
        },
        None => Weights::Sigma(Some(noise.sigma)),
    };
    let Ok((shared, sources)) = fit_sources(
        gradiometer,
        &poses,
        &readings,
        &times,
        &starts,
        background,
        drift,
        w,
    ) else {
        return Ok((Vec::new(), None));
    };
    let level = Level {
        b0: shared.background,
        drift: shared.drift.unwrap_or_else(Vec3::zeros),
        time: mean,
    };
    // Kept for the next fit while the job's budget holds it.
    let window = white.and_then(|w| KeptWindow::new(idx.clone(), w, kept));
    let chi2 = shared.chi2.unwrap_or(f64::NAN);
    let p_value = chi2_p_value(chi2, shared.dof);
    let height = poses.iter().map(|p| p.centre.z).sum::<f64>() / poses.len() as f64;
    let mut out = Vec::with_capacity(members.len());
    let mut lines: Vec<usize> = idx.iter().map(|&i| survey.lines[i]).collect();
    lines.sort_unstable();
    lines.dedup();
    for (&m, fit) in members.iter().zip(sources) {
        let alone = FieldModel {
            dipoles: vec![fit.source],
            background: Vec3::zeros(),
        };
        let model_snr = poses
            .iter()
            .map(|p| alone.gradient(&p.centre).norm() / floor)
            .fold(0.0, f64::max);
        let moment_var: Option<f64> = fit.moment_std.iter().map(|s| s.map(|s| s * s)).sum();
        let significant = moment_var.is_some_and(|v| fit.source.moment.norm() >= 3.0 * v.sqrt());
        let located = fit.position_std.iter().all(Option::is_some);
        let status = if p_value.is_some_and(|p| p < detect.min_p_value) || !shared.converged {
            TargetStatus::Inconsistent
        } else if significant && located {
            TargetStatus::Ok
        } else {
            TargetStatus::Uncertain
        };
        out.push((
            m,
            Target {
                depth_m: height - fit.source.position.z,
                fit,
                snr: found[m].snr,
                model_snr,
                status,
                chi2,
                dof: shared.dof,
                p_value,
                samples: idx.len(),
                lines: lines.len(),
                iterations: shared.iterations,
            },
        ));
    }
    Ok((out, Some(Arc::new(GroupState { ids, level, window }))))
}

/// The whitening of window samples `idx` (sorted): each sample's from `before` (a window,
/// sorted, and its whitening) where that holds it, made by `make` otherwise.
fn whitening_of(
    idx: &[usize],
    before: Option<&KeptWindow>,
    make: &SampleWhitening<'_>,
) -> Result<Vec<Mat12>, PhysicsError> {
    let (at, old): (&[usize], &[Mat12]) = before.map_or((&[], &[]), |k| (&k.idx, &k.factors));
    let mut j = 0;
    idx.iter()
        .map(|&i| {
            while j < at.len() && at[j] < i {
                j += 1;
            }
            match at.get(j) {
                Some(&a) if a == i => Ok(old[j]),
                _ => make(i),
            }
        })
        .collect()
}

/// A start for the background (T, world): the mean over `poses` of the world centre field the
/// readings give less that of the `sources`.
fn start_background(
    gradiometer: &CrossGradiometer,
    poses: &[Pose],
    readings: &[Readings],
    sources: &[Dipole],
) -> Vec3 {
    let model = FieldModel {
        dipoles: sources.to_vec(),
        background: Vec3::zeros(),
    };
    let mut sum = Vec3::zeros();
    for (p, r) in poses.iter().zip(readings) {
        let seen = gradiometer.undo_response(r);
        let centre = (seen[0] + seen[1] + seen[2] + seen[3]) * 0.25;
        sum += p.rotation() * centre - model.field(&p.centre);
    }
    let b = sum / poses.len() as f64;
    if b.iter().all(|x| x.is_finite()) {
        b
    } else {
        Vec3::zeros()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::gradiometer::real_instrument;
    use crate::physics::noise::draw_survey_readings;
    use crate::physics::{Dipole, FieldModel, Pose, Vec3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The Earth's field of PHYSICS.md's example, T, world.
    const EARTH: [f64; 3] = [2.1e-5, 1.5e-6, -4.4e-5];

    /// Away from every source, with the Earth's field, an attitude error and common-mode
    /// noise in the readings, A²/F² averages to 1 over 20,000 draws (to 2 %; its sampling
    /// error is about 0.5 %), with and without a common-mode term.
    #[test]
    fn the_floor_is_the_amplitude_of_noise_alone() {
        let g = real_instrument();
        let correction = FirstOrderCorrection::new(&g).unwrap();
        let images = ReadingImages::new(&correction, g.response());
        let model = FieldModel {
            dipoles: vec![],
            background: Vec3::from(EARTH),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (sigma, common) in [(0.02e-9, 0.0), (0.02e-9, 0.5e-9)] {
            let noise = NoiseModel {
                sigma,
                sigma_common: common,
                attitude_sigma: 0.01f64.to_radians(),
            };
            let floor = amplitude_floor(&images, &noise);
            if common > 0.0 {
                // The common-mode term is a part of F² this test would miss were it left out.
                let white = amplitude_floor(&images, &NoiseModel::white(sigma));
                assert!((floor / white).powi(2) > 1.1, "{floor} vs {white}");
            }
            let draws = 20_000;
            let mean: f64 = (0..draws)
                .map(|i| {
                    let pose = Pose::with_attitude(
                        Vec3::new(i as f64, 0.0, 0.0),
                        [3.0, -2.0, (i % 360) as f64],
                    );
                    let (_, r) = draw_survey_readings(&g, &model, &pose, &noise, &mut rng);
                    let a = amplitude(&g, &correction, &r).unwrap();
                    (a / floor).powi(2)
                })
                .sum::<f64>()
                / draws as f64;
            assert!((mean - 1.0).abs() < 0.02, "σ_c {common}: mean A²/F² {mean}");
        }
        // The common-mode term is there (the gains and offsets keep it from cancelling) and
        // small beside a white term of the same σ.
        let white = amplitude_floor(&images, &NoiseModel::white(1e-9));
        let common = amplitude_floor(
            &images,
            &NoiseModel {
                sigma: 1e-30,
                sigma_common: 1e-9,
                attitude_sigma: 0.0,
            },
        );
        assert!(common > 0.0 && common < 0.2 * white, "{common} vs {white}");
    }

    /// A line over a dipole: its amplitude is ‖G‖ of the dipole's field (the analytic gradient,
    /// not Eq 4's differences) to the finite baseline's error, and the one peak above the
    /// threshold is at the sample nearest the source, whatever the noise on its top.
    #[test]
    fn a_dipole_makes_one_peak_above_it() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let correction = FirstOrderCorrection::new(&g).unwrap();
        let images = ReadingImages::new(&correction, None);
        let source = Dipole::new(Vec3::new(3.0, 1.0, -12.0), Vec3::new(200.0, -100.0, 400.0));
        let model = FieldModel {
            dipoles: vec![source],
            background: Vec3::from(EARTH),
        };
        let noise = NoiseModel {
            sigma: 0.05e-9,
            sigma_common: 0.0,
            attitude_sigma: 0.01f64.to_radians(),
        };
        let floor = amplitude_floor(&images, &noise);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..20 {
            let snr: Vec<f64> = (0..401)
                .map(|i| {
                    let pose = Pose::new(Vec3::new(-100.0 + 0.5 * i as f64, 0.0, 0.0), 90.0);
                    let (_, r) = draw_survey_readings(&g, &model, &pose, &noise, &mut rng);
                    amplitude(&g, &correction, &r).unwrap() / floor
                })
                .collect();
            let peaks = line_peaks(&snr, 6.0, 3.0);
            assert_eq!(peaks.len(), 1, "{peaks:?}");
            // The sample at x = 3 m is index 206; the amplitude's top is flat over a few.
            let x = -100.0 + 0.5 * peaks[0].index as f64;
            assert!((x - 3.0).abs() < 4.0, "peak at {x} m");
        }
        // Noise-free, the amplitude against the analytic gradient's norm at the centre.
        let pose = Pose::new(Vec3::new(3.0, 0.0, 0.0), 0.0);
        let r = g.readings(&model, &pose).unwrap();
        let a = amplitude(&g, &correction, &r).unwrap();
        let exact = model.gradient(&pose.centre).norm();
        assert!((a / exact - 1.0).abs() < 0.01, "{a} vs {exact}");
    }

    /// A window's whitening from the last one's: the samples both hold take the last one's
    /// (marked matrices), the others are made (each the identity times its index); a window is
    /// kept only while the job's count stays within the budget, and gives its samples back
    /// when it goes.
    #[test]
    fn a_window_takes_its_whitening_from_the_last_where_that_holds_the_sample() {
        let kept = Arc::new(AtomicUsize::new(0));
        let marked = |i: usize| Mat12::from_element(-(i as f64));
        let before = KeptWindow::new(
            vec![1, 3, 5, 8],
            vec![1, 3, 5, 8].into_iter().map(marked).collect(),
            &kept,
        )
        .unwrap();
        assert_eq!(kept.load(Ordering::Relaxed), 4);
        let made = |i: usize| -> Result<Mat12, PhysicsError> { Ok(Mat12::identity() * i as f64) };
        let idx = [0, 1, 2, 3, 6, 8, 9];
        let white = whitening_of(&idx, Some(&before), &made).unwrap();
        for (&i, w) in idx.iter().zip(&white) {
            let expected = if [1, 3, 8].contains(&i) {
                marked(i)
            } else {
                Mat12::identity() * i as f64
            };
            assert_eq!(*w, expected, "sample {i}");
        }
        let fresh = whitening_of(&idx, None, &made).unwrap();
        assert!(
            idx.iter()
                .zip(&fresh)
                .all(|(&i, w)| *w == Mat12::identity() * i as f64)
        );
        let failing = |_: usize| -> Result<Mat12, PhysicsError> { Err(PhysicsError::NoSamples) };
        assert!(whitening_of(&[1, 3], Some(&before), &failing).is_ok());
        assert!(whitening_of(&[1, 2], Some(&before), &failing).is_err());
        let too_many = vec![0; WHITENING_KEPT - 3];
        let refused = KeptWindow::new(too_many, Vec::new(), &kept);
        assert!(refused.is_none());
        assert_eq!(kept.load(Ordering::Relaxed), 4);
        drop(before);
        assert_eq!(kept.load(Ordering::Relaxed), 0);
        let now = KeptWindow::new(vec![0; WHITENING_KEPT - 3], Vec::new(), &kept);
        assert!(now.is_some());
        assert_eq!(kept.load(Ordering::Relaxed), WHITENING_KEPT - 3);
    }

    /// Peaks by hand: a plateau stands once, a bump on a higher one's flank is not a peak of
    /// its own, two tops separated by a deep valley are two, NaN breaks nothing.
    #[test]
    fn peaks_are_local_tops_with_their_prominence() {
        let s = [0.0, 7.0, 7.0, 1.0, 9.0, 8.5, 8.8, 2.0, f64::NAN, 6.5, 0.0];
        let p = line_peaks(&s, 6.0, 3.0);
        let idx: Vec<usize> = p.iter().map(|p| p.index).collect();
        // 1 (plateau 7, valley 1 to the higher 9: prominence 6), 4 (the highest of its
        // side), not 6 (8.8 drops only to 8.5 before the higher 9), 9 (6.5, valleys to NaN
        // and the end: no higher ground on its right, its left's lowest is the NaN gap).
        assert_eq!(idx, vec![1, 4, 9]);
        assert!(line_peaks(&s, 10.0, 3.0).is_empty());
        assert_eq!(line_peaks(&[8.0; 5], 6.0, 3.0).len(), 1);
    }

    /// Seven lines 5 m apart, 61 samples each (2 m apart, 1 s apart, one line after the
    /// other), over `targets`, with the Earth's field drifting, white, common-mode and
    /// attitude noise drawn: the survey and its reported poses.
    struct Drawn {
        poses: Vec<Pose>,
        readings: Vec<Readings>,
        lines: Vec<usize>,
        times: Vec<f64>,
    }

    fn survey_noise() -> NoiseModel {
        NoiseModel {
            sigma: 0.05e-9,
            sigma_common: 0.1e-9,
            attitude_sigma: 0.005f64.to_radians(),
        }
    }

    fn draw_survey(g: &CrossGradiometer, targets: &[Dipole], rng: &mut ChaCha8Rng) -> Drawn {
        let lines: Vec<f64> = (0..7).map(|l| -15.0 + 5.0 * l as f64).collect();
        let xs: Vec<f64> = (0..61).map(|i| -60.0 + 2.0 * i as f64).collect();
        draw_survey_on(g, targets, &lines, &xs, rng)
    }

    /// A survey of lines along x at `lines` (y, m), samples at `xs` on each, one a second.
    fn draw_survey_on(
        g: &CrossGradiometer,
        targets: &[Dipole],
        lines: &[f64],
        xs: &[f64],
        rng: &mut ChaCha8Rng,
    ) -> Drawn {
        let rate = Vec3::new(2e-11, -1e-11, 1e-11);
        let mut d = Drawn {
            poses: vec![],
            readings: vec![],
            lines: vec![],
            times: vec![],
        };
        for (l, &y) in lines.iter().enumerate() {
            for &x in xs {
                let t = d.poses.len() as f64;
                let model = FieldModel {
                    dipoles: targets.to_vec(),
                    background: Vec3::from(EARTH) + rate * t,
                };
                let pose = Pose::with_attitude(Vec3::new(x, y, 0.0), [1.0, -2.0, 0.0]);
                let (seen, r) = draw_survey_readings(g, &model, &pose, &survey_noise(), rng);
                d.poses.push(seen);
                d.readings.push(r);
                d.lines.push(l);
                d.times.push(t);
            }
        }
        d
    }

    fn detect(g: &CrossGradiometer, d: &Drawn) -> Detection {
        let correction = FirstOrderCorrection::new(g).unwrap();
        let survey = Survey {
            poses: &d.poses,
            readings: &d.readings,
            lines: &d.lines,
            times: Some(&d.times),
        };
        let ask = Detect {
            snr: 6.0,
            max_targets: 1000,
            min_p_value: 1e-3,
        };
        find_targets(g, &correction, &survey, &survey_noise(), &ask, &|| true).unwrap()
    }

    /// Three targets of different depths and moments (peak ratios about 20 to 100): each
    /// found once in every one of 30 draws, nothing else, and their position errors over the
    /// standard errors reported have an RMS within 0.8–1.25 on every axis over the 90 targets.
    #[test]
    fn every_target_is_found_once_with_an_honest_position() {
        let g = real_instrument();
        let truth = [
            Dipole::new(Vec3::new(-30.0, -5.0, -5.0), Vec3::new(30.0, -20.0, -40.0)),
            Dipole::new(Vec3::new(0.0, 7.0, -8.0), Vec3::new(-20.0, 20.0, 30.0)),
            Dipole::new(Vec3::new(35.0, 0.0, -6.0), Vec3::new(0.0, 40.0, -20.0)),
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let mut z2 = [0.0; 3];
        let mut count = 0;
        for draw in 0..30 {
            let d = draw_survey(&g, &truth, &mut rng);
            let found = detect(&g, &d);
            let brief: Vec<String> = found
                .targets
                .iter()
                .map(|t| {
                    format!(
                        "{:.2?} |m| {:.2} snr {:.1} {:?} p {:.3?} χ² {:.1}/{} it {} n {}",
                        t.fit.source.position.as_slice(),
                        t.fit.source.moment.norm(),
                        t.snr,
                        t.status,
                        t.p_value,
                        t.chi2,
                        t.dof,
                        t.iterations,
                        t.samples
                    )
                })
                .collect();
            assert_eq!(found.targets.len(), 3, "draw {draw}: {brief:#?}");
            for t in &truth {
                let near: Vec<&Target> = found
                    .targets
                    .iter()
                    .filter(|f| (f.fit.source.position - t.position).norm() < 2.0)
                    .collect();
                assert_eq!(near.len(), 1, "draw {draw}: {t:?} in {:?}", found.targets);
                let f = near[0];
                assert_eq!(f.status, TargetStatus::Ok, "draw {draw}: {brief:#?}");
                assert!((f.depth_m + t.position.z).abs() < 1.0);
                for (a, z2) in z2.iter_mut().enumerate() {
                    let z =
                        (f.fit.source.position[a] - t.position[a]) / f.fit.position_std[a].unwrap();
                    *z2 += z * z;
                }
                count += 1;
            }
        }
        for (a, s) in z2.iter().enumerate() {
            let rms = (s / count as f64).sqrt();
            assert!((0.8..1.25).contains(&rms), "axis {a}: RMS {rms}");
        }
    }

    /// A survey dense enough that every window is cut to its nearest [`MAX_WINDOW_SAMPLES`]
    /// (lines 1 m apart, a sample every 0.2 m): two targets, 4 m and 7 m down, each found in
    /// every one of 40 draws, and their position errors over the standard errors reported have
    /// an RMS within 0.8–1.25 on every axis over the 80 targets.
    #[test]
    fn a_window_cut_to_its_nearest_samples_keeps_honest_positions() {
        let g = real_instrument();
        let truth = [
            Dipole::new(Vec3::new(-18.0, -3.0, -4.0), Vec3::new(6.0, -4.0, -8.0)),
            Dipole::new(Vec3::new(18.0, 2.0, -7.0), Vec3::new(-20.0, 15.0, 25.0)),
        ];
        let lines: Vec<f64> = (0..31).map(|l| -15.0 + l as f64).collect();
        let xs: Vec<f64> = (0..301).map(|i| -30.0 + 0.2 * i as f64).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        let mut z2 = [0.0; 3];
        let mut count = 0;
        for draw in 0..40 {
            let d = draw_survey_on(&g, &truth, &lines, &xs, &mut rng);
            let found = detect(&g, &d);
            for t in &truth {
                let near: Vec<&Target> = found
                    .targets
                    .iter()
                    .filter(|f| (f.fit.source.position - t.position).norm() < 1.0)
                    .collect();
                assert_eq!(near.len(), 1, "draw {draw}: {t:?} in {:?}", found.targets);
                let f = near[0];
                assert_eq!(
                    f.status,
                    TargetStatus::Ok,
                    "draw {draw}: {f:?} of {} candidates, {} merged: {:?}",
                    found.candidates,
                    found.merged,
                    found
                        .targets
                        .iter()
                        .map(|t| (t.fit.source.position, t.status, t.samples))
                        .collect::<Vec<_>>()
                );
                // Its window was cut, and fitted alone.
                assert_eq!(f.samples, MAX_WINDOW_SAMPLES, "draw {draw}: {f:?}");
                for (a, z2) in z2.iter_mut().enumerate() {
                    let z =
                        (f.fit.source.position[a] - t.position[a]) / f.fit.position_std[a].unwrap();
                    *z2 += z * z;
                }
                count += 1;
            }
        }
        for (a, s) in z2.iter().enumerate() {
            let rms = (s / count as f64).sqrt();
            assert!((0.8..1.25).contains(&rms), "axis {a}: RMS {rms}");
        }
    }

    /// No target where there is none: 20 draws of the same survey over nothing but the Earth's
    /// drifting field and the noise.
    #[test]
    fn an_empty_survey_has_no_targets() {
        let g = real_instrument();
        let mut rng = ChaCha8Rng::seed_from_u64(29);
        for draw in 0..20 {
            let d = draw_survey(&g, &[], &mut rng);
            let found = detect(&g, &d);
            assert!(found.targets.is_empty(), "draw {draw}: {:?}", found.targets);
            assert_eq!(found.candidates, 0);
        }
    }

    /// Two targets closer than their depth (3 m apart at 8 m, as strong as each other): in each
    /// of 10 draws they are either resolved — two targets, each within a metre of one of them —
    /// or reported as one target whose fit is `inconsistent`, never as one `ok` target.
    #[test]
    fn two_targets_closer_than_their_depth_are_resolved_or_inconsistent() {
        let g = real_instrument();
        let truth = [
            Dipole::new(Vec3::new(-1.5, 0.0, -8.0), Vec3::new(40.0, -30.0, -60.0)),
            Dipole::new(Vec3::new(1.5, 1.0, -8.0), Vec3::new(-50.0, 20.0, -50.0)),
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(37);
        for draw in 0..10 {
            let d = draw_survey(&g, &truth, &mut rng);
            let found = detect(&g, &d);
            let resolved = found.targets.len() == 2
                && truth.iter().all(|t| {
                    found
                        .targets
                        .iter()
                        .any(|f| (f.fit.source.position - t.position).norm() < 1.0)
                });
            let flagged =
                found.targets.len() == 1 && found.targets[0].status == TargetStatus::Inconsistent;
            assert!(resolved || flagged, "draw {draw}: {:?}", found.targets);
        }
    }
}
