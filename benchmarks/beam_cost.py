"""What a curved-beam law costs (docs/beams.md, "Cost"): one law (`beam_curve` and
its interpolant, 200 half-beam segments), its gradient in the geometry, a batch of 8
geometries (`jax.vmap`), and a two-element chain simulated with beam laws against the
same chain with tri-linear laws of the same extrema and with quintics, measured in the
same run.

`python benchmarks/beam_cost.py [--repeat 5] [--rounds 20] [--simulate-only]`: compile
time (first call) and the best of `--repeat` warm calls; the three simulations
interleaved over `--rounds` rounds, the best of each. Writes benchmarks/out/beam_cost.csv and beam_cost.md.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
from _tables import write_tables  # noqa: E402

import chaindiff as cd  # noqa: E402
from chaindiff._beam import BeamGeometry, beam_curve  # noqa: E402
from chaindiff._laws import CurvedBeam  # noqa: E402


def timed(fn, *args, repeat: int):
    """(first call s, best warm s) of `fn(*args)`, each to its results' readiness."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    warm = [float("inf")]
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        warm.append(time.perf_counter() - t0)
    return first, min(warm)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=20, help="interleaved rounds of the three simulations")
    parser.add_argument("--simulate-only", action="store_true", help="skip the law's own rows")
    args = parser.parse_args()

    def law_of(t):
        g = BeamGeometry(40.0, 4.0, t, 5.0, 3500.0)
        return CurvedBeam.from_curve(g, beam_curve(g))

    one = jax.jit(lambda t: law_of(t).f)
    grad = jax.jit(jax.grad(lambda t: law_of(t).extrema().f_max))
    batch = jax.jit(jax.vmap(lambda t: law_of(t).f))
    ts = jnp.linspace(0.45, 0.55, 8)
    rows = []
    for name, fn, x in (
        ()
        if args.simulate_only
        else (
            ("one law", one, 0.5),
            ("its gradient (d f_max / d t)", grad, 0.5),
            ("8 laws, vmapped", batch, ts),
        )
    ):
        first, warm = timed(fn, x, repeat=args.repeat)
        rows.append({"what": name, "first_s": first, "warm_ms": 1e3 * warm})
        print(rows[-1], flush=True)
    # a two-element chain: beams against cheap laws. No quintic has a uniform beam's
    # extrema (e_max / e_min = 0.087: `polynomial_with_extrema` turns over for every
    # initial slope), so the baselines are tri-linear laws of the same extrema and
    # quintics of the same forces at the paper's elongations (2 and 6 mm).
    beams = [CurvedBeam.of(BeamGeometry(40.0, 4.0, t, 5.0, 3500.0)) for t in (0.45, 0.5)]
    extrema = [[float(getattr(law.extrema(), k)) for k in ("eps_max", "f_max", "eps_min", "f_min")] for law in beams]
    trilinear = [cd.Trilinear(*x) for x in extrema]
    quintics = [cd.polynomial_with_extrema(2.0, x[1], 6.0, x[3]) for x in extrema]
    schedule = cd.Schedule.constant(100.0, 0.12)
    # the three simulations interleaved, round after round (this machine's speed drifts
    # by tens of percent within a minute): the best of `--rounds` each
    runs = [
        ("simulate, 2 tri-linear laws (the beams' extrema)", trilinear),
        ("simulate, 2 quintics (the beams' forces at 2 and 6 mm)", quintics),
        ("simulate, 2 beams", beams),
    ]
    chains = [cd.Chain(laws, 0.05) for _, laws in runs]
    firsts = [timed(lambda c=c: cd.simulate(c, schedule).times, repeat=0)[0] for c in chains]
    best = [float("inf")] * len(chains)
    for _ in range(args.rounds):
        for k, c in enumerate(chains):
            t0 = time.perf_counter()
            jax.block_until_ready(cd.simulate(c, schedule).times)
            best[k] = min(best[k], time.perf_counter() - t0)
    for (name, _), first, warm in zip(runs, firsts, best):
        rows.append({"what": name, "first_s": first, "warm_ms": 1e3 * warm})
        print(rows[-1], flush=True)
    caption = (
        "Curved-beam laws (2-core CPU unless said; first call with its compilation, warm: best of "
        f"{args.repeat}, the simulations of {args.rounds} interleaved rounds)"
    )
    write_tables(
        "beam_cost",
        rows,
        caption,
        [("what", "{what}"), ("first call (s)", "{first_s:.2f}"), ("warm (ms)", "{warm_ms:.1f}")],
    )


if __name__ == "__main__":
    main()
