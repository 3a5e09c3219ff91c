"""The wide sweep a researcher runs first: `chaindiff sweep configs/four_element.yaml
--rates 1:500:20000 --log` as a whole process (import, compilation, the sweep, the
files), with an empty compilation cache and again with it filled (the median of five runs), in this process's
devices and in `--workers 0`, against a Python loop of scipy's LSODA (rtol 1e-8, atol
1e-10, a terminal event) on the same chain, in the same run.

LSODA is timed on every 100th of the 20 000 rates and scaled (its cost per rate does
not depend on the batch). Accuracy: crossing times of both against a chaindiff sweep
at rtol 1e-13 on those 200 rates (the CSV keeps 9 digits of a time).

    pip install -e '.[bench]'
    python benchmarks/wide_sweep.py

Writes benchmarks/out/wide_sweep.csv and wide_sweep.md.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import NumpyChain  # noqa: E402
from _tables import write_tables  # noqa: E402

import chaindiff as cd  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "configs" / "four_element.yaml"
LO, HI, COUNT, EVERY = 1.0, 500.0, 20_000, 100
WARM_RUNS = 5  # the warm whole process is a few seconds: its median of five


def whole_process(cache: Path, out: Path, workers: bool) -> tuple[float, np.ndarray]:
    """Wall time (s) of one `chaindiff sweep` process and its crossing times (s)."""
    env = dict(os.environ, CHAINDIFF_CACHE_DIR=str(cache))
    cmd = [sys.executable, "-m", "chaindiff", "sweep", str(SCENE), "--rates", f"{LO}:{HI}:{COUNT}", "--log"]
    cmd += ["--out", str(out), "--json"] + (["--workers", "0"] if workers else [])
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    with open(out / "sweep_extend.csv") as f:
        times = np.array(
            [float(row["time_s"]) for row in csv.DictReader(line for line in f if not line.startswith("#"))]
        )
    return wall, times


def main():
    chain = cd.load_scene(SCENE).chain
    rates = np.geomspace(LO, HI, COUNT)
    pick = np.arange(0, COUNT, EVERY)
    sub = rates[pick]
    tight = cd.sweep(chain, sub, solver=cd.Solver(name="tsit5", rtol=1e-13, atol=1e-15), progress=False).time

    base = NumpyChain(chain)
    t0 = time.perf_counter()
    lsoda = np.array([base.first_crossing(v, "LSODA", 1e-8, 1e-10)[1] for v in sub])
    lsoda_s = (time.perf_counter() - t0) * COUNT / sub.size
    lsoda_err = float(np.max(np.abs(lsoda / tight - 1)))

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (False, True):
            cache = Path(tmp) / f"cache_{workers}"
            for run, repeat in (("cold", 1), ("warm", WARM_RUNS)):
                walls = []
                for k in range(repeat):
                    wall, times = whole_process(cache, Path(tmp) / f"out_{workers}_{run}_{k}", workers)
                    walls.append(wall)
                wall = float(np.median(walls))
                err = float(np.max(np.abs(times[pick] / tight - 1)))
                rows.append(
                    dict(
                        path="2 workers" if workers else "in process",
                        cache=run,
                        wall_s=wall,
                        wall_range=f"{min(walls):.2f}-{max(walls):.2f}",
                        rates_per_s=COUNT / wall,
                        x_lsoda=lsoda_s / wall,
                        max_rel_err=err,
                    )
                )
                print(rows[-1], flush=True)
    caption = (
        f"{COUNT} rates log-spaced over {LO:g}-{HI:g} mm/s, {SCENE.name}, whole process; scipy LSODA loop "
        f"(rtol 1e-8) {lsoda_s:.1f} s for all of them (timed on {sub.size}), max rel. error {lsoda_err:.1e}"
    )
    columns = [
        ("chaindiff", "{path}"),
        ("cache", "{cache}"),
        ("wall (s), median", "{wall_s:.2f}"),
        ("range (s)", "{wall_range}"),
        ("rates/s", "{rates_per_s:.0f}"),
        ("x LSODA loop", "{x_lsoda:.1f}"),
        ("max rel. error", "{max_rel_err:.1e}"),
    ]
    write_tables("wide_sweep", rows, caption, columns)


if __name__ == "__main__":
    main()
