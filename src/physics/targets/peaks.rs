//! The amplitude of the tensor at a sample, its noise floor under the noise model, and the
//! peaks of their ratio along a line.

use crate::physics::euler::FirstOrderCorrection;
use crate::physics::noise::NoiseModel;
use crate::physics::uncertainty::ReadingImages;
use crate::physics::{CrossGradiometer, Readings};

/// The floor F (T/m) of the amplitude under `noise`: √(σ² Σ_j ‖T_j‖²_F + σ_c² Σ_i ‖Σ_k
/// T_{3k+i}‖²_F), `images` those of the raw readings through the response and correction.
pub fn amplitude_floor(images: &ReadingImages, noise: &NoiseModel) -> f64 {
    let white: f64 = images.tensor.iter().map(|t| t.norm_squared()).sum();
    let common: f64 = (0..3)
        .map(|i| {
            (0..4)
                .map(|k| images.tensor[3 * k + i])
                .sum::<crate::physics::Mat3>()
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
