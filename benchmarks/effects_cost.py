"""What each effect costs: the same sweep (256 extension rates from rest, one
compiled vmapped call) on the bare four-element chain of configs/four_element.yaml
and on that chain declaring one effect at a time. The bare row is the baseline,
measured in the same run. Also the state size and the number of equations in the
compiled vector field (jaxpr equations), which show that an undeclared effect adds
nothing. Times are minima of repeats after compilation (compile time apart).
Writes benchmarks/out/effects_cost.csv.

    python benchmarks/effects_cost.py
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import chaindiff as cd  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out"
RATES = np.geomspace(1.0, 100.0, 256)


def variants() -> dict[str, cd.Chain]:
    base = cd.load_scene(ROOT / "configs" / "four_element.yaml").chain
    laws = [base.law(i) for i in range(base.n)]
    c = base.damping
    stiff = [1.5 * max(law.spinodal_stiffness() for law in laws)] * len(laws)  # stiff regime
    soft = [0.5 * law.spinodal_stiffness() for law in laws]  # fold regime
    return {
        "bare": cd.Chain(laws, c),
        "cart masses 0.01 kg": cd.Chain(laws, c, masses=0.01),
        "material damping 0.1 c": cd.Chain([cd.Element(law, material_damping=0.1 * float(c[0])) for law in laws], c),
        "series springs (stiff)": cd.Chain([cd.Element(law, series_spring=k) for law, k in zip(laws, stiff)], c),
        "series springs (fold)": cd.Chain([cd.Element(law, series_spring=k) for law, k in zip(laws, soft)], c),
    }


def measure(name: str, chain: cd.Chain, repeats: int = 3) -> dict:
    t0 = time.perf_counter()
    first = cd.sweep(chain, RATES, "extend", progress=False)
    compile_and_run = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = cd.sweep(chain, RATES, "extend", progress=False)
        best = min(best, time.perf_counter() - t0)
    y = chain.rest_state()
    eqns = len(jax.make_jaxpr(chain.vector_field)(0.0, y, 1.0).jaxpr.eqns)
    return {
        "effect": name,
        "state_size": chain.state_size,
        "field_equations": eqns,
        "sweep_s": best,
        "compile_s": max(compile_and_run - best, 0.0),
        "failed": int(np.sum(~res.ok)),
        "winners": "".join(str(w) for w in first.element[::32]),
    }


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    rows = [measure(name, chain) for name, chain in variants().items()]
    base = rows[0]["sweep_s"]
    for r in rows:
        r["vs_bare"] = r["sweep_s"] / base
    with open(OUT / "effects_cost.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"{'effect':26s} {'state':>5s} {'eqns':>5s} {'sweep s':>8s} {'x bare':>7s} {'compile s':>9s} failed winners")
    for r in rows:
        print(
            f"{r['effect']:26s} {r['state_size']:5d} {r['field_equations']:5d} {r['sweep_s']:8.3f} "
            f"{r['vs_bare']:7.2f} {r['compile_s']:9.1f} {r['failed']:6d} {r['winners']}"
        )
    print(f"wrote {OUT / 'effects_cost.csv'}")


if __name__ == "__main__":
    main()
