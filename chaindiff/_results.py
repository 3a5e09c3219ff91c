"""chaindiff's result codes: diffrax's, and the outcomes a chain stage adds to them.

`RESULTS` subclasses diffrax's enumeration, as optimistix's does: inside a traced
program a result is an enumeration item (`RESULTS.where`, `RESULTS.promote`, `==`).
Out of a batch, results travel as numpy integer codes (a sweep's batches come back from
worker processes as arrays): `codes` reads them, `name` and `message` turn a code into
the result's name ("event_occurred", "law_range_left", ...) and into a sentence for a
user. Only public interfaces are used: an item is a pytree whose one leaf is its code
(`jax.tree.leaves`), an item is made from a code by `jax.tree.unflatten`, and
`RESULTS[item]` is its message.
"""

from __future__ import annotations

import functools

import diffrax as dfx
import jax
import numpy as np


class RESULTS(dfx.RESULTS):
    """diffrax's result codes, and the outcomes chaindiff adds to them."""

    law_range_left = (
        "an element left the range where its force law is valid (beyond it the law turns over: its stiffness "
        "is negative again outside the spinodal branch, and the element would run away; or, for a fitted law, "
        "its measured data end there)"
    )
    no_crossing = "no candidate reached its threshold within the stage horizon (the chain never snaps)"
    stroke_ended = (
        "the motor reached the end of its stroke (the chain's length left the scene's motor.stroke) before the "
        "stage was done: the stage needs more travel than the stroke allows"
    )


def codes(result) -> np.ndarray:
    """The integer codes of `result` (a `RESULTS` item holding a code or an array of
    them, or codes already), as numpy. An item is a pytree whose one leaf is its code."""
    if isinstance(result, dfx.RESULTS) and not isinstance(result, RESULTS):
        result = RESULTS.promote(result)
    if isinstance(result, RESULTS):
        (value,) = jax.tree.leaves(result)
        return np.asarray(value)
    return np.asarray(result, dtype=int)


def code(name: str) -> int:
    """The integer code of the result called `name`."""
    return int(codes(getattr(RESULTS, name)))


def name(result) -> str:
    """The name of one result (an item or its integer code), e.g. "event_occurred"."""
    k = int(codes(result))
    return _names().get(k, f"result_{k}")


def message(result) -> str:
    """A readable sentence for one result (a diffrax or chaindiff item, or its integer code)."""
    k = int(codes(result))
    return _ADVICE.get(name(k)) or RESULTS[_item(k)]


# The results diffrax 0.7 documents (with optimistix's, which it includes) and
# chaindiff's own. equinox's enumerations list their names only privately, so they are
# named here; tests/test_sweep.py checks that every code of `RESULTS` has one.
NAMES = (
    "successful",
    "max_steps_reached",
    "singular",
    "breakdown",
    "stagnation",
    "conlim",
    "nonfinite_input",
    "nonlinear_max_steps_reached",
    "nonlinear_divergence",
    "nonfinite",
    "dt_min_reached",
    "event_occurred",
    "max_steps_rejected",
    "internal_error",
    "law_range_left",
    "no_crossing",
    "stroke_ended",
)


def _item(k: int) -> RESULTS:
    """The `RESULTS` item of integer code `k` (its pytree, with `k` for its leaf)."""
    return jax.tree.unflatten(jax.tree.structure(RESULTS.successful), [np.asarray(k, np.int32)])


@functools.cache
def _names() -> dict[int, str]:
    """Each code's name (built on first use, in numpy: nothing runs a JAX computation
    at import, before `jax.distributed.initialize` may be called)."""
    return {code(key): key for key in NAMES if hasattr(RESULTS, key)}


_NONFINITE = "the solve met non-finite values: the chain may have left the laws' working range"

# Where diffrax's own message would send a user to the wrong knob, chaindiff's names it.
_ADVICE = {
    "max_steps_reached": "the solver reached max_steps before the end; raise solver.max_steps or loosen rtol/atol",
    "nonlinear_max_steps_reached": (
        "a nonlinear solve did not converge (the event root find locating a threshold crossing, "
        "or an implicit solver's Newton iteration); loosen solver.event_tol or rtol/atol"
    ),
    "singular": "the implicit solver met a singular Jacobian",
    "breakdown": _NONFINITE,
    "nonfinite": _NONFINITE,
}
