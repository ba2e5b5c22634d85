//! The vector lane: `L` numbers, one per station, and the 3-vectors and 3×3 matrices made of them,
//! with the arithmetic the lanes' Euler ([`lanes`](super::lanes)) and the lane-wise sines and
//! cosines ([`degrees`](super::degrees)) are written in. A leaf: it imports nothing of the physics.
//!
//! Every operation is lane by lane, one IEEE operation per lane and no fused multiply-add, so a
//! lane gives the bits of the same arithmetic on scalars.

use std::ops::{Add, Div, Mul, Neg, Sub};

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
    pub(crate) fn zip(mut self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        for l in 0..L {
            self.0[l] = f(self.0[l], o.0[l]);
        }
        self
    }

    #[inline(always)]
    pub(crate) fn map(mut self, f: impl Fn(f64) -> f64) -> Self {
        for l in 0..L {
            self.0[l] = f(self.0[l]);
        }
        self
    }

    #[inline(always)]
    pub(crate) fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }

    #[inline(always)]
    pub(crate) fn abs(self) -> Self {
        self.map(f64::abs)
    }

    #[inline(always)]
    pub(crate) fn max(self, o: Self) -> Self {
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

/// A 3-vector of lanes.
pub(crate) type LaneVec<const L: usize> = [Lane<L>; 3];

#[inline(always)]
pub(crate) fn dot<const L: usize>(a: &LaneVec<L>, b: &LaneVec<L>) -> Lane<L> {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Adds x·0 of every number in `xs` to `acc`: 0 stays 0 while every x is finite, and becomes
/// NaN at the first that is not (∞·0 and NaN·0 are NaN). Cheaper than lane-wise flags.
#[inline(always)]
pub(crate) fn add_finite_probe<const L: usize>(acc: &mut Lane<L>, xs: &[Lane<L>]) {
    for x in xs {
        *acc = *acc + *x * 0.0;
    }
}

/// The 1-norm (largest column sum of magnitudes) of a 3×3 matrix given by rows.
#[inline(always)]
pub(crate) fn one_norm<const L: usize>(m: &[LaneVec<L>; 3]) -> Lane<L> {
    let col = |j: usize| m[0][j].abs() + m[1][j].abs() + m[2][j].abs();
    Lane::splat(0.0).max(col(0)).max(col(1)).max(col(2))
}

/// The pairs (c, d), c ≤ d, of a symmetric 3×3 matrix, in the order xx, xy, xz, yy, yz, zz.
pub(crate) const PAIRS: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

/// A 3×3 matrix of lanes, by rows.
pub(crate) type LaneMat<const L: usize> = [LaneVec<L>; 3];

/// a·b of 3×3 matrices by rows.
#[inline(always)]
pub(crate) fn mat_mul<const L: usize>(a: &LaneMat<L>, b: &LaneMat<L>) -> LaneMat<L> {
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
pub(crate) fn mat_mul_t_sym<const L: usize>(a: &LaneMat<L>, b: &LaneMat<L>) -> [Lane<L>; 6] {
    let mut out = [Lane::splat(0.0); 6];
    for (o, &(i, j)) in out.iter_mut().zip(&PAIRS) {
        *o = dot(&a[i], &b[j]);
    }
    out
}

#[inline(always)]
pub(crate) fn mat_add<const L: usize>(a: &LaneMat<L>, b: &LaneMat<L>) -> LaneMat<L> {
    let mut out = *a;
    for (o, br) in out.iter_mut().zip(b) {
        for (x, y) in o.iter_mut().zip(br) {
            *x = *x + *y;
        }
    }
    out
}

#[inline(always)]
pub(crate) fn splat3<const L: usize>(m: &[[f64; 3]; 3]) -> LaneMat<L> {
    let mut out = [[Lane::splat(0.0); 3]; 3];
    for (o, mr) in out.iter_mut().zip(m) {
        for (x, y) in o.iter_mut().zip(mr) {
            *x = Lane::splat(*y);
        }
    }
    out
}
