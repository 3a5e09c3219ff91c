"""What `snaps_alone` costs beside the critical-rate search it follows: for each scene
and direction, `critical_rates` over 0-1000 mm/s (the baseline, measured in the same
run), then `snaps_alone` on its result, first call (with its compilation) and warm
(best of 3); also how many intervals have a band where the winner does not snap alone.
Run with the compilation cache off, so that a first call compiles as on a fresh
machine: `CHAINDIFF_CACHE_DIR=off python benchmarks/alone_cost.py`.

Writes benchmarks/out/alone_cost.csv and alone_cost.md.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import chaindiff as cd  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _tables import write_tables  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENES = ["configs/paper_two_element.yaml", "configs/four_element.yaml", "tests/data/five_element_designed.yaml"]


def timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def main() -> None:
    if os.environ.get("CHAINDIFF_CACHE_DIR", "") not in ("off", ""):
        print("note: the compilation cache is on; first calls may load compiled programs")
    rows = []
    for path in SCENES:
        scene = cd.load_scene(ROOT / path)
        for direction in ("extend", "contract"):
            result, t_crit = timed(cd.critical_rates, scene.chain, direction, None, (0.0, 1000.0), scene.solver)
            alone, t_first = timed(cd.snaps_alone, scene.chain, result, None, scene.solver)
            warm = min(timed(cd.snaps_alone, scene.chain, result, None, scene.solver)[1] for _ in range(3))
            rows.append(
                {
                    "scene": Path(path).stem,
                    "n": scene.chain.n,
                    "direction": direction,
                    "intervals": len(result.intervals),
                    "with_gap": sum(bool(a.note) for a in alone),
                    "critical_s": t_crit,
                    "alone_first_s": t_first,
                    "alone_warm_s": warm,
                }
            )
    caption = (
        "`snaps_alone` beside `critical_rates` (s; first calls include compilation, which the scenes of one "
        "chain size share; warm: best of 3)"
    )
    columns = [
        ("scene", "{scene}"),
        ("N", "{n}"),
        ("direction", "{direction}"),
        ("intervals (with a gap)", "{intervals} ({with_gap})"),
        ("critical_rates", "{critical_s:.2f}"),
        ("snaps_alone, first", "{alone_first_s:.2f}"),
        ("snaps_alone, warm", "{alone_warm_s:.2f}"),
    ]
    write_tables("alone_cost", rows, caption, columns)


if __name__ == "__main__":
    main()
