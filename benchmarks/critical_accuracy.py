"""Accuracy against cost of one critical rate: the paper's tri-linear pair (error
against the closed form) and its quintic counterpart (error against an rtol = 1e-13
solve), for a few solvers and tolerances.

Compile time is reported apart; run time is the minimum of repeats after a warm-up.
Writes benchmarks/out/critical_accuracy.csv and .png.

    python benchmarks/critical_accuracy.py
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import chaindiff as cd  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out"
SOLVERS = ["tsit5", "dopri5", "dopri8"]
RTOLS = [1e-6, 1e-8, 1e-10, 1e-11, 1e-12]
REPEATS = 3


def timed(fn):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        value = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return float(value), first - best, best


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    cases = []
    tri = cd.load_scene(ROOT / "configs/paper_two_element.yaml").chain
    cases.append(("trilinear", tri, cd.two_element_closed_form(tri, +1)["transcendental"]))
    poly = cd.load_scene(ROOT / "configs/paper_two_element_poly.yaml").chain
    ref = float(cd.critical_rate(poly, (28.0, 31.0), 0, 1, +1, solver=cd.Solver(rtol=1e-13, atol=1e-15)))
    cases.append(("quintic", poly, ref))
    rows = []
    for name, chain, reference in cases:
        bracket = (0.97 * reference, 1.03 * reference)
        for solver_name in SOLVERS:
            for rtol in RTOLS:
                solver = cd.Solver(name=solver_name, rtol=rtol, atol=rtol * 1e-2)
                value, compile_s, run_s = timed(
                    lambda c=chain, b=bracket, s=solver: cd.critical_rate(c, b, 0, 1, +1, solver=s)
                )
                err = abs(value / reference - 1)
                rows.append(
                    dict(
                        law=name,
                        solver=solver_name,
                        rtol=rtol,
                        rate=value,
                        rel_error=err,
                        run_s=run_s,
                        compile_s=compile_s,
                    )
                )
                print(
                    f"{name:9s} {solver_name:7s} rtol={rtol:.0e}  v_c={value:.12f}  err={err:.2e}  run={run_s * 1e3:7.2f} ms  compile={compile_s:5.2f} s"
                )
    with open(OUT / "critical_accuracy.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, (name, _, _) in zip(axes, cases):
        for solver_name in SOLVERS:
            sel = [r for r in rows if r["law"] == name and r["solver"] == solver_name]
            ax.loglog([r["run_s"] for r in sel], [max(r["rel_error"], 1e-16) for r in sel], "o-", label=solver_name)
        ax.set_title(f"{name} pair: one critical rate")
        ax.set_xlabel("run time (s, after compilation)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("relative error of $v_c$")
    axes[0].legend()
    fig.savefig(OUT / "critical_accuracy.png", dpi=120, bbox_inches="tight")
    print(f"wrote {OUT / 'critical_accuracy.csv'} and .png")


if __name__ == "__main__":
    main()
