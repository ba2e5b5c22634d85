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

use std::ops::{Add, Div, Mul, Neg, Sub};

use super::degrees::{AttitudeTrig, sin_cos_deg};
use super::euler::{FirstOrderCorrection, MAX_CONDITION_NUMBER, TWO_PI_OVER_MU0};
use super::uncertainty::ReadingImages;
use super::{CrossGradiometer, MU0_OVER_4PI, Mat3, Pose, Vec3};

/// `L` numbers, one per station; the arithmetic is lane by lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lane<const L: usize>(pub [f64; L]);

impl<const L: usize> Lane<L> {
    #[inline(always)]
    pub fn splat(x: f64) -> Self {
        Self([x; L])
    }

    // Plain loops, not `std::array::from_fn`: everything here must inline into the caller
    // compiled for the vector unit (a function left out of line is compiled without it).
    #[inline(always)]
    fn zip(mut self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        for l in 0..L {
            self.0[l] = f(self.0[l], o.0[l]);
        }
        self
    }

    #[inline(always)]
    fn map(mut self, f: impl Fn(f64) -> f64) -> Self {
        for l in 0..L {
            self.0[l] = f(self.0[l]);
        }
        self
    }

    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }

    #[inline(always)]
    fn abs(self) -> Self {
        self.map(f64::abs)
    }

    #[inline(always)]
    fn max(self, o: Self) -> Self {
        self.zip(o, f64::max)
    }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl<const L: usize> $trait for Lane<L> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, o: Self) -> Self {
                self.zip(o, |a, b| a $op b)
            }
        }
        impl<const L: usize> $trait<f64> for Lane<L> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, o: f64) -> Self {
                self.map(|a| a $op o)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl<const L: usize> Neg for Lane<L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

type V3<const L: usize> = [Lane<L>; 3];

#[inline(always)]
fn dot<const L: usize>(a: &V3<L>, b: &V3<L>) -> Lane<L> {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Adds x·0 of every number in `xs` to `acc`: 0 stays 0 while every x is finite, and becomes
/// NaN at the first that is not (∞·0 and NaN·0 are NaN). Cheaper than lane-wise flags.
#[inline(always)]
fn add_finite_probe<const L: usize>(acc: &mut Lane<L>, xs: &[Lane<L>]) {
    for x in xs {
        *acc = *acc + *x * 0.0;
    }
}

/// The 1-norm (largest column sum of magnitudes) of a 3×3 matrix given by rows.
#[inline(always)]
fn one_norm<const L: usize>(m: &[V3<L>; 3]) -> Lane<L> {
    let col = |j: usize| m[0][j].abs() + m[1][j].abs() + m[2][j].abs();
    Lane::splat(0.0).max(col(0)).max(col(1)).max(col(2))
}

/// How `L` stations' gradiometer frames turn into the world, as the stations give it: [`Level`]
/// (a heading, R = Rz(ψ)) or [`Tilted`] (roll, pitch and heading, any R). The level form is the
/// common case and costs less; a station is run in the form its pose needs. The frame keeps the
/// angles; [`Frame::turn`] makes their sines and cosines inside the vectorised code, four
/// stations at once ([`degrees`](super::degrees)).
pub trait Frame<const L: usize>: Copy {
    /// The rotations the angles give.
    type Turn: Turn<L>;
    /// Every lane R = I.
    fn identity() -> Self;
    /// Lane `l` from `pose` (the level form reads only the heading).
    fn set(&mut self, l: usize, pose: &Pose);
    /// Adds x·0 of every angle to `acc` (`add_finite_probe`): NaN when one is not finite.
    fn probe(&self, acc: &mut Lane<L>);
    /// The lanes' rotations.
    fn turn(&self) -> Self::Turn;
}

/// `L` rotations R, gradiometer frame to world.
pub trait Turn<const L: usize>: Copy {
    /// R v: gradiometer frame to world.
    fn to_world(&self, v: &V3<L>) -> V3<L>;
    /// Rᵀ w of a world vector `w` the same for every lane.
    fn to_sensor(&self, w: &[f64; 3]) -> V3<L>;
    /// R S Rᵀ of a symmetric S given as `PAIRS`.
    fn symmetric_to_world(&self, s: &[Lane<L>; 6]) -> [Lane<L>; 6];
    /// The diagonal of R S Rᵀ, S symmetric with entries `entry(i, j)` (i ≤ j); the level form
    /// asks only for xx, xy, yy and zz.
    fn variances_to_world(&self, entry: impl Fn(usize, usize) -> Lane<L>) -> V3<L>;
}

/// Level stations: the heading ψ, degrees.
#[derive(Debug, Clone, Copy)]
pub struct Level<const L: usize> {
    pub heading_deg: Lane<L>,
}

impl<const L: usize> Frame<L> for Level<L> {
    type Turn = LevelTurn<L>;

    #[inline(always)]
    fn identity() -> Self {
        Self {
            heading_deg: Lane::splat(0.0),
        }
    }

    #[inline(always)]
    fn set(&mut self, l: usize, pose: &Pose) {
        self.heading_deg.0[l] = pose.heading_deg;
    }

    #[inline(always)]
    fn probe(&self, acc: &mut Lane<L>) {
        add_finite_probe(acc, &[self.heading_deg]);
    }

    #[inline(always)]
    fn turn(&self) -> LevelTurn<L> {
        let (sin, cos) = sin_cos_deg(self.heading_deg);
        LevelTurn { sin, cos }
    }
}

/// R = Rz(ψ) of level stations, by sin ψ and cos ψ.
#[derive(Debug, Clone, Copy)]
pub struct LevelTurn<const L: usize> {
    pub sin: Lane<L>,
    pub cos: Lane<L>,
}

impl<const L: usize> Turn<L> for LevelTurn<L> {
    #[inline(always)]
    fn to_world(&self, v: &V3<L>) -> V3<L> {
        let (c, s) = (self.cos, self.sin);
        [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]
    }

    #[inline(always)]
    fn to_sensor(&self, w: &[f64; 3]) -> V3<L> {
        let (c, s) = (self.cos, self.sin);
        let [gx, gy, gz] = *w;
        [c * gx + s * gy, c * gy - s * gx, Lane::splat(gz)]
    }

    #[inline(always)]
    fn symmetric_to_world(&self, m: &[Lane<L>; 6]) -> [Lane<L>; 6] {
        rotate_symmetric(self.cos, self.sin, m)
    }

    #[inline(always)]
    fn variances_to_world(&self, entry: impl Fn(usize, usize) -> Lane<L>) -> V3<L> {
        let (c, s) = (self.cos, self.sin);
        let (xx, xy, yy, zz) = (entry(0, 0), entry(0, 1), entry(1, 1), entry(2, 2));
        let (cc, ss, cs2) = (c * c, s * s, c * s * 2.0);
        [
            cc * xx - cs2 * xy + ss * yy,
            ss * xx + cs2 * xy + cc * yy,
            zz,
        ]
    }
}

/// Stations at any attitude: `[roll, pitch, heading]`, degrees.
#[derive(Debug, Clone, Copy)]
pub struct Tilted<const L: usize> {
    pub attitude_deg: [Lane<L>; 3],
}

impl<const L: usize> Frame<L> for Tilted<L> {
    type Turn = TiltedTurn<L>;

    #[inline(always)]
    fn identity() -> Self {
        Self {
            attitude_deg: [Lane::splat(0.0); 3],
        }
    }

    #[inline(always)]
    fn set(&mut self, l: usize, pose: &Pose) {
        for (a, v) in self.attitude_deg.iter_mut().zip(pose.attitude_deg()) {
            a.0[l] = v;
        }
    }

    #[inline(always)]
    fn probe(&self, acc: &mut Lane<L>) {
        add_finite_probe(acc, &self.attitude_deg);
    }

    /// R of each lane, the bits of [`Pose::rotation`] (a level lane gets Rz(ψ) exactly).
    #[inline(always)]
    fn turn(&self) -> TiltedTurn<L> {
        let [roll, pitch, _] = self.attitude_deg;
        let mut level = [false; L];
        for (l, flat) in level.iter_mut().enumerate() {
            *flat = roll.0[l] == 0.0 && pitch.0[l] == 0.0;
        }
        TiltedTurn {
            r: AttitudeTrig::new(self.attitude_deg).rotation(level),
        }
    }
}

/// Any R (a tilted gradiometer), by rows.
#[derive(Debug, Clone, Copy)]
pub struct TiltedTurn<const L: usize> {
    pub r: M3<L>,
}

impl<const L: usize> Turn<L> for TiltedTurn<L> {
    #[inline(always)]
    fn to_world(&self, v: &V3<L>) -> V3<L> {
        [dot(&self.r[0], v), dot(&self.r[1], v), dot(&self.r[2], v)]
    }

    #[inline(always)]
    fn to_sensor(&self, w: &[f64; 3]) -> V3<L> {
        let r = &self.r;
        let mut out = [Lane::splat(0.0); 3];
        for (i, o) in out.iter_mut().enumerate() {
            *o = r[0][i] * w[0] + r[1][i] * w[1] + r[2][i] * w[2];
        }
        out
    }

    #[inline(always)]
    fn symmetric_to_world(&self, m: &[Lane<L>; 6]) -> [Lane<L>; 6] {
        let [xx, xy, xz, yy, yz, zz] = *m;
        let full: M3<L> = [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]];
        let rs = mat_mul(&self.r, &full);
        mat_mul_t_sym(&rs, &self.r)
    }

    #[inline(always)]
    fn variances_to_world(&self, entry: impl Fn(usize, usize) -> Lane<L>) -> V3<L> {
        let m = PAIRS.map(|(i, j)| entry(i, j));
        let w = self.symmetric_to_world(&m);
        [w[0], w[3], w[5]]
    }
}

/// `L` stations: what [`EulerLanes::run`] reads.
#[derive(Debug, Clone, Copy)]
pub struct StationLanes<const L: usize, F> {
    /// Centre of the gradiometer, m, world.
    pub centre: V3<L>,
    /// The gradiometer frame to the world.
    pub frame: F,
    /// Readings s1..s4, T, sensor frame.
    pub readings: [V3<L>; 4],
}

impl<const L: usize, F: Frame<L>> StationLanes<L, F> {
    /// Station `l` of the lanes set from scalars: centre and attitude from `pose`.
    #[inline]
    pub fn set(&mut self, l: usize, pose: &Pose, readings: &[Vec3; 4]) {
        for i in 0..3 {
            self.centre[i].0[l] = pose.centre[i];
        }
        self.frame.set(l, pose);
        for (k, r) in readings.iter().enumerate() {
            for i in 0..3 {
                self.readings[k][i].0[l] = r[i];
            }
        }
    }
}

impl<const L: usize, F: Frame<L>> Default for StationLanes<L, F> {
    fn default() -> Self {
        let z = Lane::splat(0.0);
        Self {
            centre: [z; 3],
            frame: F::identity(),
            readings: [[z; 3]; 4],
        }
    }
}

/// `L` answers of [`EulerLanes::run`].
#[derive(Debug, Clone, Copy)]
pub struct EulerOut<const L: usize> {
    /// Source position, m, world.
    pub position: V3<L>,
    /// Moment, A·m², world.
    pub moment: V3<L>,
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

/// The covariances of [`uncertainty`](super::uncertainty), world frame, `L` stations.
#[derive(Debug, Clone, Copy)]
pub struct CovarianceLanes<const L: usize> {
    /// Of the source position, m²: xx, xy, xz, yy, yz, zz.
    pub position: [Lane<L>; 6],
    /// Variances of the moment, (A·m²)²: x, y, z.
    pub moment: V3<L>,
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

/// R S Rᵀ of a symmetric S (xx, xy, xz, yy, yz, zz) for R = Rz(θ) given by cos θ and sin θ.
#[inline(always)]
fn rotate_symmetric<const L: usize>(c: Lane<L>, s: Lane<L>, m: &[Lane<L>; 6]) -> [Lane<L>; 6] {
    let [xx, xy, xz, yy, yz, zz] = *m;
    let (cc, ss, cs) = (c * c, s * s, c * s);
    [
        cc * xx - cs * xy * 2.0 + ss * yy,
        cs * (xx - yy) + (cc - ss) * xy,
        c * xz - s * yz,
        ss * xx + cs * xy * 2.0 + cc * yy,
        s * xz + c * yz,
        zz,
    ]
}

/// The pairs (c, d), c ≤ d, of a symmetric 3×3 matrix, in the order xx, xy, xz, yy, yz, zz.
const PAIRS: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

/// The sums over the twelve unit readings that the covariances need, gradiometer frame, σ²
/// folded in (module docs of [`uncertainty`](super::uncertainty), v_j = T_j r + 3β_j):
/// σ² Σ_j v_j v_jᵀ and σ² Σ_j v_j β_jᵀ are polynomials in r whose coefficients depend on the
/// gradiometer and σ only.
#[derive(Debug, Clone, Copy, PartialEq)]
struct NoiseLanes {
    /// σ² Σ_j (T_j r)(T_j r)ᵀ entry PAIRS[ab] = Σ_cd `quadratic[ab][cd]` r_c r_d (cd over PAIRS).
    quadratic: [[f64; 6]; 6],
    /// σ² Σ_j (T_j r) β_jᵀ entry (a, b) = Σ_c `linear[a][b][c]` r_c.
    linear: [[[f64; 3]; 3]; 3],
    /// σ² Σ_j β_j β_jᵀ, and 3 and 9 times it.
    field: [[f64; 3]; 3],
    field3: [[f64; 3]; 3],
    field9: [[f64; 3]; 3],
}

impl NoiseLanes {
    fn new(images: &ReadingImages, variance: f64) -> Self {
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
        }
    }
}

type M3<const L: usize> = [V3<L>; 3];

/// a·b of 3×3 matrices by rows.
#[inline(always)]
fn mat_mul<const L: usize>(a: &M3<L>, b: &M3<L>) -> M3<L> {
    let mut out = *a;
    for (o, ar) in out.iter_mut().zip(a) {
        for (j, x) in o.iter_mut().enumerate() {
            *x = ar[0] * b[0][j] + ar[1] * b[1][j] + ar[2] * b[2][j];
        }
    }
    out
}

/// a·bᵀ, symmetric by construction where the caller knows it is, as PAIRS.
#[inline(always)]
fn mat_mul_t_sym<const L: usize>(a: &M3<L>, b: &M3<L>) -> [Lane<L>; 6] {
    let mut out = [Lane::splat(0.0); 6];
    for (o, &(i, j)) in out.iter_mut().zip(&PAIRS) {
        *o = dot(&a[i], &b[j]);
    }
    out
}

#[inline(always)]
fn mat_add<const L: usize>(a: &M3<L>, b: &M3<L>) -> M3<L> {
    let mut out = *a;
    for (o, br) in out.iter_mut().zip(b) {
        for (x, y) in o.iter_mut().zip(br) {
            *x = *x + *y;
        }
    }
    out
}

#[inline(always)]
fn splat3<const L: usize>(m: &[[f64; 3]; 3]) -> M3<L> {
    let mut out = [[Lane::splat(0.0); 3]; 3];
    for (o, mr) in out.iter_mut().zip(m) {
        for (x, y) in o.iter_mut().zip(mr) {
            *x = Lane::splat(*y);
        }
    }
    out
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
        let t: [V3<L>; 3] = [
            [u[0], u[1], u[2]],
            [u[3], u[4], u[5]],
            [u[2], u[5], -u[0] - u[4]],
        ];
        // Centre field, less Tᵀ·δ̄ and the background.
        let mut b = [Lane::splat(0.0); 3];
        for (i, bi) in b.iter_mut().enumerate() {
            let centre = (r[0][i] + r[1][i] + r[2][i] + r[3][i]) * 0.25;
            let corrected = match &self.mean_offset {
                None => centre,
                Some(d) => centre - (t[0][i] * d[0] + t[1][i] * d[1] + t[2][i] * d[2]),
            };
            *bi = match &bg {
                None => corrected,
                Some(bg) => corrected - bg[i],
            };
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
        let inv: [V3<L>; 3] = [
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
        let offset: V3<L> = [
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
            Some(n) => Some(covariance_lanes(
                n, &inv, &offset, &b, &moment, r2, kk, ob, frame,
            )),
            None => None,
        };
        // Residual: the source at −r from the centre, each sensor at s_k + δ_k (Eq 1).
        let mut sum = Lane::splat(0.0);
        for (k, sk) in self.sensors.iter().enumerate() {
            let p: V3<L> = [offset[0] + sk[0], offset[1] + sk[1], offset[2] + sk[2]];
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

/// The module docs of [`uncertainty`](super::uncertainty) lane by lane, summed over the
/// readings in closed form: with S_vv = Σ_j v_j v_jᵀ, S_vβ = Σ_j v_j β_jᵀ, S_ββ = Σ_j β_j β_jᵀ,
/// the position's covariance is σ² t⁻¹ S_vv t⁻ᵀ; the moment's is σ² [Q A] S [Q A]ᵀ with
/// dM_j = Q v_j + A β_j, Q = −P t⁻¹, P = M rᵀ/|r|² + κ|r| (3(r·b) I + 3 r bᵀ − 4 b rᵀ) and
/// A = κ|r| (3 r rᵀ − 2|r|² I). Rotated to the world by R = Rz(θ). `inv` is t⁻¹ by rows, `r`,
/// `b`, `m` Euler's r, B̄ and moment (gradiometer frame), `r2` = |r|², `kr` = κ|r|,
/// `rb3` = 3 r·b.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn covariance_lanes<const L: usize, T: Turn<L>>(
    n: &NoiseLanes,
    inv: &M3<L>,
    r: &V3<L>,
    b: &V3<L>,
    m: &V3<L>,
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
    let sbb = splat3::<L>(&n.field);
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

/// Stations per call of [`run_batch`].
pub const BATCH: usize = 4;

/// [`EulerLanes::run`] on [`BATCH`] stations, compiled for the best vector unit of the machine
/// it runs on (AVX2 where there is one, found at run time; SSE2 otherwise).
#[multiversion::multiversion(targets("x86_64+avx2"))]
pub fn run_batch(lanes: &EulerLanes, st: &StationLanes<BATCH, Level<BATCH>>) -> EulerOut<BATCH> {
    lanes.run(st)
}

/// [`run_batch`] for tilted stations (any attitude).
#[multiversion::multiversion(targets("x86_64+avx2"))]
pub fn run_batch_tilted(
    lanes: &EulerLanes,
    st: &StationLanes<BATCH, Tilted<BATCH>>,
) -> EulerOut<BATCH> {
    lanes.run(st)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::euler::{OffsetHandling, SourceEstimate, euler_at};
    use crate::physics::gradiometer::SensorResponse;
    use crate::physics::{Dipole, FieldModel, Pose, Readings};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A sensor response: gains within 1 % of the identity (scale, skew, misalignment), biases
    /// up to 100 nT.
    fn response(rng: &mut ChaCha8Rng) -> SensorResponse {
        let gains = std::array::from_fn(|_| {
            Mat3::identity() + Mat3::from_fn(|_, _| rng.random_range(-0.01..0.01))
        });
        let biases =
            std::array::from_fn(|_| Vec3::from_fn(|_, _| rng.random_range(-100.0..100.0)) * 1e-9);
        SensorResponse::new(gains, biases).unwrap()
    }

    /// A gradiometer with offsets (or none), a source 20–200 m away, a heading and a background:
    /// the readings the forward model gives there, and the set-up. `real`: the gradiometer
    /// tilted up to 60° in roll and pitch, its sensors with a response.
    fn station(
        rng: &mut ChaCha8Rng,
        offsets: bool,
        real: bool,
    ) -> (EulerLanes, CrossGradiometer, Vec3, Pose, Readings) {
        let h = rng.random_range(0.1..1.0);
        let mut d = [Vec3::zeros(); 4];
        if offsets {
            for dk in &mut d {
                *dk = Vec3::new(
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                ) * h;
            }
        }
        let g = CrossGradiometer::new(h, d)
            .unwrap()
            .with_response(real.then(|| response(rng)));
        let background = Vec3::new(
            rng.random_range(-5e-5..5e-5),
            rng.random_range(-5e-5..5e-5),
            rng.random_range(-5e-5..5e-5),
        );
        let unit = Vec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
        .normalize();
        let centre = Vec3::new(
            rng.random_range(-500.0..500.0),
            rng.random_range(-500.0..500.0),
            10.0,
        );
        let source = Dipole::new(
            centre + unit * rng.random_range(20.0..200.0),
            Vec3::new(
                rng.random_range(-1e7..1e7),
                rng.random_range(-1e7..1e7),
                rng.random_range(-1e7..1e7),
            ),
        );
        let heading = rng.random_range(-360.0..360.0);
        let pose = if real {
            let tilt = rng.random_range(-60.0..60.0);
            Pose::with_attitude(centre, [tilt, rng.random_range(-60.0..60.0), heading])
        } else {
            Pose::new(centre, heading)
        };
        let model = FieldModel {
            dipoles: vec![source],
            background,
        };
        let readings = g.readings(&model, &pose).unwrap();
        let correction = FirstOrderCorrection::new(&g).unwrap();
        (
            EulerLanes::new(&g, &correction, &background),
            g,
            background,
            pose,
            readings,
        )
    }

    /// One station in one lane, in the form its pose needs.
    fn one(lanes: &EulerLanes, pose: &Pose, readings: &Readings) -> EulerOut<1> {
        if pose.is_level() {
            let mut st = StationLanes::<1, Level<1>>::default();
            st.set(0, pose, readings);
            lanes.run(&st)
        } else {
            let mut st = StationLanes::<1, Tilted<1>>::default();
            st.set(0, pose, readings);
            lanes.run(&st)
        }
    }

    /// Each lane of a batch (run for this machine's vector unit) is the one-lane answer, bit for
    /// bit, for fit and unfit stations alike (non-finite, all-zero, overflowing readings), level
    /// or tilted, ideal sensors or not.
    #[test]
    fn every_lane_of_a_batch_is_the_one_lane_answer() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut unfit = 0;
        for trial in 0..1000 {
            let real = trial % 4 >= 2;
            let (lanes, g, ..) = station(&mut rng, trial % 2 == 0, real);
            // Every third trial with the covariances too.
            let lanes = if trial % 3 == 0 {
                lanes.with_noise(
                    &ReadingImages::new(&FirstOrderCorrection::new(&g).unwrap(), g.response()),
                    1e-12,
                )
            } else {
                lanes
            };
            let mut st = StationLanes::<BATCH, Level<BATCH>>::default();
            let mut tilted = StationLanes::<BATCH, Tilted<BATCH>>::default();
            let mut stations = vec![];
            for l in 0..BATCH {
                let (_, _, _, pose, mut readings) = station(&mut rng, false, real);
                match rng.random_range(0..12) {
                    0 => readings[l % 4][l % 3] = f64::NAN,
                    1 => readings = [Vec3::zeros(); 4],
                    2 => readings[1] *= 1e300,
                    _ => {}
                }
                st.set(l, &pose, &readings);
                tilted.set(l, &pose, &readings);
                stations.push((pose, readings));
            }
            let out = if real {
                run_batch_tilted(&lanes, &tilted)
            } else {
                run_batch(&lanes, &st)
            };
            for (l, (pose, readings)) in stations.iter().enumerate() {
                let o = one(&lanes, pose, readings);
                // NaN is NaN whatever its sign and payload (the vector unit's may differ).
                let canon = |x: f64| {
                    if x.is_nan() {
                        f64::NAN.to_bits()
                    } else {
                        x.to_bits()
                    }
                };
                let bits = |x: &Lane<1>| canon(x.0[0]);
                let lane_bits = |x: &Lane<BATCH>| canon(x.0[l]);
                for i in 0..3 {
                    assert_eq!(bits(&o.position[i]), lane_bits(&out.position[i]));
                    assert_eq!(bits(&o.moment[i]), lane_bits(&out.moment[i]));
                }
                assert_eq!(bits(&o.range), lane_bits(&out.range));
                assert_eq!(bits(&o.condition_number), lane_bits(&out.condition_number));
                assert_eq!(bits(&o.residual_rms), lane_bits(&out.residual_rms));
                assert_eq!(o.covariance.is_some(), trial % 3 == 0);
                if let (Some(a), Some(b)) = (&o.covariance, &out.covariance) {
                    for i in 0..6 {
                        assert_eq!(bits(&a.position[i]), lane_bits(&b.position[i]));
                    }
                    for i in 0..3 {
                        assert_eq!(bits(&a.moment[i]), lane_bits(&b.moment[i]));
                    }
                }
                assert_eq!(o.ok[0], out.ok[l]);
                unfit += usize::from(!out.ok[l]);
            }
        }
        assert!((200..2000).contains(&unfit), "{unfit} unfit lanes");
    }

    /// A level station in the tilted form gives the level form's numbers (to rounding): the
    /// two forms are one rotation written two ways.
    #[test]
    fn the_tilted_form_of_a_level_station_is_the_level_form() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for trial in 0..200 {
            let (lanes, g, _, pose, readings) = station(&mut rng, trial % 2 == 0, false);
            let lanes = lanes.with_noise(
                &ReadingImages::new(&FirstOrderCorrection::new(&g).unwrap(), None),
                1e-12,
            );
            let level = one(&lanes, &pose, &readings);
            let mut st = StationLanes::<1, Tilted<1>>::default();
            st.set(0, &pose, &readings);
            let tilted = lanes.run(&st);
            let close = |a: &Lane<1>, b: &Lane<1>| {
                (a.0[0] - b.0[0]).abs() <= 1e-12 * a.0[0].abs().max(b.0[0].abs()).max(1e-300)
            };
            for i in 0..3 {
                assert!(close(&level.position[i], &tilted.position[i]), "{trial}");
                assert!(close(&level.moment[i], &tilted.moment[i]), "{trial}");
            }
            assert!(close(&level.residual_rms, &tilted.residual_rms));
            let (a, b) = (level.covariance.unwrap(), tilted.covariance.unwrap());
            let (pa, ma) = a.lane(0);
            let (pb, mb) = b.lane(0);
            assert!((pa - pb).norm() <= 1e-10 * pa.norm(), "{trial}");
            assert!((ma - mb).norm() <= 1e-10 * ma.norm(), "{trial}");
        }
    }

    /// The lanes against the checked path (`euler_at`, the world estimate) and a residual taken
    /// in the world frame: the same numbers to rounding, with and without offsets, level or
    /// tilted, ideal sensors or not.
    #[test]
    fn the_lanes_give_the_checked_paths_numbers() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..800 {
            let real = trial % 4 >= 2;
            let (lanes, g, background, pose, readings) = station(&mut rng, trial % 2 == 1, real);
            let correction = FirstOrderCorrection::new(&g).unwrap();
            let sigma = 1e-11;
            let images = ReadingImages::new(&correction, g.response());
            let o = one(&lanes.with_noise(&images, sigma), &pose, &readings);
            assert!(o.ok[0], "{trial}");
            let rot = pose.rotation();
            let (sol, _) = euler_at(
                &g,
                &pose,
                &rot,
                &readings,
                &background,
                OffsetHandling::FirstOrder(&correction),
            )
            .unwrap();
            let want = SourceEstimate::from_euler_rotated(&sol, &pose, &rot);
            let (position, moment) = o.source(0);
            let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-10 * scale;
            for i in 0..3 {
                assert!(
                    close(position[i], want.position[i], want.range.max(1.0)),
                    "{trial}"
                );
                assert!(
                    close(moment[i], want.moment[i], want.moment.norm()),
                    "{trial}"
                );
            }
            assert!(close(o.range.0[0], want.range, want.range));
            assert!(close(
                o.condition_number.0[0],
                sol.condition_number,
                sol.condition_number
            ));
            // Residual, world frame: the estimate's field at c + R(s_k + δ_k), rotated back.
            let model = FieldModel {
                dipoles: vec![Dipole::new(want.position, want.moment)],
                background,
            };
            // Of what the sensors saw: C_k⁻¹ (reading − prediction).
            let predicted = g.readings(&model, &pose).unwrap();
            let sum: f64 = (0..4)
                .map(|k| {
                    let d = readings[k] - predicted[k];
                    match g.response() {
                        Some(r) => (r.inverse_gain(k) * d).norm_squared(),
                        None => d.norm_squared(),
                    }
                })
                .sum();
            let world = (sum / 12.0).sqrt();
            let scale = readings.iter().map(|r| r.norm()).fold(0.0, f64::max);
            assert!(
                (o.residual_rms.0[0] - world).abs() <= 1e-12 * scale,
                "{trial}"
            );
            // Euler's first-order answer is not exact: the residual is there but small.
            assert!(o.residual_rms.0[0] > 0.0 && o.residual_rms.0[0] < 0.05 * scale);
            // The covariances: the plain route (the 6×12 Jacobian, J Jᵀ σ², R·Rᵀ).
            let (t, b) = correction.apply(&g.undo_response(&readings));
            let b = b - rot.transpose() * background;
            let plain =
                crate::physics::uncertainty::euler_covariance(&images, &t, &b, &sol, &rot, sigma)
                    .unwrap();
            let (pos, mom) = o.covariance.expect("asked for").lane(0);
            assert!(
                (pos - plain.position).norm() <= 1e-9 * plain.position.norm(),
                "{trial}: {pos} vs {}",
                plain.position
            );
            let plain_mom = plain.moment.diagonal();
            // The moment's variances sum terms that cancel to a part in ~10³ on some tilted
            // stations: the two routes' rounding differs there by a part in 10⁹.
            assert!(
                (mom - plain_mom).norm() <= 1e-8 * plain_mom.norm(),
                "{trial}: {mom} vs {plain_mom}"
            );
        }
    }

    /// What the checked path refuses, the lanes do not call fit: a non-finite number anywhere,
    /// no field at all, a singular tensor, a non-finite heading.
    #[test]
    fn unfit_stations_are_not_ok() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (lanes, _, _, pose, readings) = station(&mut rng, true, false);
        assert!(one(&lanes, &pose, &readings).ok[0]);
        for k in 0..4 {
            for i in 0..3 {
                for bad in [f64::NAN, f64::INFINITY] {
                    let mut r = readings;
                    r[k][i] = bad;
                    assert!(!one(&lanes, &pose, &r).ok[0], "{k} {i} {bad}");
                }
            }
        }
        let mut p = pose;
        p.centre.y = f64::NAN;
        assert!(!one(&lanes, &p, &readings).ok[0]);
        p = pose;
        p.heading_deg = f64::INFINITY;
        assert!(!one(&lanes, &p, &readings).ok[0]);
        for bad in [f64::NAN, f64::INFINITY] {
            p = pose;
            p.pitch_deg = bad;
            assert!(!one(&lanes, &p, &readings).ok[0]);
            p = pose;
            p.roll_deg = 1.0;
            p.heading_deg = bad;
            assert!(!one(&lanes, &p, &readings).ok[0]);
        }
        // A uniform field: no gradient, the tensor is zero.
        assert!(!one(&lanes, &pose, &[Vec3::new(1e-6, 2e-6, 3e-6); 4]).ok[0]);
        // G = diag(a, −a(1 − ε), −εa) (zero trace), ε = 1e-14: κ ≈ 2/ε, over the limit; with
        // ε = 1e-6 the same tensor is fit.
        let nominal = EulerLanes::new(
            &CrossGradiometer::nominal(0.5).unwrap(),
            &FirstOrderCorrection::new(&CrossGradiometer::nominal(0.5).unwrap()).unwrap(),
            &Vec3::zeros(),
        );
        let diag = |eps: f64| {
            let mut r = [Vec3::new(1e-7, 2e-7, 3e-7); 4];
            r[0].x += 0.5e-6;
            r[2].x -= 0.5e-6;
            r[1].y -= 0.5e-6 * (1.0 - eps);
            r[3].y += 0.5e-6 * (1.0 - eps);
            r
        };
        let o = one(&nominal, &pose, &diag(1e-14));
        assert!(!o.ok[0]);
        assert!(o.condition_number.0[0] > MAX_CONDITION_NUMBER);
        assert!(one(&nominal, &pose, &diag(1e-6)).ok[0]);
    }
}
