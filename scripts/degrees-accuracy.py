"""The worst error, in units in the last place of the true value, of the sines and cosines that
`examples/degrees_dump.rs` prints (ours and libm's), against mpmath at 200 bits.

    cargo run --release --example degrees_dump | python3 scripts/degrees-accuracy.py

Needs mpmath (`pip install mpmath`).
"""
import math
import sys

import mpmath

mpmath.mp.prec = 200
ranges = ["|x| <= 90", "|x| <= 720", "|x| <= 1e7"]
worst = {}
for i, line in enumerate(sys.stdin):
    x, s, c, ls, lc = map(float, line.split())
    rad = mpmath.mpf(x) * mpmath.pi / 180
    true_s, true_c = mpmath.sin(rad), mpmath.cos(rad)
    for name, got, true in [("ours sin", s, true_s), ("ours cos", c, true_c),
                            ("libm sin", ls, true_s), ("libm cos", lc, true_c)]:
        err = float(abs(mpmath.mpf(got) - true)) / math.ulp(abs(float(true)))
        key = (ranges[i % 3], name)
        worst[key] = max(worst.get(key, 0.0), err)
for (r, name), err in sorted(worst.items()):
    print(f"{r:>11}  {name}: worst {err:.3g} ulp")
