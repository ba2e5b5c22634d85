//! Validation: every failure collected with the JSON pointer of its field, then refused at once
//! with all of them.

use super::spec::{
    DipoleSpec, GradiometerSpec, MAX_HALF_BASELINE_M, MIN_HALF_BASELINE_M, NT, SampleSpec, V3, v3,
};
use super::{FieldError, JobError};
use crate::physics::{CrossGradiometer, Dipole, Pose, Readings, Vec3};

/// Collects validation failures, each with the JSON pointer of the offending field, and stops
/// collecting after a hundred so that a bad million-sample body gives a bounded answer.
#[derive(Debug, Default)]
pub(crate) struct Check {
    errors: Vec<FieldError>,
}

const MAX_FIELD_ERRORS: usize = 100;

impl Check {
    pub(crate) fn fail(&mut self, pointer: impl Into<String>, detail: impl Into<String>) {
        if self.errors.len() < MAX_FIELD_ERRORS {
            self.errors.push(FieldError {
                pointer: pointer.into(),
                detail: detail.into(),
            });
        }
    }

    pub(crate) fn ok(&self) -> bool {
        self.errors.is_empty()
    }

    /// Every component finite; the pointer of the first bad one names its index.
    pub(crate) fn finite3(&mut self, pointer: impl Fn() -> String, v: &V3) -> Vec3 {
        for (i, x) in v.iter().enumerate() {
            if !x.is_finite() {
                self.fail(format!("{}/{i}", pointer()), "must be a finite number");
            }
        }
        v3(v)
    }

    pub(crate) fn finite(&mut self, pointer: impl Fn() -> String, x: f64) -> f64 {
        if !x.is_finite() {
            self.fail(pointer(), "must be a finite number");
        }
        x
    }

    /// Four readings (nT) into T.
    pub(crate) fn readings(&mut self, pointer: impl Fn() -> String, r: &[V3; 4]) -> Readings {
        std::array::from_fn(|k| self.finite3(|| format!("{}/{k}", pointer()), &r[k]) * NT)
    }

    /// h must lie in [`MIN_HALF_BASELINE_M`, `MAX_HALF_BASELINE_M`].
    pub(crate) fn half_baseline(&mut self, pointer: impl Fn() -> String, h: f64) -> Option<f64> {
        if h.is_finite() && (MIN_HALF_BASELINE_M..=MAX_HALF_BASELINE_M).contains(&h) {
            Some(h)
        } else {
            self.fail(
                pointer(),
                format!("must be a number from {MIN_HALF_BASELINE_M} to {MAX_HALF_BASELINE_M} (m)"),
            );
            None
        }
    }

    /// The gradiometer, pointers under `pointer()` (built only for an error).
    pub(crate) fn gradiometer(
        &mut self,
        pointer: impl Fn() -> String,
        g: &GradiometerSpec,
    ) -> Option<CrossGradiometer> {
        let h = self.half_baseline(
            || format!("{}/half_baseline_m", pointer()),
            g.half_baseline_m,
        )?;
        let offsets = match &g.sensor_offsets_m {
            None => [Vec3::zeros(); 4],
            Some(o) => std::array::from_fn(|k| {
                self.finite3(|| format!("{}/sensor_offsets_m/{k}", pointer()), &o[k])
            }),
        };
        for (k, d) in offsets.iter().enumerate() {
            if d.iter().all(|x| x.is_finite()) && d.norm() >= h {
                self.fail(
                    format!("{}/sensor_offsets_m/{k}", pointer()),
                    format!("|offset| must be smaller than half_baseline_m = {h} m"),
                );
            }
        }
        if !self.ok() {
            return None;
        }
        CrossGradiometer::new(h, offsets).ok()
    }

    pub(crate) fn dipole(&mut self, pointer: &str, d: &DipoleSpec) -> Dipole {
        Dipole::new(
            self.finite3(|| format!("{pointer}/position_m"), &d.position_m),
            self.finite3(|| format!("{pointer}/moment_am2"), &d.moment_am2),
        )
    }

    pub(crate) fn count(
        &mut self,
        pointer: &str,
        n: usize,
        min: usize,
        max: usize,
        what: &str,
        limit: &str,
    ) {
        if n < min {
            self.fail(pointer, format!("needs at least {min} {what}, got {n}"));
        } else if n > max {
            self.fail(
                pointer,
                format!("at most {max} {what} per request (limit {limit}), got {n}"),
            );
        }
    }

    pub(crate) fn finish(self, title: &str) -> Result<(), JobError> {
        if self.errors.is_empty() {
            Ok(())
        } else {
            Err(JobError::invalid(title, self.errors))
        }
    }
}

/// A validated sample: pose and readings in SI.
pub(crate) fn sample(check: &mut Check, i: usize, s: &SampleSpec, base: &str) -> (Pose, Readings) {
    let centre = check.finite3(|| format!("{base}/{i}/position_m"), &s.position_m);
    let heading = check.finite(|| format!("{base}/{i}/heading_deg"), s.heading_deg);
    let readings = check.readings(|| format!("{base}/{i}/readings_nt"), &s.readings_nt);
    (Pose::new(centre, heading), readings)
}

/// A sample whose numbers are finite, in SI: centre m and heading, world; readings T.
pub(crate) fn sample_si(s: &SampleSpec) -> (Pose, Readings) {
    let readings = s.readings_nt.map(|r| v3(&r) * NT);
    (Pose::new(v3(&s.position_m), s.heading_deg), readings)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_finite_sample_in_si_is_the_checked_one() {
        let mut c = Check::default();
        for i in 0..50 {
            let s = SampleSpec {
                position_m: [i as f64, -2.0, 100.0 + i as f64],
                heading_deg: 13.0 * i as f64,
                readings_nt: std::array::from_fn(|k| [k as f64, i as f64 * 0.5, -3.0]),
            };
            let (pose, readings) = sample_si(&s);
            assert_eq!((pose, readings), sample(&mut c, i, &s, "/s"));
            // By hand: nT → T, and the pose's own fields.
            assert_eq!(readings[1], Vec3::new(1.0, i as f64 * 0.5, -3.0) * 1e-9);
            assert_eq!(
                (pose.centre.z, pose.heading_deg),
                (100.0 + i as f64, 13.0 * i as f64)
            );
        }
        assert!(c.ok());
        let bad = SampleSpec {
            position_m: [0.0, f64::NAN, 0.0],
            heading_deg: f64::INFINITY,
            readings_nt: [[0.0; 3]; 4],
        };
        sample(&mut c, 7, &bad, "/s");
        let e = c.finish("t").unwrap_err();
        let at: Vec<_> = e.errors.iter().map(|f| f.pointer.as_str()).collect();
        assert_eq!(at, ["/s/7/position_m/1", "/s/7/heading_deg"]);
    }
}
