"""The six-element atlas's rate on this machine, to project the whole of it: K processes
side by side (one per core, each pinned to it), each exploring and replaying a share of
the extension orders of `configs/six_element.yaml` as one process of
`chaindiff._atlas.distributed_atlas` would (`atlas(..., share=...)`), with a table each.

Each process runs two shares of SHARES: the first pays the compilation, the second
runs warm. Cycles per second = the cycles of the second shares of all processes over
the longest of their times; the projection for all (6!)^2 = 518 400 cycles on K
processes adds one compilation and the extension tree, which every process explores.

    python benchmarks/atlas_scale.py [--processes K] [--shares S]

Writes benchmarks/out/atlas_scale.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from math import factorial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "configs" / "six_element.yaml"
OUT = Path(__file__).resolve().parent / "out"

WORKER = """
import json, sys, time
t0 = time.perf_counter()
import jax
jax.config.update("jax_enable_x64", True)
import chaindiff as cd
from chaindiff._atlas import atlas
scene = cd.load_scene(sys.argv[1])
index, count, shares, folder = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
times, cycles = [], []
for round in range(2):
    share = index + round * count
    t = time.perf_counter()
    a = atlas(scene.chain, scene.motor, table=f"{folder}/part{share}.csv.gz", share=(share, shares))
    times.append(time.perf_counter() - t)
    cycles.append(len(a.cycles))
print(json.dumps({"times": times, "cycles": cycles, "achievable": len(a.achievable), "wall": time.perf_counter() - t0}))
"""


def main(processes: int, shares: int) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    cores = sorted(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        procs = [
            subprocess.Popen(
                [
                    "taskset",
                    "-c",
                    str(cores[k % len(cores)]),
                    sys.executable,
                    "-c",
                    WORKER,
                    str(SCENE),
                    str(k),
                    str(processes),
                    str(shares),
                    folder,
                ],
                stdout=subprocess.PIPE,
                text=True,
                env={**os.environ, "CHAINDIFF_CACHE_DIR": "off"},
            )  # fmt: skip
            for k in range(processes)
        ]
        results = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
        wall = time.perf_counter() - t0
    warm_cycles = sum(r["cycles"][1] for r in results)
    warm_time = max(r["times"][1] for r in results)
    rate = warm_cycles / warm_time
    cold = max(r["times"][0] for r in results) - warm_time  # compilation and the tree, once
    total = factorial(6) ** 2
    projected = cold + total / rate
    lines = [
        f"Six-element atlas (configs/six_element.yaml), {processes} processes pinned to {len(cores)} cores, "
        f"shares of 1/{shares} of the extension orders, one run:",
        "",
        "| | |",
        "|---|---|",
        f"| cycles in the warm shares | {warm_cycles} in {warm_time:.1f} s |",
        f"| rate | {rate:.0f} cycles/s on {processes} processes |",
        f"| first share's excess (compilation, extension tree) | {cold:.1f} s |",
        f"| projected, all {total} cycles | {projected / 60:.0f} min ({projected / 3600:.1f} h) |",
        f"| achievable in the shares run | {sum(r['achievable'] for r in results)} (last round) |",
        f"| whole run | {wall:.1f} s |",
    ]
    (OUT / "atlas_scale.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--shares", type=int, default=240, help="each share is every S-th extension order")
    args = parser.parse_args()
    main(args.processes, args.shares)
