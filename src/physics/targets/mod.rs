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
//! the tensor as its image T_j ([`ReadingImages`](crate::physics::uncertainty::ReadingImages)), so white noise σ gives σ² Σ_j ‖T_j‖²_F, and
//! the common-mode error σ_c per axis (the same on the four sensors) gives
//! σ_c² Σ_i ‖Σ_k T_{3k+i}‖²_F — zero on an ideal cross, where it cancels in the differences.
//! Away from every source, A²/F² averages to 1; the signal-to-noise ratio of a sample is A/F.
//!
//! [`find_targets`] makes the list: the peaks of every line; around each, tensor Euler with a
//! base level over the peak's own anomaly ([`euler_window`](crate::physics::window::euler_window), one window) for where the source
//! is and how deep; peaks of neighbouring lines within a depth of each other gathered as one
//! candidate; its window, the samples of every line within [`WINDOW_DEPTHS`] depths of it;
//! candidates whose windows overlap fitted together — one dipole each, the background and its
//! drift shared ([`fit_sources`](crate::physics::inversion::fit_sources)), weighted by the noise model — and the fitted targets taken
//! out of the readings before the search runs again on what is left, until no peak remains.

//!
//! - `peaks`: the amplitude, its floor and the peaks along a line; [`alarms`]: how often noise
//!   alone passes the threshold.
//! - `search`: the search loop: candidates, rounds, what is taken out.
//! - `grid`: the samples near a point.
//! - `group`: the fits of candidates whose windows overlap.
//! - [`lag`]: the survey's lag estimated with its targets.

use super::inversion::{Navigation, SourceFit};
use super::noise::Chi2;
use super::{Pose, Readings, Vec3};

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

pub mod alarms;
mod grid;
mod group;
pub mod lag;
mod peaks;
mod search;
#[cfg(test)]
mod tests;

use grid::*;
use group::*;
pub use peaks::*;
pub use search::*;

/// A survey as detection takes it: each sample's pose and raw readings (T, sensor frame), its
/// line (a number 0..L, L the count of lines: the caller numbers its line ids densely; the
/// samples of one line in the order they were recorded) and time (s; `None`: no drift is
/// fitted). `navigation` is the platform's position and heading error, marginalised by every
/// group's fit (its process on `clock`, s, each sample's time: needed with a correlation
/// time).
#[derive(Debug, Clone, Copy)]
pub struct Survey<'a> {
    pub poses: &'a [Pose],
    pub readings: &'a [Readings],
    pub lines: &'a [usize],
    pub times: Option<&'a [f64]>,
    pub navigation: Option<Navigation>,
    pub clock: Option<&'a [f64]>,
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
    /// The fit stopped at its iteration limit before it settled.
    Unconverged,
}

/// One target of the list.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// The fitted dipole (m, A·m², world) with its standard errors and position covariance.
    pub fit: SourceFit,
    /// Depth below the mean sensor height of its window, m.
    pub depth_m: f64,
    /// The background its group's fit estimated (B0 at the window's middle time), T, world:
    /// the ambient field that magnetises it.
    pub ambient: Vec3,
    /// The highest signal-to-noise ratio of the peaks it was found from.
    pub snr: f64,
    /// The highest A/F its fitted dipole alone gives at a sample of its window (the analytic
    /// gradient's norm over the floor).
    pub model_snr: f64,
    pub status: TargetStatus,
    /// χ² of the samples it dominates (those of its group's window where its fitted field is
    /// the strongest of the group's), its share of the group's degrees of freedom
    /// (`group::own_quality`); what its status is judged by.
    pub own: Option<Chi2>,
    /// The samples it dominates.
    pub own_samples: usize,
    /// The fit it was part of.
    pub group: GroupQuality,
}

/// How the fit of a group (the targets whose windows overlap, fitted together) went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupQuality {
    /// The group's name: the smallest candidate id among its members (the same for every
    /// member, different between groups).
    pub key: usize,
    /// χ² of every sample of the window under the noise model, readings less parameters;
    /// `None` when χ² is not finite.
    pub chi2: Option<Chi2>,
    /// Samples and lines in the window.
    pub samples: usize,
    pub lines: usize,
    /// Jacobians made, and whether it settled before its limit.
    pub iterations: usize,
    pub converged: bool,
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
