//! Validation: every failure collected with the JSON pointer of its field, then refused at once
//! with all of them.

use super::spec::{
    Angles, DipoleSpec, GradiometerSpec, M3, MAX_HALF_BASELINE_M, MIN_HALF_BASELINE_M, SampleSpec,
    T_PER_NT, V3, v3,
};
use super::{FieldError, JobError};
use crate::physics::gradiometer::{MAX_GAIN_CONDITION, SensorResponse, gain_condition};
use crate::physics::{CrossGradiometer, Dipole, Mat3, Pose, Readings, Vec3};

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

    /// [`Check::finite`] for an entry of a flat column, whose pointer is only an index: the
    /// detail says what the entry is, e.g. `(sample 3, sensor s2, axis y)`.
    pub(crate) fn finite_entry(
        &mut self,
        pointer: impl Fn() -> String,
        what: impl Fn() -> String,
        x: f64,
    ) -> f64 {
        if !x.is_finite() {
            self.fail(pointer(), format!("must be a finite number ({})", what()));
        }
        x
    }

    /// Four readings (nT) into T.
    pub(crate) fn readings(&mut self, pointer: impl Fn() -> String, r: &[V3; 4]) -> Readings {
        std::array::from_fn(|k| self.finite3(|| format!("{}/{k}", pointer()), &r[k]) * T_PER_NT)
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
        let response = self.response(&pointer, g);
        if !self.ok() {
            return None;
        }
        Some(
            CrossGradiometer::new(h, offsets)
                .ok()?
                .with_response(response),
        )
    }

    /// The sensors' response of `g` (`None` when both gains and biases are absent): every
    /// number finite, every gain's condition number at most [`MAX_GAIN_CONDITION`].
    fn response(
        &mut self,
        pointer: &impl Fn() -> String,
        g: &GradiometerSpec,
    ) -> Option<SensorResponse> {
        if g.sensor_gains.is_none() && g.sensor_biases_nt.is_none() {
            return None;
        }
        let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let gains: [M3; 4] = g.sensor_gains.as_deref().copied().unwrap_or([identity; 4]);
        let mut ok = true;
        let gains: [Mat3; 4] = std::array::from_fn(|k| {
            let at = || format!("{}/sensor_gains/{k}", pointer());
            let m = &gains[k];
            let finite = m.iter().flatten().all(|x| x.is_finite());
            if !finite {
                for (i, row) in m.iter().enumerate() {
                    self.finite3(|| format!("{}/{i}", at()), row);
                }
                ok = false;
                return Mat3::identity();
            }
            let c = Mat3::from_fn(|i, j| m[i][j]);
            let condition = gain_condition(&c);
            if condition > MAX_GAIN_CONDITION {
                let why = if condition.is_finite() {
                    format!(
                        "the gain's condition number σ_max/σ_min is {condition:.4e}, more than \
                         {MAX_GAIN_CONDITION}: it cannot be inverted reliably"
                    )
                } else {
                    "the gain is singular: it cannot be inverted".to_string()
                };
                self.fail(at(), why);
                ok = false;
            }
            c
        });
        let biases: [Vec3; 4] = match &g.sensor_biases_nt {
            None => [Vec3::zeros(); 4],
            Some(b) => std::array::from_fn(|k| {
                self.finite3(|| format!("{}/sensor_biases_nt/{k}", pointer()), &b[k]) * T_PER_NT
            }),
        };
        if !ok || !self.ok() {
            return None;
        }
        match SensorResponse::new(gains, biases) {
            Ok(r) => Some(r),
            Err(e) => {
                self.fail(format!("{}/sensor_gains", pointer()), e.to_string());
                None
            }
        }
    }

    /// A pose from a centre and either a heading or an attitude (not both): pointers are
    /// `{base}/position_m`, `{base}/heading_deg`, `{base}/attitude_deg`.
    pub(crate) fn pose(
        &mut self,
        base: &dyn Fn() -> String,
        position: &V3,
        heading_deg: Option<f64>,
        attitude_deg: Option<V3>,
    ) -> (Pose, Angles) {
        let centre = self.finite3(|| format!("{}/position_m", base()), position);
        let angles = self.angles(base, heading_deg, attitude_deg);
        (angles.pose(centre), angles)
    }

    /// A heading or an attitude, not both, every number finite: pointers `{base}/heading_deg`
    /// and `{base}/attitude_deg`.
    pub(crate) fn angles(
        &mut self,
        base: &dyn Fn() -> String,
        heading_deg: Option<f64>,
        attitude_deg: Option<V3>,
    ) -> Angles {
        let angles = match Angles::of(heading_deg, attitude_deg) {
            Some(a) => a,
            None => {
                self.fail(
                    format!("{}/heading_deg", base()),
                    "give heading_deg or attitude_deg, not both",
                );
                self.fail(
                    format!("{}/attitude_deg", base()),
                    "give attitude_deg or heading_deg, not both",
                );
                Angles::Heading(0.0)
            }
        };
        match angles {
            Angles::Heading(h) => {
                self.finite(|| format!("{}/heading_deg", base()), h);
            }
            Angles::Attitude(a) => {
                self.finite3(|| format!("{}/attitude_deg", base()), &a);
            }
        }
        angles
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
    let (pose, _) = check.pose(
        &|| format!("{base}/{i}"),
        &s.position_m,
        s.heading_deg,
        s.attitude_deg,
    );
    let readings = check.readings(|| format!("{base}/{i}/readings_nt"), &s.readings_nt);
    (pose, readings)
}

/// A sample in SI, its numbers unchecked: centre m and attitude, world; readings T. Angles
/// given twice make the heading NaN, so that the path that finds non-finite numbers (Euler's
/// lanes) sends the batch to [`sample`]'s check, which names both fields.
pub(crate) fn sample_si(s: &SampleSpec) -> (Pose, Readings) {
    let readings = s.readings_nt.map(|r| v3(&r) * T_PER_NT);
    let centre = v3(&s.position_m);
    let pose = match Angles::of(s.heading_deg, s.attitude_deg) {
        Some(angles) => angles.pose(centre),
        None => Pose::new(centre, f64::NAN),
    };
    (pose, readings)
}

/// The sample's numbers are all finite and its angles given at most once: what
/// [`sample_si`] needs.
pub(crate) fn sample_is_fit(s: &SampleSpec) -> bool {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    finite(&s.position_m)
        && s.readings_nt.iter().all(|r| finite(r))
        && match (s.heading_deg, s.attitude_deg) {
            (Some(_), Some(_)) => false,
            (Some(h), None) => h.is_finite(),
            (None, Some(a)) => finite(&a),
            (None, None) => true,
        }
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
                heading_deg: Some(13.0 * i as f64),
                attitude_deg: None,
                readings_nt: std::array::from_fn(|k| [k as f64, i as f64 * 0.5, -3.0]),
                line: None,
                time_s: None,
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
            heading_deg: Some(f64::INFINITY),
            attitude_deg: None,
            readings_nt: [[0.0; 3]; 4],
            line: None,
            time_s: None,
        };
        sample(&mut c, 7, &bad, "/s");
        // An attitude: the pose's own angles, and the sample is fit.
        let tilted = SampleSpec {
            heading_deg: None,
            attitude_deg: Some([3.0, -4.0, 50.0]),
            ..bad
        };
        let tilted = SampleSpec {
            position_m: [1.0, 2.0, 3.0],
            ..tilted
        };
        assert!(sample_is_fit(&tilted));
        let (pose, _) = sample_si(&tilted);
        assert_eq!(
            (pose.roll_deg, pose.pitch_deg, pose.heading_deg),
            (3.0, -4.0, 50.0)
        );
        // Both angles: refused at both pointers, and not fit.
        let both = SampleSpec {
            heading_deg: Some(10.0),
            ..tilted
        };
        assert!(!sample_is_fit(&both));
        sample(&mut c, 8, &both, "/s");
        // A non-finite attitude is named by its index.
        let nan = SampleSpec {
            attitude_deg: Some([0.0, f64::NAN, 0.0]),
            ..tilted
        };
        assert!(!sample_is_fit(&nan));
        sample(&mut c, 9, &nan, "/s");
        let e = c.finish("t").unwrap_err();
        let at: Vec<_> = e.errors.iter().map(|f| f.pointer.as_str()).collect();
        assert_eq!(
            at,
            [
                "/s/7/position_m/1",
                "/s/7/heading_deg",
                "/s/8/heading_deg",
                "/s/8/attitude_deg",
                "/s/9/attitude_deg/1"
            ]
        );
    }
}
