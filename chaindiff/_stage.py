"""One stage: from a start state at a constant rate, until the first candidate element
reaches its threshold (MODEL.md section 5). The core every sweep and critical-rate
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
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._chain import Chain
from ._laws import Extrema
from ._solver import Solver

EXTEND, CONTRACT = 1, -1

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


def distances(p: Float[Array, " n"], extrema: Extrema, direction: int) -> Float[Array, " n"]:
    """Normalised distance of each element's bistable part to its stage threshold."""
    width = extrema.eps_min - extrema.eps_max
    if direction == EXTEND:
        return (extrema.eps_max - p) / width
    return (p - extrema.eps_min) / width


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
    - `result`: diffrax result code; `ok` is True where a crossing was found.
    """

    winner: Int[Array, ""]
    time: Float[Array, ""]
    y: Float[Array, " state"]
    distances: Float[Array, " n"]
    result: dfx.RESULTS
    ok: Bool[Array, ""]


def first_crossing(
    chain: Chain,
    y0: Float[Array, " state"],
    rate: Float[Array, ""],
    mask: Bool[Array, " n"],
    direction: int,
    solver: Solver,
    extrema: Extrema | None = None,
) -> Crossing:
    """Integrate at constant `rate` (mm/s, sign must match `direction`) from `y0` until
    the first element in `mask` reaches its threshold. `extrema` may be passed in when
    already computed (it is `chain.extrema()`)."""
    extrema = chain.extrema() if extrema is None else extrema
    offset = edge_offset(distances(chain.phase_coordinates(y0), extrema, direction))

    def stage_distances(y):
        d = distances(chain.phase_coordinates(y), extrema, direction) + offset
        return jnp.where(mask, d, jnp.inf)

    def cond_fn(t, y, args, **kwargs):
        return jnp.min(stage_distances(y))

    t1 = horizon(chain, y0, jnp.abs(rate), extrema)
    branch = jnp.where(mask, 0 if direction == EXTEND else 2, -1)
    sol = dfx.diffeqsolve(
        dfx.ODETerm(chain.stage_vector_field),
        solver.diffrax_solver(),
        t0=0.0,
        t1=t1,
        dt0=None,
        y0=y0,
        args=(rate, branch),
        saveat=dfx.SaveAt(t1=True),
        stepsize_controller=solver.controller(),
        event=dfx.Event(cond_fn, root_finder=solver.root_finder(), direction=False),
        max_steps=solver.max_steps,
        throw=False,
    )
    y = sol.ys[0]
    d = stage_distances(y)
    ok = sol.result == dfx.RESULTS.event_occurred
    winner = jnp.where(ok, jnp.argmin(d), -1)
    return Crossing(winner, sol.ts[0], y, d, sol.result, ok)


def pair_margin(
    chain: Chain,
    y0: Float[Array, " state"],
    rate: Float[Array, ""],
    a: Int[Array, ""] | int,
    b: Int[Array, ""] | int,
    direction: int,
    solver: Solver,
) -> Float[Array, ""]:
    """Smooth margin between candidates `a` and `b` (0-based): d_b - d_a at the first
    time either reaches its threshold. Positive where `a` wins, negative where `b`
    wins, zero at the critical rate where both arrive at the same instant.

    It is continuous in the rate and smooth on each side of the root; both sides
    define the same root, so the implicit function theorem applied on either side
    gives the critical rate's exact derivative.
    """
    mask = jnp.zeros(chain.n, bool).at[a].set(True).at[b].set(True)
    crossing = first_crossing(chain, y0, rate, mask, direction, solver)
    margin = crossing.distances[b] - crossing.distances[a]
    return jnp.where(crossing.ok, margin, jnp.nan)
