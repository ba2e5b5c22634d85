//! What a fitted dipole says of the object that makes it: the moment's size and direction, the
//! angle between the moment and the ambient field (the usual indicator of remanence) and the
//! radius of the steel sphere that the ambient field would magnetise to the same moment
//! (PHYSICS.md "What the object is").
//!
//! Frame: the world's, taken as east, north, up (x, y, z) — the targets job's frame, local or
//! made from a CRS. Units: A·m² for the moment and its covariance (A²·m⁴), T for the ambient
//! field, degrees for the angles, m for the radius. Every standard error is first order in the
//! moment's covariance: σ_f² = ∇fᵀ C ∇f.

use super::{MU0, Mat3, Vec3};

/// A value and its standard error (`None` when the covariance was not given or the value's
/// gradient is not defined there).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub value: f64,
    pub std: Option<f64>,
}

/// A fitted dipole's moment read as an object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectReading {
    /// |m|, A·m².
    pub moment: Estimate,
    /// The moment's inclination, degrees below the horizontal (−90 … 90; positive down, as
    /// the geomagnetic field's): I = atan2(−m_z, √(m_x² + m_y²)).
    pub inclination: Estimate,
    /// Its declination, degrees clockwise from north (world y) towards east (world x), 0 … 360:
    /// D = atan2(m_x, m_y). `None` for a vertical moment.
    pub declination: Option<Estimate>,
    /// The angle between the moment and the ambient field B0, degrees, 0 … 180:
    /// θ = atan2(|m × B̂0|, m · B̂0). Near 0 for an object magnetised by induction alone;
    /// `None` without an ambient field.
    pub remanence: Option<Estimate>,
    /// The radius of a steel sphere (μ_r ≫ 1) magnetised by B0 alone to |m|, m:
    /// m = 4π a³ B0/μ0, so a = (μ0 |m| / (4π |B0|))^⅓ — an estimate under that assumption.
    /// `None` without an ambient field.
    pub sphere_radius: Option<Estimate>,
}

const DEG: f64 = 180.0 / std::f64::consts::PI;

/// √(gᵀ C g) for a gradient `g`, when finite.
fn spread(g: &Vec3, c: Option<&Mat3>) -> Option<f64> {
    let v = (g.transpose() * c? * g)[(0, 0)];
    (v.is_finite() && v >= 0.0).then(|| v.sqrt())
}

/// The spread of an angle about `m` when its gradient has no direction (m along the axis the
/// angle is measured from): the error's mean over the directions across m,
/// √(tr(P C P)/2)/|m| with P = I − m̂m̂ᵀ, radians.
fn across(m: &Vec3, c: Option<&Mat3>) -> Option<f64> {
    let n = m.norm();
    let u = m / n;
    let p = Mat3::identity() - u * u.transpose();
    let v = (p * c? * p).trace() / 2.0;
    (v.is_finite() && v >= 0.0).then(|| v.sqrt() / n)
}

/// Read `moment` (A·m², world east-north-up) with its covariance (A²·m⁴, world) against the
/// ambient field `ambient` (T, world; zero when not known): see [`ObjectReading`]. A zero
/// moment has no direction: its angles are zero without standard errors.
pub fn read_moment(moment: &Vec3, covariance: Option<&Mat3>, ambient: &Vec3) -> ObjectReading {
    let n = moment.norm();
    let (mx, my, mz) = (moment.x, moment.y, moment.z);
    let h = mx.hypot(my);
    let none = Estimate {
        value: 0.0,
        std: None,
    };
    if !(n > 0.0 && n.is_finite()) {
        return ObjectReading {
            moment: none,
            inclination: none,
            declination: None,
            remanence: None,
            sphere_radius: None,
        };
    }
    let unit = moment / n;
    let size = Estimate {
        value: n,
        std: spread(&unit, covariance),
    };
    // dI = (h·(−dm_z) + m_z·dh)/|m|², dh = (m_x dm_x + m_y dm_y)/h.
    let vertical = h <= 1e-12 * n;
    let inclination = Estimate {
        value: (-mz).atan2(h) * DEG,
        std: if vertical {
            across(moment, covariance)
        } else {
            spread(
                &(Vec3::new(mz * mx / h, mz * my / h, -h) / (n * n)),
                covariance,
            )
        }
        .map(|s| s * DEG),
    };
    // dD = (m_y dm_x − m_x dm_y)/h².
    let declination = (!vertical).then(|| Estimate {
        value: mx.atan2(my).to_degrees().rem_euclid(360.0),
        std: spread(&(Vec3::new(my, -mx, 0.0) / (h * h)), covariance).map(|s| s * DEG),
    });
    let b = ambient.norm();
    let (remanence, sphere_radius) = if b > 0.0 && b.is_finite() {
        let bu = ambient / b;
        let cos = unit.dot(&bu);
        let perpendicular = bu - unit * cos;
        let sin = perpendicular.norm();
        // Moving m towards B̂0's part across m turns it towards B0: dθ = −(p̂ · dm)/|m|.
        let std = if sin > 1e-9 {
            spread(&(perpendicular / (sin * n)), covariance)
        } else {
            across(moment, covariance)
        };
        let radius = (MU0 * n / (4.0 * std::f64::consts::PI * b)).cbrt();
        (
            Some(Estimate {
                value: sin.atan2(cos) * DEG,
                std: std.map(|s| s * DEG),
            }),
            // da/a = d|m| / (3|m|).
            Some(Estimate {
                value: radius,
                std: size.std.map(|s| radius * s / (3.0 * n)),
            }),
        )
    } else {
        (None, None)
    };
    ObjectReading {
        moment: size,
        inclination,
        declination,
        remanence,
        sphere_radius,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// A field like the Earth's at mid-latitudes: 48 µT, inclined 65° down, declination 0.
    fn earth() -> Vec3 {
        let i = 65f64.to_radians();
        Vec3::new(0.0, i.cos(), -i.sin()) * 48e-6
    }

    /// Directions built by hand: east, north-down at 45°, straight down, along B0, across it.
    #[test]
    fn directions_are_those_of_the_moment() {
        let b0 = earth();
        let r = read_moment(&Vec3::new(2.0, 0.0, 0.0), None, &b0);
        assert!((r.moment.value - 2.0).abs() < 1e-12);
        assert!(r.inclination.value.abs() < 1e-12);
        assert!((r.declination.unwrap().value - 90.0).abs() < 1e-12);
        // East is across B0 (which lies in the north-up plane).
        assert!((r.remanence.unwrap().value - 90.0).abs() < 1e-12);
        let r = read_moment(&Vec3::new(0.0, 1.0, -1.0), None, &b0);
        assert!((r.inclination.value - 45.0).abs() < 1e-12);
        assert!(r.declination.unwrap().value.abs() < 1e-12);
        assert!((r.remanence.unwrap().value - 20.0).abs() < 1e-9);
        let r = read_moment(&Vec3::new(-1.0, -1.0, 0.0), None, &b0);
        assert!((r.declination.unwrap().value - 225.0).abs() < 1e-12);
        let r = read_moment(&Vec3::new(0.0, 0.0, -3.0), None, &b0);
        assert!((r.inclination.value - 90.0).abs() < 1e-12);
        assert!(r.declination.is_none());
        let r = read_moment(&(b0 * 1e5), None, &b0);
        assert!(r.remanence.unwrap().value.abs() < 1e-6);
        let r = read_moment(&(-b0 * 1e5), None, &b0);
        assert!((r.remanence.unwrap().value - 180.0).abs() < 1e-6);
        assert!(
            read_moment(&Vec3::new(1.0, 0.0, 0.0), None, &Vec3::zeros())
                .remanence
                .is_none()
        );
    }

    /// The sphere: 4π a³ B0/μ0 for a 5 cm steel ball in 50 µT is 0.0625 A·m² (PHYSICS.md's
    /// ≈ 0.06), whichever way the moment points.
    #[test]
    fn a_five_centimetre_sphere_has_its_moment() {
        let b0 = Vec3::new(0.0, 0.0, -50e-6);
        let m = 4.0 * std::f64::consts::PI * 0.05f64.powi(3) * 50e-6 / MU0;
        assert!((m - 0.0625).abs() < 1e-12);
        let r = read_moment(&Vec3::new(m, 0.0, 0.0), None, &b0);
        assert!((r.sphere_radius.unwrap().value - 0.05).abs() < 1e-12);
    }

    /// Every standard error against many draws of the moment from its covariance (a route
    /// that differentiates nothing): the spread of each quantity over 20,000 draws is the
    /// first-order σ to 4 % where σ/|m| is small, for moments at several angles to B0.
    #[test]
    fn standard_errors_are_the_spread_of_the_draws() {
        let b0 = earth();
        let c = Mat3::new(4.0, 1.0, -0.5, 1.0, 2.0, 0.3, -0.5, 0.3, 3.0) * 1e-4;
        let l = c.cholesky().expect("positive definite").l();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for m0 in [
            Vec3::new(1.0, 0.5, -0.4),
            Vec3::new(-0.3, 0.8, 0.9),
            Vec3::new(0.2, -1.1, -0.2),
        ] {
            let r = read_moment(&m0, Some(&c), &b0);
            let draws: Vec<ObjectReading> = (0..20_000)
                .map(|_| {
                    let z = Vec3::from_fn(|_, _| StandardNormal.sample(&mut rng));
                    read_moment(&(m0 + l * z), None, &b0)
                })
                .collect();
            let sd = |f: &dyn Fn(&ObjectReading) -> f64| {
                let v: Vec<f64> = draws.iter().map(f).collect();
                let mean = v.iter().sum::<f64>() / v.len() as f64;
                (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
            };
            let check = |name: &str, drawn: f64, said: Option<f64>| {
                let said = said.expect("a standard error");
                assert!(
                    (drawn / said - 1.0).abs() < 0.04,
                    "{name}: {drawn} drawn, {said} said"
                );
            };
            check("moment", sd(&|o| o.moment.value), r.moment.std);
            check(
                "inclination",
                sd(&|o| o.inclination.value),
                r.inclination.std,
            );
            check(
                "declination",
                sd(&|o| o.declination.unwrap().value),
                r.declination.unwrap().std,
            );
            check(
                "remanence",
                sd(&|o| o.remanence.unwrap().value),
                r.remanence.unwrap().std,
            );
            check(
                "sphere",
                sd(&|o| o.sphere_radius.unwrap().value),
                r.sphere_radius.unwrap().std,
            );
        }
    }
}
