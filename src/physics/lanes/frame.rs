//! How `L` stations' gradiometer frames turn into the world: level (a heading) or tilted (roll,
//! pitch and heading), the stations the lanes read, and the rotations the lanes apply.

use crate::physics::Pose;
use crate::physics::Vec3;
use crate::physics::degrees::{AttitudeTrig, sin_cos_deg};
use crate::physics::lane::{
    Lane, LaneMat, LaneVec, PAIRS, add_finite_probe, dot, mat_mul, mat_mul_t_sym,
};

/// How `L` stations' gradiometer frames turn into the world, as the stations give it: [`Level`]
/// (a heading, R = Rz(ψ)) or [`Tilted`] (roll, pitch and heading, any R). The level form is the
/// common case and costs less; a station is run in the form its pose needs. The frame keeps the
/// angles; [`Frame::turn`] makes their sines and cosines inside the vectorised code, four
/// stations at once ([`degrees`](crate::physics::degrees)).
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
    fn to_world(&self, v: &LaneVec<L>) -> LaneVec<L>;
    /// Rᵀ w of a world vector `w` the same for every lane.
    fn to_sensor(&self, w: &[f64; 3]) -> LaneVec<L>;
    /// R S Rᵀ of a symmetric S given as `PAIRS`.
    fn symmetric_to_world(&self, s: &[Lane<L>; 6]) -> [Lane<L>; 6];
    /// The diagonal of R S Rᵀ, S symmetric with entries `entry(i, j)` (i ≤ j); the level form
    /// asks only for xx, xy, yy and zz.
    fn variances_to_world(&self, entry: impl Fn(usize, usize) -> Lane<L>) -> LaneVec<L>;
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
    fn to_world(&self, v: &LaneVec<L>) -> LaneVec<L> {
        let (c, s) = (self.cos, self.sin);
        [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]
    }

    #[inline(always)]
    fn to_sensor(&self, w: &[f64; 3]) -> LaneVec<L> {
        let (c, s) = (self.cos, self.sin);
        let [gx, gy, gz] = *w;
        [c * gx + s * gy, c * gy - s * gx, Lane::splat(gz)]
    }

    #[inline(always)]
    fn symmetric_to_world(&self, m: &[Lane<L>; 6]) -> [Lane<L>; 6] {
        rotate_symmetric(self.cos, self.sin, m)
    }

    #[inline(always)]
    fn variances_to_world(&self, entry: impl Fn(usize, usize) -> Lane<L>) -> LaneVec<L> {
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
    pub r: LaneMat<L>,
}

impl<const L: usize> Turn<L> for TiltedTurn<L> {
    #[inline(always)]
    fn to_world(&self, v: &LaneVec<L>) -> LaneVec<L> {
        [dot(&self.r[0], v), dot(&self.r[1], v), dot(&self.r[2], v)]
    }

    #[inline(always)]
    fn to_sensor(&self, w: &[f64; 3]) -> LaneVec<L> {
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
        let full: LaneMat<L> = [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]];
        let rs = mat_mul(&self.r, &full);
        mat_mul_t_sym(&rs, &self.r)
    }

    #[inline(always)]
    fn variances_to_world(&self, entry: impl Fn(usize, usize) -> Lane<L>) -> LaneVec<L> {
        let m = PAIRS.map(|(i, j)| entry(i, j));
        let w = self.symmetric_to_world(&m);
        [w[0], w[3], w[5]]
    }
}

/// `L` stations: what [`EulerLanes::run`](super::EulerLanes::run) reads.
#[derive(Debug, Clone, Copy)]
pub struct StationLanes<const L: usize, F> {
    /// Centre of the gradiometer, m, world.
    pub centre: LaneVec<L>,
    /// The gradiometer frame to the world.
    pub frame: F,
    /// Readings s1..s4, T, sensor frame.
    pub readings: [LaneVec<L>; 4],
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
