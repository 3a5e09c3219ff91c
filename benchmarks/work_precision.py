"""What accuracy costs in time: error against wall time of (a) one critical rate and
(b) a sweep of 1000 rates, for chaindiff's solvers and for scipy's solve_ivp with
events in a Python loop (the baseline a user would otherwise write), at the same
tolerances rtol = 1e-3 ... 1e-10 (atol = rtol / 100, mm), in the same run.

References: (a) the tri-linear pair's closed form (configs/paper_two_element.yaml) and,
for the quintic pair (paper_two_element_poly.yaml), a chaindiff solve at rtol 1e-13;
(b) crossing times of a chaindiff sweep at rtol 1e-13. Times are the minimum of
repeats after a warm-up (compilation reported apart). scipy's sweep is timed on 100
of the 1000 rates (its cost per rate does not depend on the batch) and scaled.

The slow-rate panel (`--slow`): a sweep of 40 rates log-spaced over 0.001-1 mm/s on
the quintic pair, where the stages are stiff (they last about 4 to 4000 s against a
relaxation time c / k0 of 0.03-0.05 s): chaindiff's default `auto` (Tsit5, and
Kvaerno5 for the rates that reach Tsit5's step budget), Tsit5 with a budget of 10^6
steps, and Kvaerno5, against scipy's LSODA and Radau in a loop; crossing times against
Radau at rtol 1e-12.

    python benchmarks/work_precision.py [--quick] [--slow]

Writes benchmarks/out/work_precision.csv and work_precision.png (with `--slow`,
work_precision_slow.csv and work_precision_slow.png).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import NumpyChain  # noqa: E402

import chaindiff as cd  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out"
CHAINDIFF = ("tsit5", "dopri5", "dopri8", "kvaerno5")
SCIPY = ("RK45", "DOP853", "LSODA")


def best_of(fn, repeats=3):
    t0 = time.perf_counter()
    value = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = first
    for _ in range(repeats):
        t0 = time.perf_counter()
        value = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return value, best, max(first - best, 0.0)


def main(quick: bool):
    OUT.mkdir(parents=True, exist_ok=True)
    rtols = [1e-3, 1e-5, 1e-7, 1e-9] if quick else [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10]
    n_rates = 200 if quick else 1000
    n_scipy = 20 if quick else 100
    tight = cd.Solver(name="tsit5", rtol=1e-13, atol=1e-15)
    cases = []
    tri = cd.load_scene(ROOT / "configs/paper_two_element.yaml").chain
    cases.append(("trilinear", tri, cd.two_element_closed_form(tri, +1)["transcendental"]))
    poly = cd.load_scene(ROOT / "configs/paper_two_element_poly.yaml").chain
    v_poly = cd.critical_rates(poly).critical_rates[0]
    cases.append(
        ("quintic", poly, float(cd.critical_rate(poly, (0.97 * v_poly, 1.03 * v_poly), 1, 2, "extend", solver=tight)))
    )
    rows = []
    for name, chain, v_ref in cases:
        bracket = (0.97 * v_ref, 1.03 * v_ref)
        rates = np.geomspace(1.0, 100.0, n_rates)
        ref_sweep = cd.sweep(chain, rates, solver=tight, progress=False).time
        base = NumpyChain(chain)
        sub = np.arange(0, n_rates, n_rates // n_scipy)
        for solver_name in CHAINDIFF:
            for rtol in rtols:
                solver = cd.Solver(name=solver_name, rtol=rtol, atol=rtol * 1e-2, max_steps=100_000)
                v, t_one, c_one = best_of(
                    lambda s=solver, c=chain, b=bracket: cd.critical_rate(c, b, 1, 2, "extend", solver=s)
                )
                res, t_sweep, c_sweep = best_of(
                    lambda s=solver, c=chain, r=rates: cd.sweep(c, r, solver=s, progress=False).time, repeats=2
                )
                rows.append(
                    dict(
                        law=name,
                        tool="chaindiff",
                        method=solver_name,
                        rtol=rtol,
                        critical_error=abs(float(v) / v_ref - 1),
                        critical_s=t_one,
                        critical_compile_s=c_one,
                        sweep_error=float(np.max(np.abs(res / ref_sweep - 1))),
                        sweep_s=t_sweep,
                        sweep_compile_s=c_sweep,
                    )
                )
                print(_line(rows[-1]), flush=True)
        for method in SCIPY:
            for rtol in rtols:
                t0 = time.perf_counter()
                v = base.critical_rate(0, 1, bracket, method, rtol, rtol * 1e-2)
                t_one = time.perf_counter() - t0
                t0 = time.perf_counter()
                times = np.array([base.first_crossing(r, method, rtol, rtol * 1e-2)[1] for r in rates[sub]])
                t_sweep = (time.perf_counter() - t0) * n_rates / sub.size
                rows.append(
                    dict(
                        law=name,
                        tool="scipy",
                        method=method,
                        rtol=rtol,
                        critical_error=abs(v / v_ref - 1),
                        critical_s=t_one,
                        critical_compile_s=0.0,
                        sweep_error=float(np.nanmax(np.abs(times / ref_sweep[sub] - 1))),
                        sweep_s=t_sweep,
                        sweep_compile_s=0.0,
                    )
                )
                print(_line(rows[-1]), flush=True)
    with open(OUT / "work_precision.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot(rows, n_rates)
    print(f"wrote {OUT / 'work_precision.csv'} and .png")


def _line(r):
    return (
        f"{r['law']:9s} {r['tool']:9s} {r['method']:8s} rtol={r['rtol']:.0e}  critical: err {r['critical_error']:.1e} "
        f"in {r['critical_s'] * 1e3:8.2f} ms | sweep: err {r['sweep_error']:.1e} in {r['sweep_s'] * 1e3:9.1f} ms"
    )


def plot(rows, n_rates):
    laws = sorted({r["law"] for r in rows}, reverse=True)
    fig, axes = plt.subplots(2, len(laws), figsize=(6 * len(laws), 9), squeeze=False)
    for j, law in enumerate(laws):
        for i, (key, t_key, title) in enumerate(
            [
                ("critical_error", "critical_s", "one critical rate"),
                ("sweep_error", "sweep_s", f"sweep of {n_rates} rates"),
            ]
        ):
            ax = axes[i, j]
            for tool, method in sorted({(r["tool"], r["method"]) for r in rows}):
                sel = [r for r in rows if r["law"] == law and r["tool"] == tool and r["method"] == method]
                style = "o-" if tool == "chaindiff" else "s--"
                ax.loglog(
                    [r[t_key] for r in sel], [max(r[key], 1e-16) for r in sel], style, label=f"{tool} {method}", ms=4
                )
            ax.set_title(f"{law} pair: {title}")
            ax.set_xlabel("wall time (s, after compilation)")
            ax.set_ylabel("relative error")
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "work_precision.png", dpi=110)


def slow_panel(quick: bool):
    """Work against precision of a sweep at slow (stiff) rates: see the docstring."""
    OUT.mkdir(parents=True, exist_ok=True)
    rtols = [1e-4, 1e-7, 1e-10] if quick else [1e-4, 1e-6, 1e-8, 1e-10]
    chain = cd.load_scene(ROOT / "configs/paper_two_element_poly.yaml").chain
    rates = np.geomspace(1e-3, 1.0, 40)
    base = NumpyChain(chain)
    ref = np.array([base.first_crossing(v, "Radau", 1e-12, 1e-14)[1] for v in rates])
    rows = []

    def add(tool, method, rtol, times, seconds, compile_s=0.0):
        ok = np.isfinite(times)
        err = float(np.max(np.abs(times[ok] / ref[ok] - 1))) if ok.any() else np.nan
        rows.append(
            dict(tool=tool, method=method, rtol=rtol, failed=int((~ok).sum()), sweep_error=err, sweep_s=seconds,
                 compile_s=compile_s)
        )  # fmt: skip
        r = rows[-1]
        print(
            f"slow {tool:9s} {method:8s} rtol={rtol:.0e}: err {err:.1e} in {seconds:8.3f} s "
            f"({r['failed']} of {rates.size} failed)",
            flush=True,
        )

    for method, max_steps in (("auto", 16384), ("tsit5", 1_000_000), ("kvaerno5", 16384)):
        for rtol in rtols:
            solver = cd.Solver(name=method, rtol=rtol, atol=rtol * 1e-2, max_steps=max_steps)

            def run(s=solver):
                swept = cd.sweep(chain, rates, solver=s, progress=False)
                return np.where(swept.ok, swept.time, np.nan)

            times, seconds, compile_s = best_of(run, repeats=1)
            add("chaindiff", method, rtol, times, seconds, compile_s)
    for method in ("LSODA", "Radau"):
        for rtol in rtols:
            t0 = time.perf_counter()
            times = np.array([base.first_crossing(v, method, rtol, rtol * 1e-2)[1] for v in rates])
            add("scipy", method, rtol, times, time.perf_counter() - t0)
    with open(OUT / "work_precision_slow.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for tool, method in sorted({(r["tool"], r["method"]) for r in rows}):
        sel = [r for r in rows if r["tool"] == tool and r["method"] == method and not r["failed"]]
        style = "o-" if tool == "chaindiff" else "s--"
        ax.loglog([r["sweep_s"] for r in sel], [max(r["sweep_error"], 1e-16) for r in sel], style,
                  label=f"{tool} {method}", ms=4)  # fmt: skip
    ax.set_title(f"quintic pair: sweep of {rates.size} slow rates (0.001-1 mm/s)")
    ax.set_xlabel("wall time (s, after compilation)")
    ax.set_ylabel("relative error of the crossing time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "work_precision_slow.png", dpi=110)
    print(f"wrote {OUT / 'work_precision_slow.csv'} and .png")


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--slow", action="store_true", help="the slow-rate panel only")
    args = parser.parse_args()
    slow_panel(args.quick) if args.slow else main(args.quick)
