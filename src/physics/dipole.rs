//! The forward model: the field (Eq 1) and the gradient tensor (Eq 3) of point dipoles, and a
//! model made of several dipoles plus a uniform background field.
//!
//! All quantities are world frame and SI: positions in m, moments in A·m², fields in T,
//! gradients in T/m. The gradient tensor is `G[(i, j)] = ∂B_i/∂x_j`; for a source-free region it
//! is symmetric and traceless.

use super::{MU0_OVER_4PI, Mat3, Vec3};

/// A point magnetic dipole: position (m, world) and moment (A·m², world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dipole {
    pub position: Vec3,
    pub moment: Vec3,
}

impl Dipole {
    pub fn new(position: Vec3, moment: Vec3) -> Self {
        Self { position, moment }
    }

    /// Field at `p` (m, world), in T. Eq 1:
    /// B = μ0/4π · (3 (M·r) r / |r|⁵ − M / |r|³), r = p − position.
    /// At r = 0 the result is not finite; callers that take positions from a request check that.
    #[inline]
    pub fn field(&self, p: &Vec3) -> Vec3 {
        let r = p - self.position;
        let inv_r2 = 1.0 / r.norm_squared();
        let inv_r = inv_r2.sqrt();
        let inv_r3 = inv_r * inv_r2;
        let mr = self.moment.dot(&r);
        (r * (3.0 * mr * inv_r2) - self.moment) * (MU0_OVER_4PI * inv_r3)
    }

    /// Gradient tensor at `p` (m, world), in T/m, `G[(i, j)] = ∂B_i/∂x_j`. Eq 3:
    /// G_ij = μ0/4π · (−15 (M·r) r_i r_j / |r|⁷ + 3 (M_i r_j + M_j r_i + (M·r) δ_ij) / |r|⁵).
    #[inline]
    pub fn gradient(&self, p: &Vec3) -> Mat3 {
        self.field_and_gradient(p).1
    }

    /// Field (T) and gradient tensor (T/m) at `p` together, sharing the powers of |r|.
    #[inline]
    pub fn field_and_gradient(&self, p: &Vec3) -> (Vec3, Mat3) {
        let r = p - self.position;
        let m = &self.moment;
        let inv_r2 = 1.0 / r.norm_squared();
        let inv_r = inv_r2.sqrt();
        let inv_r3 = inv_r * inv_r2;
        let inv_r5 = inv_r3 * inv_r2;
        let mr = m.dot(&r);
        let b = (r * (3.0 * mr * inv_r2) - m) * (MU0_OVER_4PI * inv_r3);
        let k5 = 3.0 * MU0_OVER_4PI * inv_r5;
        let k7 = -15.0 * MU0_OVER_4PI * mr * inv_r5 * inv_r2;
        let g = (r * r.transpose()) * k7
            + (m * r.transpose() + r * m.transpose() + Mat3::identity() * mr) * k5;
        (b, g)
    }

    /// ∂B/∂M at `p`: the 3×3 matrix K with B = K M, K = μ0/4π (3 r rᵀ/|r|⁵ − I/|r|³), in T/(A·m²).
    #[inline]
    pub fn moment_kernel(position: &Vec3, p: &Vec3) -> Mat3 {
        let r = p - position;
        let inv_r2 = 1.0 / r.norm_squared();
        let inv_r3 = inv_r2 * inv_r2.sqrt();
        ((r * r.transpose()) * (3.0 * inv_r2) - Mat3::identity()) * (MU0_OVER_4PI * inv_r3)
    }
}

/// Eq 1 for one dipole at many points: `out[i]` = B(`points[i]`) in T. The fast path for
/// simulations and benchmarks; the same formula as [`Dipole::field`], written so that the
/// compiler vectorises the loop (no branches, one square root and one division a point).
/// Points and output must have the same length; extra elements of the longer one are ignored.
pub fn dipole_field_batch(source: &Dipole, points: &[Vec3], out: &mut [Vec3]) {
    let [sx, sy, sz] = [source.position.x, source.position.y, source.position.z];
    let [mx, my, mz] = [source.moment.x, source.moment.y, source.moment.z];
    for (p, b) in points.iter().zip(out.iter_mut()) {
        let (rx, ry, rz) = (p.x - sx, p.y - sy, p.z - sz);
        let inv_r2 = 1.0 / (rx * rx + ry * ry + rz * rz);
        let inv_r3 = inv_r2 * inv_r2.sqrt();
        let k = 3.0 * (mx * rx + my * ry + mz * rz) * inv_r2;
        let c = MU0_OVER_4PI * inv_r3;
        *b = Vec3::new((k * rx - mx) * c, (k * ry - my) * c, (k * rz - mz) * c);
    }
}

/// A magnetic scene: several dipoles plus a uniform background field (T, world), such as the
/// geomagnetic field. The background adds to every reading; it has no gradient.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FieldModel {
    pub dipoles: Vec<Dipole>,
    pub background: Vec3,
}

impl FieldModel {
    /// One dipole, no background.
    pub fn single(dipole: Dipole) -> Self {
        Self {
            dipoles: vec![dipole],
            background: Vec3::zeros(),
        }
    }

    /// Total field at `p` (m, world), in T: the sum of Eq 1 over the dipoles plus the background.
    pub fn field(&self, p: &Vec3) -> Vec3 {
        self.dipoles
            .iter()
            .fold(self.background, |acc, d| acc + d.field(p))
    }

    /// Total gradient at `p` (m, world), in T/m: the sum of Eq 3 over the dipoles.
    pub fn gradient(&self, p: &Vec3) -> Mat3 {
        self.dipoles
            .iter()
            .fold(Mat3::zeros(), |acc, d| acc + d.gradient(p))
    }

    /// Distance (m) from `p` to the nearest dipole, or +∞ when there is none.
    pub fn nearest_source_distance(&self, p: &Vec3) -> f64 {
        self.dipoles
            .iter()
            .map(|d| (p - d.position).norm())
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_source() -> Dipole {
        Dipole::new(Vec3::zeros(), Vec3::new(4.5e7, 1e5, 1e6))
    }

    #[test]
    fn gradient_matches_central_difference_of_field() {
        let d = Dipole::new(Vec3::new(1.0, -2.0, 0.5), Vec3::new(4.5e7, 1e5, 1e6));
        for p in [
            Vec3::new(20.0, 20.0, 100.0),
            Vec3::new(-300.0, 20.0, 100.0),
            Vec3::new(3.0, -7.0, 2.0),
        ] {
            let g = d.gradient(&p);
            let eps = 1e-4 * (p - d.position).norm();
            for j in 0..3 {
                let mut dp = Vec3::zeros();
                dp[j] = eps;
                let fd = (d.field(&(p + dp)) - d.field(&(p - dp))) / (2.0 * eps);
                for i in 0..3 {
                    let scale = g.norm();
                    assert!(
                        (fd[i] - g[(i, j)]).abs() <= 1e-6 * scale,
                        "G[{i},{j}] = {} vs FD {} at {p:?}",
                        g[(i, j)],
                        fd[i]
                    );
                }
            }
        }
    }

    #[test]
    fn gradient_is_symmetric_and_traceless() {
        let g = paper_source().gradient(&Vec3::new(20.0, 20.0, 100.0));
        assert!((g - g.transpose()).norm() < 1e-15 * g.norm());
        assert!(g.trace().abs() < 1e-15 * g.norm());
    }

    #[test]
    fn field_on_axis_is_two_m_over_r_cubed() {
        // On the moment's axis Eq 1 reduces to B = μ0/4π · 2M/r³.
        let d = Dipole::new(Vec3::zeros(), Vec3::new(0.0, 0.0, 1e6));
        let b = d.field(&Vec3::new(0.0, 0.0, 10.0));
        assert!((b.z - 1e-7 * 2.0 * 1e6 / 1000.0).abs() < 1e-18);
        assert!(b.x.abs() < 1e-20 && b.y.abs() < 1e-20);
        // In the equatorial plane: B = −μ0/4π · M/r³.
        let b = d.field(&Vec3::new(10.0, 0.0, 0.0));
        assert!((b.z + 1e-7 * 1e6 / 1000.0).abs() < 1e-18);
    }

    #[test]
    fn batch_agrees_with_single_point_field() {
        let d = paper_source();
        let pts: Vec<Vec3> = (0..37)
            .map(|i| Vec3::new(-300.0 + 17.0 * i as f64, 20.0 + i as f64, 100.0))
            .collect();
        let mut out = vec![Vec3::zeros(); pts.len()];
        dipole_field_batch(&d, &pts, &mut out);
        for (p, b) in pts.iter().zip(&out) {
            assert!((b - d.field(p)).norm() <= 1e-15 * b.norm());
        }
    }

    #[test]
    fn moment_kernel_reproduces_field() {
        let d = paper_source();
        let p = Vec3::new(20.0, 20.0, 100.0);
        let b = Dipole::moment_kernel(&d.position, &p) * d.moment;
        assert!((b - d.field(&p)).norm() <= 1e-14 * b.norm());
    }

    #[test]
    fn model_sums_dipoles_and_background() {
        let a = paper_source();
        let b = Dipole::new(Vec3::new(50.0, 0.0, 0.0), Vec3::new(0.0, 1e6, 0.0));
        let bg = Vec3::new(2e-5, 0.0, 4.5e-5);
        let m = FieldModel {
            dipoles: vec![a, b],
            background: bg,
        };
        let p = Vec3::new(20.0, 20.0, 100.0);
        assert!((m.field(&p) - (a.field(&p) + b.field(&p) + bg)).norm() < 1e-20);
        assert!((m.gradient(&p) - (a.gradient(&p) + b.gradient(&p))).norm() < 1e-22);
        assert!(
            (m.nearest_source_distance(&p) - p.norm().min((p - b.position).norm())).abs() < 1e-12
        );
    }
}
