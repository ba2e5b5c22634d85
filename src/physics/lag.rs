//! The lag between a sample's readings and its time stamp (PHYSICS.md, "Navigation, lag and
//! heading"): readings stamped at t were taken at t − τ, where the platform was at c(t − τ) with
//! the attitude it had then. Each line's track is taken as linear between its samples (and
//! beyond its ends along its first and last step), so that c(t − τ) ≈ c(t) − v τ with v the
//! platform's velocity from the line's positions and times.
//!
//! Units and frames: τ and times s (the survey's clock), positions m (world), attitudes
//! degrees. On lines flown one way a lag is a shift along the track that moves every target
//! with it; on lines flown both ways it is observable ([`crate::physics::targets`] estimates it).

use super::Pose;

/// Why the poses cannot be moved by a lag.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LagError {
    #[error(
        "sample {index}'s time_s does not increase along its line (a lag needs the track's speed)"
    )]
    NotIncreasing { index: usize },
    #[error("the lag {tau} s is not a finite number")]
    NotFinite { tau: f64 },
}

/// The poses where each sample's readings were taken, `tau` s before its time: along its
/// line's track (`lines[i]`, samples of a line in the order given, `times[i]` s strictly
/// increasing along it) at t_i − τ, the centre linear between the two samples around that time,
/// or along the line's first or last step beyond its ends; the attitude its own. A line of one
/// sample keeps its pose (no speed to move it by).
pub fn lagged(
    poses: &[Pose],
    times: &[f64],
    lines: &[usize],
    tau: f64,
) -> Result<Vec<Pose>, LagError> {
    if !tau.is_finite() {
        return Err(LagError::NotFinite { tau });
    }
    let count = lines.iter().max().map_or(0, |m| m + 1);
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); count];
    for (i, &l) in lines.iter().enumerate() {
        members[l].push(i);
    }
    let mut out = poses.to_vec();
    if tau == 0.0 {
        return Ok(out);
    }
    for line in members.iter().filter(|m| m.len() >= 2) {
        for w in line.windows(2) {
            if times[w[1]].partial_cmp(&times[w[0]]) != Some(std::cmp::Ordering::Greater) {
                return Err(LagError::NotIncreasing { index: w[1] });
            }
        }
        let stamps: Vec<f64> = line.iter().map(|&i| times[i]).collect();
        for &i in line {
            let t = times[i] - tau;
            // The step [a, a + 1] of the line around t (its first or last beyond the ends).
            let a = stamps
                .partition_point(|&s| s <= t)
                .saturating_sub(1)
                .min(line.len() - 2);
            let (p, q) = (&poses[line[a]], &poses[line[a + 1]]);
            let f = (t - stamps[a]) / (stamps[a + 1] - stamps[a]);
            out[i] = between(&poses[i], p, q, f);
        }
    }
    Ok(out)
}

/// The pose of `own` with its centre a fraction `f` of the way from `p`'s to `q`'s (beyond
/// them for f outside 0..1). The attitude stays the sample's own: within a lag of tens of
/// milliseconds on a line it hardly turns, and one made of two samples' attitudes would mix
/// their errors, which the noise model takes as independent.
fn between(own: &Pose, p: &Pose, q: &Pose, f: f64) -> Pose {
    Pose {
        centre: p.centre + (q.centre - p.centre) * f,
        ..*own
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::Vec3;

    /// Two lines flown at 2 m/s, one east and one west, a sample every 0.5 s: a lag of 0.3 s
    /// moves every sample 0.6 m back along its own track (west on the first line, east on the
    /// second), the ends included, and keeps its attitude.
    #[test]
    fn a_lag_moves_each_sample_back_along_its_track() {
        let mut poses = Vec::new();
        let (mut times, mut lines) = (Vec::new(), Vec::new());
        for (l, dir) in [(0usize, 1.0), (1, -1.0)] {
            for k in 0..5 {
                let t = 0.5 * k as f64 + 10.0 * l as f64;
                let x = dir * 2.0 * 0.5 * k as f64;
                poses.push(Pose::with_attitude(
                    Vec3::new(x, 3.0 * l as f64, 1.0),
                    [1.0, -2.0, 358.0 + 1.0 * k as f64],
                ));
                times.push(t);
                lines.push(l);
            }
        }
        let moved = lagged(&poses, &times, &lines, 0.3).unwrap();
        for (i, (p, m)) in poses.iter().zip(&moved).enumerate() {
            let dir = if lines[i] == 0 { 1.0 } else { -1.0 };
            let shift = m.centre - p.centre;
            assert!(
                (shift - Vec3::new(-0.6 * dir, 0.0, 0.0)).norm() < 1e-12,
                "{i}: {shift}"
            );
            assert_eq!(m.attitude_deg(), p.attitude_deg(), "{i}");
        }
        assert_eq!(lagged(&poses, &times, &lines, 0.0).unwrap(), poses);
    }

    /// A line whose times do not increase is refused at the sample where they stop.
    #[test]
    fn a_line_whose_time_stands_still_is_refused() {
        let poses = vec![Pose::new(Vec3::zeros(), 0.0); 3];
        let err = lagged(&poses, &[0.0, 1.0, 1.0], &[0, 0, 0], 0.1).unwrap_err();
        assert_eq!(err, LagError::NotIncreasing { index: 2 });
        assert!(lagged(&poses, &[0.0, 1.0, 2.0], &[0, 0, 0], f64::NAN).is_err());
    }
}
