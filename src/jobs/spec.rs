//! The pieces every job request is made of, at the API edge: vectors, the gradiometer, a
//! dipole, a sample. Units are those of the contract (m, nT, A·m², degrees); the jobs convert
//! to SI on validation.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::schema;
use crate::physics::{Pose, Vec3};

/// A vector `[x, y, z]` at the API edge.
pub type V3 = [f64; 3];
/// A 3×3 matrix by rows.
pub type M3 = [[f64; 3]; 3];

pub use crate::physics::T_PER_NT;

/// The half-baselines a request may give, m: a cross from 2 mm to 200 m across.
pub const MIN_HALF_BASELINE_M: f64 = 1e-3;
pub const MAX_HALF_BASELINE_M: f64 = 100.0;

/// The gradiometer: half-baseline h (m), optional per-sensor offsets (m, gradiometer frame)
/// and the sensors' response: sensor k reports C_k · B + b_k of the field B it sees
/// (gradiometer frame), C_k = `sensor_gains[k]`, b_k = `sensor_biases_nt[k]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GradiometerSpec {
    /// h, m: s1 and s3 are 2h apart. From 0.001 to 100.
    #[schema(minimum = 0.001, maximum = 100.0, example = 0.5)]
    pub half_baseline_m: f64,
    /// δ_k, m, gradiometer frame, s1..s4; absent means all zero. Each must be shorter than h.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3x4>)]
    pub sensor_offsets_m: Option<[V3; 4]>,
    /// C_k, dimensionless, s1..s4, each a 3 × 3 matrix by rows (scale factors on the
    /// diagonal, non-orthogonality and misalignment off it); absent means identity (ideal
    /// sensors). Each must be finite with a condition number (σ_max/σ_min) of at most 1000.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Mat3x4>)]
    pub sensor_gains: Option<Box<[M3; 4]>>,
    /// b_k, nT, s1..s4, in each sensor's own axes; absent means zero.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3x4>)]
    pub sensor_biases_nt: Option<Box<[V3; 4]>>,
    /// The frame the gains' columns are in: `gradiometer` (the default; the frame the
    /// attitudes describe) or `sensor_1` (a magnitude-only array calibration's, turned from it
    /// by an unknown rotation until `calibrate` with `model: align` finds it). A known
    /// background is not taken with `sensor_1`: the rotation would leak part of it into
    /// every reading.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains_frame: Option<GainsFrame>,
}

/// The frame of a gradiometer's gains.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum GainsFrame {
    /// The gradiometer frame, the one the attitudes describe (field known, or aligned).
    #[default]
    Gradiometer,
    /// Sensor 1's frame: its z axis is the gradiometer's z and its y axis in the y–z plane,
    /// by the convention of the magnitude-only array calibration; turned from the gradiometer
    /// frame by a rotation the calibration cannot see.
    #[serde(rename = "sensor_1")]
    Sensor1,
}

impl GradiometerSpec {
    /// Whether the gains are in sensor 1's frame, not yet aligned to the attitudes'.
    pub fn unaligned(&self) -> bool {
        self.gains_frame == Some(GainsFrame::Sensor1)
    }

    /// A gradiometer of half-baseline `h` with nominal sensors and no offsets.
    pub fn nominal(half_baseline_m: f64) -> Self {
        Self {
            half_baseline_m,
            sensor_offsets_m: None,
            sensor_gains: None,
            sensor_biases_nt: None,
            gains_frame: None,
        }
    }
}

/// A point dipole: position (m, world) and moment (A·m², world).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DipoleSpec {
    /// Position, m, world.
    #[schema(value_type = schema::Vec3)]
    pub position_m: V3,
    /// Moment, A·m², world.
    #[schema(value_type = schema::Vec3)]
    pub moment_am2: V3,
}

/// One station's raw readings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SampleSpec {
    /// Centre of the gradiometer, m, world.
    #[schema(value_type = schema::Vec3)]
    pub position_m: V3,
    /// Heading about world Z, degrees, counter-clockwise seen from +Z; the gradiometer level.
    /// Default 0. Not with `attitude_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `[roll, pitch, heading]`, degrees: R = Rz(heading)·Ry(pitch)·Rx(roll) takes the
    /// gradiometer frame to the world (roll about the gradiometer's x axis, pitch about its y
    /// axis). Not with `heading_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::Vec3>)]
    pub attitude_deg: Option<V3>,
    /// Four readings, nT, sensor frame, s1..s4.
    #[schema(value_type = schema::Vec3x4)]
    pub readings_nt: [V3; 4],
    /// The survey line the sample belongs to: an integer, or a string of at most 31 bytes.
    /// The window methods fit each sample with its neighbours along its line, in the order
    /// the line's samples come; without it a job is one line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<schema::LineIdSchema>)]
    pub line: Option<LineId>,
    /// The time of the sample, s (any origin; increasing along a line): what a linear drift
    /// of the background is a rate in. Without it the window methods count samples.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_s: Option<f64>,
}

/// A survey line's id: an integer, or a short name (at most 31 bytes of UTF-8), held inline so
/// that a sample stays a plain value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LineId {
    Number(i64),
    Name(LineName),
}

/// A line's name, inline.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct LineName {
    len: u8,
    bytes: [u8; LineName::MAX],
}

impl LineName {
    /// The longest name, bytes.
    pub const MAX: usize = 31;

    /// The name, when it is at most [`LineName::MAX`] bytes.
    pub fn new(name: &str) -> Option<Self> {
        let b = name.as_bytes();
        (b.len() <= Self::MAX).then(|| {
            let mut bytes = [0; Self::MAX];
            bytes[..b.len()].copy_from_slice(b);
            Self {
                len: b.len() as u8,
                bytes,
            }
        })
    }

    pub fn as_str(&self) -> &str {
        // Made from a &str, cut at its end: valid UTF-8.
        std::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or_default()
    }
}

impl std::fmt::Debug for LineName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl LineId {
    /// A line id from a number that must be a whole number of magnitude below 2⁵³ (a column
    /// of doubles).
    pub fn from_f64(x: f64) -> Option<Self> {
        (x.fract() == 0.0 && x.abs() < 9_007_199_254_740_992.0).then_some(Self::Number(x as i64))
    }
}

impl Serialize for LineId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Number(n) => s.serialize_i64(*n),
            Self::Name(name) => s.serialize_str(name.as_str()),
        }
    }
}

impl<'de> Deserialize<'de> for LineId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Id;
        impl serde::de::Visitor<'_> for Id {
            type Value = LineId;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(
                    "a line id: an integer of magnitude below 2^53, or a string of at most 31 bytes",
                )
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<LineId, E> {
                LineId::from_f64(v as f64)
                    .filter(|_| v.unsigned_abs() < 1 << 53)
                    .ok_or_else(|| E::invalid_value(serde::de::Unexpected::Signed(v), &self))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<LineId, E> {
                (v < 1 << 53)
                    .then_some(LineId::Number(v as i64))
                    .ok_or_else(|| E::invalid_value(serde::de::Unexpected::Unsigned(v), &self))
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<LineId, E> {
                LineId::from_f64(v)
                    .ok_or_else(|| E::invalid_value(serde::de::Unexpected::Float(v), &self))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<LineId, E> {
                LineName::new(v)
                    .map(LineId::Name)
                    .ok_or_else(|| E::invalid_value(serde::de::Unexpected::Str(v), &self))
            }
        }
        d.deserialize_any(Id)
    }
}

/// A pose's angles at the API edge: a heading (level), or a full attitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Angles {
    Heading(f64),
    /// `[roll, pitch, heading]`, degrees.
    Attitude(V3),
}

impl Angles {
    /// From the two optional fields, when not both are given (neither: heading 0).
    pub fn of(heading_deg: Option<f64>, attitude_deg: Option<V3>) -> Option<Self> {
        match (heading_deg, attitude_deg) {
            (Some(_), Some(_)) => None,
            (None, Some(a)) => Some(Self::Attitude(a)),
            (h, None) => Some(Self::Heading(h.unwrap_or(0.0))),
        }
    }

    /// The pose at `centre` (m, world), numbers as they are.
    pub fn pose(&self, centre: Vec3) -> Pose {
        match *self {
            Self::Heading(h) => Pose::new(centre, h),
            Self::Attitude(a) => Pose::with_attitude(centre, a),
        }
    }

    /// The two fields an answer echoes.
    pub fn fields(&self) -> (Option<f64>, Option<V3>) {
        match *self {
            Self::Heading(h) => (Some(h), None),
            Self::Attitude(a) => (None, Some(a)),
        }
    }
}

/// `[x, y, z]` as a vector.
pub(crate) fn v3(v: &V3) -> Vec3 {
    Vec3::new(v[0], v[1], v[2])
}

pub(crate) fn arr(v: &Vec3) -> V3 {
    [v.x, v.y, v.z]
}

/// A 3×3 matrix by rows.
pub(crate) fn rows(m: &crate::physics::Mat3) -> M3 {
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// Standard errors as a vector when all three are determined.
pub(crate) fn std3(s: &[Option<f64>; 3]) -> Option<V3> {
    match s {
        [Some(a), Some(b), Some(c)] => Some([*a, *b, *c]),
        _ => None,
    }
}

/// A finite number or nothing (JSON has no infinity).
pub(crate) fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// A count or a seed, u64: a JSON number whose value is a whole number from 0 to 2⁶⁴ − 1,
/// written as an integer (`4207`) or not (`4207.0`, `4.207e3`) — JSON Schema's `integer` is
/// any number with no fractional part, and clients that hold numbers as doubles write them so.
pub(crate) fn whole_number<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    struct Whole;
    impl serde::de::Visitor<'_> for Whole {
        type Value = u64;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("a whole number from 0 to 18446744073709551615")
        }
        fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<u64, E> {
            Ok(v)
        }
        fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<u64, E> {
            u64::try_from(v).map_err(|_| E::invalid_value(serde::de::Unexpected::Signed(v), &self))
        }
        fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<u64, E> {
            // 2⁶⁴ is the first double past u64::MAX.
            if v.fract() == 0.0 && (0.0..18_446_744_073_709_551_616.0).contains(&v) {
                Ok(v as u64)
            } else {
                Err(E::invalid_value(serde::de::Unexpected::Float(v), &self))
            }
        }
    }
    d.deserialize_any(Whole)
}

/// An optional count, u32, written as an integer or as a whole number with a fractional
/// part of zero (`5.0`), as [`whole_number`] takes a u64.
pub(crate) fn optional_whole_u32<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<u32>, D::Error> {
    let v: Option<f64> = serde::Deserialize::deserialize(d)?;
    v.map(|x| {
        if x.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&x) {
            Ok(x as u32)
        } else {
            Err(serde::de::Error::invalid_value(
                serde::de::Unexpected::Float(x),
                &"a whole number from 0 to 4294967295",
            ))
        }
    })
    .transpose()
}

/// A number that JSON writes as null when it is not finite (serde_json's way with NaN), read
/// back as NaN.
pub(crate) fn nan_for_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    let v: Option<f64> = serde::Deserialize::deserialize(d)?;
    Ok(v.unwrap_or(f64::NAN))
}

#[cfg(test)]
mod tests {
    #[derive(serde::Deserialize, Debug)]
    struct N {
        #[serde(deserialize_with = "super::whole_number")]
        n: u64,
    }

    fn n(json: &str) -> Result<u64, String> {
        serde_json::from_str::<N>(json)
            .map(|v| v.n)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_whole_number_may_be_written_as_a_float() {
        assert_eq!(n(r#"{"n": 4207}"#), Ok(4207));
        assert_eq!(n(r#"{"n": 4207.0}"#), Ok(4207));
        assert_eq!(n(r#"{"n": 4.207e3}"#), Ok(4207));
        assert_eq!(n(r#"{"n": 18446744073709551615}"#), Ok(u64::MAX));
        assert_eq!(n(r#"{"n": 1e19}"#), Ok(10_000_000_000_000_000_000));
        for bad in [
            "4207.5",
            "-1",
            "-1.0",
            "1.8446744073709552e19",
            "\"7\"",
            "null",
        ] {
            let e = n(&format!(r#"{{"n": {bad}}}"#)).unwrap_err();
            assert!(
                e.contains("whole number") || e.contains("invalid"),
                "{bad}: {e}"
            );
        }
    }
}
