"""Critical rates: where the winner of a stage changes (MODEL.md sections 4-5).

`critical_rate` is the differentiable core: the root in |v| of the smooth margin
between two candidates (`pair_margin`), found by optimistix bisection inside a
bracket, and differentiated by the implicit function theorem,
dv_c/dθ = -(∂m/∂θ)/(∂m/∂v), with one reverse pass through the solve at the root (not
by backpropagating through the bisection).

`critical_rates` is the Python entry point: a vmapped sweep brackets every change of
winner in a rate range, each bracket is refined by `critical_rate`, and each root is
checked by classifying rates just below and above it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float

from ._analytic import two_element_closed_form
from ._chain import Chain
from ._errors import ChainDiffError, SolverError
from ._solver import Solver
from ._stage import CONTRACT, pair_margin
from ._start import (
    Handoff,
    check_default_contraction_start,
    direction_code,
    next_state,
    stage_candidates,
    start_phases,
    start_state,
)
from ._sweep import sweep

# Bisection runs on x = (|v| - lo)/(hi - lo) in [0, 1] and stops when the bracket is
# narrower than X_TOL; margins below MARGIN_TOL count as zero (they are at the noise
# level of the default ODE tolerances), so only the bracket width decides. In a
# lower precision both are raised to what it resolves (float32: 1.2e-6 and 1.2e-5).
X_TOL = 1e-12
MARGIN_TOL = 1e-8


def _tolerances(dtype) -> tuple[float, float]:
    eps = float(jnp.finfo(dtype).eps)
    return max(X_TOL, 10 * eps), max(MARGIN_TOL, 100 * eps)


def _margin_at(chain, initial, speed, a, b, direction, solver):
    y0 = start_state(chain, direction, initial)
    return pair_margin(chain, y0, direction * speed, a, b, direction, solver)


def _bisect(chain, initial, lo, hi, a, b, direction, solver):
    x_tol, margin_tol = _tolerances(lo.dtype)

    def fn(x, _):
        speed = lo + x * (hi - lo)
        return _margin_at(chain, initial, speed, a, b, direction, solver) * (x_tol / margin_tol)

    bisection = optx.Bisection(rtol=0.0, atol=x_tol, flip=True)
    sol = optx.root_find(
        fn, bisection, jnp.asarray(0.5, lo.dtype), options=dict(lower=0.0, upper=1.0), max_steps=128, throw=False
    )
    ok = sol.result == optx.RESULTS.successful
    return jnp.where(ok, lo + sol.value * (hi - lo), jnp.nan)


@eqx.filter_custom_vjp
def _critical_speed(chain, initial, lo, hi, a, b, direction, solver):
    return _bisect(chain, initial, lo, hi, a, b, direction, solver)


@_critical_speed.def_fwd
def _critical_speed_fwd(perturbed, chain, initial, lo, hi, a, b, direction, solver):
    speed = _bisect(chain, initial, lo, hi, a, b, direction, solver)
    return speed, speed


@_critical_speed.def_bwd
def _critical_speed_bwd(speed, g, perturbed, chain, initial, lo, hi, a, b, direction, solver):
    def margin(chain, speed):
        return _margin_at(chain, initial, speed, a, b, direction, solver)

    # A failed bisection (NaN) gives NaN gradients, but the reverse pass itself runs at
    # a finite speed: NaN cotangents would trip optimistix's and lineax's checks.
    failed = jnp.isnan(speed)
    _, vjp = eqx.filter_vjp(margin, chain, jnp.where(failed, lo, speed))
    d_chain, d_speed = vjp(jnp.ones_like(speed))
    scale = jnp.where(failed, jnp.nan, -g / d_speed)
    return jax.tree.map(lambda x: None if x is None else scale * x, d_chain)


def critical_rate(
    chain: Chain,
    bracket: tuple[Float[Array, ""], Float[Array, ""]],
    a: int,
    b: int,
    direction: int,
    initial: Float[Array, " n"] | None = None,
    solver: Solver = Solver(),
) -> Float[Array, ""]:
    """Signed critical rate (mm/s) between candidates `a` and `b` (0-based) of a stage.

    **Arguments:**
    - `bracket`: speeds (|v|, mm/s) `(lo, hi)` with `a` winning at `lo`, `b` at `hi`.
    - `direction`: +1 extend, -1 contract; `initial`: start configuration at rest
      (mm, shape `(N,)`) or `None` for the default start (which then moves with the
      laws under differentiation).

    Differentiable in every parameter of `chain` (implicit function theorem).
    NaN if the bisection did not converge.
    """
    lo, hi = (jnp.asarray(x, dtype=float) for x in bracket)
    # The candidates are traced indices, so every pair shares one compilation.
    a, b = jnp.asarray(a, dtype=int), jnp.asarray(b, dtype=int)
    return _critical_rate_jit(chain, initial, lo, hi, a, b, direction, solver)


@eqx.filter_jit
def _critical_rate_jit(chain, initial, lo, hi, a, b, direction, solver):
    return direction * _critical_speed(chain, initial, lo, hi, a, b, direction, solver)


@dataclass(frozen=True)
class Interval:
    """A range of signed rates (by increasing |v|) in which `element` (1-based) wins."""

    rates: tuple[float, float]
    element: int
    next_state: str


@dataclass(frozen=True)
class CriticalRates:
    """All changes of winner of one stage within a rate range."""

    direction: str
    initial_state: str
    critical_rates: list[float]
    intervals: list[Interval]
    analytic: dict[str, float] | None
    rate_range: tuple[float, float]
    unreachable: list[int] = field(default_factory=list)
    swept: int = field(default=0)

    def to_dict(self) -> dict:
        return {
            "direction": self.direction,
            "initial_state": self.initial_state,
            "critical_rates": self.critical_rates,
            "intervals": [
                {"rates": list(iv.rates), "element": iv.element, "next_state": iv.next_state} for iv in self.intervals
            ],
            "analytic": self.analytic,
            "unreachable": self.unreachable,
        }


def sweep_speeds(chain: Chain, lo: float, hi: float, count: int) -> np.ndarray:
    """Log-spaced speeds for bracketing: from `lo` (or 1e-3 of the chain's
    characteristic rate min f_max / c when `lo` is 0) to `hi`."""
    ext = chain.extrema()
    c = float(jnp.max(chain.damping)) if chain.n > 1 else 1.0
    v_char = float(jnp.min(ext.f_max)) / c
    start = lo if lo > 0 else min(1e-3 * v_char, hi / 10)
    return np.geomspace(start, hi, count)


def critical_rates(
    chain: Chain,
    direction: str | int = "extend",
    initial: ArrayLike | None = None,
    rates: tuple[float, float] = (0.0, 1000.0),
    solver: Solver = Solver(),
    count: int = 48,
) -> CriticalRates:
    """Every critical rate of one stage with |v| in `rates` (mm/s).

    A sweep of `count` log-spaced rates brackets each change of winner; each bracket
    is refined to a root of the pair margin and verified by classifying the rates
    1e-6 relative below and above it (a bracket hiding a third winner is re-swept).
    Below the lowest swept rate the winner is taken as the one found there.
    Candidates that win nowhere in the range are listed in `unreachable`.
    """
    d = direction_code(direction)
    lo, hi = float(rates[0]), float(rates[1])
    if not (0 <= lo < hi and np.isfinite(hi)):
        raise ChainDiffError(f"rate range must satisfy 0 <= lo < hi, got {lo}:{hi}")
    if initial is None and d == CONTRACT:
        check_default_contraction_start(chain)
    init = _as_start(initial)
    speeds = sweep_speeds(chain, lo, hi, count)
    base = sweep(chain, speeds, d, init, solver)
    _raise_failed(base)
    roots: list[tuple[float, int, int]] = []
    _resolve(chain, init, d, solver, base.rates, base.element, roots, depth=0)
    roots.sort()
    crit = [d * r for r, _, _ in roots]
    winners = [int(base.element[0])] + [b for _, _, b in roots]
    edges = [d * lo if lo else 0.0] + crit + [d * hi]
    intervals = [
        Interval((edges[k], edges[k + 1]), winners[k], next_state(base.initial_state, winners[k] - 1, d))
        for k in range(len(winners))
    ]
    analytic = two_element_closed_form(chain, d) if initial is None else None
    cands = np.flatnonzero(stage_candidates(start_phases(chain, d, init), d)) + 1
    unreachable = [int(i) for i in cands if i not in winners]
    return CriticalRates(
        direction="extend" if d > 0 else "contract",
        initial_state=base.initial_state,
        critical_rates=crit,
        intervals=intervals,
        analytic=analytic,
        rate_range=(lo, hi),
        unreachable=unreachable,
        swept=len(speeds),
    )


def _as_start(initial):
    if initial is None or isinstance(initial, Handoff):
        return initial
    return jnp.asarray(initial, dtype=float)


def _raise_failed(result) -> None:
    if not result.ok.all():
        bad = np.flatnonzero(~result.ok)
        why = result.result[bad[0]]
        if why == "successful":
            why = "no candidate reached its threshold within the stage horizon"
        raise SolverError(
            f"stage solve failed at {bad.size} of {result.ok.size} swept rates "
            f"(first at |v| = {abs(result.rates[bad[0]]):.6g} mm/s: {why}); "
            "raise solver.max_steps or check that some element can reach its threshold"
        )


def _resolve(chain, initial, d, solver, rates, element, roots, depth):
    """Refine every change of winner between consecutive swept rates into `roots`."""
    speeds = np.abs(rates)
    for k in np.flatnonzero(element[1:] != element[:-1]):
        lo, hi = speeds[k], speeds[k + 1]
        a, b = int(element[k]) - 1, int(element[k + 1]) - 1
        root = float(jnp.abs(critical_rate(chain, (lo, hi), a, b, d, initial, solver)))
        if not np.isfinite(root):
            raise SolverError(f"the critical-rate bisection between {lo:.6g} and {hi:.6g} mm/s did not converge")
        check = sweep(chain, [root * (1 - 1e-6), root * (1 + 1e-6)], d, initial, solver)
        _raise_failed(check)
        if list(check.element) == [a + 1, b + 1]:
            roots.append((root, a + 1, b + 1))
            continue
        if depth >= 4:
            raise SolverError(f"could not separate the winners between {lo:.6g} and {hi:.6g} mm/s")
        fine = sweep(chain, np.geomspace(lo, hi, 9), d, initial, solver)
        _raise_failed(fine)
        _resolve(chain, initial, d, solver, fine.rates, fine.element, roots, depth + 1)
