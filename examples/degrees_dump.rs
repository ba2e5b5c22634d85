//! Angles and their sines and cosines, ours (`physics::degrees`) and libm's
//! (`x.to_radians().sin_cos()`), for `scripts/degrees-accuracy.py` to check against 200-bit
//! arithmetic:
//!
//! ```sh
//! cargo run --release --example degrees_dump | python3 scripts/degrees-accuracy.py
//! ```
//! One line an angle: x (degrees), our sin, our cos, libm's sin, libm's cos. 200,000 angles from
//! a fixed xorshift sequence, a third each uniform in ±90°, ±720° and ±10⁷°.
use magtensor::physics::degrees::sin_cos_deg;
use magtensor::physics::lane::Lane;

fn main() {
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    for i in 0..200_000 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let u = (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        let a = u * [180.0, 1440.0, 2e7][i % 3];
        let (s, c) = sin_cos_deg(Lane([a]));
        let (ls, lc) = a.to_radians().sin_cos();
        println!("{a:e} {:e} {:e} {ls:e} {lc:e}", s.0[0], c.0[0]);
    }
}
