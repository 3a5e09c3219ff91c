"""Writes `cyclic_export.csv` beside this file: a test machine's export of three loading
cycles of one element, from a known quintic and a known noise, so that a fit of it has
a reference (tests/test_measured.py, tests/test_fit.py). Run it from anywhere:
`python tests/data/make_cyclic_export.py`; it writes the same bytes every time.

- The law: F(e) = 0.45 e - 0.1104 e^2 - 0.001331 e^3 - 0.0002315 e^4 + 0.0001881 e^5
  (N, mm): f_max 0.450 N at 2.000 mm, f_min -0.399 N at 5.999 mm.
- The stroke: 0 -> 8 mm -> 0 at 1 mm/s, sampled every 0.2 s (0.2 mm), three times; at
  each top the machine dwells for three more samples, its extension reading jittering
  by up to 3 um (`JITTER`), far below the 0.16 mm (2 % of the stroke) that counts as a
  reversal.
- The noise: the load reading is F(e) + (-1)^j SIGMA at row j, SIGMA = 2 mN: its RMS
  is exactly SIGMA, and it alternates faster than any quintic can follow.
- The layout: four metadata lines, a header (Time;Extension;Load), a units row,
  semicolons, load in kN to 7 significant digits (rounded by at most 5e-7 of it:
  5e-7 N at the largest load, 1.07 N), extension to 0.1 um.
"""

from pathlib import Path

import numpy as np

LAW = [0.0, 0.45, -0.1104, -0.001331, -0.0002315, 0.0001881]
SIGMA = 0.002  # N
STROKE, STEP, CYCLES = 8.0, 0.2, 3  # mm, mm, count
JITTER = [-0.003, 0.002, -0.001]  # mm: the readings after the top, as the machine dwells


def extension() -> np.ndarray:
    """The extension column (mm): 0, then CYCLES times up to STROKE, dwell, down to 0."""
    up = np.linspace(0.0, STROKE, round(STROKE / STEP) + 1)
    cycle = np.concatenate([up[1:], STROKE + np.asarray(JITTER), up[::-1][1:]])
    return np.concatenate([[0.0], np.tile(cycle, CYCLES)])


def main() -> Path:
    e = extension()
    force = np.polynomial.polynomial.polyval(e, LAW) + SIGMA * (-1.0) ** np.arange(e.size)
    lines = [
        "Test machine export;cyclic tensile test",
        "Specimen;B7 (curved beam, 0.6 mm)",
        "Test speed;1;mm/s",
        f"Cycles;{CYCLES}",
        "Time;Extension;Load",
        "s;mm;kN",
    ]
    lines += [f"{0.2 * j:.1f};{x:.4f};{f / 1000:.6e}" for j, (x, f) in enumerate(zip(e, force))]
    path = Path(__file__).with_name("cyclic_export.csv")
    path.write_text("\n".join(lines) + "\n")
    return path


if __name__ == "__main__":
    print(main())
