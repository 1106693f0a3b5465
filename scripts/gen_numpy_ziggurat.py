#!/usr/bin/env python3
"""Derive NumPy's ziggurat tables for `Generator.standard_normal` and write fixtures.

Usage (after ./setup.sh, which installs NumPy in .venv):

    .venv/bin/python scripts/gen_numpy_ziggurat.py

NumPy's `random_standard_normal` (numpy/random/src/distributions/distributions.c) takes
one 64-bit draw r: idx = r & 0xff, sign = bit 8, rabs = the next 52 bits, and returns
x = ±rabs·w[idx] when rabs < k[idx] (99.3% of draws); otherwise it tests the wedge with
f[idx − 1], f[idx] (or, for idx = 0, samples the tail beyond r = 3.6541528853610088).
Tables built here from the ziggurat's defining equations (Marsaglia & Tsang 2000)
differ from NumPy's in the last bits of w, and w is the one table every draw's value
depends on, so this script reads w off NumPy itself: for each layer it finds the unique
double w with rabs·w == |x| (correctly rounded) for every fast-path draw observed. The
acceptance thresholds k[i] = ⌊2^52·x_{i−1}/x_i⌋ and the wedge heights f[i] = exp(−x_i²/2)
are computed from that w (x_i = 2^52·w[i]); a last-unit difference in them could change
a draw only with probability about 2^-52 per draw.

Then it checks a direct Python transcription of the algorithm with these tables against
NumPy on 200,000 draws from each of several seeds, and writes

  crates/rng/src/ziggurat_tables.rs            the tables (generated; do not edit)
  crates/rng/tests/fixtures/numpy_normal.json  per seed: the first 64 draws, an FNV-1a
                                               hash of all 200,000 draws' bit patterns,
                                               the next raw 64-bit output after them
"""

import json
import math
import pathlib
import struct
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
TABLES = ROOT / "crates" / "rng" / "src" / "ziggurat_tables.rs"
FIXTURE = ROOT / "crates" / "rng" / "tests" / "fixtures" / "numpy_normal.json"
R = 3.6541528853610087963519472518  # the base layer's right edge
INV_R = 0.27366123732975827203338247596  # 1 / R
SEEDS = [0, 1, 2, 500, 2027, 123456789]
DRAWS = 200_000
TWO52 = 2.0**52


def bits(x):
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def layer_widths():
    """Approximate w from the ziggurat's equations, to recognise fast-path draws."""
    area = 0.00492867323399  # the area of each layer
    x = [0.0] * 256
    x[255] = R
    for i in range(255, 1, -1):
        x[i - 1] = math.sqrt(-2.0 * math.log(area / x[i] + math.exp(-0.5 * x[i] * x[i])))
    return [area / math.exp(-0.5 * R * R) / TWO52] + [xi / TWO52 for xi in x[1:]]


def read_w_off_numpy():
    approx = layer_widths()
    samples = {}
    seed = 0
    while len(samples) < 256 or min(len(s) for s in samples.values()) < 40:
        raw = int(np.random.PCG64(seed).random_raw())
        value = float(np.random.Generator(np.random.PCG64(seed)).standard_normal())
        seed += 1
        idx, rabs = raw & 0xFF, (raw >> 9) & 0x000FFFFFFFFFFFFF
        # A fast-path draw is rabs·w[idx] exactly; the approximation is good to 1e-9.
        if rabs > 0 and abs(abs(value) / rabs / approx[idx] - 1.0) < 1e-6:
            samples.setdefault(idx, []).append((rabs, abs(value)))
    w = []
    for idx in range(256):
        obs = samples[idx]
        centre = obs[0][1] / obs[0][0]
        candidates = [centre]
        for direction in (math.inf, -math.inf):
            c = centre
            for _ in range(16):
                c = math.nextafter(c, direction)
                candidates.append(c)
        fits = sorted({c for c in candidates if all(rabs * c == v for rabs, v in obs)})
        if len(fits) != 1:
            sys.exit(f"layer {idx}: {len(fits)} widths fit its {len(obs)} draws")
        w.append(fits[0])
    return w, seed


def tables(w):
    x = [wi * TWO52 for wi in w]
    k = [math.floor(R / w[0]), 0] + [math.floor(x[i - 1] / x[i] * TWO52) for i in range(2, 256)]
    f = [1.0] + [math.exp(-0.5 * xi * xi) for xi in x[1:]]
    return k, f


class Stream:
    def __init__(self, seed):
        self.bitgen = np.random.PCG64(seed)
        self.buffer, self.pos = [], 0

    def u64(self):
        if self.pos == len(self.buffer):
            self.buffer, self.pos = [int(v) for v in self.bitgen.random_raw(4096)], 0
        self.pos += 1
        return self.buffer[self.pos - 1]

    def double(self):
        return (self.u64() >> 11) * (1.0 / 9007199254740992.0)


def standard_normal(s, w, k, f):
    while True:
        r = s.u64()
        idx = r & 0xFF
        r >>= 8
        rabs = (r >> 1) & 0x000FFFFFFFFFFFFF
        x = rabs * w[idx]
        if r & 1:
            x = -x
        if rabs < k[idx]:
            return x
        if idx == 0:
            while True:
                xx = -INV_R * math.log1p(-s.double())
                yy = -math.log1p(-s.double())
                if yy + yy > xx * xx:
                    return -(R + xx) if (rabs >> 8) & 1 else R + xx
        elif (f[idx - 1] - f[idx]) * s.double() + f[idx] < math.exp(-0.5 * x * x):
            return x


def fnv1a(values):
    h = 0xCBF29CE484222325
    for v in values:
        for byte in struct.pack("<d", v):
            h = ((h ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def main():
    w, seeds_read = read_w_off_numpy()
    k, f = tables(w)
    print(f"widths read off {seeds_read} seeded NumPy draws")
    records = []
    for seed in SEEDS:
        ours_stream = Stream(seed)
        ours = [standard_normal(ours_stream, w, k, f) for _ in range(DRAWS)]
        generator = np.random.Generator(np.random.PCG64(seed))
        numpy = [float(v) for v in generator.standard_normal(DRAWS)]
        if ours != numpy:
            first = next(i for i, (a, b) in enumerate(zip(ours, numpy)) if a != b)
            sys.exit(f"seed {seed}: draw {first} differs: {ours[first]!r} vs {numpy[first]!r}")
        next_raw = int(generator.bit_generator.random_raw())
        if next_raw != ours_stream.u64():
            sys.exit(f"seed {seed}: different numbers of raw draws consumed")
        records.append({"seed": seed, "first": numpy[:64], "draws": DRAWS,
                        "fnv1a_bits": f"{fnv1a(numpy):016x}", "next_raw": f"{next_raw:016x}"})
        print(f"seed {seed}: {DRAWS} draws identical to NumPy's")
    rows = lambda values: "\n".join(f"    0x{v:016x}," for v in values)
    TABLES.write_text(
        "// @generated by scripts/gen_numpy_ziggurat.py from NumPy "
        f"{np.__version__}; do not edit.\n"
        "//! NumPy's 256-layer ziggurat for the standard normal, as bit patterns.\n\n"
        "/// Layer widths w[i] (x = rabs·w[idx]).\n"
        f"pub(crate) const WIDTH_BITS: [u64; 256] = [\n{rows(bits(v) for v in w)}\n];\n\n"
        "/// Fast-path thresholds k[i] (accept when rabs < k[idx]).\n"
        f"pub(crate) const THRESHOLDS: [u64; 256] = [\n{rows(k)}\n];\n\n"
        "/// Wedge heights f[i] = exp(−x_i²/2), f[0] = 1.\n"
        f"pub(crate) const HEIGHT_BITS: [u64; 256] = [\n{rows(bits(v) for v in f)}\n];\n"
    )
    FIXTURE.parent.mkdir(parents=True, exist_ok=True)
    FIXTURE.write_text(json.dumps({"numpy": np.__version__, "seeds": records}, indent=1) + "\n")
    print(f"wrote {TABLES.relative_to(ROOT)} and {FIXTURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
