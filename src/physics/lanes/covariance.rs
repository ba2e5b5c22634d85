//! The covariances of Euler's estimate under the reading noise, lane by lane
//! ([`uncertainty`](crate::physics::uncertainty) in closed form).

use super::frame::Turn;
use crate::physics::lane::{
    Lane, LaneMat, LaneVec, PAIRS, dot, mat_add, mat_mul, mat_mul_t_sym, splat3,
};
use crate::physics::uncertainty::ReadingImages;
use crate::physics::{Mat3, Vec3};

/// The covariances of [`uncertainty`](crate::physics::uncertainty), world frame, `L` stations.
#[derive(Debug, Clone, Copy)]
pub struct CovarianceLanes<const L: usize> {
    /// Of the source position, m²: xx, xy, xz, yy, yz, zz.
    pub position: [Lane<L>; 6],
    /// Variances of the moment, (A·m²)²: x, y, z.
    pub moment: LaneVec<L>,
}

impl<const L: usize> CovarianceLanes<L> {
    /// Lane `l`'s position covariance as a matrix, m², and its moment variances, (A·m²)².
    pub fn lane(&self, l: usize) -> (Mat3, Vec3) {
        let p = self.position.map(|x| x.0[l]);
        (
            Mat3::new(p[0], p[1], p[2], p[1], p[3], p[4], p[2], p[4], p[5]),
            Vec3::new(
                self.moment[0].0[l],
                self.moment[1].0[l],
                self.moment[2].0[l],
            ),
        )
    }
}

/// The sums over the twelve unit readings that the covariances need, gradiometer frame, σ²
/// folded in (module docs of [`uncertainty`](super::uncertainty), v_j = T_j r + 3β_j):
/// σ² Σ_j v_j v_jᵀ and σ² Σ_j v_j β_jᵀ are polynomials in r whose coefficients depend on the
/// gradiometer and σ only.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct NoiseLanes {
    /// σ² Σ_j (T_j r)(T_j r)ᵀ entry PAIRS[ab] = Σ_cd `quadratic[ab][cd]` r_c r_d (cd over PAIRS).
    quadratic: [[f64; 6]; 6],
    /// σ² Σ_j (T_j r) β_jᵀ entry (a, b) = Σ_c `linear[a][b][c]` r_c.
    linear: [[[f64; 3]; 3]; 3],
    /// σ² Σ_j β_j β_jᵀ, and 3 and 9 times it.
    field: [[f64; 3]; 3],
    field3: [[f64; 3]; 3],
    field9: [[f64; 3]; 3],
    /// The noise's low-rank part beyond white, when there is one.
    pub(super) low_rank: Option<LowRank>,
}

/// One image: a tensor by rows (T/m) and a field (T).
pub(super) type Image = ([[f64; 3]; 3], [f64; 3]);

/// What the images of the low-rank part U of a sample's Σ are made of (module docs of
/// [`noise`](crate::physics::noise)): the three common-mode columns' images, σ_c folded in
/// (the same at every station: tensor by rows, field), and σ_att (rad) with s_k × e_i (m,
/// gradiometer frame) for sensor k and axis i, the attitude columns' lever arms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct LowRank {
    pub common: Option<[Image; 3]>,
    pub attitude: Option<(f64, [[[f64; 3]; 3]; 4])>,
}

impl NoiseLanes {
    pub(super) fn new(images: &ReadingImages, variance: f64) -> Self {
        let (t, f) = (&images.tensor, &images.field);
        let quadratic = PAIRS.map(|(a, b)| {
            PAIRS.map(|(c, d)| {
                let sum: f64 = (0..12)
                    .map(|j| {
                        let same = t[j][(a, c)] * t[j][(b, d)];
                        if c == d {
                            same
                        } else {
                            same + t[j][(a, d)] * t[j][(b, c)]
                        }
                    })
                    .sum();
                sum * variance
            })
        });
        let linear = std::array::from_fn(|a| {
            std::array::from_fn(|b| {
                std::array::from_fn(|c| {
                    (0..12).map(|j| t[j][(a, c)] * f[j][b]).sum::<f64>() * variance
                })
            })
        });
        let field: [[f64; 3]; 3] = std::array::from_fn(|a| {
            std::array::from_fn(|b| (0..12).map(|j| f[j][a] * f[j][b]).sum::<f64>() * variance)
        });
        Self {
            quadratic,
            linear,
            field,
            field3: field.map(|r| r.map(|x| 3.0 * x)),
            field9: field.map(|r| r.map(|x| 9.0 * x)),
            low_rank: None,
        }
    }
}

/// The module docs of [`uncertainty`](super::uncertainty) lane by lane, summed over the
/// readings in closed form: with S_vv = Σ_j v_j v_jᵀ, S_vβ = Σ_j v_j β_jᵀ, S_ββ = Σ_j β_j β_jᵀ,
/// the position's covariance is σ² t⁻¹ S_vv t⁻ᵀ; the moment's is σ² [Q A] S [Q A]ᵀ with
/// dM_j = Q v_j + A β_j, Q = −P t⁻¹, P = M rᵀ/|r|² + κ|r| (3(r·b) I + 3 r bᵀ − 4 b rᵀ) and
/// A = κ|r| (3 r rᵀ − 2|r|² I). Rotated to the world by R = Rz(θ). `inv` is t⁻¹ by rows, `r`,
/// `b`, `m` Euler's r, B̄ and moment (gradiometer frame), `r2` = |r|², `kr` = κ|r|,
/// `rb3` = 3 r·b. `low_rank` holds the images (T_u, β_u) of the columns of the noise's
/// low-rank part U, each adding v_u v_uᵀ, v_u β_uᵀ and β_u β_uᵀ (v_u = T_u r + 3β_u) to the
/// sums: J Σ Jᵀ = σ² J Jᵀ + (J U)(J U)ᵀ.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn covariance_lanes<const L: usize, T: Turn<L>>(
    n: &NoiseLanes,
    low_rank: &[(LaneMat<L>, LaneVec<L>)],
    inv: &LaneMat<L>,
    r: &LaneVec<L>,
    b: &LaneVec<L>,
    m: &LaneVec<L>,
    r2: Lane<L>,
    kr: Lane<L>,
    rb3: Lane<L>,
    frame: &T,
) -> CovarianceLanes<L> {
    let z = Lane::splat(0.0);
    let mut rr = [z; 6];
    for (x, &(i, j)) in rr.iter_mut().zip(&PAIRS) {
        *x = r[i] * r[j];
    }
    // S_vv and S_vβ (module docs): X = Σ_j (T_j r) β_jᵀ.
    let mut x = [[z; 3]; 3];
    for (xa, la) in x.iter_mut().zip(&n.linear) {
        for (xab, lab) in xa.iter_mut().zip(la) {
            *xab = r[0] * lab[0] + r[1] * lab[1] + r[2] * lab[2];
        }
    }
    let mut sbb = splat3::<L>(&n.field);
    let mut svv = [[z; 3]; 3];
    for (k, &(i, j)) in PAIRS.iter().enumerate() {
        let q = &n.quadratic[k];
        let mut acc = rr[0] * q[0];
        for p in 1..6 {
            acc = acc + rr[p] * q[p];
        }
        let v = acc + (x[i][j] + x[j][i]) * 3.0 + n.field9[i][j];
        svv[i][j] = v;
        svv[j][i] = v;
    }
    let mut svb = x;
    for (row, fr) in svb.iter_mut().zip(&n.field3) {
        for (e, f) in row.iter_mut().zip(fr) {
            *e = *e + *f;
        }
    }
    for (tu, bu) in low_rank {
        let mut v = *bu;
        for (vi, row) in v.iter_mut().zip(tu) {
            *vi = dot(row, r) + *vi * 3.0;
        }
        for i in 0..3 {
            for j in 0..3 {
                svv[i][j] = svv[i][j] + v[i] * v[j];
                svb[i][j] = svb[i][j] + v[i] * bu[j];
                sbb[i][j] = sbb[i][j] + bu[i] * bu[j];
            }
        }
    }
    let position = mat_mul_t_sym(&mat_mul(inv, &svv), inv);
    // P = u rᵀ + w bᵀ + 3κ|r|(r·b) I with u = M/|r|² − 4κ|r| b, w = 3κ|r| r; Q = −P t⁻¹;
    // A = w rᵀ − 2κ|r||r|² I.
    let inv_r2 = Lane::splat(1.0) / r2;
    let mut u = [z; 3];
    let mut w = [z; 3];
    for i in 0..3 {
        u[i] = m[i] * inv_r2 - kr * b[i] * 4.0;
        w[i] = kr * r[i] * 3.0;
    }
    let (p_diag, a_diag) = (kr * rb3, kr * r2 * 2.0);
    // Q = −P t⁻¹ row by row: q_i = −(u_i (rᵀt⁻¹) + w_i (bᵀt⁻¹) + p_diag (t⁻¹)_i).
    let mut rt = [z; 3];
    let mut bt = [z; 3];
    for j in 0..3 {
        rt[j] = r[0] * inv[0][j] + r[1] * inv[1][j] + r[2] * inv[2][j];
        bt[j] = b[0] * inv[0][j] + b[1] * inv[1][j] + b[2] * inv[2][j];
    }
    let mut q = [[z; 3]; 3];
    let mut a = [[z; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            q[i][j] = -(u[i] * rt[j] + w[i] * bt[j] + p_diag * inv[i][j]);
            a[i][j] = w[i] * r[j];
        }
        a[i][i] = a[i][i] - a_diag;
    }
    let svb_t = [
        [svb[0][0], svb[1][0], svb[2][0]],
        [svb[0][1], svb[1][1], svb[2][1]],
        [svb[0][2], svb[1][2], svb[2][2]],
    ];
    let z1 = mat_add(&mat_mul(&q, &svv), &mat_mul(&a, &svb_t));
    let z2 = mat_add(&mat_mul(&q, &svb), &mat_mul(&a, &sbb));
    // The moment's covariance, gradiometer frame, entry by entry as the frame asks.
    let entry = |i: usize, j: usize| dot(&z1[i], &q[j]) + dot(&z2[i], &a[j]);
    CovarianceLanes {
        position: frame.symmetric_to_world(&position),
        moment: frame.variances_to_world(entry),
    }
}
