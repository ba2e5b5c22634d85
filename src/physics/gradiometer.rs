//! The cross-shaped gradiometer: four three-axis sensors on two arms, their installation
//! offsets, the readings they give at a station, and the tensor (Eq 4) and centre field built
//! from those readings.
//!
//! Frames: the gradiometer frame has its origin at the centre of the cross; sensor k sits at
//! its nominal place `s_k` (s1 = (+h,0,0), s2 = (0,+h,0), s3 = (−h,0,0), s4 = (0,−h,0)) plus its
//! installation offset `δ_k`. At a [`Pose`] (centre c in the world, attitude R from roll φ,
//! pitch θ and heading ψ: R = Rz(ψ)·Ry(θ)·Rx(φ), gradiometer to world), sensor k is at
//! `c + R(s_k + δ_k)` and sees `Rᵀ B` there, in the gradiometer frame. A real sensor reports
//! that through its response ([`SensorResponse`]): `C_k · Rᵀ B + b_k`, with C_k its gain matrix
//! (scale, non-orthogonality and misalignment) and b_k its bias; ideal sensors (C_k = I,
//! b_k = 0) report `Rᵀ B`. All lengths in m, fields in T, angles in degrees.

use super::degrees::{AttitudeTrig, sin_cos_deg};
use super::dipole::FieldModel;
use super::lane::Lane;
use super::{Mat3, PhysicsError, Vec3, check_finite};

/// The four readings of one station, in the sensor (= gradiometer) frame, in T, ordered
/// s1, s2, s3, s4.
pub type Readings = [Vec3; 4];

/// Where the gradiometer is and which way it points: centre (m, world) and attitude — roll φ
/// about the gradiometer's x axis, pitch θ about its y axis, heading ψ about world Z
/// (degrees; R = Rz(ψ)·Ry(θ)·Rx(φ) takes gradiometer-frame vectors to the world). A heading
/// alone is roll = pitch = 0: the gradiometer level, turned counter-clockwise seen from +Z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub centre: Vec3,
    pub heading_deg: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
}

impl Pose {
    /// A level pose: heading only.
    pub fn new(centre: Vec3, heading_deg: f64) -> Self {
        Self {
            centre,
            heading_deg,
            roll_deg: 0.0,
            pitch_deg: 0.0,
        }
    }

    /// A pose from `[roll, pitch, heading]`, degrees.
    pub fn with_attitude(centre: Vec3, [roll_deg, pitch_deg, heading_deg]: [f64; 3]) -> Self {
        Self {
            centre,
            heading_deg,
            roll_deg,
            pitch_deg,
        }
    }

    /// `[roll, pitch, heading]`, degrees.
    pub fn attitude_deg(&self) -> [f64; 3] {
        [self.roll_deg, self.pitch_deg, self.heading_deg]
    }

    /// The pose turned by δ (rad, gradiometer frame): R' = R·exp(\[δ\]×), its angles read back
    /// from R' (ZYX: pitch = −asin R'₂₀, roll = atan2(R'₂₁, R'₂₂), heading = atan2(R'₁₀,
    /// R'₀₀)). What an INS with an attitude error δ reports for a true pose R.
    pub fn turned(&self, delta: &Vec3) -> Pose {
        let turn = nalgebra::Rotation3::new(*delta).into_inner();
        let r = self.rotation() * turn;
        let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
        let roll = r[(2, 1)].atan2(r[(2, 2)]);
        let heading = r[(1, 0)].atan2(r[(0, 0)]);
        Pose::with_attitude(
            self.centre,
            [roll.to_degrees(), pitch.to_degrees(), heading.to_degrees()],
        )
    }

    /// Roll and pitch both zero: R = Rz(ψ), and the level arithmetic applies.
    #[inline]
    pub fn is_level(&self) -> bool {
        self.roll_deg == 0.0 && self.pitch_deg == 0.0
    }

    /// R = Rz(ψ)·Ry(θ)·Rx(φ): takes gradiometer-frame vectors to world-frame vectors. Level, it
    /// is Rz(ψ) = [[c, −s, 0], [s, c, 0], [0, 0, 1]] exactly. The sines and cosines are those of
    /// [`degrees`](super::degrees), the same bits as the localize job's vector lanes.
    pub fn rotation(&self) -> Mat3 {
        if self.is_level() {
            let (s, c) = self.sin_cos();
            return Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        }
        let r = AttitudeTrig::new(self.attitude_deg().map(|a| Lane([a]))).rotation([false]);
        Mat3::from_fn(|i, j| r[i][j].0[0])
    }

    /// (sin ψ, cos ψ) of the heading: Rz = [[c, −s, 0], [s, c, 0], [0, 0, 1]].
    #[inline]
    pub fn sin_cos(&self) -> (f64, f64) {
        let (s, c) = sin_cos_deg(Lane([self.heading_deg]));
        (s.0[0], c.0[0])
    }

    pub(crate) fn check(&self) -> Result<(), PhysicsError> {
        check_finite(&self.centre, "station position")?;
        if self.heading_deg.is_finite() && self.roll_deg.is_finite() && self.pitch_deg.is_finite() {
            Ok(())
        } else {
            Err(PhysicsError::NonFinite { what: "attitude" })
        }
    }
}

/// The largest condition number σ_max/σ_min (2-norm) a sensor's gain matrix may have: past it
/// the inverse C⁻¹ amplifies the reading noise more than a thousand-fold in some direction.
pub const MAX_GAIN_CONDITION: f64 = 1e3;

/// What the four sensors do to the field they see (gradiometer frame, T): sensor k reports
/// `C_k · B + b_k`. C_k (dimensionless) holds the scale factors, non-orthogonality and
/// misalignment of its three axes; b_k (T) its bias. [`SensorResponse::undo`] is
/// `C_k⁻¹ (reading − b_k)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorResponse {
    gains: [Mat3; 4],
    biases: [Vec3; 4],
    inverse_gains: [Mat3; 4],
}

/// Why a sensor response was refused: sensor (1-based) and the rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResponseError {
    #[error("sensor {sensor} gain must be finite")]
    GainNotFinite { sensor: usize },
    #[error("sensor {sensor} bias must be finite")]
    BiasNotFinite { sensor: usize },
    #[error(
        "sensor {sensor} gain is singular or too ill-conditioned: condition number {condition:.3e} > {MAX_GAIN_CONDITION:e}"
    )]
    IllConditioned { sensor: usize, condition: f64 },
}

impl SensorResponse {
    /// Gains C_k (each finite, condition number ≤ [`MAX_GAIN_CONDITION`]) and biases b_k (T).
    pub fn new(gains: [Mat3; 4], biases: [Vec3; 4]) -> Result<Self, ResponseError> {
        let mut inverse_gains = [Mat3::identity(); 4];
        for k in 0..4 {
            if !gains[k].iter().all(|x| x.is_finite()) {
                return Err(ResponseError::GainNotFinite { sensor: k + 1 });
            }
            if !biases[k].iter().all(|x| x.is_finite()) {
                return Err(ResponseError::BiasNotFinite { sensor: k + 1 });
            }
            let condition = gain_condition(&gains[k]);
            let inverse = gains[k].try_inverse();
            match inverse {
                Some(inv)
                    if condition <= MAX_GAIN_CONDITION && inv.iter().all(|x| x.is_finite()) =>
                {
                    inverse_gains[k] = inv
                }
                _ => {
                    return Err(ResponseError::IllConditioned {
                        sensor: k + 1,
                        condition,
                    });
                }
            }
        }
        Ok(Self {
            gains,
            biases,
            inverse_gains,
        })
    }

    /// C_k, dimensionless, sensor `k` 0-based.
    pub fn gain(&self, k: usize) -> &Mat3 {
        &self.gains[k]
    }

    /// C_k⁻¹.
    pub fn inverse_gain(&self, k: usize) -> &Mat3 {
        &self.inverse_gains[k]
    }

    /// b_k, T.
    pub fn bias(&self, k: usize) -> &Vec3 {
        &self.biases[k]
    }

    pub fn gains(&self) -> &[Mat3; 4] {
        &self.gains
    }

    pub fn biases(&self) -> &[Vec3; 4] {
        &self.biases
    }

    /// What sensor `k` reports of the field `b` it sees (T, gradiometer frame): C_k b + b_k.
    #[inline]
    pub fn apply(&self, k: usize, b: &Vec3) -> Vec3 {
        self.gains[k] * b + self.biases[k]
    }

    /// The field the four sensors saw (T, gradiometer frame) from what they report:
    /// C_k⁻¹ (reading_k − b_k).
    #[inline]
    pub fn undo(&self, readings: &Readings) -> Readings {
        std::array::from_fn(|k| self.inverse_gains[k] * (readings[k] - self.biases[k]))
    }
}

/// σ_max/σ_min of a 3×3 matrix (2-norm condition number); ∞ when singular or not finite.
pub fn gain_condition(c: &Mat3) -> f64 {
    if !c.iter().all(|x| x.is_finite()) {
        return f64::INFINITY;
    }
    let sv = c.singular_values();
    let (max, min) = (sv.max(), sv.min());
    if min > 0.0 { max / min } else { f64::INFINITY }
}

/// A cross gradiometer: half-baseline h (m; the paper's "baseline length", s1 and s3 are 2h
/// apart), per-sensor installation offsets δ_k (m, gradiometer frame) and the sensors'
/// response (none: ideal sensors).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrossGradiometer {
    half_baseline: f64,
    offsets: [Vec3; 4],
    response: Option<SensorResponse>,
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
            response: None,
        })
    }

    /// The same gradiometer with sensors that respond by `response` (`None`: ideal).
    pub fn with_response(mut self, response: Option<SensorResponse>) -> Self {
        self.response = response;
        self
    }

    /// The sensors' response; `None` when they are ideal.
    pub fn response(&self) -> Option<&SensorResponse> {
        self.response.as_ref()
    }

    /// The field the sensors saw, T, gradiometer frame: C_k⁻¹ (reading_k − b_k), or the
    /// readings themselves for ideal sensors.
    #[inline]
    pub fn undo_response(&self, readings: &Readings) -> Readings {
        match &self.response {
            Some(r) => r.undo(readings),
            None => *readings,
        }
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

    /// The same instrument with no offsets (the response kept).
    pub fn without_offsets(&self) -> Self {
        Self {
            offsets: [Vec3::zeros(); 4],
            ..*self
        }
    }

    /// The nominal instrument of the same size: no offsets, ideal sensors — what a user who
    /// knows neither assumes.
    pub fn nominal_instrument(&self) -> Self {
        Self {
            half_baseline: self.half_baseline,
            offsets: [Vec3::zeros(); 4],
            response: None,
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
        self.sensor_positions_rotated(pose, &pose.rotation())
    }

    /// [`Self::sensor_world_positions`] with the pose's rotation R already made.
    pub(crate) fn sensor_positions_rotated(&self, pose: &Pose, r: &Mat3) -> [Vec3; 4] {
        std::array::from_fn(|k| pose.centre + r * self.sensor_position(k))
    }

    /// Noise-free readings at `pose` in the sensor frame (T): C_k Rᵀ B(c + R(s_k + δ_k)) + b_k
    /// (Rᵀ B for ideal sensors). Fails when a sensor sits on a dipole or the pose is not finite.
    pub fn readings(&self, model: &FieldModel, pose: &Pose) -> Result<Readings, PhysicsError> {
        self.readings_of(model, pose, true)
    }

    /// What `model`'s field adds to the readings at `pose` (T, sensor frame): C_k Rᵀ B(c +
    /// R(s_k + δ_k)), the readings less those of no field (the biases b_k, which cancel).
    /// Fails as [`Self::readings`] does.
    pub fn field_readings(
        &self,
        model: &FieldModel,
        pose: &Pose,
    ) -> Result<Readings, PhysicsError> {
        self.readings_of(model, pose, false)
    }

    /// [`Self::readings`] with the biases added or not.
    fn readings_of(
        &self,
        model: &FieldModel,
        pose: &Pose,
        biases: bool,
    ) -> Result<Readings, PhysicsError> {
        pose.check()?;
        let rot = pose.rotation();
        let positions = self.sensor_positions_rotated(pose, &rot);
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
            out[k] = match &self.response {
                Some(resp) if biases => resp.apply(k, &b),
                Some(resp) => resp.gain(k) * b,
                None => b,
            };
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

/// Sensors 1 % off in gain (scale, skew, misalignment), biased by up to 100 nT: a real sensor
/// response, for tests.
#[cfg(test)]
pub(crate) fn real_response() -> SensorResponse {
    SensorResponse::new(
        std::array::from_fn(|k| {
            Mat3::identity() + Mat3::from_fn(|i, j| 0.01 * ((3 * i + j + 5 * k) as f64).sin())
        }),
        std::array::from_fn(|k| Vec3::new(80.0, -60.0, 100.0 - 40.0 * k as f64) * 1e-9),
    )
    .expect("gains near the identity")
}

/// The 0.5 m cross with offsets on all four sensors (up to 5 mm) and [`real_response`]: a
/// real instrument, for tests.
#[cfg(test)]
pub(crate) fn real_instrument() -> CrossGradiometer {
    CrossGradiometer::new(
        0.5,
        [
            Vec3::new(0.005, 0.001, -0.002),
            Vec3::new(-0.001, 0.003, 0.0),
            Vec3::new(0.002, 0.0, 0.001),
            Vec3::new(0.0, -0.004, 0.002),
        ],
    )
    .expect("offsets within the half-baseline")
    .with_response(Some(real_response()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::Dipole;

    fn paper() -> FieldModel {
        FieldModel::single(Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6)))
    }

    /// A turned pose's angles, made back into a rotation by `rotation` (the angle arithmetic
    /// of the lanes), are R·exp([δ]×) built by nalgebra from its axis-angle, for level and
    /// tilted poses and turns from 10⁻⁶ rad to 0.3 rad.
    #[test]
    fn a_turned_pose_is_the_rotation_times_the_turn() {
        for (angles, delta) in [
            ([0.0, 0.0, 30.0], Vec3::new(1e-6, -2e-6, 3e-6)),
            ([5.0, -8.0, 170.0], Vec3::new(0.1, 0.2, -0.3)),
            ([-20.0, 15.0, -95.0], Vec3::new(0.0, 0.0, 0.01)),
        ] {
            let pose = Pose::with_attitude(Vec3::new(1.0, 2.0, 3.0), angles);
            let turned = pose.turned(&delta);
            let want = pose.rotation() * nalgebra::Rotation3::from_scaled_axis(delta).into_inner();
            assert!((turned.rotation() - want).norm() < 1e-12, "{angles:?}");
            assert_eq!(turned.centre, pose.centre);
        }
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

    /// Rz(ψ)·Ry(θ)·Rx(φ) built another way: the product of three unit quaternions about the
    /// world z, then y, then x axes (intrinsic z–y′–x″); readings of a tilted gradiometer by
    /// that route, to 1e-12 relative.
    #[test]
    fn tilted_readings_match_a_quaternion_rotation() {
        use nalgebra::{UnitQuaternion, Vector3};
        let g = CrossGradiometer::new(
            0.5,
            [
                Vec3::new(0.004, -0.002, 0.001),
                Vec3::new(0.0, 0.003, -0.002),
                Vec3::zeros(),
                Vec3::new(-0.001, 0.0, 0.002),
            ],
        )
        .unwrap();
        let scene = paper();
        for (k, att) in [
            [10.0, 0.0, 0.0],
            [0.0, -25.0, 0.0],
            [33.0, -47.0, 128.0],
            [-170.0, 80.0, -60.0],
            [5.0, 5.0, 359.0],
        ]
        .into_iter()
        .enumerate()
        {
            let pose = Pose::with_attitude(Vec3::new(20.0 + k as f64, 20.0, 100.0), att);
            let [roll, pitch, heading] = att.map(f64::to_radians);
            let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading)
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll);
            let r = pose.rotation();
            assert!((r - q.to_rotation_matrix().into_inner()).norm() < 1e-15);
            let got = g.readings(&scene, &pose).unwrap();
            for (j, reading) in got.iter().enumerate() {
                let p = pose.centre + q * g.sensor_position(j);
                let want = q.inverse() * scene.field(&p);
                assert!(
                    (reading - want).norm() <= 1e-12 * want.norm(),
                    "{att:?} s{}: {reading} vs {want}",
                    j + 1
                );
            }
        }
        // Level: the heading's own matrix, exactly.
        let p = Pose::with_attitude(Vec3::zeros(), [0.0, 0.0, 37.0]);
        assert_eq!(p.rotation(), Pose::new(Vec3::zeros(), 37.0).rotation());
        assert!(p.is_level());
    }

    /// Sensor k reports C_k B + b_k of the field B the ideal sensor reads; undoing it gives B
    /// back (round trip); gains that cannot be inverted are refused by name.
    #[test]
    fn the_sensor_response_applies_and_undoes() {
        let gains: [Mat3; 4] = std::array::from_fn(|k| {
            Mat3::identity() + Mat3::from_fn(|i, j| 1e-3 * ((i + 2 * j + k) as f64).cos())
        });
        let biases: [Vec3; 4] =
            std::array::from_fn(|k| Vec3::new(10.0, -20.0, 5.0 * k as f64) * 1e-9);
        let resp = SensorResponse::new(gains, biases).unwrap();
        let ideal = CrossGradiometer::nominal(0.5).unwrap();
        let real = ideal.with_response(Some(resp));
        let pose = Pose::with_attitude(Vec3::new(20.0, 20.0, 100.0), [4.0, -3.0, 30.0]);
        let b = ideal.readings(&paper(), &pose).unwrap();
        let r = real.readings(&paper(), &pose).unwrap();
        for k in 0..4 {
            // By hand: the matrix-vector product row by row, plus the bias.
            let want = Vec3::from_fn(|i, _| {
                (0..3).map(|j| gains[k][(i, j)] * b[k][j]).sum::<f64>() + biases[k][i]
            });
            assert!((r[k] - want).norm() <= 1e-15 * want.norm());
        }
        let back = real.undo_response(&r);
        for k in 0..4 {
            assert!((back[k] - b[k]).norm() <= 1e-14 * b[k].norm());
        }
        let mut singular = gains;
        singular[2] = Mat3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0);
        assert!(matches!(
            SensorResponse::new(singular, biases),
            Err(ResponseError::IllConditioned { sensor: 3, .. })
        ));
        let mut stretched = gains;
        stretched[0] = Mat3::from_diagonal(&Vec3::new(1.0, 1.0, 2e-4));
        assert!(matches!(
            SensorResponse::new(stretched, biases),
            Err(ResponseError::IllConditioned { sensor: 1, condition }) if (condition - 5e3).abs() < 1e-6
        ));
        let mut nan = gains;
        nan[3][(1, 2)] = f64::NAN;
        assert_eq!(
            SensorResponse::new(nan, biases),
            Err(ResponseError::GainNotFinite { sensor: 4 })
        );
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
