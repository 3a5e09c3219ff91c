"""chaindiff's result codes: diffrax's, and the outcomes a chain stage adds to them.

`RESULTS` subclasses diffrax's enumeration, as optimistix's does: inside a traced
program a result is an enumeration item (`RESULTS.where`, `RESULTS.promote`, `==`).
Out of a batch, results travel as numpy integer codes (a sweep's batches come back from
worker processes as arrays): `codes` reads them, `name` and `message` turn a code into
the result's name ("event_occurred", "law_range_left", ...) and into a sentence for a
user. equinox's enumerations have no public integer view, so `codes` and `_items` are
the one place that reads the enumeration's storage.
"""

from __future__ import annotations

import functools

import diffrax as dfx
import numpy as np


class RESULTS(dfx.RESULTS):
    """diffrax's result codes, and the outcomes chaindiff adds to them."""

    law_range_left = (
        "an element left the range where its force law is valid (beyond it the law turns over: its stiffness "
        "is negative again outside the spinodal branch, and the element would run away; or, for a fitted law, "
        "its measured data end there)"
    )
    no_crossing = "no candidate reached its threshold within the stage horizon (the chain never snaps)"


def codes(result) -> np.ndarray:
    """The integer codes of `result` (a `RESULTS` item holding a code or an array of
    them, or codes already), as numpy."""
    if isinstance(result, dfx.RESULTS) and not isinstance(result, RESULTS):
        result = RESULTS.promote(result)
    if isinstance(result, RESULTS):
        return np.asarray(result._value)
    return np.asarray(result, dtype=int)


def code(name: str) -> int:
    """The integer code of the result called `name`."""
    return int(_items()[name]._value)


def name(result) -> str:
    """The name of one result (an item or its integer code), e.g. "event_occurred"."""
    return _names()[int(codes(result))]


def message(result) -> str:
    """A readable sentence for one result (a diffrax or chaindiff item, or its integer code)."""
    return _messages()[name(result)]


def _items() -> dict:
    return RESULTS._name_to_item


@functools.cache
def _names() -> dict[int, str]:
    return {int(item._value): key for key, item in _items().items()}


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


@functools.cache
def _messages() -> dict[str, str]:
    """Each result's sentence, by name (built on first use, in numpy: comparing items
    runs a JAX computation, which must not happen at import, before
    `jax.distributed.initialize` may be called)."""
    return {key: _ADVICE.get(key, RESULTS[item]) for key, item in _items().items()}
