"""Sweep throughput: rates classified per second by `chaindiff.sweep` against a Python
loop of scipy solve_ivp (DOP853, RK45) with a terminal event, in the same run.

Chains: quintic laws (`polynomial_with_extrema`) with N = 2, 4, 16 elements of graded
strength; extension stages from rest; rates log-spaced over the default motor range
1-100 mm/s. scipy runs at rtol = 1e-8, atol = 1e-10. Accuracy is the largest
relative error of the crossing time against a tight chaindiff reference (rtol 1e-12)
on a common subset of rates; chaindiff's tolerance is tightened from 1e-7 until its
error is no worse than either scipy method's, so every ratio is quoted at equal (or
better) accuracy. scipy is timed on a subset of rates (its per-rate cost does not
depend on the batch); chaindiff's compile time is reported apart.

chaindiff runs two ways, both on every core: in worker processes (`chaindiff.Workers`,
one per core, each pinned to its core: the headline number), and in this process, as
`sweep` runs by default (one XLA device, its batches on one thread per core;
--host-devices for one XLA host device per core instead, set through XLA_FLAGS). On a
GPU (or any non-CPU default backend) there are no workers and the in-process path is
the headline. scipy's loop uses one core, as a user's loop would.

    python benchmarks/sweep_throughput.py [--quick] [--host-devices]

Writes benchmarks/out/sweep_throughput.csv.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import os
import sys
import time
from pathlib import Path

if __name__ == "__main__" and "--host-devices" in sys.argv:
    # one XLA host device per core, each running its share of every batch
    os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import NumpyChain  # noqa: E402

import chaindiff as cd  # noqa: E402

OUT = Path(__file__).resolve().parent / "out"
RTOL, ATOL = 1e-8, 1e-10


def graded_chain(n: int) -> cd.Chain:
    """n quintic elements, f_max rising from 0.30 N with growing gaps (docs/model.md's
    quasi-steady design rule), |f_min| = f_max, eps_max = 2 mm, eps_min = 6 mm."""
    f = 0.30 + 0.02 * np.arange(n) + 0.004 * np.arange(n) ** 2
    return cd.Chain([cd.polynomial_with_extrema(2.0, fi, 6.0, -fi) for fi in f], 0.015)


def time_sweep(chain, rates, solver, chunk, workers=None):
    """Best of two sweeps of `rates` (s), and the compile time: a first sweep of one
    chunk per worker (or one chunk), less its share of the best time."""
    warm = chunk * (workers.count if workers is not None else 1)
    t0 = time.perf_counter()
    cd.sweep(chain, rates[:warm], solver=solver, chunk=chunk, progress=False, workers=workers)
    first = time.perf_counter() - t0
    best, result = np.inf, None
    for _ in range(2):
        t0 = time.perf_counter()
        result = cd.sweep(chain, rates, solver=solver, chunk=chunk, progress=False, workers=workers)
        best = min(best, time.perf_counter() - t0)
    share = best * min(warm, rates.size) / rates.size
    return result, best, max(first - share, 0.0)


def main(quick: bool = False):
    OUT.mkdir(parents=True, exist_ok=True)
    # Workers are a CPU device's answer; on a GPU the in-process path is the headline.
    cpu = jax.default_backend() == "cpu"
    with cd.Workers() if cpu else contextlib.nullcontext() as workers:
        rows = measure(quick, workers)
    with open(OUT / "sweep_throughput.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(
        f"wrote {OUT / 'sweep_throughput.csv'} ({os.cpu_count()} CPUs, {jax.devices()[0].platform}, "
        f"{len(jax.devices())} device(s) in process"
        + (f", {workers.count} workers, pinned: {workers.pinned})" if workers else ", no workers)")
    )


def measure(quick, workers):
    sizes = (1000,) if quick else (1000, 10000)
    elements = (2, 4) if quick else (2, 4, 16)
    subset = 40 if quick else 120
    tight = cd.Solver(name="tsit5", rtol=1e-12, atol=1e-14)
    rows = []
    for n in elements:
        chain = graded_chain(n)
        base = NumpyChain(chain)
        probe = np.geomspace(1.0, 100.0, subset)
        reference = cd.sweep(chain, probe, solver=tight, progress=False)
        t_sp = {}
        err_sp = {}
        for method in ("DOP853", "RK45"):
            t0 = time.perf_counter()
            times = np.array([base.first_crossing(v, method, RTOL, ATOL)[1] for v in probe])
            t_sp[method] = (time.perf_counter() - t0) / probe.size
            err_sp[method] = float(np.nanmax(np.abs(times / reference.time - 1)))
        for rtol in (1e-7, 3e-8, 1e-8, 3e-9, 1e-9, 3e-10, 1e-10, 3e-11):
            solver = cd.Solver(name="tsit5", rtol=rtol, atol=rtol * 1e-2)
            check = cd.sweep(chain, probe, solver=solver, progress=False)
            err_cd = float(np.max(np.abs(check.time / reference.time - 1)))
            if err_cd <= min(err_sp.values()):  # no worse than either scipy method
                break
        for m in sizes:
            rates = np.geomspace(1.0, 100.0, m)
            chunk = min(cd.default_chunk(chain.state_size, m), m)
            timed = time_sweep(chain, rates, solver, chunk, workers) if workers else None
            here, here_s, here_compile_s = time_sweep(chain, rates, solver, chunk)
            result, run_s, compile_s = timed or (here, here_s, here_compile_s)
            assert result.ok.all() and np.array_equal(result.element, here.element)
            row = dict(
                n=n,
                rates=m,
                chaindiff_rtol=solver.rtol,
                chaindiff_s=run_s,
                chaindiff_rates_per_s=m / run_s,
                compile_s=compile_s,
                in_process_rates_per_s=m / here_s,
                in_process_compile_s=here_compile_s,
                chaindiff_err=err_cd,
                dop853_rates_per_s=1 / t_sp["DOP853"],
                dop853_err=err_sp["DOP853"],
                rk45_rates_per_s=1 / t_sp["RK45"],
                rk45_err=err_sp["RK45"],
                speedup_vs_dop853=t_sp["DOP853"] * m / run_s,
                speedup_vs_rk45=t_sp["RK45"] * m / run_s,
                in_process_speedup_vs_dop853=t_sp["DOP853"] * m / here_s,
            )
            rows.append(row)
            print(
                f"N={n:2d} rates={m:5d}: chaindiff {m / run_s:9.0f} rates/s (rtol {solver.rtol:.0e}, err {err_cd:.1e}, "
                f"compile {compile_s:.1f} s; in process {m / here_s:.0f}/s x{row['in_process_speedup_vs_dop853']:.0f}) | "
                f"DOP853 {1 / t_sp['DOP853']:6.0f}/s (err {err_sp['DOP853']:.1e}) x{row['speedup_vs_dop853']:.0f} | "
                f"RK45 {1 / t_sp['RK45']:6.0f}/s (err {err_sp['RK45']:.1e}) x{row['speedup_vs_rk45']:.0f}",
                flush=True,
            )
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="N = 2, 4 and 1000 rates only")
    parser.add_argument(
        "--host-devices", action="store_true", help="split every batch over one XLA host device per core"
    )
    main(parser.parse_args().quick)
