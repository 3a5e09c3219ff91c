"""The root of a margin in a bracket: safeguarded Newton, for critical rates.

A margin m(v) between two candidates is positive below its root (the first candidate
wins), negative above (the second wins), continuous, and smooth on each side of the
root, where its slope changes (the two sides are two smooth functions that vanish at
the same speed). Newton's iteration converges quadratically on either side, so a few
solves (each with the derivative dm/dv, by forward-mode differentiation through the
solve) replace the ~40 halvings of a bisection. The bracket keeps it safe: a step
that would leave it, or that a wrong-signed slope produces, is a bisection instead.

Written for one root; callers vmap it (a batched while loop runs until every member
is done, each member's carry kept once it is).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int


class Root(NamedTuple):
    """Where the iteration ended: `speed` (the root where `converged`), the bracket
    (`lo`, `hi`) it kept, the margin `m` and slope `dm` at its last evaluated speed,
    and the number of margin evaluations `steps`."""

    speed: Float[Array, ""]
    lo: Float[Array, ""]
    hi: Float[Array, ""]
    m: Float[Array, ""]
    dm: Float[Array, ""]
    steps: Int[Array, ""]
    done: Bool[Array, ""]
    converged: Bool[Array, ""]


MAX_STEPS = 32  # margin evaluations of one root at most


def newton_root(fn, lo, hi, guess, x_tol, m_tol, max_steps=MAX_STEPS) -> Root:
    """Root of `fn` (speed -> margin, decreasing through zero) in [`lo`, `hi`].

    `guess` starts the iteration where it lies inside the bracket (a warm start: the
    last root of a moving problem), else the bracket's geometric middle. Converged
    when |m| <= `m_tol` (the margin's noise level) or a Newton step is shorter than
    `x_tol` times the speed; the step computed there is still taken. A bracket that
    shrinks below `x_tol` without that (the margin jumps across zero instead of
    crossing it), a non-finite margin, or `max_steps` evaluations end it unconverged.
    The bracket ends are not evaluated: a warm bracket whose root has moved out of it
    ends unconverged at its edge, so a caller that tracks a moving root gives it a
    few evaluations (`max_steps`, may be traced): converged or lost, not 32 halvings
    towards the edge. `max_steps` 0 (a member of a vmapped batch with nothing to
    find) takes no step.
    """
    dtype = jnp.result_type(lo, hi, float)
    lo, hi = jnp.asarray(lo, dtype), jnp.asarray(hi, dtype)
    guess = jnp.asarray(guess, dtype)
    inside = jnp.isfinite(guess) & (guess > lo) & (guess < hi)
    x0 = jnp.where(inside, guess, jnp.sqrt(lo * hi))
    nan = jnp.asarray(jnp.nan, dtype)
    false = jnp.asarray(False)
    init = Root(x0, lo, hi, nan, nan, jnp.asarray(0), jnp.asarray(max_steps) <= 0, false)

    def body(c: Root) -> Root:
        m, dm = jax.jvp(fn, (c.speed,), (jnp.ones_like(c.speed),))
        finite = jnp.isfinite(m) & jnp.isfinite(dm)
        lo = jnp.where(finite & (m > 0), c.speed, c.lo)
        hi = jnp.where(finite & (m <= 0), c.speed, c.hi)
        newton = c.speed - m / dm
        good = finite & (dm < 0) & (newton >= lo) & (newton <= hi)
        converged = good & ((jnp.abs(m) <= m_tol) | (jnp.abs(newton - c.speed) <= x_tol * c.speed))
        nxt = jnp.where(good, newton, 0.5 * (lo + hi))
        done = converged | ~finite | (hi - lo <= x_tol * nxt)
        return Root(nxt, lo, hi, m, dm, c.steps + 1, done, converged)

    def cond(c: Root):
        return ~c.done & (c.steps < max_steps)

    return jax.lax.while_loop(cond, body, init)
