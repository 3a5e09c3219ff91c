"""Does a curved beam's law scale exactly with its width? It must: the width b enters
the rod model only through E b t^3 / 12 and E b t, so every equilibrium shape is the
same and every force scales with b (docs/beams.md, "The element"). That makes it an
exact reference for the path's own decisions: where the law is not proportional to b,
something other than the physics chose it.

The profile is demo 6's fourth beam as a design run had moved it (span 80 mm, apex
3.0505 mm, PLA, two beams, thickness 0.45294 / 0.43230 / t_3 mm clamp to midpoint),
with t_3 = t_1 + `delta`: mirror-symmetric along the half beam at delta = 0 (a
pitchfork: the path has two kinks) and just off it otherwise (an imperfect
pitchfork). For each delta the law is computed at widths 3.5616 mm x (1 + k 1e-4),
k = 0..10, and compared with the law at k = 0 divided by the width ratio: the largest
change of e_min (mm), of f_min / b and f_max / b (relative), and of any node's e (mm).

Run: `python benchmarks/beam_width_scaling.py [--deltas 0,1e-6,...]` (mm; default
`DELTAS`). Writes benchmarks/out/beam_width_scaling.csv and .md. Takes about 2 minutes
on 2 CPU cores for six offsets (the law compiles once).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _tables import write_tables  # noqa: E402

from chaindiff._beam import BeamGeometry  # noqa: E402
from chaindiff._laws import CurvedBeam  # noqa: E402

SPAN, APEX, WIDTH, MODULUS = 80.0, 3.05054064466366, 3.5615990995054645, 3500.0  # mm, MPa (PLA)
T1, T2 = 0.45294216417441574, 0.4322990925306497  # mm
DELTAS = (0.0, 1e-6, 1e-5, 1.0754e-4, 1e-3, 1e-2)  # mm: t_3 - t_1 (1.0754e-4: the design run's)
SCALES = 1.0 + 1e-4 * np.arange(11)


def law(delta: float, scale: float):
    """The law's nodes e (mm), forces divided by `scale`, and its extrema (the forces
    divided by `scale`)."""
    beam = CurvedBeam.of(BeamGeometry(SPAN, APEX, [T1, T2, T1 + delta], WIDTH * scale, MODULUS, beams=2))
    ext = beam.extrema()
    return (
        np.asarray(beam.e),
        np.asarray(beam.f) / scale,
        float(ext.eps_min),
        float(ext.f_min) / scale,
        float(ext.f_max) / scale,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--deltas", default=",".join(f"{d:g}" for d in DELTAS), help="t_3 - t_1 (mm), comma-separated")
    deltas = [float(x) for x in parser.parse_args().deltas.split(",") if x]
    rows = []
    for delta in deltas:
        laws = [law(delta, s) for s in SCALES]
        e0, _, emin0, fmin0, fmax0 = laws[0]
        rows.append(
            {
                "delta_mm": delta,
                "e_min_mm": emin0,
                "f_min_N": fmin0,
                "e_min_change_mm": max(abs(x[2] - emin0) for x in laws),
                "f_min_change": max(abs(x[3] - fmin0) for x in laws) / abs(fmin0),
                "f_max_change": max(abs(x[4] - fmax0) for x in laws) / abs(fmax0),
                "node_e_change_mm": max(float(np.max(np.abs(x[0] - e0))) for x in laws),
                "distinct_f_min": len({round(x[3], 5) for x in laws}),
            }
        )
        print(rows[-1], flush=True)
    caption = (
        "A curved beam's law at widths 1 to 1.001 times 3.5616 mm (11 widths), forces divided by the width "
        "ratio, against the first: the largest changes (exact scaling: 0 to rounding). t_3 - t_1 = delta."
    )
    write_tables(
        "beam_width_scaling",
        rows,
        caption,
        [
            ("delta (mm)", "{delta_mm:g}"),
            ("e_min (mm)", "{e_min_mm:.5f}"),
            ("f_min (N)", "{f_min_N:.5f}"),
            ("e_min change (mm)", "{e_min_change_mm:.2e}"),
            ("f_min / b change", "{f_min_change:.2e}"),
            ("f_max / b change", "{f_max_change:.2e}"),
            ("node e change (mm)", "{node_e_change_mm:.2e}"),
            ("distinct f_min / b (of 11)", "{distinct_f_min}"),
        ],
    )


if __name__ == "__main__":
    main()
