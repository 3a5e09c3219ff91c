"""What a design step costs: one loss evaluation, one gradient (reverse mode through
the solves and the implicit-function critical rates), and the same gradient by
central finite differences (2 P loss evaluations for P tuned coefficients), for
chains of N = 2, 4, 8 quintic elements; and the wall time of the shipped demos.

Each chain gets two extension targets from rest: element 1 below its first critical
rate and element N above its last one, with a gap around each, so the loss has
margin and critical-rate terms. Times are minima of repeats after compilation
(reported apart). Writes benchmarks/out/design_cost.csv.

Each demo named by --demos (default 1; demo 2 takes about 10 minutes) is run as
`chaindiff design` runs it, verification included (its whole-cycle atlases, its
Monte-Carlo check), and timed from start to end, compilation included. Writes
benchmarks/out/design_demos.csv.

    python benchmarks/design_cost.py [--demos 1,2,3 | --demos none]
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sweep_throughput import graded_chain  # noqa: E402

import chaindiff as cd  # noqa: E402
from chaindiff._design import Designer  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out"


def timed(fn, repeats=3):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = first
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best, max(first - best, 0.0)


def measure(n: int) -> dict:
    chain = graded_chain(n)
    crit = cd.critical_rates(chain, rates=(0.5, 300.0)).critical_rates
    targets = (
        cd.Target(+1, 1, (1.0, 0.95 * crit[0])),
        cd.Target(+1, n, (1.05 * crit[-1], 2.0 * crit[-1])),
    )
    spec = cd.DesignSpec(tune=tuple(range(1, n + 1)), targets=targets, samples=4, margin=1e-3)
    designer = Designer(chain, spec, log=lambda m: None)
    u = jnp.zeros_like(jnp.asarray(designer.problem.theta0))
    brackets = designer.brackets(u)
    loss = eqx_jit_loss(designer)
    t_loss, c_loss = timed(lambda: loss(u, brackets))
    t_grad, c_grad = timed(lambda: designer._step(u, brackets)[-1])
    flat = np.asarray(u).ravel()

    def fd(h=1e-6):
        out = []
        for k in range(flat.size):
            e = np.zeros_like(flat)
            e[k] = h
            plus = float(loss(jnp.asarray(flat + e).reshape(u.shape), brackets))
            minus = float(loss(jnp.asarray(flat - e).reshape(u.shape), brackets))
            out.append((plus - minus) / (2 * h))
        return jnp.asarray(out)

    t_fd, _ = timed(fd, repeats=1)
    print(
        f"N={n}: {flat.size} coefficients, {len(brackets)} critical terms: loss {t_loss * 1e3:.1f} ms, "
        f"gradient {t_grad * 1e3:.1f} ms, finite differences {t_fd * 1e3:.0f} ms ({t_fd / t_grad:.0f}x); "
        f"compile {c_loss:.1f} s + {c_grad:.1f} s",
        flush=True,
    )
    return dict(
        n=n,
        params=flat.size,
        critical_terms=len(brackets),
        loss_s=t_loss,
        grad_s=t_grad,
        fd_grad_s=t_fd,
        fd_over_grad=t_fd / t_grad,
        compile_loss_s=c_loss,
        compile_grad_s=c_grad,
    )


DEMOS = {
    1: "configs/paper_two_element_poly_design.yaml",
    2: "configs/four_element_design.yaml",
    3: "configs/robust_two_element_design.yaml",
}


def time_demo(k: int) -> dict:
    scene = cd.load_scene(ROOT / DEMOS[k])
    t0 = time.perf_counter()
    result = cd.design(scene.chain, scene.design, scene.solver, log=lambda m: None)
    seconds = time.perf_counter() - t0
    v = result.verification
    row = dict(demo=k, config=DEMOS[k], steps=result.steps, stop_reason=result.stop_reason)
    row.update(verified=bool(v["met"]), seconds=seconds)
    if "atlas" in v:
        row["result"] = f"{v['atlas']['cycles_achievable']} of {v['atlas']['cycles_total']} cycles"
    elif "monte_carlo" in v:
        mc = v["monte_carlo"]
        row["result"] = f"P(all targets) = {mc['probability']:.3f} +- {mc['stderr']:.3f}"
    else:
        row["result"] = f"critical rates {[s['critical_rates'] for s in v['stages']]}"
    print(f"demo {k}: {row['stop_reason']}; verified {row['verified']}; {row['result']}; {seconds:.0f} s")
    return row


def main(demos: list[int]):
    OUT.mkdir(parents=True, exist_ok=True)
    write_csv(OUT / "design_cost.csv", [measure(n) for n in (2, 4, 8)])
    if demos:
        write_csv(OUT / "design_demos.csv", [time_demo(k) for k in demos])


def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {path}")


def eqx_jit_loss(designer):
    """The loss alone, no gradient: its margin and constraint terms (one compiled
    call), and the critical-rate terms from each bracket's critical rate (one compiled
    bisection shared by all pairs), as a design step assembles it."""
    import equinox as eqx

    problem = designer.problem
    rest = eqx.filter_jit(lambda u: problem.rest_loss(u)[0])

    def loss(u, brackets):
        chain = problem.chain_of(u)
        pairs = [pair for pair, _ in brackets]
        roots = [
            jnp.abs(cd.critical_rate(chain, bracket, p.a, p.b, p.direction, designer._initial(p), designer.solver))
            for p, bracket in brackets
        ]
        return rest(u) + sum(problem.critical_terms(pairs, roots).values())

    return loss


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--demos", default="1", help="comma-separated demo numbers (1, 2, 3), or none")
    arg = parser.parse_args().demos
    main([] if arg == "none" else [int(k) for k in arg.split(",")])
