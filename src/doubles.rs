//! A column of doubles as a job reads it: owned (from JSON, or built), or little-endian bytes
//! borrowed from a received buffer (a protobuf packed field is laid out so, in the request
//! body). A bulk protobuf job's columns are megabytes, and its body is already in memory: the
//! values are read from it where they are instead of being copied out first. This module knows
//! the byte layout; the jobs see only values.

use bytes::Bytes;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

#[derive(Clone, Debug)]
pub enum Doubles {
    Owned(Vec<f64>),
    /// A whole number of little-endian doubles (8 bytes each).
    Wire(Bytes),
}

impl Default for Doubles {
    fn default() -> Self {
        Doubles::Owned(Vec::new())
    }
}

impl From<Vec<f64>> for Doubles {
    fn from(v: Vec<f64>) -> Self {
        Doubles::Owned(v)
    }
}

impl FromIterator<f64> for Doubles {
    fn from_iter<I: IntoIterator<Item = f64>>(it: I) -> Self {
        Doubles::Owned(it.into_iter().collect())
    }
}

/// Value by value, as `Vec<f64>` compares (NaN is unequal to itself).
impl PartialEq for Doubles {
    fn eq(&self, other: &Self) -> bool {
        self.len() == other.len() && self.iter().zip(other.iter()).all(|(a, b)| a == b)
    }
}

#[inline]
fn le(b: &[u8]) -> f64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(b);
    f64::from_le_bytes(a)
}

impl Doubles {
    /// `bytes` as doubles; `None` unless its length is a multiple of 8.
    pub fn from_wire(bytes: Bytes) -> Option<Self> {
        bytes
            .len()
            .is_multiple_of(8)
            .then_some(Doubles::Wire(bytes))
    }

    pub fn len(&self) -> usize {
        match self {
            Doubles::Owned(v) => v.len(),
            Doubles::Wire(b) => b.len() / 8,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Value `i`, if there is one.
    #[inline]
    pub fn get(&self, i: usize) -> Option<f64> {
        match self {
            Doubles::Owned(v) => v.get(i).copied(),
            Doubles::Wire(b) => b.get(8 * i..8 * i + 8).map(le),
        }
    }

    /// Values `from..from + N`; panics past the end (callers check the shape first).
    #[inline]
    pub fn read<const N: usize>(&self, from: usize) -> [f64; N] {
        match self {
            Doubles::Owned(v) => {
                let s = &v[from..from + N];
                std::array::from_fn(|k| s[k])
            }
            Doubles::Wire(b) => {
                let s = &b[8 * from..8 * (from + N)];
                std::array::from_fn(|k| le(&s[8 * k..8 * k + 8]))
            }
        }
    }

    pub fn iter(&self) -> impl Iterator<Item = f64> + '_ {
        (0..self.len()).map(move |i| self.read::<1>(i)[0])
    }

    pub fn to_vec(&self) -> Vec<f64> {
        match self {
            Doubles::Owned(v) => v.clone(),
            Doubles::Wire(_) => self.iter().collect(),
        }
    }

    /// The values as a vector to change (bytes from the wire are copied out once).
    pub fn make_mut(&mut self) -> &mut Vec<f64> {
        if let Doubles::Wire(_) = self {
            *self = Doubles::Owned(self.to_vec());
        }
        match self {
            Doubles::Owned(v) => v,
            Doubles::Wire(_) => unreachable!("just made owned"),
        }
    }

    /// Values `from..to` finite (within the column).
    pub fn range_finite(&self, from: usize, to: usize) -> bool {
        match self {
            Doubles::Owned(v) => all_finite_f64(&v[from..to]),
            Doubles::Wire(b) => all_finite_le(&b[8 * from..8 * to]),
        }
    }

    /// Every value finite, a block at a time (see `all_finite_f64`).
    pub fn all_finite(&self) -> bool {
        match self {
            Doubles::Owned(v) => all_finite_f64(v),
            Doubles::Wire(b) => all_finite_le(b),
        }
    }
}

/// Every number of `xs` finite: a block at a time with no early exit inside it, which the
/// compiler turns into vector instructions; blocks on every core for long slices.
fn all_finite_f64(xs: &[f64]) -> bool {
    use rayon::prelude::*;
    let block = |c: &[f64]| c.iter().fold(true, |ok, x| ok & (x.to_bits() & EXP != EXP));
    if xs.len() > 1 << 17 {
        xs.par_chunks(1 << 15).all(block)
    } else {
        xs.chunks(1 << 10).all(block)
    }
}

/// The exponent bits of an f64: all set for an infinity or a NaN.
const EXP: u64 = 0x7ff0_0000_0000_0000;

/// Every little-endian double in `b` (a whole number of them) finite, as [`all_finite_f64`]
/// checks them.
fn all_finite_le(b: &[u8]) -> bool {
    use rayon::prelude::*;
    let block = |c: &[u8]| {
        c.chunks_exact(8).fold(true, |ok, x| {
            let mut a = [0u8; 8];
            a.copy_from_slice(x);
            ok & (u64::from_le_bytes(a) & EXP != EXP)
        })
    };
    if b.len() > 8 << 17 {
        b.par_chunks(8 << 15).all(block)
    } else {
        b.chunks(8 << 10).all(block)
    }
}

impl Serialize for Doubles {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Doubles::Owned(v) => v.serialize(s),
            Doubles::Wire(_) => s.collect_seq(self.iter()),
        }
    }
}

impl<'de> Deserialize<'de> for Doubles {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Vec::<f64>::deserialize(d).map(Doubles::Owned)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wire(v: &[f64]) -> Doubles {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        Doubles::from_wire(Bytes::from(bytes)).unwrap()
    }

    #[test]
    fn the_wire_form_reads_the_values_the_owned_form_holds() {
        let v: Vec<f64> = (0..40).map(|i| (i as f64).sin() * 1e5 - 3.0).collect();
        let (w, o) = (wire(&v), Doubles::from(v.clone()));
        assert_eq!(w.len(), 40);
        assert_eq!(w, o);
        assert_eq!(w.read::<12>(24), o.read::<12>(24));
        assert_eq!(w.read::<3>(3)[2], v[5]);
        assert_eq!((w.get(39), w.get(40)), (Some(v[39]), None));
        assert_eq!(w.to_vec(), v);
        assert_eq!(
            serde_json::to_string(&w).unwrap(),
            serde_json::to_string(&v).unwrap()
        );
        let mut m = w.clone();
        m.make_mut()[7] = f64::NAN;
        assert!(w.all_finite() && !m.all_finite());
        assert!(m.range_finite(0, 7) && m.range_finite(8, 40) && !m.range_finite(7, 8));
        assert!(!wire(&m.to_vec()).range_finite(5, 9));
        assert!(!wire(&[1.0, f64::INFINITY]).all_finite());
        assert!(Doubles::from_wire(Bytes::from_static(&[0; 7])).is_none());
    }

    #[test]
    fn the_block_finiteness_check_is_is_finite() {
        for n in [0usize, 1, 7, 1024, 1025, (1 << 17) + 5] {
            let mut xs: Vec<f64> = (0..n).map(|i| (i as f64).sin() * 1e300).collect();
            assert!(all_finite_f64(&xs) && wire(&xs).all_finite(), "{n}");
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -f64::NAN] {
                for at in [0, n / 2, n.saturating_sub(1)] {
                    if n == 0 {
                        continue;
                    }
                    let keep = xs[at];
                    xs[at] = bad;
                    assert!(!all_finite_f64(&xs), "{n} {at} {bad}");
                    assert!(!wire(&xs).all_finite(), "{n} {at} {bad}");
                    xs[at] = keep;
                }
            }
            // The largest finite numbers and subnormals are finite.
            if n > 2 {
                xs[0] = f64::MAX;
                xs[1] = -f64::MIN_POSITIVE / 2.0;
                assert!(all_finite_f64(&xs) && wire(&xs).all_finite());
            }
        }
    }
}
