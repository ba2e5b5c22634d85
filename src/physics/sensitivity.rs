//! Sensitivity of Euler to sensor offsets (the paper's Eq 8–10, Fig 5a). The tensor-error
//! ratio of Fig 5d is `reproduce`'s, from the tensors themselves.
//!
//! From G r = −3 B̄, a perturbation (dG, dB̄) moves Euler's r by dr = −G⁻¹ (dG r + 3 dB̄). To first
//! order an offset δ_k changes sensor k's reading by Tᵀ δ_k (T the Eq 4 tensor, row i ≈ ∂B/∂x_i),
//! so the measured rows change by Tᵀ(δ1 − δ3)/2h and Tᵀ(δ2 − δ4)/2h, row 3 follows by Eq 4's
//! construction (G_xx also moves G_zz, G_xz also moves G_zx), and B̄ by Tᵀ δ̄. For the paper's
//! δ1 = (Δh, 0, 0), dG's row 1 is +G_x·Δh/2h: the sign PHYSICS.md establishes (Eq 11 and Eq 17
//! of the paper have it reversed). The paper's Eq 8–10 keep the tensor part; the B̄ part is
//! ours and is smaller by about h/|r|.

use super::dipole::FieldModel;
use super::euler::EulerError;
use super::euler::euler;
use super::gradiometer::{
    CrossGradiometer, Pose, centre_field, tensor_from_readings, tensor_from_rows,
};
use super::{Mat3, PhysicsError, Vec3};

/// First-order change dr (m, gradiometer frame) of Euler's r = −3 G⁻¹ B̄ when sensors are
/// displaced by `offsets` (m, gradiometer frame) on a gradiometer of half-baseline `h` (m);
/// `g` (T/m) and `b` (T) are the nominal Eq 4 tensor and centre field, gradiometer frame.
pub fn euler_offset_sensitivity(
    g: &Mat3,
    b: &Vec3,
    h: f64,
    offsets: &[Vec3; 4],
) -> Result<Vec3, EulerError> {
    let sol = euler(g, b)?;
    let r = sol.offset;
    let tt = g.transpose();
    let d_row1 = tt * (offsets[0] - offsets[2]) / (2.0 * h);
    let d_row2 = tt * (offsets[1] - offsets[3]) / (2.0 * h);
    let dg = tensor_from_rows(&d_row1, &d_row2);
    let db = tt * ((offsets[0] + offsets[1] + offsets[2] + offsets[3]) * 0.25);
    let inv = g.try_inverse().ok_or(EulerError::Singular {
        condition_number: f64::INFINITY,
    })?;
    Ok(-(inv * (dg * r + db * 3.0)))
}

/// The nominal instrument's readings (T, sensor frame) at `pose` in the scene `model`, its
/// half-baseline h (m) and the scene's background in the gradiometer frame, Rᵀ B0 (T).
fn nominal_station(
    gradiometer: &CrossGradiometer,
    model: &FieldModel,
    pose: &Pose,
) -> Result<(super::Readings, f64, Vec3), SensitivityError> {
    let readings = gradiometer.nominal_instrument().readings(model, pose)?;
    let bg = pose.rotation().transpose() * model.background;
    Ok((readings, gradiometer.half_baseline(), bg))
}

/// The location error (m, world) that the gradiometer's offsets predict at `pose` for the
/// scene `model` (Fig 5a): the change of err_location = r_true − r_estimated that they cause,
/// R dr with dr from [`euler_offset_sensitivity`] (the estimate c − R r moves by −R dr).
pub fn predicted_location_error(
    gradiometer: &CrossGradiometer,
    model: &FieldModel,
    pose: &Pose,
) -> Result<Vec3, SensitivityError> {
    let (readings, h, bg) = nominal_station(gradiometer, model, pose)?;
    let g = tensor_from_readings(&readings, h);
    let b = centre_field(&readings) - bg;
    let dr = euler_offset_sensitivity(&g, &b, h, gradiometer.offsets())?;
    Ok(pose.rotation() * dr)
}

/// The location error (m, world) that the gradiometer's offsets and sensor response cause at
/// `pose` when Euler assumes the nominal instrument, for the scene `model`: each sensor sees
/// its nominal reading B_k (gradiometer frame, background included) moved by the offset's
/// first-order change Rᵀ G(p_k) R δ_k, with G(p_k) the scene's gradient tensor (Eq 3, world) at
/// the sensor's nominal world position p_k = c + R s_k, and reports that through its response,
/// C_k (B_k + Rᵀ G(p_k) R δ_k) + b_k; Euler (Eq 4–6) runs on those readings, and the change of
/// err_location = r_true − r_estimated is R (r′ − r).
/// Unlike [`predicted_location_error`] (the paper's Eq 8–10: the tensor at the centre, G⁻¹
/// linearised) it stays right where the gradient varies across the cross or the tensor is
/// badly conditioned — over the source on the paper's line, where G_xx passes through zero.
pub fn instrument_location_error(
    gradiometer: &CrossGradiometer,
    model: &FieldModel,
    pose: &Pose,
) -> Result<Vec3, SensitivityError> {
    let (readings, h, bg) = nominal_station(gradiometer, model, pose)?;
    let rot = pose.rotation();
    let mut moved = readings;
    for (k, (b, d)) in moved.iter_mut().zip(gradiometer.offsets()).enumerate() {
        let p = pose.centre + rot * gradiometer.nominal_position(k);
        *b += rot.transpose() * model.gradient(&p) * (rot * d);
        if let Some(resp) = gradiometer.response() {
            *b = resp.apply(k, b);
        }
    }
    let solve = |r: &[Vec3; 4]| euler(&tensor_from_readings(r, h), &(centre_field(r) - bg));
    let dr = solve(&moved)?.offset - solve(&readings)?.offset;
    Ok(rot * dr)
}

/// Why a sensitivity could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensitivityError {
    #[error(transparent)]
    Euler(#[from] EulerError),
    #[error(transparent)]
    Input(#[from] PhysicsError),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::dipole::Dipole;
    use crate::physics::euler::{OffsetHandling, localize_euler};

    fn scene() -> FieldModel {
        FieldModel::single(Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6)))
    }

    /// The error Euler actually makes when the real instrument has the offsets and the user
    /// assumes none, minus the finite-difference error of the nominal instrument.
    fn actual_change(g: &CrossGradiometer, pose: &Pose) -> Vec3 {
        let src = scene().dipoles[0];
        let nominal = g.without_offsets();
        let e = |inst: &CrossGradiometer| {
            let r = inst.readings(&scene(), pose).unwrap();
            localize_euler(&nominal, pose, &r, &Vec3::zeros(), OffsetHandling::Ignore)
                .unwrap()
                .error_against(&src)
                .location
        };
        e(g) - e(&nominal)
    }

    #[test]
    fn prediction_matches_simulated_error_for_small_offsets() {
        let g = CrossGradiometer::with_delta_h(0.5, 1e-5).unwrap();
        for (x, heading) in [(-300.0, 0.0), (-120.0, 30.0), (60.0, 0.0), (300.0, 75.0)] {
            let pose = Pose::new(Vec3::new(x, 20.0, 100.0), heading);
            let p = predicted_location_error(&g, &scene(), &pose).unwrap();
            let a = actual_change(&g, &pose);
            // The first-order model takes the gradient at the centre, not at s1: off by ~4h/|r|.
            assert!(
                (p - a).norm() < 0.05 * a.norm(),
                "x {x}: predicted {p:?} actual {a:?}"
            );
        }
    }

    #[test]
    fn fig5a_matches_fig4b_at_the_line_ends() {
        let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
        for x in [-300.0, 300.0] {
            let pose = Pose::new(Vec3::new(x, 20.0, 100.0), 0.0);
            let p = predicted_location_error(&g, &scene(), &pose)
                .unwrap()
                .norm();
            let a = actual_change(&g, &pose).norm();
            assert!(a > 1.0);
            assert!((p / a - 1.0).abs() < 0.1, "x {x}: predicted {p} actual {a}");
        }
    }

    #[test]
    fn general_offsets_prediction_matches_simulation() {
        let mut d = [Vec3::zeros(); 4];
        d[1] = Vec3::new(1e-5, -2e-5, 0.0);
        d[3] = Vec3::new(0.0, 1e-5, 3e-5);
        let g = CrossGradiometer::new(0.5, d).unwrap();
        let pose = Pose::new(Vec3::new(-200.0, 20.0, 100.0), 10.0);
        let p = predicted_location_error(&g, &scene(), &pose).unwrap();
        let a = actual_change(&g, &pose);
        assert!(
            (p - a).norm() < 0.02 * a.norm(),
            "predicted {p:?} actual {a:?}"
        );
    }

    /// With the gradient at each sensor and the inverse exact, the offsets' error matches the
    /// simulated one within 5 % along the whole paper line at Δh = 5 mm wherever it is above
    /// 0.1 m, and equals the paper's linear prediction at the line's ends.
    #[test]
    fn the_offset_error_with_an_exact_inverse_matches_along_the_line() {
        let g = CrossGradiometer::with_delta_h(0.5, 0.005).unwrap();
        let mut compared = 0;
        for i in 0..100 {
            let pose = Pose::new(
                Vec3::new(-300.0 + 600.0 * i as f64 / 99.0, 20.0, 100.0),
                0.0,
            );
            let p = instrument_location_error(&g, &scene(), &pose).unwrap();
            let a = actual_change(&g, &pose);
            // At a general offset too (all four sensors, every axis).
            if i % 10 == 3 {
                let mut d = [Vec3::new(0.002, -0.001, 0.003); 4];
                d[2] = Vec3::new(-0.001, 0.002, 0.0);
                let g4 = CrossGradiometer::new(0.5, d).unwrap();
                let (p4, a4) = (
                    instrument_location_error(&g4, &scene(), &pose).unwrap(),
                    actual_change(&g4, &pose),
                );
                assert!((p4 - a4).norm() < 0.05 * a4.norm(), "{i}: {p4:?} vs {a4:?}");
            }
            if a.norm() > 0.1 {
                compared += 1;
                assert!((p - a).norm() < 0.05 * a.norm(), "{i}: {p:?} vs {a:?}");
            }
        }
        assert!(compared > 20, "{compared}");
        let end = Pose::new(Vec3::new(-300.0, 20.0, 100.0), 0.0);
        let (p, l) = (
            instrument_location_error(&g, &scene(), &end).unwrap(),
            predicted_location_error(&g, &scene(), &end).unwrap(),
        );
        assert!((p - l).norm() < 0.05 * l.norm(), "{p:?} vs {l:?}");
    }
}
