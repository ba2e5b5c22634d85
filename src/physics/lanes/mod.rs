//! Euler (Eq 4–6) with the first-order offset correction, the source in the world and the RMS
//! residual of the readings, for `L` stations at once: the same arithmetic as
//! [`euler_at`](super::euler::euler_at) + [`SourceEstimate::from_euler_rotated`] + the residual
//! of the localize job, written lane by lane so that the compiler keeps `L` stations in one
//! vector register (SoA). [`EulerLanes::run`] with `L = 1` is the scalar form; every lane of any
//! `L` gives the same bits as `L = 1` on the same station (each lane is the same sequence of
//! IEEE operations, no fused multiply-add), so a sample's answer does not depend on the batch it
//! came in.
//!
//! Units and frames: readings T, sensor (= gradiometer) frame, s1..s4; centre m, world; the
//! heading ψ (level, R = Rz(ψ)) or the attitude `[roll, pitch, heading]`, degrees, turned into
//! R inside the lanes ([`degrees`](super::degrees)); the background T, world. Out: the source
//! position m, world; its moment A·m², world; the range |r| m; the 1-norm condition number of the
//! corrected tensor; the RMS over the twelve readings of Bₖ − B_dipole(sₖ + δₖ) − Rᵀ·background,
//! T. A lane is `ok` only when every check of [`euler`](super::euler::euler) passes and the
//! answer is finite; the others are for the caller to redo with the checked path, which says
//! why (non-finite input, singular tensor).
//!
//! [`SourceEstimate::from_euler_rotated`]: super::euler::SourceEstimate::from_euler_rotated

mod covariance;
mod frame;
#[cfg(test)]
mod tests;

pub use covariance::CovarianceLanes;
pub use frame::{Frame, Level, LevelTurn, StationLanes, Tilted, TiltedTurn, Turn};

use covariance::{LowRank, NoiseLanes, covariance_lanes};

use super::euler::{FirstOrderCorrection, MAX_CONDITION_NUMBER, TWO_PI_OVER_MU0};
use super::lane::{Lane, LaneMat, LaneVec, add_finite_probe, dot, one_norm, splat3};
use super::noise::NoiseModel;
use super::uncertainty::ReadingImages;
use super::{CrossGradiometer, MU0_OVER_4PI, Mat3, Vec3};

/// `L` answers of [`EulerLanes::run`].
#[derive(Debug, Clone, Copy)]
pub struct EulerOut<const L: usize> {
    /// Source position, m, world.
    pub position: LaneVec<L>,
    /// Moment, A·m², world.
    pub moment: LaneVec<L>,
    /// |r|, m: from the centre to the source.
    pub range: Lane<L>,
    /// 1-norm condition number of the tensor inverted.
    pub condition_number: Lane<L>,
    /// RMS residual of the twelve readings, T.
    pub residual_rms: Lane<L>,
    /// The estimate's covariances under the reading noise, world frame (when the lanes know
    /// σ: [`EulerLanes::with_noise`]).
    pub covariance: Option<CovarianceLanes<L>>,
    /// Every check passed and the answer is finite.
    pub ok: [bool; L],
}

impl<const L: usize> EulerOut<L> {
    /// Lane `l`'s position and moment as arrays.
    pub fn source(&self, l: usize) -> ([f64; 3], [f64; 3]) {
        (self.position.map(|x| x.0[l]), self.moment.map(|x| x.0[l]))
    }
}

/// A gradiometer and its first-order correction, a known background, as the lanes use them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerLanes {
    /// 1/(2h), 1/m.
    inv_baseline: f64,
    /// The correction's 6×6 inverse by rows, or `None` when it is the identity (no offsets).
    inverse: Option<[[f64; 6]; 6]>,
    /// δ̄, m, gradiometer frame; `None` when zero.
    mean_offset: Option<[f64; 3]>,
    /// s_k + δ_k, m, gradiometer frame.
    sensors: [[f64; 3]; 4],
    /// Per sensor C_k⁻¹ by rows (9) and b_k (3, T): the response undone first,
    /// C_k⁻¹ (reading − b_k); `None` for ideal sensors.
    response: Option<[[f64; 12]; 4]>,
    /// T, world; `None` when zero (the rotation is then needed only for the answer, late).
    background: Option<[f64; 3]>,
    /// The reading noise, when the covariances are wanted.
    noise: Option<NoiseLanes>,
}

impl EulerLanes {
    /// `correction` must be the one made of `gradiometer`; `background` T, world.
    pub fn new(
        gradiometer: &CrossGradiometer,
        correction: &FirstOrderCorrection,
        background: &Vec3,
    ) -> Self {
        let mean = correction.mean_offset();
        Self {
            inv_baseline: 0.5 / gradiometer.half_baseline(),
            inverse: correction
                .inverse()
                .map(|a| std::array::from_fn(|i| std::array::from_fn(|j| a[(i, j)]))),
            mean_offset: (*mean != Vec3::zeros()).then(|| [mean.x, mean.y, mean.z]),
            sensors: std::array::from_fn(|k| {
                let s = gradiometer.sensor_position(k);
                [s.x, s.y, s.z]
            }),
            response: gradiometer.response().map(|resp| {
                std::array::from_fn(|k| {
                    let (inv, b) = (resp.inverse_gain(k), resp.bias(k));
                    std::array::from_fn(|n| if n < 9 { inv[(n / 3, n % 3)] } else { b[n - 9] })
                })
            }),
            background: (*background != Vec3::zeros())
                .then(|| [background.x, background.y, background.z]),
            noise: None,
        }
    }

    /// The same lanes that also give each estimate's covariances under independent reading
    /// noise σ (`sigma`, T), by the images of the unit readings through the correction these
    /// lanes were made with (`ReadingImages::new` of it).
    pub fn with_noise(mut self, images: &ReadingImages, sigma: f64) -> Self {
        self.noise = Some(NoiseLanes::new(images, sigma * sigma));
        self
    }

    /// The same under a sample's whole noise model (white, common-mode and the attitude error
    /// with its lever arm, [`noise`](super::noise)): J Σ Jᵀ = σ² J Jᵀ + (J U)(J U)ᵀ, the
    /// low-rank part through the images of U's six columns — what
    /// [`euler_covariance_under`](super::uncertainty::euler_covariance_under) gives, lane by
    /// lane.
    pub fn with_noise_model(mut self, images: &ReadingImages, noise: &NoiseModel) -> Self {
        let mut lanes = NoiseLanes::new(images, noise.sigma * noise.sigma);
        let common = (noise.sigma_common > 0.0).then(|| {
            // A unit raw reading on axis i of every sensor: the sum of the four images.
            std::array::from_fn(|i| {
                let (t, b) = (0..4).fold((Mat3::zeros(), Vec3::zeros()), |(t, b), k| {
                    (t + images.tensor[3 * k + i], b + images.field[3 * k + i])
                });
                let (t, b) = (t * noise.sigma_common, b * noise.sigma_common);
                (
                    std::array::from_fn(|r| std::array::from_fn(|c| t[(r, c)])),
                    [b.x, b.y, b.z],
                )
            })
        });
        let attitude = (noise.attitude_sigma > 0.0).then(|| {
            // s_k × e_i, the lever arm's direction for a turn about axis i.
            let arms = self.sensors.map(|s| {
                let s = Vec3::from(s);
                std::array::from_fn(|i| {
                    let c = s.cross(&Vec3::ith(i, 1.0));
                    [c.x, c.y, c.z]
                })
            });
            (noise.attitude_sigma, arms)
        });
        if common.is_some() || attitude.is_some() {
            lanes.low_rank = Some(LowRank { common, attitude });
        }
        self.noise = Some(lanes);
        self
    }

    /// Eq 4 with the first-order correction on what the sensors saw, `r` (T, gradiometer
    /// frame): the corrected tensor by rows (T/m) and the centre field less Tᵀ·δ̄ (T). Linear
    /// in `r`: on a change of the readings it gives that change's image.
    #[inline(always)]
    fn tensor_and_field<const L: usize>(
        &self,
        r: &[LaneVec<L>; 4],
    ) -> ([LaneVec<L>; 3], LaneVec<L>) {
        // The measured rows (Eq 4) and the nominal rows the correction gives back.
        let k = self.inv_baseline;
        let m = [
            (r[0][0] - r[2][0]) * k,
            (r[0][1] - r[2][1]) * k,
            (r[0][2] - r[2][2]) * k,
            (r[1][0] - r[3][0]) * k,
            (r[1][1] - r[3][1]) * k,
            (r[1][2] - r[3][2]) * k,
        ];
        let u = match &self.inverse {
            None => m,
            Some(a) => {
                let mut u = m;
                for (ui, ai) in u.iter_mut().zip(a) {
                    let mut acc = m[0] * ai[0];
                    for j in 1..6 {
                        acc = acc + m[j] * ai[j];
                    }
                    *ui = acc;
                }
                u
            }
        };
        let t: [LaneVec<L>; 3] = [
            [u[0], u[1], u[2]],
            [u[3], u[4], u[5]],
            [u[2], u[5], -u[0] - u[4]],
        ];
        let mut b = [Lane::splat(0.0); 3];
        for (i, bi) in b.iter_mut().enumerate() {
            let centre = (r[0][i] + r[1][i] + r[2][i] + r[3][i]) * 0.25;
            *bi = match &self.mean_offset {
                None => centre,
                Some(d) => centre - (t[0][i] * d[0] + t[1][i] * d[1] + t[2][i] * d[2]),
            };
        }
        (t, b)
    }

    /// The images (T_u, β_u) of the columns of the noise's low-rank part U (module docs of
    /// [`noise`](super::noise)): the common-mode columns' (the same for every station) and
    /// the attitude error's, σ_att C_k([v_k]× e_i − t [s_k]× e_i) on sensor k — whose image,
    /// the response undone, is Eq 4 of σ_att(v_k × e_i − t (s_k × e_i)), v_k what sensor k
    /// saw (`seen`) and t the corrected tensor. Into `out`; how many there are.
    #[inline(always)]
    fn low_rank_images<const L: usize>(
        &self,
        low: &LowRank,
        seen: &[LaneVec<L>; 4],
        t: &[LaneVec<L>; 3],
        out: &mut [(LaneMat<L>, LaneVec<L>); 6],
    ) -> usize {
        let mut n = 0;
        if let Some(common) = &low.common {
            for (tc, bc) in common {
                out[n] = (splat3(tc), bc.map(Lane::splat));
                n += 1;
            }
        }
        if let Some((sigma, arms)) = &low.attitude {
            for (i, slot) in out.iter_mut().skip(n).take(3).enumerate() {
                let mut x = *seen;
                for ((xk, v), arm) in x.iter_mut().zip(seen).zip(arms) {
                    let turned = match i {
                        0 => [Lane::splat(0.0), v[2], -v[1]],
                        1 => [-v[2], Lane::splat(0.0), v[0]],
                        _ => [v[1], -v[0], Lane::splat(0.0)],
                    };
                    let c = &arm[i];
                    for ((xa, row), turned) in xk.iter_mut().zip(t).zip(turned) {
                        let lever = row[0] * c[0] + row[1] * c[1] + row[2] * c[2];
                        *xa = (turned - lever) * *sigma;
                    }
                }
                *slot = self.tensor_and_field(&x);
            }
            n += 3;
        }
        n
    }

    /// The stations' answers (module docs).
    #[inline(always)]
    pub fn run<const L: usize, F: Frame<L>>(&self, st: &StationLanes<L, F>) -> EulerOut<L> {
        let frame = &st.frame.turn();
        let mut probe = Lane::splat(0.0);
        add_finite_probe(&mut probe, &st.centre);
        st.frame.probe(&mut probe);
        for r in &st.readings {
            add_finite_probe(&mut probe, r);
        }
        // Rᵀ·background, gradiometer frame (x − 0 is x: leaving out a zero background changes
        // no bit).
        let bg = self.background.map(|w| frame.to_sensor(&w));
        // The field the sensors saw: C_k⁻¹ (reading_k − b_k) (no copy for ideal sensors).
        let undone;
        let r = match &self.response {
            None => &st.readings,
            Some(resp) => {
                let mut seen = st.readings;
                for (k, (out, a)) in seen.iter_mut().zip(resp).enumerate() {
                    let raw = &st.readings[k];
                    let d = [raw[0] - a[9], raw[1] - a[10], raw[2] - a[11]];
                    for (i, o) in out.iter_mut().enumerate() {
                        *o = d[0] * a[3 * i] + d[1] * a[3 * i + 1] + d[2] * a[3 * i + 2];
                    }
                }
                undone = seen;
                &undone
            }
        };
        let (t, corrected) = self.tensor_and_field(r);
        // Centre field, less Tᵀ·δ̄ and the background.
        let mut b = corrected;
        if let Some(bg) = &bg {
            for (bi, g) in b.iter_mut().zip(bg) {
                *bi = *bi - *g;
            }
        }
        for row in &t {
            add_finite_probe(&mut probe, row);
        }
        add_finite_probe(&mut probe, &b);
        // Eq 5: r = −3 G⁻¹ B̄, G⁻¹ by cofactors.
        let c00 = t[1][1] * t[2][2] - t[1][2] * t[2][1];
        let c01 = t[1][2] * t[2][0] - t[1][0] * t[2][2];
        let c02 = t[1][0] * t[2][1] - t[1][1] * t[2][0];
        let det = t[0][0] * c00 + t[0][1] * c01 + t[0][2] * c02;
        let inv_det = Lane::splat(1.0) / det;
        let inv: [LaneVec<L>; 3] = [
            [
                c00,
                t[0][2] * t[2][1] - t[0][1] * t[2][2],
                t[0][1] * t[1][2] - t[0][2] * t[1][1],
            ],
            [
                c01,
                t[0][0] * t[2][2] - t[0][2] * t[2][0],
                t[0][2] * t[1][0] - t[0][0] * t[1][2],
            ],
            [
                c02,
                t[0][1] * t[2][0] - t[0][0] * t[2][1],
                t[0][0] * t[1][1] - t[0][1] * t[1][0],
            ],
        ];
        let mut inv = inv;
        for x in inv.iter_mut().flatten() {
            *x = *x * inv_det;
        }
        let condition_number = one_norm(&t) * one_norm(&inv);
        let offset: LaneVec<L> = [
            dot(&inv[0], &b) * -3.0,
            dot(&inv[1], &b) * -3.0,
            dot(&inv[2], &b) * -3.0,
        ];
        // Eq 6 with 1/μ0.
        let r2 = dot(&offset, &offset);
        let range = r2.sqrt();
        let kk = range * TWO_PI_OVER_MU0;
        let ob = dot(&offset, &b) * 3.0;
        let two_r2 = r2 * 2.0;
        let mut moment = offset;
        for (i, mi) in moment.iter_mut().enumerate() {
            *mi = (offset[i] * ob - b[i] * two_r2) * kk;
        }
        // World: the source at c − R r, the moment R m.
        let ro = frame.to_world(&offset);
        let position = [
            st.centre[0] - ro[0],
            st.centre[1] - ro[1],
            st.centre[2] - ro[2],
        ];
        let moment_world = frame.to_world(&moment);
        // A plain match, not `Option::map`: nothing here may be left to a call out of line.
        #[allow(clippy::manual_map)]
        let covariance = match &self.noise {
            Some(n) => {
                let mut images = [([[Lane::splat(0.0); 3]; 3], [Lane::splat(0.0); 3]); 6];
                let count = match &n.low_rank {
                    Some(low) => self.low_rank_images(low, r, &t, &mut images),
                    None => 0,
                };
                Some(covariance_lanes(
                    n,
                    &images[..count],
                    &inv,
                    &offset,
                    &b,
                    &moment,
                    r2,
                    kk,
                    ob,
                    frame,
                ))
            }
            None => None,
        };
        // Residual: the source at −r from the centre, each sensor at s_k + δ_k (Eq 1).
        let mut sum = Lane::splat(0.0);
        for (k, sk) in self.sensors.iter().enumerate() {
            let p: LaneVec<L> = [offset[0] + sk[0], offset[1] + sk[1], offset[2] + sk[2]];
            let inv_r2 = Lane::splat(1.0) / dot(&p, &p);
            let inv_r3 = inv_r2.sqrt() * inv_r2;
            let mr3 = dot(&moment, &p) * 3.0 * inv_r2;
            let scale = inv_r3 * MU0_OVER_4PI;
            let mut d = p;
            for (i, di) in d.iter_mut().enumerate() {
                let d = r[k][i] - (p[i] * mr3 - moment[i]) * scale;
                *di = match &bg {
                    None => d,
                    Some(bg) => d - bg[i],
                };
            }
            sum = sum + dot(&d, &d);
        }
        let residual_rms = (sum * (1.0 / 12.0)).sqrt();
        add_finite_probe(&mut probe, &position);
        add_finite_probe(&mut probe, &moment_world);
        add_finite_probe(&mut probe, &[range, det, condition_number]);
        let mut ok = [false; L];
        for (l, ok) in ok.iter_mut().enumerate() {
            // `probe == 0` also says det and κ are finite; κ ≤ MAX is false for NaN.
            *ok = probe.0[l] == 0.0
                && det.0[l] != 0.0
                && condition_number.0[l] <= MAX_CONDITION_NUMBER
                && r2.0[l] != 0.0;
        }
        EulerOut {
            position,
            moment: moment_world,
            range,
            condition_number,
            residual_rms,
            covariance,
            ok,
        }
    }
}

/// Stations per call of [`run_wide`].
pub const WIDTH: usize = 4;

/// [`EulerLanes::run`] on [`WIDTH`] stations, compiled for the best vector unit of the machine
/// it runs on (AVX2 where there is one, found at run time; SSE2 otherwise).
#[multiversion::multiversion(targets("x86_64+avx2"))]
pub fn run_wide(lanes: &EulerLanes, st: &StationLanes<WIDTH, Level<WIDTH>>) -> EulerOut<WIDTH> {
    lanes.run(st)
}

/// [`run_wide`] for tilted stations (any attitude).
#[multiversion::multiversion(targets("x86_64+avx2"))]
pub fn run_wide_tilted(
    lanes: &EulerLanes,
    st: &StationLanes<WIDTH, Tilted<WIDTH>>,
) -> EulerOut<WIDTH> {
    lanes.run(st)
}
