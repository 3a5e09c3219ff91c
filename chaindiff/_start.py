"""Stage starts and state strings (MODEL.md section 5).

Default starts: extension from rest at e = 0 (state 0...0); contraction from rest in
1...1 at zero chain force, each element at the zero of its phase-1 branch. An
explicit start is a configuration at rest given as element elongations (mm).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._chain import Chain
from ._errors import ChainDiffError
from ._laws import PHASE_LABELS
from ._stage import CONTRACT, EXTEND

DIRECTIONS = {"extend": EXTEND, "contract": CONTRACT}


def direction_code(direction: str | int) -> int:
    """+1 for "extend", -1 for "contract" (also accepts +1/-1)."""
    if direction in (EXTEND, CONTRACT):
        return int(direction)
    try:
        return DIRECTIONS[direction]
    except KeyError:
        raise ValueError(f"direction must be 'extend' or 'contract', got {direction!r}") from None


def state_string(phases: ArrayLike) -> str:
    """Phase string of a state, element 1 first: codes (0, 1, 2) -> "0", "s", "1"."""
    return "".join(PHASE_LABELS[int(p)] for p in np.asarray(phases))


def start_state(chain: Chain, direction: int, initial: ArrayLike | None = None) -> Float[Array, " state"]:
    """ODE state at the start of a stage.

    `initial` (shape `(N,)`, mm) is an explicit start configuration at rest; `None`
    gives the default start of `direction`. Traceable in the chain's parameters, so
    the default contraction start moves with the laws when they are differentiated.
    """
    if initial is not None:
        initial = jnp.asarray(initial, dtype=float)
        if initial.shape != (chain.n,):
            raise ChainDiffError(
                f"initial configuration needs {chain.n} elongations, got {initial.shape[0] if initial.ndim else 1}"
            )
        return chain.state_from_elongations(initial)
    if direction == EXTEND:
        return chain.rest_state()
    return chain.rest_state(phase1=[True] * chain.n)


def check_default_contraction_start(chain: Chain) -> None:
    """Raise if some element has no zero-force rest in phase 1 (f_min >= 0)."""
    rest = np.asarray(chain.rest_phase1())
    bad = [i + 1 for i in range(chain.n) if not np.isfinite(rest[i])]
    if bad:
        raise ChainDiffError(
            f"element(s) {', '.join(map(str, bad))} have no rest state in phase 1 at zero force "
            "(f_min >= 0): give an explicit start configuration (--initial / initial:)"
        )


def next_state(state: str, element: int, direction: int) -> str:
    """The binary state after `element` (0-based) snaps in `direction`."""
    chars: Sequence[str] = list(state)
    chars[element] = "1" if direction == EXTEND else "0"
    return "".join(chars)
