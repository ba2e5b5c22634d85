//! The cross-shaped gradiometer: four three-axis sensors on two arms, their installation
//! offsets, the readings they give at a station, and the tensor (Eq 4) and centre field built
//! from those readings.
//!
//! Frames: the gradiometer frame has its origin at the centre of the cross; sensor k sits at
//! its nominal place `s_k` (s1 = (+h,0,0), s2 = (0,+h,0), s3 = (−h,0,0), s4 = (0,−h,0)) plus its
//! installation offset `δ_k`. At a [`Pose`] (centre c in the world, heading θ about world Z),
//! sensor k is at `c + R(s_k + δ_k)` with R = Rz(θ), and reports `Rᵀ B` there (sensor axes are
//! parallel to the gradiometer axes). All lengths in m, fields in T.

use super::dipole::FieldModel;
use super::{Mat3, PhysicsError, Vec3, check_finite};

/// The four readings of one station, in the sensor (= gradiometer) frame, in T, ordered
/// s1, s2, s3, s4.
pub type Readings = [Vec3; 4];

/// Where the gradiometer is and which way it points: centre (m, world) and heading θ
/// (degrees, counter-clockwise about world Z seen from +Z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub centre: Vec3,
    pub heading_deg: f64,
}

impl Pose {
    pub fn new(centre: Vec3, heading_deg: f64) -> Self {
        Self {
            centre,
            heading_deg,
        }
    }

    /// R = Rz(θ): takes gradiometer-frame vectors to world-frame vectors.
    pub fn rotation(&self) -> Mat3 {
        let (s, c) = self.sin_cos();
        Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    }

    /// (sin θ, cos θ) of the heading: R = [[c, −s, 0], [s, c, 0], [0, 0, 1]].
    #[inline]
    pub fn sin_cos(&self) -> (f64, f64) {
        self.heading_deg.to_radians().sin_cos()
    }

    pub(crate) fn check(&self) -> Result<(), PhysicsError> {
        check_finite(&self.centre, "station position")?;
        if self.heading_deg.is_finite() {
            Ok(())
        } else {
            Err(PhysicsError::NonFinite { what: "heading" })
        }
    }
}

/// A cross gradiometer: half-baseline h (m; the paper's "baseline length", s1 and s3 are 2h
/// apart) and per-sensor installation offsets δ_k (m, gradiometer frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrossGradiometer {
    half_baseline: f64,
    offsets: [Vec3; 4],
}

impl CrossGradiometer {
    /// A gradiometer with the given offsets. h must be finite and > 0; each offset must be
    /// finite and shorter than h (a sensor stays on its own half of its arm).
    pub fn new(half_baseline: f64, offsets: [Vec3; 4]) -> Result<Self, PhysicsError> {
        if !half_baseline.is_finite() {
            return Err(PhysicsError::NonFinite {
                what: "half_baseline",
            });
        }
        if half_baseline <= 0.0 {
            return Err(PhysicsError::NonPositiveBaseline(half_baseline));
        }
        for (k, d) in offsets.iter().enumerate() {
            check_finite(d, "sensor offset")?;
            if d.norm() >= half_baseline {
                return Err(PhysicsError::OffsetTooLarge {
                    sensor: k + 1,
                    norm: d.norm(),
                    h: half_baseline,
                });
            }
        }
        Ok(Self {
            half_baseline,
            offsets,
        })
    }

    /// A gradiometer with every sensor at its nominal place.
    pub fn nominal(half_baseline: f64) -> Result<Self, PhysicsError> {
        Self::new(half_baseline, [Vec3::zeros(); 4])
    }

    /// The paper's case: s1 pushed outwards along its arm by Δh, δ_1 = (Δh, 0, 0).
    pub fn with_delta_h(half_baseline: f64, delta_h: f64) -> Result<Self, PhysicsError> {
        let mut offsets = [Vec3::zeros(); 4];
        offsets[0] = Vec3::new(delta_h, 0.0, 0.0);
        Self::new(half_baseline, offsets)
    }

    pub fn half_baseline(&self) -> f64 {
        self.half_baseline
    }

    pub fn offsets(&self) -> &[Vec3; 4] {
        &self.offsets
    }

    /// The same geometry with no offsets: what a user who does not know them assumes.
    pub fn without_offsets(&self) -> Self {
        Self {
            half_baseline: self.half_baseline,
            offsets: [Vec3::zeros(); 4],
        }
    }

    pub fn has_offsets(&self) -> bool {
        self.offsets.iter().any(|d| d.norm_squared() > 0.0)
    }

    /// Nominal place s_k of sensor `k` (0-based: 0 is s1), gradiometer frame, m.
    pub fn nominal_position(&self, k: usize) -> Vec3 {
        nominal_position(self.half_baseline, k)
    }

    /// Real place s_k + δ_k of sensor `k` (0-based), gradiometer frame, m.
    pub fn sensor_position(&self, k: usize) -> Vec3 {
        self.nominal_position(k) + self.offsets[k]
    }

    /// World positions of the four sensors at `pose`: c + R(s_k + δ_k), m.
    pub fn sensor_world_positions(&self, pose: &Pose) -> [Vec3; 4] {
        let r = pose.rotation();
        std::array::from_fn(|k| pose.centre + r * self.sensor_position(k))
    }

    /// Noise-free readings at `pose` in the sensor frame (T): Rᵀ B(c + R(s_k + δ_k)).
    /// Fails when a sensor sits on a dipole or the pose is not finite.
    pub fn readings(&self, model: &FieldModel, pose: &Pose) -> Result<Readings, PhysicsError> {
        pose.check()?;
        let rot = pose.rotation();
        let positions = self.sensor_world_positions(pose);
        let mut out = [Vec3::zeros(); 4];
        for (k, p) in positions.iter().enumerate() {
            let distance = model.nearest_source_distance(p);
            let b = rot.transpose() * model.field(p);
            if distance <= MIN_SOURCE_DISTANCE || !b.iter().all(|x| x.is_finite()) {
                return Err(PhysicsError::SensorAtSource {
                    sensor: k + 1,
                    distance,
                });
            }
            out[k] = b;
        }
        Ok(out)
    }
}

/// Closer than this (m) to a dipole, a sensor is taken to sit on it.
pub const MIN_SOURCE_DISTANCE: f64 = 1e-6;

/// Nominal place of sensor `k` (0-based) for half-baseline `h`, gradiometer frame, m.
pub fn nominal_position(h: f64, k: usize) -> Vec3 {
    match k % 4 {
        0 => Vec3::new(h, 0.0, 0.0),
        1 => Vec3::new(0.0, h, 0.0),
        2 => Vec3::new(-h, 0.0, 0.0),
        _ => Vec3::new(0.0, -h, 0.0),
    }
}

/// The two measured rows of Eq 4 (T/m, gradiometer frame): row 1 = (B1 − B3)/2h (≈ ∂B/∂x),
/// row 2 = (B2 − B4)/2h (≈ ∂B/∂y).
#[inline]
pub fn measured_rows(readings: &Readings, h: f64) -> (Vec3, Vec3) {
    let k = 0.5 / h;
    (
        (readings[0] - readings[2]) * k,
        (readings[1] - readings[3]) * k,
    )
}

/// Eq 4's construction of the full tensor from its two measured rows: row 3 is
/// (G_xz, G_yz, −G_xx − G_yy), taken from rows 1 and 2 (symmetry and zero trace).
/// Element (i, j) is row i, column j as printed in the paper; row i ≈ ∂B/∂x_i.
#[inline]
pub fn tensor_from_rows(row1: &Vec3, row2: &Vec3) -> Mat3 {
    Mat3::new(
        row1.x,
        row1.y,
        row1.z,
        row2.x,
        row2.y,
        row2.z,
        row1.z,
        row2.z,
        -row1.x - row2.y,
    )
}

/// Eq 4: the tensor (T/m, gradiometer frame) from the four readings (T) and h (m).
#[inline]
pub fn tensor_from_readings(readings: &Readings, h: f64) -> Mat3 {
    let (r1, r2) = measured_rows(readings, h);
    tensor_from_rows(&r1, &r2)
}

/// The field at the centre (T, gradiometer frame): B̄ = (B1 + B2 + B3 + B4)/4.
#[inline]
pub fn centre_field(readings: &Readings) -> Vec3 {
    (readings[0] + readings[1] + readings[2] + readings[3]) * 0.25
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::Dipole;

    fn paper() -> FieldModel {
        FieldModel::single(Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6)))
    }

    #[test]
    fn rotation_turns_x_to_y_at_ninety_degrees() {
        let r = Pose::new(Vec3::zeros(), 90.0).rotation();
        assert!((r * Vec3::x() - Vec3::y()).norm() < 1e-15);
        assert!((r.transpose() * r - Mat3::identity()).norm() < 1e-15);
    }

    #[test]
    fn eq4_tensor_approaches_analytic_gradient() {
        // The finite-difference error of Eq 4 is of order (h/r)²: 2.5e-5 relative at 100 m.
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let pose = Pose::new(Vec3::new(20.0, 20.0, 100.0), 0.0);
        let t = tensor_from_readings(&g.readings(&paper(), &pose).unwrap(), 0.5);
        let exact = paper().gradient(&pose.centre);
        let rel = (t - exact).norm() / exact.norm();
        assert!(rel < 1e-4, "relative error {rel}");
        assert!(rel > 1e-7, "finite differences cannot be exact: {rel}");
        let bbar = centre_field(&g.readings(&paper(), &pose).unwrap());
        assert!((bbar - paper().field(&pose.centre)).norm() < 1e-4 * bbar.norm());
    }

    #[test]
    fn readings_are_in_the_sensor_frame() {
        // At heading 90°, the sensor x axis is world +y: the reading's x is the world field's y.
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let pose = Pose::new(Vec3::new(20.0, 20.0, 100.0), 90.0);
        let r = g.readings(&paper(), &pose).unwrap();
        let p1 = pose.centre + Vec3::new(0.0, 0.5, 0.0);
        let b = paper().field(&p1);
        assert!((r[0] - Vec3::new(b.y, -b.x, b.z)).norm() < 1e-20);
    }

    #[test]
    fn delta_h_moves_sensor_one_outwards() {
        let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
        assert_eq!(g.sensor_position(0), Vec3::new(0.505, 0.0, 0.0));
        assert_eq!(g.sensor_position(2), Vec3::new(-0.5, 0.0, 0.0));
    }

    #[test]
    fn bad_geometry_is_refused() {
        assert_eq!(
            CrossGradiometer::nominal(0.0),
            Err(PhysicsError::NonPositiveBaseline(0.0))
        );
        assert!(matches!(
            CrossGradiometer::nominal(f64::NAN),
            Err(PhysicsError::NonFinite { .. })
        ));
        assert!(matches!(
            CrossGradiometer::with_delta_h(0.5, 0.6),
            Err(PhysicsError::OffsetTooLarge { sensor: 1, .. })
        ));
        assert!(matches!(
            CrossGradiometer::with_delta_h(0.5, f64::INFINITY),
            Err(PhysicsError::NonFinite { .. })
        ));
    }

    #[test]
    fn sensor_on_the_source_is_an_error_not_a_nan() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let pose = Pose::new(Vec3::new(-0.5, 0.0, 0.0), 0.0);
        assert!(matches!(
            g.readings(&paper(), &pose),
            Err(PhysicsError::SensorAtSource { sensor: 1, .. })
        ));
    }
}
