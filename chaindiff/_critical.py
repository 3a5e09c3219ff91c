"""Critical rates: where the winner of a stage changes (docs/model.md, "Stages" and "The closed forms").

`critical_rate` is the differentiable core: the root in |v| of the smooth margin
between two candidates (`pair_margin`), found by safeguarded Newton inside a bracket
(`_root`: a few solves with the margin's derivative in v, by forward-mode
differentiation through the solve), and differentiated by the implicit function
theorem, dv_c/dθ = -(∂m/∂θ)/(∂m/∂v), with one reverse pass through the solve at the
root (not by differentiating the iteration).

`critical_rates` is the Python entry point: a vmapped sweep brackets every change of
winner in a rate range, every bracket is refined in one vmapped call, and each root is
checked by classifying rates just below and above it (one more sweep for all): the
batches of `_brackets`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._analytic import two_element_closed_form
from ._brackets import checked_roots, refine
from ._chain import Chain
from ._direction import Direction
from ._errors import ChainDiffError, SolverError
from ._programs import program
from ._solver import Solver
from ._stage import CONTRACT, pair_margin
from ._start import (
    Handoff,
    check_default_contraction_start,
    next_state,
    stage_candidates,
    start_phases,
    start_state,
)
from ._sweep import sweep


def _margin_at(chain, initial, speed, a, b, direction, solver, adjoint=None):
    y0 = start_state(chain, direction, initial)
    return pair_margin(chain, y0, direction * speed, a, b, direction, solver, adjoint)


def _solve(chain, initial, lo, hi, guess, a, b, direction, solver):
    mask = jnp.zeros(chain.n, bool).at[a].set(True).at[b].set(True)
    root = refine(chain, start_state(chain, direction, initial), lo, hi, guess, mask, a, direction, solver)
    return jnp.where(root.converged, root.speed, jnp.nan)


@eqx.filter_custom_vjp
def _critical_speed(chain, initial, lo, hi, guess, a, b, direction, solver):
    return _solve(chain, initial, lo, hi, guess, a, b, direction, solver)


@_critical_speed.def_fwd
def _critical_speed_fwd(perturbed, chain, initial, lo, hi, guess, a, b, direction, solver):
    speed = _solve(chain, initial, lo, hi, guess, a, b, direction, solver)
    return speed, speed


@_critical_speed.def_bwd
def _critical_speed_bwd(speed, g, perturbed, chain, initial, lo, hi, guess, a, b, direction, solver):
    def margin(chain, speed):
        return _margin_at(chain, initial, speed, a, b, direction, solver)

    # A failed root (NaN) gives NaN gradients, but the reverse pass itself runs at a
    # finite speed: NaN cotangents would trip optimistix's and lineax's checks.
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
    guess: Float[Array, ""] | None = None,
) -> Float[Array, ""]:
    """Signed critical rate (mm/s) between candidates `a` and `b` (0-based) of a stage.

    **Arguments:**
    - `bracket`: speeds (|v|, mm/s) `(lo, hi)` with `a` winning at `lo`, `b` at `hi`.
    - `direction`: +1 extend, -1 contract; `initial`: start configuration at rest
      (mm, shape `(N,)`) or `None` for the default start (which then moves with the
      laws under differentiation).
    - `guess`: a speed inside the bracket to start from (a warm start), or `None`
      for its geometric middle.

    Differentiable in every parameter of `chain` (implicit function theorem).
    NaN if the iteration did not converge.
    """
    lo, hi = (jnp.asarray(x, dtype=float) for x in bracket)
    guess = jnp.asarray(jnp.nan if guess is None else guess, dtype=float)
    # The candidates are traced indices, so every pair shares one compilation.
    a, b = jnp.asarray(a, dtype=int), jnp.asarray(b, dtype=int)
    return _critical_rate_jit(chain, initial, lo, hi, guess, a, b, direction, solver)


@program
def _critical_rate_jit(chain, initial, lo, hi, guess, a, b, direction, solver):
    return direction * _critical_speed(chain, initial, lo, hi, guess, a, b, direction, solver)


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

    def to_dict(self, alone=None) -> dict:
        """The result as JSON data; with `alone` (`snaps_alone`'s list, one `Alone` an
        interval), each interval also says where its winner snaps alone."""
        intervals = [
            {"rates": list(iv.rates), "element": iv.element, "next_state": iv.next_state} for iv in self.intervals
        ]
        for out, a in zip(intervals, alone or ()):
            out["alone"] = [list(r) for r in a.rates]
            out["alone_note"] = a.note
        return {
            "direction": self.direction,
            "initial_state": self.initial_state,
            "critical_rates": self.critical_rates,
            "intervals": intervals,
            "analytic": self.analytic,
            "unreachable": self.unreachable,
        }


STRADDLE = 0.05  # the runs either side of a critical rate are this fraction off it


def straddle(
    chain: Chain, result: CriticalRates, initial: ArrayLike | None = None, solver: Solver = Solver(), alone=None
):
    """Two stage runs (`stage_run`, `Simulation`s) at `1 -+ STRADDLE` times the first
    critical rate of `result`, from `initial` (elongations `(N,)` in mm, `None`: the
    default start): one element snaps first below it, another above (what the
    critical-rate figure shows). With `alone` (`snaps_alone`'s list), a run that would
    fall where its winner does not snap alone moves to the nearest rate (1 % inside the
    edge) at which it does, so that each run shows its winner snapping. `result` must
    have a critical rate."""
    from ._simulate import stage_run

    if not result.critical_rates:
        raise ChainDiffError("straddle: the result has no critical rate")
    v_c = abs(result.critical_rates[0])
    d = 1 if result.critical_rates[0] > 0 else -1
    speeds = [v_c * (1 - STRADDLE), v_c * (1 + STRADDLE)]
    if alone is not None:
        for k, side in enumerate((alone[0].rates, alone[1].rates)):
            ranges = [sorted(abs(x) for x in r) for r in side]
            if ranges and not any(lo <= speeds[k] <= hi for lo, hi in ranges):
                lo, hi = min(ranges, key=lambda r: max(r[0] / v_c, v_c / r[1]))  # the nearest to v_c
                speeds[k] = float(np.clip(speeds[k], lo * 1.01, hi / 1.01)) if hi > lo * 1.0201 else np.sqrt(lo * hi)
    return tuple(stage_run(chain, d * s, initial, solver) for s in speeds)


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
    d = Direction.of(direction)
    lo, hi = float(rates[0]), float(rates[1])
    if not (0 <= lo < hi and np.isfinite(hi)):
        raise ChainDiffError(f"rate range must satisfy 0 <= lo < hi, got {lo}:{hi}")
    if initial is None and d == CONTRACT:
        check_default_contraction_start(chain)
    init = _as_start(initial)
    if not isinstance(init, Handoff):  # the start, once for every sweep and search below
        y0 = start_state(chain, d, init)
        init = Handoff(y0, start_phases(chain, d, init, y0))
    speeds = sweep_speeds(chain, lo, hi, count)
    base = sweep(chain, speeds, d, init, solver)
    _raise_failed(base)
    roots: list[tuple[float, int, int]] = []
    _resolve(chain, init, d, solver, base.rates, base.element, roots, depth=0, implicit=base.implicit)
    roots.sort()
    crit = [d * r for r, _, _ in roots]
    intervals = intervals_from(roots, int(base.element[0]), (lo, hi), d, base.initial_state)
    winners = [iv.element for iv in intervals]
    analytic = two_element_closed_form(chain, d) if initial is None else None
    cands = np.flatnonzero(stage_candidates(start_phases(chain, d, init), d)) + 1
    unreachable = [int(i) for i in cands if i not in winners]
    return CriticalRates(
        direction=d.word,
        initial_state=base.initial_state,
        critical_rates=crit,
        intervals=intervals,
        analytic=analytic,
        rate_range=(lo, hi),
        unreachable=unreachable,
        swept=len(speeds),
    )


def intervals_from(roots, first: int, rates: tuple[float, float], d: int, state: str) -> list[Interval]:
    """The winning intervals over |v| in `rates` of a stage from `state` in direction
    `d`: `first` (1-based) wins below the first of the sorted `roots` (speed, winner
    below, winner above), each root's winner above it up to the next."""
    lo, hi = rates
    winners = [first] + [b for _, _, b in roots]
    edges = [d * lo if lo else 0.0] + [d * r for r, _, _ in roots] + [d * hi]
    return [
        Interval((edges[k], edges[k + 1]), winners[k], next_state(state, winners[k] - 1, d))
        for k in range(len(winners))
    ]


def _as_start(initial):
    if initial is None or isinstance(initial, Handoff):
        return initial
    return jnp.asarray(initial, dtype=float)


def _raise_failed(result) -> None:
    if not result.ok.all():
        bad = np.flatnonzero(~result.ok)
        raise SolverError(
            f"stage solve failed at {bad.size} of {result.ok.size} swept rates "
            f"(first at |v| = {abs(result.rates[bad[0]]):.6g} mm/s): {result.reason[bad[0]]}"
        )


def _resolve(chain, initial, d, solver, rates, element, roots, depth, implicit=None):
    """Refine every change of winner between consecutive swept rates into `roots`: all
    brackets in one vmapped call (two where some are stiff: a bracket whose slow end
    the sweep solved implicitly, `Sweep.implicit`, is refined with that solver), all
    checks in one sweep; brackets that hide a third winner are swept finer, all
    together."""
    speeds = np.abs(rates)
    if not np.any(element[1:] != element[:-1]):
        return
    y0 = np.asarray(start_state(chain, d, initial))[None]
    stiff = np.zeros(speeds.size, bool) if implicit is None else np.asarray(implicit, bool)

    def classify(_, near):
        check = sweep(chain, near, d, initial, solver, progress=False)
        _raise_failed(check)
        return check.element, check.ok

    _, a, b, lo, hi, found, sound = checked_roots(
        chain, y0, element[None], speeds[None], d, stiff[None], solver, classify
    )
    bad = ~np.isfinite(found)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise SolverError(f"the critical-rate iteration between {lo[k]:.6g} and {hi[k]:.6g} mm/s did not converge")
    fine = []
    for k in range(found.size):
        if sound[k]:
            roots.append((float(found[k]), int(a[k]), int(b[k])))
        elif depth >= 4:
            raise SolverError(f"could not separate the winners between {lo[k]:.6g} and {hi[k]:.6g} mm/s")
        else:
            fine.append(np.geomspace(lo[k], hi[k], 9))
    if fine:
        result = sweep(chain, np.concatenate(fine), d, initial, solver, progress=False)
        _raise_failed(result)
        # each group of 9 is its own sweep; changes between groups are not brackets
        for g in range(len(fine)):
            part = slice(9 * g, 9 * g + 9)
            _resolve(
                chain, initial, d, solver, result.rates[part], result.element[part], roots, depth + 1,
                implicit=result.implicit[part],
            )  # fmt: skip
