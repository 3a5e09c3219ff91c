"""Critical speeds of many brackets in one batch: the Newton batches of critical-rate
searches, atlas levels and the design step.

`refine` is the safeguarded Newton iteration (`newton_root`) on one stage's margin
inside a bracket of speeds; `_roots_batch` is one program that vmaps it over a batch
of stages, each with its own start, candidates, direction, bracket and budget of
margin evaluations; `critical_speeds` pads a batch to a few shapes so that the
searches share compilations, `refine_brackets` refines brackets found by a sweep
(stiff ones with the implicit fallback), and `checked_roots` refines every change of
winner of swept starts and checks each root by the winners just below and above it.

Units: speeds |v| in mm/s, states as in `_start` (elongations in mm). Not
differentiable: `critical_rate` (`_critical`) differentiates a root by the implicit
function theorem.
"""

from __future__ import annotations

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._batch import bucket, in_batches
from ._chain import Chain
from ._programs import program
from ._root import MAX_STEPS, newton_root
from ._solver import Solver, _resolvable
from ._stage import stage_margin
from ._stiffness import fallback, first_choice

# Newton stops when a step is shorter than X_TOL of the speed, or when the margin is
# below its noise level: MARGIN_TOL, or 100 rtol for looser solver tolerances (the
# distances are accurate to about the solver's rtol), and the step computed there is
# still taken. In a lower precision both are raised to what it resolves.
X_TOL = 1e-12
MARGIN_TOL = 1e-8


def tolerances(solver: Solver, dtype) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """(x_tol, m_tol) of the Newton iteration for `solver`'s tolerances (traced)."""
    eps = float(jnp.finfo(dtype).eps)
    return jnp.asarray(max(X_TOL, 10 * eps), dtype), jnp.maximum(
        max(MARGIN_TOL, 100 * eps), 100 * _resolvable(solver.rtol)
    )


def refine(chain, y0, lo, hi, guess, mask, element, direction, solver, extrema=None, max_steps=MAX_STEPS):
    """The speed (|v|, mm/s) in [`lo`, `hi`] where the margin of `element` over the
    candidates `mask` of the stage from `y0` crosses zero (a critical rate where `mask`
    holds two candidates), from `guess` where it is inside, in at most `max_steps`
    margin evaluations (see `newton_root`; 0: no step): the `Root` it ended with.
    `direction` may be traced. Not differentiable itself (see `critical_rate`)."""
    chain, y0 = jax.lax.stop_gradient((chain, y0))
    x_tol, m_tol = tolerances(solver, lo.dtype)

    def margin(speed):
        return stage_margin(chain, y0, direction * speed, mask, element, direction, solver, extrema, dfx.ForwardMode())

    return newton_root(margin, lo, hi, guess, x_tol, m_tol, max_steps)


# Each root is checked by classifying the rates this far (relative) below and above it.
CHECKED = 1e-6


@program
def _roots_batch(chain, y0, mask, element, direction, lo, hi, guess, max_steps, solver):
    """Member k: the root in [`lo[k]`, `hi[k]`] of the margin of `element[k]` over the
    candidates `mask[k]` of the stage from `y0[k]` in `direction[k]` (traced +1 / -1),
    by Newton from `guess[k]` in at most `max_steps[k]` evaluations (see `newton_root`).
    The speeds (NaN where unconverged) and whether each converged. One program serves
    `critical_rates` and the design step (`critical_speeds`)."""
    extrema = jax.lax.stop_gradient(chain.extrema())

    def one(y0, mask, element, direction, lo, hi, guess, max_steps):
        root = refine(chain, y0, lo, hi, guess, mask, element, direction, solver, extrema, max_steps)
        return jnp.where(root.converged, root.speed, jnp.nan), root.converged

    return jax.vmap(one)(y0, mask, element, direction, lo, hi, guess, max_steps)


def critical_speeds(
    chain: Chain, y0, mask, element, direction, lo, hi, guess=None, max_steps=MAX_STEPS, solver: Solver = Solver(),
    size=None,
):  # fmt: skip
    """Critical speeds |v| (mm/s) of a batch of stages (numpy arrays with one leading
    axis m: start states `(m, state)`, candidates `(m, n)`, the element whose margin is
    followed `(m,)`, directions `(m,)`, brackets `lo`, `hi` `(m,)` with `element`
    winning at `lo`; optional warm starts `guess`, and the margin evaluations each
    member may take, `max_steps`, one number or `(m,)`, 0 for none): the roots (NaN
    where unconverged) and whether each converged, numpy `(m,)`.
    The batch is padded to `size` members (default `bucket`, at least 4: a few shapes,
    so that the critical-rate searches of a chain, and the steps of a design with few
    pairs, share one compilation)."""
    m = len(lo)
    guess = np.full(m, np.nan) if guess is None else guess
    budget = np.broadcast_to(max_steps, (m,))
    args = [np.asarray(x) for x in (y0, mask, element, direction, lo, hi, guess, budget)]
    if m > ROOTS_BATCH and size is None:
        # many brackets (an atlas's level, a rest atlas's states): batches of
        # ROOTS_BATCH side by side, not one batch that runs in lock step to its slowest
        # member on one core
        return in_batches(_roots_part, (chain, first_choice(solver)), tuple(args), ROOTS_BATCH)
    size = bucket(m, least=4) if size is None else size
    args = [np.concatenate([x, np.repeat(x[-1:], size - m, axis=0)]) for x in args]
    args[-1][m:] = 0  # padded members take no step
    speed, converged = _roots_batch(chain, *(jnp.asarray(x) for x in args), first_choice(solver))
    return np.asarray(speed)[:m], np.asarray(converged)[:m]


# The most brackets `critical_speeds` refines in one batch.
ROOTS_BATCH = 256


def _roots_part(chain, solver: Solver, part):
    """`_roots_batch` of one batch of `critical_speeds` (`in_batches` pads it, the
    padded members repeating the last), numpy out."""
    speed, converged = _roots_batch(chain, *(jnp.asarray(x) for x in part), solver)
    return np.asarray(speed), np.asarray(converged)


def refine_brackets(chain: Chain, y0, mask, element, direction: int, lo, hi, stiff, solver: Solver) -> np.ndarray:
    """The critical speed (|v|, mm/s; NaN where unconverged) in each bracket [`lo[k]`,
    `hi[k]`] of the stage from `y0[k]` over the pair `mask[k]`, `element[k]` winning at
    `lo[k]` (numpy, one leading axis): `critical_speeds` of all of them in one batch,
    two where some are `stiff` (a bracket whose slow end a sweep solved implicitly is
    refined with `solver`'s implicit fallback, where it has one)."""
    stiff = np.asarray(stiff, bool) & (fallback(solver) is not None)
    found = np.full(len(lo), np.nan)
    for group, chosen in ((~stiff, solver), (stiff, fallback(solver))):
        if group.any():
            found[group], _ = critical_speeds(
                chain, y0[group], mask[group], element[group], np.full(group.sum(), direction), lo[group],
                hi[group], solver=chosen,
            )  # fmt: skip
    return found


def checked_roots(chain: Chain, y0, element, speeds, direction: int, stiff, solver: Solver, classify):
    """Every change of winner between neighbouring swept speeds of every start, refined
    to a root and checked as `critical_rates` checks it: by the winners 1e-6 relative
    (`CHECKED`) below and above the root.

    `y0` `(k, state)`: the starts; `element`, `speeds`, `stiff` `(k, s)`: the winner
    (1-based) at each swept speed |v| (mm/s) of each start, and whether the sweep
    solved it implicitly. `classify(rows, speeds)`: the winners (1-based) and ok of the
    stages from the starts `rows` at `speeds` (numpy `(m,)`).

    Returns numpy arrays, one entry a bracket: its start `rows`, the winners below and
    above it `a`, `b` (1-based), its edges `lo`, `hi`, the root `found` (NaN where the
    iteration did not converge) and whether the check confirmed it (`sound`)."""
    rows, cols = np.nonzero(element[:, 1:] != element[:, :-1])
    a, b = element[rows, cols], element[rows, cols + 1]
    lo, hi = speeds[rows, cols], speeds[rows, cols + 1]
    pair = np.zeros((rows.size, chain.n), bool)
    pair[np.arange(rows.size), a - 1] = pair[np.arange(rows.size), b - 1] = True
    found = refine_brackets(chain, y0[rows], pair, a - 1, direction, lo, hi, stiff[rows, cols], solver)
    probe = np.where(np.isfinite(found), found, lo)
    check, check_ok = classify(
        np.concatenate([rows, rows]), np.concatenate([probe * (1 - CHECKED), probe * (1 + CHECKED)])
    )
    m = rows.size
    below_ok, above_ok = check_ok[:m], check_ok[m:]
    sound = np.isfinite(found) & below_ok & above_ok & (check[:m] == a) & (check[m:] == b)
    return rows, a, b, lo, hi, found, sound
