"""One stage: from a start state at a constant rate, until the first candidate element
reaches its threshold (docs/model.md, "Stages"). The core every sweep and critical-rate
search is built on, written for one rate; callers vmap it.

Distances to threshold are normalised by each element's spinodal width
w_i = eps_min,i - eps_max,i (bistable part), so they are dimensionless and positive
before the crossing:

    extension (rate > 0), candidates in phase 0:   d_i = (eps_max,i - p_i) / w_i
    contraction (rate < 0), candidates in phase 1: d_i = (p_i - eps_min,i) / w_i

The solve stops at the first zero of min_i d_i over the candidates, located by an
event root find on the dense interpolant: one scalar condition, so the earliest
crossing wins without PyTree-order ambiguity (NOTES-diffrax, #639).
"""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._chain import Chain
from ._direction import Direction
from ._errors import InputError
from ._laws import Extrema
from ._results import RESULTS, message
from ._results import name as result_name
from ._solve import solve_until
from ._solver import Solver

EXTEND, CONTRACT = Direction.EXTEND, Direction.CONTRACT

# A stage can start with an element exactly on its threshold: at a dynamic handoff the
# element that just snapped sits on the boundary of its new phase. The event only
# fires on a down-crossing from a positive value, so distances that start below EDGE
# are lifted to EDGE: such an element triggers as soon as it moves back across, and
# one moving away never does. Starts at rest are far from every threshold and are
# not shifted.
EDGE = 1e-9


def edge_offset(d0: Float[Array, " n"]) -> Float[Array, " n"]:
    """Offsets that lift initial distances below EDGE up to EDGE (0 elsewhere)."""
    return jnp.maximum(0.0, EDGE - d0)


def distances(p: Float[Array, " n"], extrema: Extrema, direction) -> Float[Array, " n"]:
    """Normalised distance of each element's bistable part to its stage threshold.
    `direction` is +1 / -1, as a Python int or a traced array (a batch may mix both
    directions)."""
    width = extrema.eps_min - extrema.eps_max
    return jnp.where(direction > 0, (extrema.eps_max - p) / width, (p - extrema.eps_min) / width)


def range_distances(p: Float[Array, " n"], bounds, extrema: Extrema) -> Float[Array, " n"]:
    """Normalised distance of each element's bistable part to the edge of the range
    where its law is valid (`Chain.law_range`), positive inside it."""
    lo, hi = bounds
    return jnp.minimum(p - lo, hi - p) / (extrema.eps_min - extrema.eps_max)


class RangeGuard(eqx.Module):
    """Where a solve of a chain may go, as its event watches it: the range where every
    law is valid (`Chain.law_range`, `bounds`; None where no law can turn over) and
    the motor's stroke (`Chain.stroke`, None where unbounded). `distance(y)` is the
    smallest normalised distance to an edge of either (offset like the thresholds,
    `edge_offset`, so that a start on an edge is not a crossing). Every stage,
    simulation piece and plan stage puts it beside its own event distance and reads
    its outcome with `outcome`."""

    chain: Chain
    extrema: Extrema
    bounds: tuple | None
    offset: Float[Array, " n"] | None
    stroke_offset: Float[Array, " 2"] | None

    def law_distance(self, y) -> Float[Array, ""]:
        if self.bounds is None:
            return jnp.inf
        d = range_distances(self.chain.phase_coordinates(y), self.bounds, self.extrema)
        return jnp.min(d + self.offset)

    def stroke_distance(self, y) -> Float[Array, ""]:
        if self.stroke_offset is None:
            return jnp.inf
        return jnp.min(stroke_distances(self.chain, y, self.extrema) + self.stroke_offset)

    def distance(self, y) -> Float[Array, ""]:
        return jnp.minimum(self.law_distance(y), self.stroke_distance(y))


def stroke_distances(chain: Chain, y, extrema: Extrema) -> Float[Array, " 2"]:
    """The chain's length L (mm) from the ends of its stroke, (L - lo, hi - L), in units
    of the narrowest spinodal width (as every event distance), positive inside it."""
    lo, hi = chain.stroke[0], chain.stroke[1]
    length = chain.length(y)
    return jnp.stack([length - lo, hi - length]) / jnp.min(extrema.eps_min - extrema.eps_max)


# `bounds` of a chain none of whose laws turns over within the range searched
# (`AbstractLaw.valid_range` gave -NEVER / NEVER for every element): no law guard.
UNBOUNDED = ()


def range_guard(chain: Chain, y0, extrema: Extrema, bounds=None) -> RangeGuard | None:
    """The guard of solves from `y0`, or None where no law of the chain can turn over
    and its stroke is unbounded (then a solve carries no guard at all). `bounds`:
    `chain.law_range(extrema)` where already computed (computed here if None), or
    `UNBOUNDED`."""
    bounds = chain.law_range(extrema) if bounds is None else bounds
    bounds = bounds or None  # None (no law can turn over) or UNBOUNDED: no law guard
    if bounds is None and chain.stroke is None:
        return None
    offset = None
    if bounds is not None:
        offset = edge_offset(range_distances(chain.phase_coordinates(y0), bounds, extrema))
    stroke = None if chain.stroke is None else edge_offset(stroke_distances(chain, y0, extrema))
    return RangeGuard(chain, extrema, bounds, offset, stroke)


def guarded(guard: RangeGuard | None, own):
    """An event distance `own(y)` with the guard's beside it: the event stops at the
    first of the two."""
    if guard is None:
        return own
    return lambda y: jnp.minimum(own(y), guard.distance(y))


def outcome(solved, y, t, guard: RangeGuard | None, own: Float[Array, ""]):
    """`(event, result)` of a guarded solve that ended at `(t, y)` with diffrax's result
    code `solved`: `event` where its own event stopped it at a finite state, `result`
    a chaindiff result code (`RESULTS.nonfinite` for a non-finite end,
    `RESULTS.law_range_left` or `RESULTS.stroke_ended` where the guard stopped it
    first, `own` being the event's own distance at `y`)."""
    finite = jnp.all(jnp.isfinite(y)) & jnp.isfinite(t)
    event = (solved == dfx.RESULTS.event_occurred) & finite
    result = RESULTS.where(finite, RESULTS.promote(solved), RESULTS.nonfinite)
    if guard is not None:
        left = event & (guard.distance(y) < own)
        why = RESULTS.where(
            guard.stroke_distance(y) < guard.law_distance(y), RESULTS.stroke_ended, RESULTS.law_range_left
        )
        result = RESULTS.where(left, why, result)
        event = event & ~left
    return event, result


def stage_result(event, result):
    """A stage's result code from `outcome`'s: `RESULTS.no_crossing` where the solve
    reached the stage's horizon without its event (diffrax's "successful"): a stage
    that never completes is a failure with a physical reason, not a success."""
    return RESULTS.where(event | (result != RESULTS.successful), result, RESULTS.no_crossing)


def branch_codes(mask: Bool[Array, " n"], direction) -> Int[Array, " n"]:
    """The branch each element stays on during a stage (`Chain.stage_vector_field`):
    candidates on their current phase's (0 extending, 2 contracting), others -1."""
    return jnp.where(mask, jnp.where(direction > 0, 0, 2), -1)


def law_range_message(chain: Chain, p: np.ndarray, rate: float, t: float) -> str:
    """The element whose elongation `p` (mm, per element) is nearest to, or past, the
    edge of the range where its law is valid (`Chain.law_range`, the bounds the solves'
    guard watches), said with its elongation, the rate and the time (s), and what the
    edge is (`AbstractLaw.range_message`): where its law turns over, where the range
    its measured data cover ends (a fitted law's `Polynomial.trusted`), or where the
    stroke a curved beam's law was computed over ends."""
    ext = jax.tree.map(np.asarray, chain.extrema())
    lo, hi = (np.asarray(x, dtype=float) for x in chain.law_range())
    inside = np.minimum(p - lo, hi - p) / (ext.eps_min - ext.eps_max)
    i = int(np.argmin(inside))
    low = p[i] - lo[i] < hi[i] - p[i]
    where = f"e = {p[i]:.4g} mm at t = {t:.6g} s (rate {rate:g} mm/s)"
    return chain.law(i).range_message(i + 1, where, bool(low), float(lo[i] if low else hi[i]))


def stroke_message(chain: Chain, length: float, rate: float, t: float, what: str = "stage") -> str:
    """The motor at the end of its stroke: the chain's length `length` (mm) at time `t`
    (s) at `rate` (mm/s), against `Chain.stroke`, before `what` was done."""
    lo, hi = (float(x) for x in np.asarray(chain.stroke))
    end = "lower" if abs(length - lo) < abs(hi - length) else "upper"
    return (
        f"the motor reached the {end} end of its stroke [{lo:.4g}, {hi:.4g}] mm (L = {length:.4g} mm at "
        f"t = {t:.6g} s, rate {rate:g} mm/s) before the {what} was done: it needs more travel than the stroke "
        "allows (motor.stroke)"
    )


def stop_message(chain: Chain, result, y, rate: float, t: float, what: str = "stage") -> str:
    """Why a solve of `chain` that ended at state `y` at time `t` (s), at `rate`
    (mm/s), with result `result` (an item or its code) did not finish: where an element
    left its law's range (`law_range_message`), where the motor reached the end of its
    stroke (`stroke_message`), else the result's message."""
    which = result_name(result)
    if which == "law_range_left":
        return law_range_message(chain, np.asarray(chain.phase_coordinates(y)), rate, t)
    if which == "stroke_ended":
        return stroke_message(chain, float(chain.length(y)), rate, t, what)
    return message(result)


def horizon(chain: Chain, y0: Float[Array, " state"], speed: Float[Array, ""], extrema: Extrema) -> Float[Array, ""]:
    """A time (s) by which some candidate must have crossed: generous, so that only a
    chain that truly never snaps reaches it. Ten times the time to drive the whole
    chain across all spinodal regions, plus 200 relaxation times."""
    p = chain.phase_coordinates(y0)
    span = jnp.sum(jnp.abs(extrema.eps_min - p)) + jnp.sum(jnp.abs(extrema.eps_max - p))
    tau = jnp.min(jnp.atleast_1d(chain.damping)) / jnp.max(extrema.f_max / extrema.eps_max) if chain.n > 1 else 1.0
    return 10.0 * span / speed + 200.0 * tau


class Crossing(eqx.Module):
    """Outcome of one stage solve (arrays; batched under vmap).

    - `winner`: 0-based index of the first candidate to reach its threshold (-1: none).
    - `time`: crossing time in s from the stage start.
    - `y`: state at the crossing.
    - `distances`: normalised distances of all candidates at the crossing (inf for
      non-candidates); the winner's is 0.
    - `result`: chaindiff result code (`RESULTS`): `event_occurred` where a candidate
      crossed, `law_range_left` where an element left the range where its law is
      valid first (`y` is then where it left it); `ok` is True where a crossing was found.
    """

    winner: Int[Array, ""]
    time: Float[Array, ""]
    y: Float[Array, " state"]
    distances: Float[Array, " n"]
    result: RESULTS
    ok: Bool[Array, ""]


def first_crossing(
    chain: Chain,
    y0: Float[Array, " state"],
    rate: Float[Array, ""],
    mask: Bool[Array, " n"],
    direction,
    solver: Solver,
    extrema: Extrema | None = None,
    adjoint: dfx.AbstractAdjoint | None = None,
    bounds: tuple | None = None,
) -> Crossing:
    """Integrate at constant `rate` (mm/s, sign must match `direction`, +1 / -1 as an
    int or a traced array) from `y0` until the first element in `mask` reaches its
    threshold. `extrema` may be passed in when already computed (it is
    `chain.extrema()`). `adjoint`: diffrax's (default `RecursiveCheckpointAdjoint`, for
    reverse mode; `ForwardMode` for jvp; `_solve.solve_until`). `bounds`:
    `chain.law_range(extrema)` where already computed, or `UNBOUNDED`: a batch of
    members of one chain computes it once, not per member (256 grid points per side
    of every polynomial law: 0.7 ms of a 64-member batch's 1.9 ms when it was
    computed per member).

    Where a law of the chain can turn over (`Chain.law_range`), the same event also
    stops the solve when an element leaves the range where its law is valid: the
    result is then `RESULTS.law_range_left`, not a runaway to max_steps."""
    extrema = chain.extrema() if extrema is None else extrema
    offset = edge_offset(distances(chain.phase_coordinates(y0), extrema, direction))
    guard = range_guard(chain, y0, extrema, bounds)

    def stage_distances(y):
        d = distances(chain.phase_coordinates(y), extrema, direction) + offset
        return jnp.where(mask, d, jnp.inf)

    stop = guarded(guard, lambda y: jnp.min(stage_distances(y)))
    t1 = horizon(chain, y0, jnp.abs(rate), extrema)
    args = (rate, branch_codes(mask, direction))
    term = dfx.ODETerm(chain.stage_vector_field)
    t, y, solved, _ = solve_until(term, solver, 0.0, t1, y0, args, stop, adjoint=adjoint, tridiagonal=chain.tridiagonal)
    d = stage_distances(y)
    # (a non-finite end state is a failure too: with equinox's checks returning NaN,
    # see `_cache`, that is how a failed inner solve shows)
    ok, result = outcome(solved, y, t, guard, jnp.min(d))
    result = stage_result(ok, result)
    winner = jnp.where(ok, jnp.argmin(d), -1)
    return Crossing(winner, t, y, d, result, ok)


def stage_margin(
    chain: Chain,
    y0: Float[Array, " state"],
    rate: Float[Array, ""],
    mask: Bool[Array, " n"],
    element: Int[Array, ""] | int,
    direction,
    solver: Solver,
    extrema: Extrema | None = None,
    adjoint: dfx.AbstractAdjoint | None = None,
) -> Float[Array, ""]:
    """How clearly `element` (0-based) wins the stage over the candidates `mask`: the
    smallest distance of a rival minus its own at the first crossing. Positive iff
    `element` wins, zero where it ties with a rival; NaN where the solve failed."""
    crossing = first_crossing(chain, y0, rate, mask, direction, solver, extrema, adjoint)
    return winning_margin(crossing.distances, element, crossing.ok)


def winning_margin(distances, element, ok):
    """The smallest distance of a rival minus that of `element` at a crossing (distances
    `(..., n)`, `element` and `ok` `(...)`), NaN where not `ok`: `stage_margin` from a
    `Crossing`'s fields, traced, or in numpy where they are numpy arrays (a sweep's)."""
    xp = np if isinstance(distances, np.ndarray) else jnp
    element = xp.asarray(element)[..., None]
    own = xp.take_along_axis(distances, element, axis=-1)[..., 0]
    rival = xp.min(xp.where(xp.arange(distances.shape[-1]) == element, xp.inf, distances), axis=-1)
    return xp.where(ok, rival - own, xp.nan)


def pair_margin(
    chain: Chain,
    y0: Float[Array, " state"],
    rate: Float[Array, ""],
    a: Int[Array, ""] | int,
    b: Int[Array, ""] | int,
    direction,
    solver: Solver,
    adjoint: dfx.AbstractAdjoint | None = None,
) -> Float[Array, ""]:
    """Smooth margin between the candidate elements `a` and `b` (element numbers,
    counted from 1; traced numbers are taken as they are): d_b - d_a at the first time
    either reaches its threshold. Positive where `a` wins, negative where `b` wins, zero
    at the critical rate where both arrive at the same instant. `direction`: "extend" /
    "contract", or +1 / -1 (may be traced); `rate` signed (mm/s); `y0` the start state
    (`start_state`).

    It is continuous in the rate and smooth on each side of the root; both sides
    define the same root, so the implicit function theorem applied on either side
    gives the critical rate's exact derivative.
    """
    if isinstance(direction, str):
        direction = Direction.of(direction)
    for x in (a, b):
        if isinstance(x, int) and not 1 <= x <= chain.n:
            raise InputError(f"pair_margin: {x} is not an element of this chain (elements count from 1 to {chain.n})")
    a, b = jnp.asarray(a) - 1, jnp.asarray(b) - 1
    mask = jnp.zeros(chain.n, bool).at[a].set(True).at[b].set(True)
    return stage_margin(chain, y0, rate, mask, a, direction, solver, adjoint=adjoint)
