//! The fits of candidates whose windows overlap: one dipole each, the background and its drift
//! shared, weighted by the noise model; what a group's fit leaves for its next.

use rayon::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::physics::NT_PER_T;
use crate::physics::dipole::Dipole;
#[cfg(doc)]
use crate::physics::inversion::COLUMN_DEPTHS;
use crate::physics::inversion::SourceFit;
use crate::physics::inversion::{Weights, fit_sources_navigated, inverse_factor};
use crate::physics::noise::{
    Chi2, Mat12, NoiseModel, Vec12, covariance_modelled, lever_arm_matters,
};
use crate::physics::{CrossGradiometer, FieldModel, PhysicsError, Pose, Readings, Vec3};

use super::*;

/// What a group's fit leaves its members: the members' ids, the background found, and the
/// window's samples with their whitening (L⁻¹ of each Σ, 1/nT; kept while the job's
/// [`WHITENING_KEPT`] allows), for the group's next fit.
#[derive(Debug)]
pub(super) struct GroupState {
    pub(super) ids: Vec<usize>,
    pub(super) level: FoundBackground,
    pub(super) window: Option<KeptWindow>,
}

/// A window's samples (sorted) and their whitening, counted in the job's `kept` samples while
/// it lives.
#[derive(Debug)]
pub(super) struct KeptWindow {
    pub(super) idx: Vec<usize>,
    pub(super) factors: Vec<Mat12>,
    pub(super) kept: Arc<AtomicUsize>,
    /// Whether the factors are the ones the attitude term's lever arm was modelled for, under
    /// the group's last fit ([`covariance_modelled`]).
    pub(super) modelled: bool,
}

impl KeptWindow {
    /// The window kept, if the job's kept samples stay within [`WHITENING_KEPT`] with it.
    pub(super) fn new(
        idx: Vec<usize>,
        factors: Vec<Mat12>,
        kept: &Arc<AtomicUsize>,
    ) -> Option<Self> {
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
            modelled: false,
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
pub(super) struct FoundBackground {
    b0: Vec3,
    pub(super) drift: Vec3,
    pub(super) time: f64,
}

/// A candidate's target, the ids of the group it was fitted in and that group's background.
pub(super) type GroupFit = (Target, Arc<GroupState>);
/// A group's fits: each member's index and target, and the background found.
pub(super) type MemberFits = (Vec<(usize, Target)>, Option<Arc<GroupState>>);

/// A sample's whitening, L⁻¹ of its Σ (1/nT), or why it cannot be made.
pub(super) type SampleWhitening<'a> = dyn Fn(usize) -> Result<Mat12, PhysicsError> + Sync + 'a;

/// The most window samples whose whitening a job keeps for its later fits (1,152 bytes
/// each: 150 MB); past that, a window's whitening is made for each fit.
pub(super) const WHITENING_KEPT: usize = 1 << 17;

/// Fit every group of candidates whose windows overlap, the groups in parallel (a group whose
/// members are clean and together as at their last fit keeps its fits): one target per
/// candidate with what its group's fit leaves (`GroupState`), in the candidates' order
/// (`None` where its group's fit could not be made); `floor` the amplitude's, T/m. `weights`
/// makes a sample's whitening (none: σ alone); `kept` counts the window samples whose
/// whitening the groups keep.
#[allow(clippy::too_many_arguments)]
pub(super) fn fit_groups(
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
    let mut groups = overlapping(found);
    // The costliest first (a fit of n sources costs about n of one: n windows, each station
    // holding the few sources near it), one group a task, so that no large fit is left to run alone at the end.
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

/// The groups of `found` (indices) whose windows overlap: two windows overlap when their
/// reaches ([`WINDOW_DEPTHS`] of each one's depths) do, and a group is every candidate linked
/// to another of it (union–find). On a dense site the links chain into groups of tens of
/// candidates; a fit of n sources costs about n times one's (each station holds the columns
/// of the few sources near it: [`COLUMN_DEPTHS`]), but its damping is that of its worst
/// member, so a group of more than [`MAX_GROUP`] is cut in two at the median of its longer
/// horizontal extent, and each half grouped again. The parts are fitted apart, each with the
/// others taken out of its readings at their last estimate, and again until they settle.
pub(super) fn overlapping(found: &[Candidate]) -> Vec<Vec<usize>> {
    let all: Vec<usize> = (0..found.len()).collect();
    let mut groups = Vec::new();
    split(found, all, &mut groups);
    groups
}

/// The most candidates fitted as one group ([`overlapping`]).
pub(super) const MAX_GROUP: usize = 48;

/// `members` of `found` linked where their windows overlap; each part pushed to `groups`, or,
/// when it holds more than [`MAX_GROUP`], cut in two halves along its longer horizontal
/// extent and each grouped again.
fn split(found: &[Candidate], members: Vec<usize>, groups: &mut Vec<Vec<usize>>) {
    let n = members.len();
    let mut group: Vec<usize> = (0..n).collect();
    fn root(g: &mut [usize], mut i: usize) -> usize {
        while g[i] != i {
            g[i] = g[g[i]];
            i = g[i];
        }
        i
    }
    for a in 0..n {
        for b in a + 1..n {
            let (ca, cb) = (&found[members[a]], &found[members[b]]);
            let reach = WINDOW_DEPTHS * (ca.depth + cb.depth);
            if horizontal(&ca.source.position, &cb.source.position) < reach {
                let (ra, rb) = (root(&mut group, a), root(&mut group, b));
                group[ra] = rb;
            }
        }
    }
    let mut parts: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (i, &m) in members.iter().enumerate() {
        let r = root(&mut group, i);
        parts[r].push(m);
    }
    for mut part in parts.into_iter().filter(|p| !p.is_empty()) {
        if part.len() <= MAX_GROUP {
            groups.push(part);
            continue;
        }
        let at = |m: usize, axis: usize| found[m].source.position[axis];
        let extent = |axis: usize| {
            let (lo, hi) = part
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &m| {
                    (l.min(at(m, axis)), h.max(at(m, axis)))
                });
            hi - lo
        };
        // A position that is not finite sorts last; the halves are never empty.
        let axis = if extent(1) > extent(0) { 1 } else { 0 };
        part.sort_by(|&a, &b| at(a, axis).total_cmp(&at(b, axis)));
        let upper = part.split_off(part.len() / 2);
        split(found, part, groups);
        split(found, upper, groups);
    }
}

/// The fit of one group of candidates (`members` of `found`) over their windows' samples,
/// the other candidates that reach the windows taken out at their last estimate, started from
/// the members' last fits (the background from the first's that has one): each member's
/// target and the background found, none when the fit could not be made (its start
/// degenerate, a sensor on a source).
#[allow(clippy::too_many_arguments)]
pub(super) fn fit_group(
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
    // estimate, taken out: those whose change makes the group dirty ([`Candidate::reached_by`]);
    // and the strong ones felt farther than that ([`Candidate::felt_in`]), whose small changes
    // do not.
    let others = FieldModel {
        dipoles: (0..found.len())
            .filter(|i| !members.contains(i))
            .filter(|&i| {
                members.iter().any(|&m| {
                    found[m].reached_by(&found[i]) || found[i].felt_in(&found[m], noise.sigma)
                })
            })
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
    let (white, modelled_before) = match weights {
        Some(make) => {
            let before = members
                .iter()
                .filter_map(last)
                .find_map(|g| g.window.as_ref());
            let all = before.is_some_and(|b| b.modelled && holds(&b.idx, &idx));
            (Some(whitening_of(&idx, before, make)?), all)
        }
        None => (None, false),
    };
    let w = match &white {
        Some(factors) => Weights::Whitened {
            factors,
            sigma: noise.sigma,
        },
        None => Weights::Sigma(Some(noise.sigma)),
    };
    let clock: Option<Vec<f64>> = survey.clock.map(|c| idx.iter().map(|&i| c[i]).collect());
    let nav = survey.navigation.as_ref().map(|n| (n, clock.as_deref()));
    let fit = |w: Weights<'_>, starts: &[Dipole], background: Vec3, drift: Option<Vec3>| {
        fit_sources_navigated(
            gradiometer,
            &poses,
            &readings,
            &times,
            starts,
            background,
            drift,
            w,
            nav,
        )
    };
    let Ok(first) = fit(w, &starts, background, drift) else {
        return Ok((Vec::new(), None));
    };
    // The attitude term's lever arm from each sensor's own gradient under the sources just
    // fitted (and the others taken out), then the fit again from where it ended under that
    // whitening: at close range the readings' one tensor is tens of percent off at the arms.
    // A fit that stopped at its limit is not a model to weigh by; a window whitened for its
    // last fit's sources, which this fit moved by less than a hundredth of their depths, is
    // weighed by them already.
    let settled = modelled_before
        && first.1.iter().zip(&starts).all(|(f, s)| {
            let depth = f.source.position.z.abs().max(s.position.z.abs()).max(1e-3);
            (f.source.position - s.position).norm() < 0.01 * depth
        });
    let mut modelled = modelled_before && settled;
    let (white, (shared, sources, squares)) = match &white {
        Some(_) if noise.attitude_sigma > 0.0 && first.0.converged && !settled => {
            let mut model = others.clone();
            model.dipoles.extend(first.1.iter().map(|f| f.source));
            let mut again = white.clone().unwrap_or_default();
            if modelled_whitening(gradiometer, survey, &idx, &model, noise, &mut again)? == 0 {
                (white, first)
            } else {
                let w = Weights::Whitened {
                    factors: &again,
                    sigma: noise.sigma,
                };
                let starts: Vec<Dipole> = first.1.iter().map(|f| f.source).collect();
                match fit(w, &starts, first.0.background, first.0.drift) {
                    Ok(second) => {
                        modelled = true;
                        (Some(again), second)
                    }
                    Err(_) => (white, first),
                }
            }
        }
        _ => (white, first),
    };
    let level = FoundBackground {
        b0: shared.background,
        drift: shared.drift.unwrap_or_else(Vec3::zeros),
        time: mean,
    };
    let quality = GroupQuality {
        key: ids[0],
        chi2: shared.chi2.filter(|c| c.is_finite()).map(|chi2| Chi2 {
            chi2,
            dof: shared.dof,
        }),
        samples: idx.len(),
        lines: 0,
        iterations: shared.iterations,
        converged: shared.converged,
    };
    let owned = own_quality(
        gradiometer,
        &poses,
        &readings,
        &times,
        &sources,
        &level,
        white.as_deref(),
        noise.sigma,
        shared.dof,
        squares.as_deref(),
    );
    let height = poses.iter().map(|p| p.centre.z).sum::<f64>() / poses.len() as f64;
    let mut out = Vec::with_capacity(members.len());
    let mut lines: Vec<usize> = idx.iter().map(|&i| survey.lines[i]).collect();
    lines.sort_unstable();
    lines.dedup();
    let quality = GroupQuality {
        lines: lines.len(),
        ..quality
    };
    for ((&m, fit), (own, own_samples)) in members.iter().zip(sources).zip(owned) {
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
        let status = if !shared.converged {
            TargetStatus::Unconverged
        } else if own
            .and_then(|c| c.p_value())
            .is_some_and(|p| p < detect.min_p_value)
        {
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
                ambient: level.b0,
                fit,
                snr: found[m].snr,
                model_snr,
                status,
                own,
                own_samples,
                group: quality,
            },
        ));
    }
    // Kept for the next fit while the job's budget holds it.
    let window = white
        .and_then(|w| KeptWindow::new(idx.clone(), w, kept))
        .map(|mut w| {
            w.modelled = modelled;
            w
        });
    Ok((out, Some(Arc::new(GroupState { ids, level, window }))))
}

/// Each member's own χ² and the samples it dominates, in the members' order: sample k of the
/// window (pose `poses[k]`, readings `readings[k]` with the other groups' targets taken out,
/// T, time `times[k]` s from `level`'s) belongs to the member whose fitted dipole alone has the
/// largest gradient ‖G‖_F at its centre; its weighted residual square is
/// ‖L⁻¹ (reading − model)‖² (`white[k]` = L⁻¹ of its Σ, 1/nT) or ‖reading − model‖²/σ² (σ in
/// T) without a whitening, the model being the group's fitted sources and background
/// (B0 + Ḃ0 (t − t_ref)) — or, when the fit marginalised the navigation, its own shares
/// `squares` (the augmented problem's residuals with the prior's term). A member's χ² is the
/// sum over its samples; its degrees of freedom
/// are its readings less its own six parameters less the shared ones (background, drift: the
/// group's parameters beyond six a member) in proportion to its samples,
///   ν_m = 12 n_m − 6 − round(p_shared · n_m / n),  p_shared = 12 n − ν − 6 M,
/// so that the members' ν sum to the group's (to rounding). `None` for a member with no
/// degrees of freedom left or a χ² that is not finite.
#[allow(clippy::too_many_arguments)]
fn own_quality(
    gradiometer: &CrossGradiometer,
    poses: &[Pose],
    readings: &[Readings],
    times: &[f64],
    sources: &[SourceFit],
    level: &FoundBackground,
    white: Option<&[Mat12]>,
    sigma: f64,
    group_dof: usize,
    squares: Option<&[f64]>,
) -> Vec<(Option<Chi2>, usize)> {
    let members = sources.len();
    let mut sums = vec![(0.0f64, 0usize); members];
    let mut model = FieldModel {
        dipoles: sources.iter().map(|f| f.source).collect(),
        background: Vec3::zeros(),
    };
    for (k, pose) in poses.iter().enumerate() {
        let owner = (0..members)
            .map(|m| (m, sources[m].source.gradient(&pose.centre).norm()))
            .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a })
            .0;
        model.background = level.b0 + level.drift * times[k];
        let square = match squares {
            Some(s) => s[k],
            None => sample_square(
                gradiometer,
                &model,
                pose,
                &readings[k],
                white.map(|w| &w[k]),
                sigma,
            ),
        };
        sums[owner].0 += square;
        sums[owner].1 += 1;
    }
    let n = poses.len();
    let shared = (12 * n).saturating_sub(group_dof + 6 * members);
    sums.into_iter()
        .map(|(chi2, count)| {
            let share = (shared as f64 * count as f64 / n as f64).round() as usize;
            let dof = (12 * count).saturating_sub(6 + share);
            let own = (dof > 0 && chi2.is_finite()).then_some(Chi2 { chi2, dof });
            (own, count)
        })
        .collect()
}

/// One sample's weighted residual square under `model`: ‖L⁻¹ (reading − model)‖² with `white`
/// = L⁻¹ of its Σ (1/nT), or ‖reading − model‖²/σ² (σ in T) without; NaN when the model
/// cannot be evaluated there (a sensor on a source).
fn sample_square(
    gradiometer: &CrossGradiometer,
    model: &FieldModel,
    pose: &Pose,
    reading: &Readings,
    white: Option<&Mat12>,
    sigma: f64,
) -> f64 {
    let Ok(fitted) = gradiometer.readings(model, pose) else {
        return f64::NAN;
    };
    let r = Vec12::from_fn(|i, _| reading[i / 3][i % 3] - fitted[i / 3][i % 3]);
    match white {
        Some(w) => (w * (r * NT_PER_T)).norm_squared(),
        None => r.norm_squared() / (sigma * sigma),
    }
}

/// The whitening of window samples `idx` (sorted): each sample's from `before` (a window,
/// sorted, and its whitening) where that holds it, made by `make` otherwise.
pub(super) fn whitening_of(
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

/// The whitening (L⁻¹ of each Σ, 1/nT) of window samples `idx` made again, in `white`, with
/// the attitude term's gradient at each sensor from `model` (world, every source that reaches
/// the window) and the survey's whole readings ([`covariance_modelled`]) where that matters
/// ([`lever_arm_matters`]); how many were made again.
fn modelled_whitening(
    gradiometer: &CrossGradiometer,
    survey: &Survey<'_>,
    idx: &[usize],
    model: &FieldModel,
    noise: &NoiseModel,
    white: &mut [Mat12],
) -> Result<usize, PhysicsError> {
    let mut made = 0;
    for (&i, w) in idx.iter().zip(white.iter_mut()) {
        let pose = &survey.poses[i];
        if !lever_arm_matters(gradiometer, pose, model, noise) {
            continue;
        }
        *w = covariance_modelled(gradiometer, pose, &survey.readings[i], model, noise)
            .as_ref()
            .and_then(inverse_factor)
            .ok_or(PhysicsError::InvalidSigma(noise.sigma))?;
        made += 1;
    }
    Ok(made)
}

/// Whether sorted `outer` holds every index of sorted `inner`.
fn holds(outer: &[usize], inner: &[usize]) -> bool {
    let mut j = 0;
    inner.iter().all(|i| {
        while j < outer.len() && outer[j] < *i {
            j += 1;
        }
        outer.get(j) == Some(i)
    })
}

/// A start for the background (T, world): the mean over `poses` of the world centre field the
/// readings give less that of the `sources`.
pub(super) fn start_background(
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
