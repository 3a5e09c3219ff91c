"""What `snaps_alone` costs beside the critical-rate search it follows: for each scene
and direction, `critical_rates` (the baseline, measured in the same run), then
`snaps_alone` on its result, each as a first call (with its compilation: a chain
size's first call compiles, the other direction then shares its programs) and warm
(best of `--repeat`); also how many intervals have a band where the winner does not
snap alone.

Scenes: the shipped pair, four- and five-element chains over 0-1000 / 0-200 mm/s, and
the long quintic chains of benchmarks/_long_chain.py (N = 4, 16, 32, 64 by default, f_max
growing about as i^2, every element winning somewhere) over 0.04-400 mm/s (N = 64:
0.04-8 mm/s, `RATES`).

Run with the compilation cache off, so that a first call compiles as on a fresh
machine: `CHAINDIFF_CACHE_DIR=off python benchmarks/alone_cost.py [--sizes 4,16,32,64]
[--repeat 2] [--no-scenes]`. The N = 64 chain takes several minutes on 2 CPU cores.

Writes benchmarks/out/alone_cost.csv and alone_cost.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import chaindiff as cd  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _long_chain import long_chain  # noqa: E402
from _tables import write_tables  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENES = [
    ("configs/paper_two_element.yaml", (0.0, 1000.0)),
    ("configs/four_element.yaml", (0.0, 1000.0)),
    ("tests/data/five_element_designed.yaml", (0.0, 200.0)),
]
LONG_RATES = (0.04, 400.0)  # mm/s
# The 64-element chain's critical rates crowd below 12 mm/s (63 of them, a few tenths of
# a percent apart at the top), where `critical_rates` fails ("the critical-rate
# iteration between 9.66 and 11.75 mm/s did not converge", also with f_max as i^3 and a
# 96-rate sweep): it is measured over 0.04-8 mm/s, where it finds 24.
RATES = {64: (0.04, 8.0)}


def timed(fn, *args):
    """`fn(*args)` and its wall time (s)."""
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def measure(name: str, chain, solver, rates, repeat: int) -> list[dict]:
    """One row a direction: `critical_rates` and `snaps_alone`, first and warm."""
    rows = []
    for direction in ("extend", "contract"):
        try:
            result, crit_first = timed(cd.critical_rates, chain, direction, None, rates, solver)
        except cd.ChainDiffError as e:  # a search that fails is reported, not timed
            print(f"{name} {direction}: critical_rates failed: {e}", flush=True)
            continue
        crit_warm = min(timed(cd.critical_rates, chain, direction, None, rates, solver)[1] for _ in range(repeat))
        alone, alone_first = timed(cd.snaps_alone, chain, result, None, solver)
        alone_warm = min(timed(cd.snaps_alone, chain, result, None, solver)[1] for _ in range(repeat))
        rows.append(
            {
                "scene": name,
                "n": chain.n,
                "direction": direction,
                "rates": f"{rates[0]:g}-{rates[1]:g}",
                "intervals": len(result.intervals),
                "with_gap": sum(bool(a.note) for a in alone),
                "critical_first_s": crit_first,
                "critical_warm_s": crit_warm,
                "alone_first_s": alone_first,
                "alone_warm_s": alone_warm,
            }
        )
        print(
            f"{name} {direction}: critical {crit_first:.2f} / {crit_warm:.2f} s, "
            f"snaps_alone {alone_first:.2f} / {alone_warm:.2f} s",
            flush=True,
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="4,16,32,64", help="long chains' sizes, comma-separated")
    parser.add_argument("--repeat", type=int, default=2, help="warm calls, the best kept")
    parser.add_argument("--no-scenes", action="store_true", help="the long chains only")
    args = parser.parse_args()
    if os.environ.get("CHAINDIFF_CACHE_DIR", "") not in ("off", ""):
        print("note: the compilation cache is on; first calls may load compiled programs")
    rows = []
    for path, rates in [] if args.no_scenes else SCENES:
        scene = cd.load_scene(ROOT / path)
        rows += measure(Path(path).stem, scene.chain, scene.solver, rates, args.repeat)
    for n in (int(x) for x in args.sizes.split(",") if x):
        rows += measure(f"long_chain({n})", long_chain(n), cd.Solver(), RATES.get(n, LONG_RATES), args.repeat)
    caption = (
        "`snaps_alone` beside `critical_rates` (s, 2-core CPU unless said; first: the call with its compilation, "
        "for a chain size's first direction, the other direction sharing its programs; warm: best of "
        f"{args.repeat})"
    )
    columns = [
        ("scene", "{scene}"),
        ("N", "{n}"),
        ("direction", "{direction}"),
        ("rates (mm/s)", "{rates}"),
        ("intervals (with a gap)", "{intervals} ({with_gap})"),
        ("critical_rates, first", "{critical_first_s:.2f}"),
        ("critical_rates, warm", "{critical_warm_s:.2f}"),
        ("snaps_alone, first", "{alone_first_s:.2f}"),
        ("snaps_alone, warm", "{alone_warm_s:.2f}"),
    ]
    write_tables("alone_cost", rows, caption, columns)


if __name__ == "__main__":
    main()
