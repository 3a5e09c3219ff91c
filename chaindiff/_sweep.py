"""Batched rate sweeps: classify many rates of one stage in one compiled call.

Three layers: `sweep` validates and converts; `_sweep_batch` is jitted and vmaps;
`first_crossing` (in `_stage`) is the core for one rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._chain import Chain
from ._errors import ChainDiffError
from ._solver import Solver
from ._stage import Crossing, candidates, first_crossing
from ._start import direction_code, next_state, start_state, state_string


@eqx.filter_jit
def _sweep_batch(
    chain: Chain, y0: Float[Array, " state"], speeds: Float[Array, " m"], direction: int, solver: Solver
) -> Crossing:
    mask = candidates(chain, y0, direction)
    return jax.vmap(lambda s: first_crossing(chain, y0, direction * s, mask, direction, solver))(speeds)


@dataclass(frozen=True)
class Sweep:
    """Classification of a batch of rates of one stage (numpy arrays of shape `(m,)`).

    - `rates`: signed rates (mm/s).
    - `element`: winning element, 1-based; 0 where the solve failed (see `ok`).
    - `next_state`: state after the winner snaps ("" where failed).
    - `time`: crossing time (s).
    - `ok`: whether a crossing was found; `result`: diffrax result message per rate.
    """

    initial_state: str
    rates: np.ndarray
    element: np.ndarray
    next_state: list[str]
    time: np.ndarray
    ok: np.ndarray
    result: list[str]


def sweep(
    chain: Chain,
    rates: ArrayLike,
    direction: str | int = "extend",
    initial: ArrayLike | None = None,
    solver: Solver = Solver(),
) -> Sweep:
    """Which element wins the stage at each of `rates` (|v| in mm/s, shape `(m,)`).

    Failed members are masked (`ok` False, `element` 0) and never classified.
    """
    d = direction_code(direction)
    speeds = np.abs(np.asarray(rates, dtype=float)).ravel()
    if speeds.size == 0 or not np.all(speeds > 0) or not np.all(np.isfinite(speeds)):
        raise ChainDiffError("sweep rates must be finite and non-zero")
    y0 = start_state(chain, d, initial)
    mask = np.asarray(candidates(chain, y0, d))
    if not mask.any():
        raise ChainDiffError("no element can snap from this start in this direction (no candidate)")
    crossing = _sweep_batch(chain, y0, jnp.asarray(speeds), d, solver)
    ok = np.asarray(crossing.ok)
    winner = np.asarray(crossing.winner)
    state0 = state_string(chain.phases(y0))
    messages = [_result_text(r) for r in np.asarray(crossing.result._value)]
    return Sweep(
        initial_state=state0,
        rates=d * speeds,
        element=np.where(ok, winner + 1, 0),
        next_state=[next_state(state0, int(w), d) if good else "" for w, good in zip(winner, ok)],
        time=np.asarray(crossing.time),
        ok=ok,
        result=messages,
    )


def _result_text(code: int) -> str:
    import diffrax as dfx

    for name, item in dfx.RESULTS._name_to_item.items():
        if int(item._value) == int(code):
            return name
    return str(code)
