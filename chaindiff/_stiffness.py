"""The solver of a batch of stages, where the scene leaves the choice to chaindiff.

A slow stage is stiff: an explicit step stays near its stability limit (about R / rho,
rho the spectral radius of the vector field's Jacobian, of order k_max / c, R = 3.5 for
Tsit5) or below it where the tolerance asks, while the stage lasts about L / |v|. So
the explicit step count grows as 1 / |v|, and at slow enough rates it exceeds any step
budget, while an implicit method's steps follow the slow quasi-static solution.

A solver named "auto" (the default `Solver`) is Tsit5 first (`first_choice`), and the
members of a batch that reach Tsit5's step budget are solved again with the implicit
Kvaerno5 (`fallback`), as LSODA detects stiffness from the solve itself rather than
from a model of it. Callers sort rates into batches by speed (sweeps, critical-rate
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

import numpy as np

from ._solver import AUTO, RESULTS

EXPLICIT, IMPLICIT = "tsit5", "kvaerno5"
_MAX_STEPS = int(RESULTS.max_steps_reached._value)


def first_choice(solver):
    """The solver a batch is solved with first: Tsit5 for "auto", else `solver`."""
    return dataclasses.replace(solver, name=EXPLICIT) if solver.name == AUTO else solver


def fallback(solver):
    """The solver for the members that `first_choice` left at its step budget:
    Kvaerno5 (same tolerances and budget) for "auto", else None (a named solver's
    failure is reported as it is)."""
    return dataclasses.replace(solver, name=IMPLICIT) if solver.name == AUTO else None


def reached_budget(result) -> np.ndarray:
    """Which members' result codes (numpy, or a `RESULTS` holding them) say the solve
    reached its step budget: a boolean mask."""
    return np.asarray(getattr(result, "_value", result)) == _MAX_STEPS


def solve_stiff_again(solve, solver):
    """`solve(first_choice(solver))`, and where its result (the last of what it returns)
    reached the step budget and `solver` is "auto", `solve(fallback(solver))` instead:
    for one solve at a time (a simulation's pieces, a plan's stages)."""
    out = solve(first_choice(solver))
    again = fallback(solver)
    if again is not None and reached_budget(out[-1]).any():
        out = solve(again)
    return out
