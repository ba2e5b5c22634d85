//! How well a dipole explains a sample's twelve readings: the RMS of the readings minus the
//! model at the sensors' real positions. Used by every localize method and by `simulate` as the
//! misfit diagnostic.

use super::{CrossGradiometer, Dipole, Mat3, Pose, Readings, Vec3};

/// RMS of the readings minus the field of `d` and `background` at the gradiometer's real
/// sensor positions, T:
/// sqrt(Σₖ |Bₖ − Rᵀ(B_d(c + R(sₖ + δₖ)) + B₀)|² / 12).
///
/// `d` (m, A·m²) and `background` B₀ (T) are in the world frame; `readings` (T) in the sensor
/// frame; `rot` is R = Rz(θ) of `pose` (centre c, m, world). Evaluated in the gradiometer frame:
/// Rᵀ B_d(c + R s) = B_d′(s) with d′ = (Rᵀ(p − c), Rᵀ m), the dipole field being
/// rotation-covariant, so no sensor position or field is rotated. Not finite when the numbers
/// overflow.
pub fn reading_residual_rms(
    g: &CrossGradiometer,
    pose: &Pose,
    rot: &Mat3,
    readings: &Readings,
    d: &Dipole,
    background: &Vec3,
) -> f64 {
    let rt = rot.transpose();
    let local = Dipole::new(rt * (d.position - pose.centre), rt * d.moment);
    reading_residual_rms_local(g, readings, &local, &(rt * background))
}

/// [`reading_residual_rms`] with the dipole `local` (position m from the centre, moment A·m²)
/// and the background `bg` (T) already in the gradiometer frame:
/// sqrt(Σₖ |Bₖ − B_local(sₖ + δₖ) − bg|² / 12), T.
pub fn reading_residual_rms_local(
    g: &CrossGradiometer,
    readings: &Readings,
    local: &Dipole,
    bg: &Vec3,
) -> f64 {
    let mut sum = 0.0;
    for (k, reading) in readings.iter().enumerate() {
        sum += (reading - local.field(&g.sensor_position(k)) - bg).norm_squared();
    }
    (sum * (1.0 / 12.0)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::FieldModel;

    /// The gradiometer-frame residual against the world-frame forward model (readings rotated
    /// into the sensor frame from world fields at world sensor positions).
    #[test]
    fn residual_matches_the_world_frame_forward_model() {
        let g = CrossGradiometer::new(
            0.5,
            [
                Vec3::new(0.004, -0.002, 0.001),
                Vec3::zeros(),
                Vec3::new(0.0, 0.003, 0.0),
                Vec3::zeros(),
            ],
        )
        .unwrap();
        let d = Dipole::new(Vec3::new(3.0, -2.0, 1.0), Vec3::new(4.5e7, 1e5, 1e6));
        let bg = Vec3::new(2e-5, -1e-5, 4e-5);
        let model = FieldModel {
            dipoles: vec![d],
            background: bg,
        };
        let nt = 1e-9;
        for heading in [0.0, 37.0, 200.0] {
            let pose = Pose::new(Vec3::new(20.0, 20.0, 100.0), heading);
            let mut r = g.readings(&model, &pose).unwrap();
            let exact = reading_residual_rms(&g, &pose, &pose.rotation(), &r, &d, &bg);
            assert!(exact < 1e-18, "{exact} T");
            // Known misfits: the RMS of 12 components of 3, 4, 0 / 0, 0, 12 nT ... by hand.
            r[0] += Vec3::new(3.0, 4.0, 0.0) * nt;
            r[3] += Vec3::new(0.0, 0.0, 12.0) * nt;
            let rms = reading_residual_rms(&g, &pose, &pose.rotation(), &r, &d, &bg) / nt;
            let want = ((25.0 + 144.0) / 12.0f64).sqrt();
            assert!((rms - want).abs() < 1e-6, "{rms} vs {want}");
        }
    }
}
