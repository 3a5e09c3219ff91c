"""The solver of a batch of stages, where the scene leaves the choice to chaindiff.

A slow stage is stiff: an explicit step stays near its stability limit (about R / rho,
rho the spectral radius of the vector field's Jacobian, of order k_max / c, R = 3.5 for
Tsit5) or below it where the tolerance asks, while the stage lasts about L / |v|. So
the explicit step count grows as 1 / |v|, and at slow enough rates it exceeds any step
budget, while an implicit method's steps follow the slow quasi-static solution.

A solver named "auto" (the default `Solver`) is Tsit5 first (`first_choice`), and the
members of a batch that fail with it as stiff stages do (its step budget reached, or
the event's root find defeated by steps at the stability limit: `failed_as_stiff`)
are solved again with the implicit Kvaerno5 (`fallback`), as LSODA detects stiffness
from the solve itself rather than from a model of it. Callers sort rates into batches by speed (sweeps, critical-rate
searches), so a batch is all fast or all slow, and a sweep of fast rates never pays
for an implicit solve. A solver that the scene or the caller names is kept.

Why not decide before solving: the stability bound alone, T rho / R, was 5-15 times
below Tsit5's real step count on the designed four-element chain at the default
rtol 1e-11 (v = 0.3 mm/s: about 3000 steps against 430; accuracy, not stability,
limits those steps), and Gershgorin's bound at each law's stiffest elongation was 70
times above it; an estimate that misjudges the budget either fails (max_steps) or
solves fast rates implicitly, 10-40 times slower than Tsit5 (docs/development.md,
"Stiffness at slow rates").
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import numpy as np

from ._results import code, codes
from ._solver import AUTO, Solver

EXPLICIT, IMPLICIT = "tsit5", "kvaerno5"
# How an explicit solve of a stiff stage fails: the step budget runs out, or steps held
# at the stability limit make the dense interpolant too rough for the event's root find
# (measured: Tsit5 at rtol 1e-4 on the quintic pair at 0.001-0.002 mm/s), or blow up.
# Not among them: leaving a law's valid range, or a stage that never crosses (physics).
STIFF_FAILURES = tuple(
    code(name)
    for name in ("max_steps_reached", "max_steps_rejected", "nonlinear_max_steps_reached", "nonlinear_divergence",
                 "nonfinite")
)  # fmt: skip


def first_choice(solver):
    """The solver a batch is solved with first: Tsit5 for "auto", else `solver`."""
    return _renamed(solver, EXPLICIT) if solver.name == AUTO else solver


def fallback(solver):
    """The solver for the members that failed with `first_choice` as stiff stages do:
    Kvaerno5 (same tolerances and budget) for "auto", else None (a named solver's
    failure is reported as it is)."""
    return _renamed(solver, IMPLICIT) if solver.name == AUTO else None


def _renamed(solver, name: str):
    """`solver` with another method (made once per setting: a sweep asks for it in
    every batch, and building a `Solver` checks and converts every field)."""
    fields = {f.name: getattr(solver, f.name) for f in dataclasses.fields(solver)}
    try:
        key = tuple((k, v if isinstance(v, (str, int)) else float(v)) for k, v in fields.items())
    except TypeError:  # a traced tolerance
        return dataclasses.replace(solver, name=name)
    return _made(key, name)


@functools.lru_cache(maxsize=64)
def _made(key: tuple, name: str):
    return Solver(**{**dict(key), "name": name})


def failed_as_stiff(result) -> np.ndarray:
    """Which members' result codes (numpy, or a `RESULTS` holding them) are failures
    that a stiff stage gives an explicit method (`STIFF_FAILURES`): a boolean mask."""
    return np.isin(codes(result), STIFF_FAILURES)


def solve_stiff_again(solve, solver):
    """`solve(first_choice(solver))`, and where its result (the last of what it returns)
    failed as a stiff stage does and `solver` is "auto", `solve(fallback(solver))`
    instead: for one solve at a time (a simulation's pieces, a plan's stages)."""
    used = first_choice(solver)
    out = solve(used)
    again = fallback(solver)
    if again is not None and failed_as_stiff(out[-1]).any():
        used = again
        out = solve(used)
    if np.isin(codes(out[-1]), EVENT_FAILURES).any():
        # the event's Newton root find ran out of steps: it can cycle where the smallest
        # distance has a kink (two elements near their edges at once; seen on ten
        # elements). Again with the crossing located to EVENT_RETRY times the tolerance.
        out = solve(eqx.tree_at(lambda s: s.event_tol, used, used.event_tol * EVENT_RETRY))
    return out


# A solve whose event root find fails is solved again with its tolerance this much
# looser (`solve_stiff_again`): 1e-10 s from the default 1e-12 s.
EVENT_RETRY = 100.0
EVENT_FAILURES = (code("nonlinear_max_steps_reached"),)
