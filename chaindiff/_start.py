"""Stage starts and state strings (docs/model.md, "Stages").

Default starts: extension from rest at e = 0 (state 0...0); contraction from rest in
1...1 at zero chain force, each element at the zero of its phase-1 branch. An
explicit start is a configuration at rest given as element elongations (mm).
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ._chain import Chain
from ._direction import Direction
from ._errors import ChainDiffError
from ._laws import PHASE_LABELS
from ._stage import EXTEND


def state_string(phases: ArrayLike) -> str:
    """Phase string of a state, element 1 first: codes (0, 1, 2) -> "0", "s", "1"."""
    return "".join(PHASE_LABELS[int(p)] for p in np.asarray(phases))


class Handoff(eqx.Module):
    """A stage start given as a full ODE state `y` (shape `(chain.state_size,)`), not
    necessarily at rest: the state a previous stage left (the dynamic handoff).

    `phases` (codes 0, 1, 2 per element) is the state the previous stage reached. It
    is given rather than recomputed because at a handoff the element that just
    snapped sits exactly on its threshold, where recomputing its phase would be a
    coin toss of rounding.
    """

    y: Float[Array, " state"]
    phases: Int[Array, " n"]  # an array, not static: a new handoff must not recompile

    def __init__(self, y, phases):
        # numpy where both are concrete: an atlas makes one handoff a stage (tens of
        # thousands), and two JAX conversions cost about 0.2 ms each time
        if any(isinstance(x, jax.core.Tracer) for x in (y, phases)):
            self.y, self.phases = jnp.asarray(y), jnp.asarray(phases, dtype=int)
            return
        y = np.asarray(y)
        self.y = y.astype(jax.dtypes.canonicalize_dtype(y.dtype), copy=False)  # as jnp.asarray would
        self.phases = np.asarray(phases, dtype=jax.dtypes.canonicalize_dtype(int))


def start_state(chain: Chain, direction: int, initial: ArrayLike | Handoff | None = None) -> Float[Array, " state"]:
    """ODE state at the start of a stage.

    `initial` is an explicit start configuration at rest (shape `(N,)`, mm), or a
    `Handoff` state; `None` gives the default start of `direction` ("extend" /
    "contract", +1 / -1, or a traced array: then both starts are computed and its sign
    picks one). Traceable
    in the chain's parameters, so the default contraction start moves with the laws
    when they are differentiated.
    """
    if isinstance(direction, str):
        direction = Direction.of(direction)
    if isinstance(initial, Handoff):
        if initial.y.shape != (chain.state_size,):
            raise ChainDiffError(f"handoff state needs {chain.state_size} entries, got {initial.y.shape}")
        return initial.y
    if initial is not None:
        initial = jnp.asarray(initial, dtype=float)
        if initial.shape != (chain.n,):
            raise ChainDiffError(
                f"initial configuration needs {chain.n} elongations, got {initial.shape[0] if initial.ndim else 1}"
            )
        return chain.state_from_elongations(initial)
    if isinstance(direction, int | np.integer):
        return chain.rest_state() if direction == EXTEND else chain.rest_state(phase1=[True] * chain.n)
    # a traced direction (+1 / -1): both starts, the one of its sign taken
    return jnp.where(direction > 0, chain.rest_state(), chain.rest_state(phase1=[True] * chain.n))


def start_phases(chain: Chain, direction: int, initial: ArrayLike | Handoff | None = None, y0=None) -> np.ndarray:
    """Phase codes of each element at the start of a stage (numpy, concrete); `y0`:
    its `start_state`, where already computed."""
    if isinstance(initial, Handoff):
        return np.asarray(initial.phases)
    return np.asarray(chain.phases(start_state(chain, direction, initial) if y0 is None else y0))


def stage_candidates(phases: np.ndarray, direction) -> np.ndarray:
    """Elements that can snap: phase 0 when extending, phase 1 when contracting.
    `phases` `(..., n)`, `direction` one (+1 / -1) or one a row (`phases.shape[:-1]`)."""
    start = np.where(np.asarray(direction) == EXTEND, 0, 2)
    return np.asarray(phases) == np.expand_dims(start, -1)


def check_default_contraction_start(chain: Chain) -> None:
    """Raise if some element has no zero-force rest in phase 1, saying why: f_min >= 0,
    or a phase-1 branch that turns over before it reaches zero force."""
    rest = np.asarray(chain.rest_phase1())
    bad = [i for i in range(chain.n) if not np.isfinite(rest[i])]
    if not bad:
        return
    f_min = np.asarray(chain.extrema().f_min)
    turn = chain.turnovers()
    reasons = []
    for i in bad:
        if f_min[i] >= 0:
            reasons.append(f"element {i + 1}: f_min = {f_min[i]:.4g} N >= 0")
        elif np.isfinite(turn[i]):
            peak = float(chain.law(i).force(turn[i]))
            reasons.append(
                f"element {i + 1}: its phase-1 branch turns over at e = {turn[i]:.4g} mm "
                f"(F = {peak:.4g} N) before reaching zero force"
            )
        else:
            reasons.append(f"element {i + 1}: no zero of its phase-1 branch was found")
    raise ChainDiffError(
        "no rest state in phase 1 at zero force ("
        + "; ".join(reasons)
        + "): give an explicit start configuration (--initial / initial:)"
    )


def next_state(state: str, element: int, direction: int) -> str:
    """The binary state after `element` (0-based) snaps in `direction`."""
    chars: Sequence[str] = list(state)
    chars[element] = "1" if direction == EXTEND else "0"
    return "".join(chars)
