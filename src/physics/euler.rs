//! Euler deconvolution (Eq 5) and the moment (Eq 6) from one station's readings, the errors
//! against a known source (Eq 15–16), and the first-order correction of known sensor offsets
//! (Eq 17, with the sign the forward model shows to be right).
//!
//! Frames: Euler works in the gradiometer frame. Its r is the vector from the source to the
//! gradiometer's centre, so the source is at c − R r in the world, and the moment found in the
//! gradiometer frame is rotated back with R.

use super::dipole::Dipole;
use super::gradiometer::{
    CrossGradiometer, Pose, Readings, centre_field, measured_rows, tensor_from_readings,
    tensor_from_rows,
};
use super::{MU0, Mat3, PhysicsError, Vec3};
use nalgebra::{Matrix6, Vector6};

/// Above this 1-norm condition number the tensor is treated as singular: Euler's answer would
/// carry less than about four significant digits of the readings' precision.
pub const MAX_CONDITION_NUMBER: f64 = 1e12;

/// Euler's answer in the gradiometer frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerSolution {
    /// r: from the source to the gradiometer's centre, m, gradiometer frame.
    pub offset: Vec3,
    /// Moment, A·m², gradiometer frame.
    pub moment: Vec3,
    /// 1-norm condition number ‖G‖₁‖G⁻¹‖₁ of the tensor that was inverted.
    pub condition_number: f64,
}

/// Why Euler gave no answer for a sample.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum EulerError {
    /// The tensor is singular or too ill-conditioned to invert (κ₁ may be +∞, never NaN).
    #[error("the tensor is singular (condition number {condition_number:e})")]
    Singular { condition_number: f64 },
    /// A reading, the tensor or the field is not finite.
    #[error("the readings are not finite")]
    NonFinite,
}

/// 2π/μ0 (A/(T·m)), Eq 6's factor, folded once: a product instead of a division per sample.
pub(crate) const TWO_PI_OVER_MU0: f64 = 2.0 * std::f64::consts::PI / MU0;

/// Eq 6 with the 1/μ0 the paper drops: the moment (A·m²) of a dipole whose field at r (m,
/// from source to observer) is `b` (T): M = (2π |r| / μ0) (3 r rᵀ − 2 |r|² I) b.
/// It inverts Eq 1 exactly (frame: any, as long as r and b share it).
#[inline]
pub fn moment_from_field(r: &Vec3, b: &Vec3) -> Vec3 {
    let r2 = r.norm_squared();
    let k = TWO_PI_OVER_MU0 * r2.sqrt();
    (r * (3.0 * r.dot(b)) - b * (2.0 * r2)) * k
}

/// 3×3 inverse by cofactors with the 1-norm condition number; `None` if the determinant is
/// zero or not finite.
#[inline]
fn inverse_and_condition(g: &Mat3) -> Option<(Mat3, f64)> {
    let c00 = g[(1, 1)] * g[(2, 2)] - g[(1, 2)] * g[(2, 1)];
    let c01 = g[(1, 2)] * g[(2, 0)] - g[(1, 0)] * g[(2, 2)];
    let c02 = g[(1, 0)] * g[(2, 1)] - g[(1, 1)] * g[(2, 0)];
    let det = g[(0, 0)] * c00 + g[(0, 1)] * c01 + g[(0, 2)] * c02;
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv_det = 1.0 / det;
    let inv = Mat3::new(
        c00,
        g[(0, 2)] * g[(2, 1)] - g[(0, 1)] * g[(2, 2)],
        g[(0, 1)] * g[(1, 2)] - g[(0, 2)] * g[(1, 1)],
        c01,
        g[(0, 0)] * g[(2, 2)] - g[(0, 2)] * g[(2, 0)],
        g[(0, 2)] * g[(1, 0)] - g[(0, 0)] * g[(1, 2)],
        c02,
        g[(0, 1)] * g[(2, 0)] - g[(0, 0)] * g[(2, 1)],
        g[(0, 0)] * g[(1, 1)] - g[(0, 1)] * g[(1, 0)],
    ) * inv_det;
    let cond = one_norm(g) * one_norm(&inv);
    cond.is_finite().then_some((inv, cond))
}

#[inline]
fn one_norm(m: &Mat3) -> f64 {
    (0..3)
        .map(|j| m[(0, j)].abs() + m[(1, j)].abs() + m[(2, j)].abs())
        .fold(0.0, f64::max)
}

/// Eq 5 and Eq 6: r = −3 G⁻¹ B̄ and the moment at r, from a tensor `g` (T/m) and the anomaly
/// field at the centre `b` (T), both gradiometer frame.
#[inline]
pub fn euler(g: &Mat3, b: &Vec3) -> Result<EulerSolution, EulerError> {
    if !g.iter().all(|x| x.is_finite()) || !b.iter().all(|x| x.is_finite()) {
        return Err(EulerError::NonFinite);
    }
    let Some((inv, condition_number)) = inverse_and_condition(g) else {
        return Err(EulerError::Singular {
            condition_number: f64::INFINITY,
        });
    };
    if condition_number > MAX_CONDITION_NUMBER {
        return Err(EulerError::Singular { condition_number });
    }
    let offset = inv * b * -3.0;
    if offset.norm_squared() == 0.0 {
        // All-zero field: no direction to the source.
        return Err(EulerError::Singular { condition_number });
    }
    Ok(EulerSolution {
        offset,
        moment: moment_from_field(&offset, b),
        condition_number,
    })
}

/// Euler from raw readings (T, sensor frame) with the nominal geometry of half-baseline `h`:
/// Eq 4 tensor, centre field, Eq 5, Eq 6. `background` (T, sensor frame) is subtracted from
/// the centre field.
#[inline]
pub fn euler_from_readings(
    readings: &Readings,
    h: f64,
    background: &Vec3,
) -> Result<EulerSolution, EulerError> {
    let g = tensor_from_readings(readings, h);
    euler(&g, &(centre_field(readings) - background))
}

/// The first-order correction of known sensor offsets, prepared once per gradiometer.
///
/// Model: to first order the field at s_k + δ_k is B(s_k) + Tᵀ δ_k, with T the Eq 4 tensor
/// (row i ≈ ∂B/∂x_i). The measured rows are then m1 = Tᵀ(e_x + (δ1 − δ3)/2h) and
/// m2 = Tᵀ(e_y + (δ2 − δ4)/2h), linear in the nominal rows (u1, u2) once row 3 is built from
/// them by Eq 4. Solving that 6×6 system gives the rows the nominal instrument would have
/// measured. For the paper's δ1 = (Δh, 0, 0) it reduces to G = G′ · 2h/(2h + Δh) for row 1:
/// the paper's Eq 17 with its sign corrected (G − G′ ≈ −G Δh/2h). The centre field is
/// corrected by −Tᵀ δ̄, with δ̄ the mean offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstOrderCorrection {
    h: f64,
    inverse: Matrix6<f64>,
    mean_offset: Vec3,
    /// No offsets: `inverse` is the identity and `mean_offset` zero.
    identity: bool,
}

impl FirstOrderCorrection {
    pub fn new(gradiometer: &CrossGradiometer) -> Result<Self, PhysicsError> {
        let h = gradiometer.half_baseline();
        let d = gradiometer.offsets();
        if d.iter().all(|o| *o == Vec3::zeros()) {
            // No offsets: the system is the identity (m1 = u1, m2 = u2), nothing to invert.
            return Ok(Self {
                h,
                inverse: Matrix6::identity(),
                mean_offset: Vec3::zeros(),
                identity: true,
            });
        }
        let p1 = Vec3::x() + (d[0] - d[2]) / (2.0 * h);
        let p2 = Vec3::y() + (d[1] - d[3]) / (2.0 * h);
        let mut l = Matrix6::zeros();
        for i in 0..6 {
            let mut u = Vector6::zeros();
            u[i] = 1.0;
            let t = tensor_from_rows(&u.fixed_rows::<3>(0).into(), &u.fixed_rows::<3>(3).into());
            let m1 = t.transpose() * p1;
            let m2 = t.transpose() * p2;
            l.fixed_view_mut::<3, 1>(0, i).copy_from(&m1);
            l.fixed_view_mut::<3, 1>(3, i).copy_from(&m2);
        }
        let inverse = l.try_inverse().ok_or(PhysicsError::SingularCorrection)?;
        if !inverse.iter().all(|x| x.is_finite()) {
            return Err(PhysicsError::SingularCorrection);
        }
        Ok(Self {
            h,
            inverse,
            mean_offset: (d[0] + d[1] + d[2] + d[3]) * 0.25,
            identity: false,
        })
    }

    /// The 6×6 matrix that takes the measured rows (m1, m2) to the nominal ones (u1, u2), or
    /// `None` when there are no offsets (it is the identity then).
    pub fn inverse(&self) -> Option<&Matrix6<f64>> {
        (!self.identity).then_some(&self.inverse)
    }

    /// δ̄, the mean of the four offsets, m, gradiometer frame.
    pub fn mean_offset(&self) -> &Vec3 {
        &self.mean_offset
    }

    /// The corrected Eq 4 tensor (T/m) and centre field (T), gradiometer frame.
    #[inline]
    pub fn apply(&self, readings: &Readings) -> (Mat3, Vec3) {
        let (m1, m2) = measured_rows(readings, self.h);
        let m = Vector6::new(m1.x, m1.y, m1.z, m2.x, m2.y, m2.z);
        let u = self.inverse * m;
        let t = tensor_from_rows(&Vec3::new(u[0], u[1], u[2]), &Vec3::new(u[3], u[4], u[5]));
        let b = centre_field(readings) - t.transpose() * self.mean_offset;
        (t, b)
    }
}

/// A located source, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SourceEstimate {
    /// Source position, m, world.
    pub position: Vec3,
    /// Moment, A·m², world.
    pub moment: Vec3,
    /// Distance from the gradiometer's centre to the source, m.
    pub range: f64,
    /// 1-norm condition number of the tensor Euler inverted.
    pub condition_number: f64,
}

impl SourceEstimate {
    /// World-frame estimate from Euler's gradiometer-frame answer at `pose`.
    pub fn from_euler(sol: &EulerSolution, pose: &Pose) -> Self {
        Self::from_euler_rotated(sol, pose, &pose.rotation())
    }

    /// The same with R of `pose` already computed.
    pub fn from_euler_rotated(sol: &EulerSolution, pose: &Pose, r: &Mat3) -> Self {
        Self {
            position: pose.centre - r * sol.offset,
            moment: r * sol.moment,
            range: sol.offset.norm(),
            condition_number: sol.condition_number,
        }
    }

    /// Eq 15–16 against a known source: truth − estimate, for position and moment.
    pub fn error_against(&self, truth: &Dipole) -> LocationError {
        LocationError {
            location: truth.position - self.position,
            moment: truth.moment - self.moment,
        }
    }
}

/// Eq 15–16: err_location = r_true − r_estimated (m, world), err_moment = M_true − M_estimated
/// (A·m², world). The location here is the source's world position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocationError {
    pub location: Vec3,
    pub moment: Vec3,
}

impl LocationError {
    pub fn location_norm(&self) -> f64 {
        self.location.norm()
    }
    pub fn moment_norm(&self) -> f64 {
        self.moment.norm()
    }
}

/// How Euler treats the gradiometer's known offsets and sensor response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OffsetHandling<'a> {
    /// Use the nominal instrument, the readings as they are (what a user who knows neither
    /// the offsets nor the response gets).
    Ignore,
    /// Undo the sensors' response (C_k⁻¹(reading − b_k)), then apply a prepared first-order
    /// correction of the offsets.
    FirstOrder(&'a FirstOrderCorrection),
}

/// Locate the source from one station: Euler (Eq 5–6) on the readings (T, sensor frame) at
/// `pose`, after subtracting the known uniform `background` (T, world) from the centre field
/// (and, with [`OffsetHandling::FirstOrder`], undoing the sensors' response first).
pub fn localize_euler(
    gradiometer: &CrossGradiometer,
    pose: &Pose,
    readings: &Readings,
    background: &Vec3,
    offsets: OffsetHandling<'_>,
) -> Result<SourceEstimate, EulerError> {
    let rot = pose.rotation();
    let (sol, _) = euler_at(gradiometer, pose, &rot, readings, background, offsets)?;
    Ok(SourceEstimate::from_euler_rotated(&sol, pose, &rot))
}

/// Euler's own answer for [`localize_euler`], with R of `pose` given (`rot`, for a caller
/// that needs it again): the gradiometer-frame solution, and the background in that frame,
/// Rᵀ·background (T), that was subtracted from the centre field.
pub fn euler_at(
    gradiometer: &CrossGradiometer,
    pose: &Pose,
    rot: &Mat3,
    readings: &Readings,
    background: &Vec3,
    offsets: OffsetHandling<'_>,
) -> Result<(EulerSolution, Vec3), EulerError> {
    if !readings.iter().all(|b| b.iter().all(|x| x.is_finite())) || pose.check().is_err() {
        return Err(EulerError::NonFinite);
    }
    let bg = rot.transpose() * background;
    let sol = match offsets {
        OffsetHandling::Ignore => euler_from_readings(readings, gradiometer.half_baseline(), &bg)?,
        OffsetHandling::FirstOrder(c) => {
            let (t, b) = c.apply(&gradiometer.undo_response(readings));
            euler(&t, &(b - bg))?
        }
    };
    Ok((sol, bg))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::dipole::FieldModel;
    use crate::physics::survey::{line_stations, simulate};

    fn paper_source() -> Dipole {
        Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6))
    }

    fn line() -> Vec<Pose> {
        line_stations(
            Vec3::new(-300.0, 20.0, 100.0),
            Vec3::new(300.0, 20.0, 100.0),
            100,
            0.0,
        )
        .unwrap()
    }

    fn errors(
        grad_true: &CrossGradiometer,
        grad_used: &CrossGradiometer,
        correct: bool,
    ) -> Vec<LocationError> {
        let src = paper_source();
        let st = line();
        let r = simulate(grad_true, &FieldModel::single(src), &st, None).unwrap();
        let corr = FirstOrderCorrection::new(grad_used).unwrap();
        st.iter()
            .zip(&r)
            .map(|(p, rd)| {
                let h = if correct {
                    OffsetHandling::FirstOrder(&corr)
                } else {
                    OffsetHandling::Ignore
                };
                localize_euler(grad_used, p, rd, &Vec3::zeros(), h)
                    .unwrap()
                    .error_against(&src)
            })
            .collect()
    }

    fn max_loc(e: &[LocationError]) -> f64 {
        e.iter().map(|e| e.location_norm()).fold(0.0, f64::max)
    }

    #[test]
    fn moment_formula_inverts_eq1() {
        let d = Dipole::new(Vec3::new(3.0, -1.0, 2.0), Vec3::new(4.5e7, 1e5, 1e6));
        for p in [Vec3::new(20.0, 20.0, 100.0), Vec3::new(-1.0, 5.0, -7.0)] {
            let m = moment_from_field(&(p - d.position), &d.field(&p));
            assert!((m - d.moment).norm() <= 1e-9 * d.moment.norm(), "{m:?}");
        }
    }

    #[test]
    fn euler_is_exact_for_the_analytic_tensor() {
        let d = paper_source();
        let p = Vec3::new(20.0, 20.0, 100.0);
        let s = euler(&d.gradient(&p), &d.field(&p)).unwrap();
        assert!((s.offset - p).norm() < 1e-9);
        assert!((s.moment - d.moment).norm() < 1e-6 * d.moment.norm());
        assert!(s.condition_number > 1.0 && s.condition_number < 1e3);
    }

    #[test]
    fn euler_without_offsets_is_within_finite_difference_error() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let e = errors(&g, &g, false);
        let m = max_loc(&e);
        assert!(m < 0.05, "max location error {m}");
        // Finite differences are not exact: the error is there, but millimetric.
        assert!(m > 1e-5, "max location error {m}");
    }

    #[test]
    fn heading_does_not_move_the_world_estimate() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let src = FieldModel::single(paper_source());
        let c = Vec3::new(-150.0, 20.0, 100.0);
        let mut estimates = vec![];
        for heading in [0.0, 37.0, 90.0, 200.0, -75.0] {
            let pose = Pose::new(c, heading);
            let r = g.readings(&src, &pose).unwrap();
            estimates.push(
                localize_euler(&g, &pose, &r, &Vec3::zeros(), OffsetHandling::Ignore).unwrap(),
            );
        }
        for e in &estimates {
            assert!(
                (e.position - estimates[0].position).norm() < 0.02,
                "{:?}",
                e.position
            );
            assert!((e.position - paper_source().position).norm() < 0.02);
            assert!((e.moment - paper_source().moment).norm() < 1e-3 * 4.5e7);
        }
    }

    #[test]
    fn delta_h_spoils_euler_and_eq17_with_the_right_sign_mends_it() {
        let nominal = CrossGradiometer::nominal(0.5).unwrap();
        let real = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
        let spoiled = errors(&real, &nominal, false);
        let ends = spoiled[0].location_norm().max(spoiled[99].location_norm());
        assert!(ends > 1.0, "error at the line's ends {ends}");
        let corrected = errors(&real, &real, true);
        let m = max_loc(&corrected);
        assert!(m < 0.25, "corrected max {m}");
        // What is left is the first-order model's own limit (the gradient at s1 is not the
        // gradient at the centre): about 1 cm at the line's ends, where Δh did the most harm.
        let ends = corrected[0]
            .location_norm()
            .max(corrected[99].location_norm());
        assert!(ends < 0.03, "corrected error at the ends {ends}");
        // The paper's sign (G = G′(1 + Δh/2h)) makes it worse, not better: correcting with
        // −Δh is the same first-order operation.
        let wrong_sign = CrossGradiometer::with_delta_h(0.5, -0.005).unwrap();
        let worse = errors(&real, &wrong_sign, true);
        assert!(max_loc(&worse) > 1.5 * max_loc(&spoiled));
    }

    #[test]
    fn first_order_correction_of_delta_h_is_eq17() {
        let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
        let c = FirstOrderCorrection::new(&g).unwrap();
        let readings = [
            Vec3::new(3.0, -2.0, 1.0),
            Vec3::new(0.5, 0.25, -4.0),
            Vec3::new(-1.0, 7.0, 2.0),
            Vec3::new(2.0, 1.0, 1.0),
        ];
        let (t, _) = c.apply(&readings);
        let (m1, m2) = measured_rows(&readings, 0.5);
        let expect = m1 * (1.0 / (1.0 + 0.005));
        for j in 0..3 {
            assert!((t[(0, j)] - expect[j]).abs() < 1e-12);
            assert!((t[(1, j)] - m2[j]).abs() < 1e-12);
        }
        assert!((t[(2, 2)] + t[(0, 0)] + t[(1, 1)]).abs() < 1e-12);
    }

    #[test]
    fn without_offsets_the_correction_is_eq4_and_continuous() {
        let readings = [
            Vec3::new(3.0, -2.0, 1.0),
            Vec3::new(0.5, 0.25, -4.0),
            Vec3::new(-1.0, 7.0, 2.0),
            Vec3::new(2.0, 1.0, 1.0),
        ];
        let nominal = CrossGradiometer::nominal(0.5).unwrap();
        let (t, b) = FirstOrderCorrection::new(&nominal)
            .unwrap()
            .apply(&readings);
        assert!((t - tensor_from_readings(&readings, 0.5)).norm() < 1e-15);
        assert!((b - centre_field(&readings)).norm() < 1e-15);
        // The general route (a 6×6 inverse) with offsets of 1 nm lands on the same numbers.
        let tiny = CrossGradiometer::new(0.5, [Vec3::new(1e-9, 0.0, 0.0); 4]).unwrap();
        let (t2, b2) = FirstOrderCorrection::new(&tiny).unwrap().apply(&readings);
        assert!((t - t2).norm() < 1e-7 * t.norm(), "{}", (t - t2).norm());
        assert!((b - b2).norm() < 1e-7 * b.norm());
    }

    #[test]
    fn general_offsets_are_corrected_to_first_order() {
        let mut d = [Vec3::zeros(); 4];
        d[0] = Vec3::new(0.004, -0.002, 0.001);
        d[1] = Vec3::new(0.001, 0.003, 0.0);
        d[2] = Vec3::new(-0.002, 0.0, 0.002);
        d[3] = Vec3::new(0.0, -0.001, -0.003);
        let real = CrossGradiometer::new(0.5, d).unwrap();
        let nominal = real.without_offsets();
        let spoiled = max_loc(&errors(&real, &nominal, false));
        let fixed = max_loc(&errors(&real, &real, true));
        assert!(fixed < 0.1 * spoiled, "spoiled {spoiled}, fixed {fixed}");
    }

    #[test]
    fn degenerate_inputs_give_typed_errors() {
        let g = CrossGradiometer::nominal(0.5).unwrap();
        let pose = Pose::new(Vec3::new(0.0, 0.0, 100.0), 0.0);
        let zero = [Vec3::zeros(); 4];
        assert!(matches!(
            localize_euler(&g, &pose, &zero, &Vec3::zeros(), OffsetHandling::Ignore),
            Err(EulerError::Singular { condition_number }) if !condition_number.is_nan()
        ));
        let mut nan = zero;
        nan[2].y = f64::NAN;
        assert_eq!(
            localize_euler(&g, &pose, &nan, &Vec3::zeros(), OffsetHandling::Ignore),
            Err(EulerError::NonFinite)
        );
        // A uniform field has no gradient: singular, not a NaN.
        let uniform = [Vec3::new(1e-5, 2e-5, 3e-5); 4];
        assert!(matches!(
            localize_euler(&g, &pose, &uniform, &Vec3::zeros(), OffsetHandling::Ignore),
            Err(EulerError::Singular { .. })
        ));
        // A rank-one tensor: ill-conditioned, reported with its (huge) condition number.
        let t = Mat3::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0) * 1e-7;
        assert!(matches!(
            euler(&t, &Vec3::new(1e-6, 0.0, 0.0)),
            Err(EulerError::Singular { .. })
        ));
    }
}
