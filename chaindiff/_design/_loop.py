"""A design step, a few compiled calls, and the loop around it.

`step(problem, state) -> (state, report)` runs five parts, in three compiled programs
of which two are shared with the rest of chaindiff, so that a design traces and
compiles little that its verification does not use too:

1. the critical rate of every pair that had one is found again by safeguarded Newton,
   warm-started where the last step predicted it (the last root moved with u to first
   order, by the implicit function theorem), inside +-3 % of that (one to four solves
   with the margin's slope, `WARM_STEPS` at most, all pairs in one vmapped call:
   `critical_speeds`, the program `critical_rates` refines its brackets with);
2. only if some pair has no root now, every such pair is searched again in the same
   step: its margin on a log grid of its search range (the sweeps' program, in its
   batches: `crossings_by_speed`), then Newton from the bracket it shows (all of them in one
   call again, at most `SEARCH_STEPS` evaluations each), or an anchor, or a jump
   (`search`);
3. one batched solve gives every target margin and every root's margin, and one in
   forward mode their derivatives in u (and the roots' in v, so that the implicit
   function theorem gives dv/du = -(dm/du)/(dm/dv)) where the loss or the step needs
   them: every root, and the samples short of the margin asked (`_live_tangents`);
4. whole-cycle goals add the anchored and squeezed pairs and the cascade samples,
   each only where there are some (a `lax.cond`);
5. the loss is assembled from what the solves observed (`_loss`), differentiated in
   reverse mode and chained with their tangents, and optax takes the step.

Parts 3 to 5 are one compiled program (`_update`), traced once per problem shape.
The loop (`run`) is plain Python around the step: progress, stop rules, checkpoints.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._batch import bucket, crossings_by_speed
from .._chain import Chain
from .._critical import critical_speeds
from .._programs import program
from .._root import MAX_STEPS
from .._stage import winning_margin
from ._loss import (
    CLEAN_MARGIN,
    MARGIN_SCALE,
    Observed,
    cascade_speeds,
    clean_margins,
    live_cascades,
    live_targets,
    loss_terms,
    margins_and_tangents,
    member_margins,
    member_starts,
    stage_gaps,
)
from ._problem import SEARCH_POINTS, DesignError, DesignProblem, concat
from ._state import ANCHORED, NONE, ROOT, SQUEEZED, DesignState, save

WARM = 0.03  # a warm root is looked for within +-3 % of the last one
PREDICTED = 0.25  # ... around where the last step predicted it, if that moved it by less
WARM_STEPS = 6  # ... in this many margin evaluations: a warm root inside converges in 1-4
# (measured, four-element demo), one that left the bracket would take 32 halvings
# towards its edge, and the batch runs in lock step, so it is searched again instead
SEARCH_STEPS = 12  # Newton evaluations of a lost root from its grid cell: a root converges
# in 2-6 (measured, four-element demo), a margin that jumps across zero would bisect
# its cell 32 times, holding the batch, before it is taken as the jump it is
SEARCH_PAIRS = 8  # lost roots refined at a time (where there are more pairs)
CASCADE_BATCH = 16  # cascade samples differentiated at a time (only the live ones are)
LIVE_SAMPLES = 4  # target samples differentiated with the pairs' roots in one batch
# (only those short of the margin asked are: 0 to 2 of demo 1's 20 at every step)
CASCADE_STEP = 0.02  # once the cascade term is on, no step moves u further (2-norm)
# the trust region that enforces it: updates scaled down to that norm when longer
TRUST_REGION = optax.clip_by_global_norm(CASCADE_STEP)

TRACES = {"step": 0}  # how often the step was traced (a test counts them)


class Report(eqx.Module):
    """What one step saw, at the state it started from (arrays)."""

    loss: jax.Array
    terms: dict
    margins: jax.Array  # target margins, per sample
    roots: jax.Array  # critical rates |v| of the pairs (NaN where none)
    found: jax.Array
    narrowest: jax.Array  # narrowest whole-cycle interval (mm/s; NaN if none known)
    missing: jax.Array  # whole-cycle critical rates not found
    clean_worst: jax.Array  # smallest used cascade margin (NaN if none)
    met: jax.Array
    finite: jax.Array  # the loss and its gradient are finite
    grad: jax.Array  # the loss's gradient in u, (t, d)


# -- the pieces of a step -------------------------------------------------------------


@program
def _starts(problem: DesignProblem, u):
    """The chain at u and the start state of every pair's stage `(p, state)`."""
    chain = problem.chain_of(u)
    return chain, member_starts(problem, chain, problem.pairs.members)[2]


def chain_at(problem: DesignProblem, u) -> Chain:
    """`problem.chain_of(u)`, by the step's own compiled program (no eager ops)."""
    return _starts(problem, jnp.asarray(u, problem.theta0.dtype))[0]


def batch_sizes(p: int) -> tuple[int, int]:
    """The Newton batches of a design with `p` pairs: every pair's warm iteration in one
    batch (padded as `critical_rates` pads its own for up to 8 pairs, so that they share
    a compilation; exactly `p` beyond, since a padded member costs as much as a real
    one), and lost roots `SEARCH_PAIRS` at a time (or in that same batch)."""
    full = bucket(p, least=4) if p <= SEARCH_PAIRS else p
    return full, min(full, SEARCH_PAIRS)


class _Pairs:
    """The pairs' members as numpy arrays, with the chain and start states of one step
    (host side: the roots are found by the shared programs `critical_speeds` and
    `crossings_by_speed`)."""

    def __init__(self, problem: DesignProblem, chain, y0):
        m = problem.pairs.members
        self.problem, self.chain, self.y0 = problem, chain, np.asarray(y0)
        self.mask, self.element, self.direction = (np.asarray(x) for x in (m.mask, m.element, m.direction))
        self.sizes = batch_sizes(len(problem.pairs))

    def newton(self, index, lo, hi, guess, max_steps=MAX_STEPS, size=None):
        """Newton for the pairs `index` in their brackets, at most `max_steps` margin
        evaluations each: roots (NaN where unconverged) and whether each converged. All
        pairs in one batch, or `SEARCH_PAIRS` at a time when few are asked for (or
        batches of `size`)."""
        full, some = self.sizes
        size = size or (full if len(index) > some else some)
        found, converged = np.full(len(index), np.nan), np.zeros(len(index), bool)
        for start in range(0, len(index), size):
            part = slice(start, start + size)
            who = index[part]
            found[part], converged[part] = critical_speeds(
                self.chain, self.y0[who], self.mask[who], self.element[who], self.direction[who],
                lo[part], hi[part], guess[part], max_steps, self.problem.solver, size,
            )  # fmt: skip
        return found, converged

    def margins(self, index, speeds):
        """The margin of pair `index[k]` at every speed of row k of `speeds` `(k, g)` (NaN
        where the solve failed), in the sweeps' batches (`crossings_by_speed`)."""
        take = np.repeat(index, speeds.shape[1])
        c = crossings_by_speed(
            self.chain, self.y0[take], self.mask[take], speeds.reshape(-1), self.direction[take], self.problem.solver
        )
        return winning_margin(c.distances, self.element[take], c.ok).reshape(speeds.shape)


def track(pairs: _Pairs, last, status):
    """Each pair's root found again near its last one (where it had one): roots (NaN
    where none) and whether each was found."""
    index = np.flatnonzero(status == ROOT)
    found, converged = np.full(len(status), np.nan), np.zeros(len(status), bool)
    if index.size:
        r = last[index]
        found[index], converged[index] = pairs.newton(index, r * (1 - WARM), r * (1 + WARM), r, max_steps=WARM_STEPS)
    return found, converged


def search(pairs: _Pairs, need):
    """For the pairs in `need`: the pair margin on `SEARCH_POINTS` log-spaced speeds of
    its search range and at the motor's edges (one sweep of them all); Newton from the
    first cell where it changes sign (a wins below, b above); where that does not
    converge the margin jumps (SQUEEZED, at the cell's middle); without such a cell, a
    whole-cycle pair is ANCHORED (its first candidate must win at the motor's low edge
    where it loses there, its second at the high edge). Returns the roots, status and
    anchors of every pair (those not in `need` as NONE)."""
    problem = pairs.problem
    p = len(problem.pairs)
    index = np.flatnonzero(need)
    k = index.size
    lo, hi = problem.spec.motor
    bounds = np.asarray(problem.pairs.search)[index]
    grid = bounds[:, :1] * (bounds[:, 1:] / bounds[:, :1]) ** np.linspace(0.0, 1.0, SEARCH_POINTS)
    m = pairs.margins(index, np.concatenate([grid, np.broadcast_to([lo, hi], (k, 2))], axis=1))
    m_grid, m_lo, m_hi = m[:, :SEARCH_POINTS], m[:, -2], m[:, -1]
    change = (m_grid[:, :-1] > 0) & (m_grid[:, 1:] < 0)
    j = np.argmax(change, axis=1)
    bracketed = np.any(change, axis=1)
    b_lo, b_hi = grid[np.arange(k), j], grid[np.arange(k), j + 1]
    found, converged = np.full(k, np.nan), np.zeros(k, bool)
    if bracketed.any():
        b = np.flatnonzero(bracketed)
        found[b], converged[b] = pairs.newton(
            index[b], b_lo[b], b_hi[b], np.full(b.size, np.nan), max_steps=SEARCH_STEPS
        )
    cycle = np.asarray(problem.pairs.stage)[index] >= 0
    squeezed = bracketed & ~converged & cycle
    anchored = ~bracketed & cycle
    roots_, status, anchor = np.full(p, np.nan), np.full(p, NONE), np.zeros((p, 2), bool)
    status[index] = np.where(converged, ROOT, np.where(squeezed, SQUEEZED, np.where(anchored, ANCHORED, NONE)))
    roots_[index] = np.where(converged, found, np.where(squeezed, np.sqrt(b_lo * b_hi), np.nan))
    anchor[index] = np.stack([anchored & (m_lo < 0), anchored & (m_hi > 0)], axis=1)
    return roots_, status, anchor


def find_roots(problem: DesignProblem, state: DesignState):
    """Steps 1 and 2 of a step (module docstring): every pair's root, status and
    anchors at `state.u`, numpy `(p,)`, `(p,)`, `(p, 2)`."""
    pairs = _Pairs(problem, *_starts(problem, state.u))
    found_roots, found = track(pairs, np.asarray(state.roots), np.asarray(state.status))
    status, anchor = np.where(found, ROOT, NONE), np.zeros((len(found), 2), bool)
    need = ~found
    if need.any():
        r, st, an = search(pairs, need)
        found_roots, status, anchor = np.where(need, r, found_roots), np.where(need, st, status), an
    return found_roots, status, anchor


def _win_members(problem: DesignProblem, status, roots, anchor):
    """The margins asked of anchored and squeezed pairs: slot 2p the low-edge anchor
    (a must win at the motor's low edge) or the jump (b must win the whole stage
    there), slot 2p + 1 the high-edge anchor (b at the high edge)."""
    pairs = problem.pairs
    lo, hi = problem.spec.motor
    m = pairs.members
    a, b = m.element, pairs.b
    squeezed = status == SQUEEZED
    first = dataclasses.replace(
        m,
        mask=jnp.where(squeezed[:, None], pairs.stage_mask, m.mask),
        element=jnp.where(squeezed, b, a),
    )
    second = dataclasses.replace(m, element=b)
    both = jax.tree.map(lambda x, y: jnp.stack([x, y], axis=1).reshape((-1, *x.shape[1:])), first, second)
    speeds = jnp.stack([jnp.where(squeezed, roots, lo), jnp.full_like(roots, hi)], axis=1).reshape(-1)
    use = jnp.stack([squeezed | ((status == ANCHORED) & anchor[:, 0]), (status == ANCHORED) & anchor[:, 1]], 1)
    kind = jnp.stack([jnp.where(squeezed, 1.0, 0.0), jnp.zeros_like(roots)], axis=1)
    return both, speeds, use.reshape(-1), kind.reshape(-1)


def _live_tangents(problem: DesignProblem, u, fn, speeds, live, size: int, speed_tangent: bool = False):
    """The derivatives of the margins `fn(chain, speeds[rows], adjoint, rows)` in u
    `(n, t, d)` (and, where `speed_tangent`, in each one's own speed `(n,)`), only for
    the rows `live`: zero elsewhere, where the loss has no gradient. In forward mode
    (`margins_and_tangents`), `size` rows at a time, the live rows first, in as many
    batches as there are live rows (a `fori_loop`): exact, with no cap, and a
    tangent's cost is per row, so a solve of the few live rows costs as much as their
    share of one of all rows."""
    n = live.shape[0]
    size = min(size, n)
    order = jnp.argsort(~live, stable=True)  # the live rows first
    order = jnp.concatenate([order, order[: (-n) % size]])
    count = jnp.sum(live)

    def batch(k, acc):
        du, dv = acc
        at = k * size + jnp.arange(size)
        rows = jax.lax.dynamic_slice(order, (k * size,), (size,))
        _, dm_du, dm_dv = margins_and_tangents(
            problem, u, lambda c, v, adj: fn(c, v, adj, rows), speeds[rows], speed_tangent=speed_tangent
        )
        keep = at < count  # the padding and the rows past the live ones
        du = du.at[rows].add(jnp.where(keep[:, None, None], dm_du, 0.0))
        if speed_tangent:
            dv = dv.at[rows].add(jnp.where(keep, dm_dv, 0.0))
        return du, dv

    batches = (count + size - 1) // size
    zeros = (jnp.zeros((n, *u.shape), u.dtype), jnp.zeros(n, u.dtype))
    du, dv = jax.lax.fori_loop(0, batches, batch, zeros)
    return du, (dv if speed_tangent else None)


def _member_margins(problem: DesignProblem, u, chain, members, speeds, s: int, found):
    """The target margins of the `s` samples and the pairs' margins at their roots
    (`members`, at `speeds`), with their derivatives in u `(n, t, d)` and in the speed
    `(n,)`: the margins of all in one plain batched solve, the derivatives only where
    the loss or the step needs them (`_live_tangents`): a sample whose margin is short
    of the one asked (`live_targets`), and every pair with a root (`found`: its
    implicit-function gradient and the next step's warm start). Demo 1 asks 22 rows,
    of which 2 to 4 are live."""
    s_live = min(s, LIVE_SAMPLES)
    p = len(members.element) - s
    if s == 0:  # every row is a root: one forward-mode solve of them all
        return margins_and_tangents(
            problem, u, lambda c, v, adj: member_margins(problem, c, members, v, adj), speeds, speed_tangent=True
        )
    m = member_margins(problem, chain, members, speeds)
    live = jnp.concatenate([live_targets(m[:s], problem.spec.margin), found])

    def fn(c, v, adj, rows):
        return member_margins(problem, c, jax.tree.map(lambda x: x[rows], members), v, adj)

    dm_du, dm_dv = _live_tangents(problem, u, fn, speeds, live, p + s_live, speed_tangent=True)
    return m, dm_du, dm_dv


def _cascade_margins(problem: DesignProblem, u, speeds, use):
    """The cascade margins `(c,)` at u and their derivatives `(c, t, d)`, tangents
    only where the loss has a gradient (`live_cascades`: a few of the samples; 4 of
    168 in demo 2), `CASCADE_BATCH` at a time (`_live_tangents`)."""
    clean = clean_margins(problem, problem.chain_of(u), speeds)
    live = live_cascades(clean, use)

    def fn(c, v, adj, rows):
        return clean_margins(problem, c, v, adj, rows=rows)

    du, _ = _live_tangents(problem, u, fn, speeds, live, CASCADE_BATCH)
    return clean, du


def _maybe(pred, fn, shapes):
    """`fn()` where `pred`, else zeros shaped like `shapes` (a `lax.cond`: under jit
    only one branch runs)."""
    return jax.lax.cond(pred, fn, lambda: jax.tree.map(jnp.zeros_like, shapes))


# -- the step ---------------------------------------------------------------------------


@program
def _update(problem: DesignProblem, state: DesignState, roots, status, anchor):
    """Steps 3 to 5 of a step (module docstring), from the roots, status and anchors
    that steps 1 and 2 found at `state.u`: the next state and the report."""
    TRACES["step"] += 1
    u = state.u
    chain = jax.lax.stop_gradient(problem.chain_of(u))
    found = status == ROOT
    spec = problem.spec

    # target margins and root margins, with their tangents, in one batched solve
    samples, pairs = problem.samples, problem.pairs.members
    if samples.delta is not None:
        pairs = dataclasses.replace(pairs, delta=jnp.zeros((len(pairs), chain.n, 2), u.dtype))
    members = concat(samples, pairs) if len(samples) else pairs
    s = len(samples)
    at = jnp.concatenate([problem.sample_speeds, jnp.where(found, roots, 1.0)])
    m, dm_du, dm_dv = _member_margins(problem, u, chain, members, at, s, found)
    good = found & (dm_dv[s:] < 0)
    found = found & good
    root_du = jnp.where(found[:, None, None], -dm_du[s:] / jnp.where(found, dm_dv[s:], 1.0)[:, None, None], 0.0)

    # whole-cycle goals: anchored and squeezed pairs, cascades
    n_pairs = len(problem.pairs)
    wins = jnp.zeros(2 * n_pairs, u.dtype)
    wins_du = jnp.zeros((2 * n_pairs, *u.shape), u.dtype)
    win_use, win_kind = jnp.zeros(2 * n_pairs, bool), jnp.zeros(2 * n_pairs, u.dtype)
    n_clean = int(problem.cascades.stage.shape[0])
    clean, clean_du = jnp.zeros(n_clean, u.dtype), jnp.zeros((n_clean, *u.shape), u.dtype)
    clean_use, cascades = jnp.zeros(n_clean, bool), state.cascades
    narrowest, missing = jnp.asarray(jnp.nan, u.dtype), jnp.asarray(0)
    if problem.stages:
        win_members, win_speeds, win_use, win_kind = _win_members(problem, status, roots, anchor)

        def win_margins():
            fn = lambda c, v, adj: member_margins(problem, c, win_members, v, adj)  # noqa: E731
            w, w_du, _ = margins_and_tangents(problem, u, fn, win_speeds)
            return jnp.nan_to_num(w, nan=-1.0), jnp.nan_to_num(w_du)

        wins, wins_du = _maybe(jnp.any(win_use), win_margins, (wins, wins_du))
        gaps, valid = stage_gaps(problem, roots, found)
        narrowest = jnp.min(jnp.where(valid, gaps, jnp.inf), initial=jnp.inf)
        narrowest = jnp.where(jnp.isfinite(narrowest), narrowest, jnp.nan)
        cycle = problem.pairs.stage >= 0
        missing = jnp.sum(cycle & ~found)
        intervals_met = (missing == 0) & (narrowest >= 1.1 * spec.min_interval)
        cascades = state.cascades | intervals_met
        speeds, clean_use = cascade_speeds(problem, roots, found)
        clean_use = clean_use & cascades

        def cascade_margins():
            return _cascade_margins(problem, u, speeds, clean_use)

        clean, clean_du = _maybe(jnp.any(clean_use), cascade_margins, (clean, clean_du))

    obs = Observed(m[:s], jnp.where(found, roots, jnp.nan), found, wins, win_use, win_kind, clean, clean_use)

    def loss(u, margins, roots, wins, clean):
        terms = loss_terms(problem, u, obs._replace(margins=margins, roots=roots, wins=wins, clean=clean))
        return sum(terms.values()), terms

    safe_roots = jnp.where(found, roots, 1.0)
    (value, terms), grads = jax.value_and_grad(loss, argnums=(0, 1, 2, 3, 4), has_aux=True)(
        u, m[:s], safe_roots, wins, clean
    )
    g_u, g_m, g_v, g_w, g_c = grads
    # a failed solve counts as a margin of -1 (a constant): no gradient through it
    sample_du = jnp.where(jnp.isfinite(m[:s])[:, None, None], dm_du[:s], 0.0)
    grad = (
        g_u
        + jnp.tensordot(g_m, sample_du, axes=1)
        + jnp.tensordot(g_v, root_du, axes=1)
        + jnp.tensordot(jnp.where(win_use, g_w, 0.0), wins_du, axes=1)
        + jnp.tensordot(jnp.where(clean_use, g_c, 0.0), clean_du, axes=1)
    )
    finite = jnp.isfinite(value) & jnp.all(jnp.isfinite(grad))

    # stop rule, at the state the step started from
    margins_ok = jnp.all(m[:s] >= spec.margin) if s else jnp.asarray(True)
    critical = [v for k, v in terms.items() if k.startswith("critical")]
    gaps_found = jnp.all(found | (problem.pairs.stage >= 0))
    met = margins_ok & gaps_found & (jnp.all(jnp.stack(critical) == 0.0) if critical else True)
    clean_worst = jnp.min(jnp.where(clean_use, clean, jnp.inf), initial=jnp.inf)
    clean_worst = jnp.where(jnp.isfinite(clean_worst), clean_worst, jnp.nan)
    if problem.stages:
        met = met & intervals_met & (clean_worst >= 0.5 * CLEAN_MARGIN)

    # the update: a fresh optimizer memory when the cascade term comes in (the loss
    # changed), and then a trust region (its samples move with the intervals, and a
    # full step can snap the intervals shut)
    opt = problem.optimizer
    switch = cascades & ~state.cascades
    fresh = opt.init(u)
    opt_state = jax.tree.map(lambda a, b: jnp.where(switch, a, b), fresh, state.opt_state)
    updates, opt_state = opt.update(grad, opt_state, u)
    clipped, _ = TRUST_REGION.update(updates, TRUST_REGION.init(u))
    updates = jax.tree.map(lambda a, b: jnp.where(cascades, a, b), clipped, updates)
    # the next step's warm start of each root: where it moves to with u, to first
    # order (dv/du, above), so that Newton starts closer than the old root, and a root
    # that moves by more than the warm bracket in one step stays in it (the old root
    # is kept where the prediction moves it by more than PREDICTED)
    shift = jnp.einsum("ptd,td->p", root_du, updates)
    predicted = jnp.where(found & (jnp.abs(shift) <= PREDICTED * safe_roots), safe_roots + shift, roots)
    new = DesignState(
        optax.apply_updates(u, updates),
        opt_state,
        state.step + 1,
        jnp.where(found | (status == SQUEEZED), predicted, jnp.nan),
        jnp.where(found, ROOT, jnp.where(status == ROOT, NONE, status)),
        anchor,
        cascades,
    )
    report = Report(value, terms, m[:s], obs.roots, found, narrowest, missing, clean_worst, met, finite, grad)
    # strongly typed, as `DesignState.init` makes them: the next step is the same program
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype), new), report


def prepare(problem: DesignProblem, state: DesignState) -> None:
    """Trace and compile the step's own programs (`_starts`, `_update`, and the Newton
    batches of a problem with many pairs) for `problem`, without taking a step:
    `design` does it in a thread while the checks before the loop run, which compile
    the programs the step shares with them."""
    arrays = state.arrays()
    chain, y0 = _starts(problem, arrays.u)
    full, some = batch_sizes(len(problem.pairs))
    if some < full:  # batch shapes of the Newton iterations that the checks do not compile
        pairs = _Pairs(problem, chain, y0)
        for size in (some, full):  # batches of members that take no step
            ones = np.ones(size)
            pairs.newton(np.zeros(size, int), ones, 2 * ones, ones, max_steps=0, size=size)
    p = len(problem.pairs)
    jax.block_until_ready(
        _update(
            problem,
            arrays,
            jnp.full(p, jnp.nan, arrays.roots.dtype),
            jnp.full(p, NONE, arrays.status.dtype),
            jnp.zeros((p, 2), bool),
        )
    )


def step(problem: DesignProblem, state: DesignState) -> tuple[DesignState, Report]:
    """One design step from `state`: the next state and what the step saw at `state`
    (a few compiled calls, see the module docstring; the history is carried over, not appended)."""
    arrays = state.arrays()
    roots_, status, anchor = find_roots(problem, arrays)
    as_ = lambda x, like: jnp.asarray(x, dtype=like.dtype)  # noqa: E731
    new, report = _update(
        problem, arrays, as_(roots_, arrays.roots), as_(status, arrays.status), as_(anchor, arrays.anchor)
    )
    return new.with_history(state.history), report


# -- the loop ---------------------------------------------------------------------------


def record(state: DesignState, report: Report) -> dict:
    """The history record of the step taken from `state`."""
    margins = np.asarray(report.margins)
    return {
        "step": state.steps_taken,
        "loss": float(report.loss),
        "worst_margin": float(np.min(margins)) if margins.size else float("nan"),
        "met": bool(report.met),
        "terms": {k: float(v) for k, v in report.terms.items()},
    }


def run(
    problem: DesignProblem,
    state: DesignState | None = None,
    steps: int | None = None,
    callback: Callable[[DesignState, Report], bool | None] | None = None,
    checkpoint: str | Path | None = None,
) -> tuple[DesignState, str, bool]:
    """Step from `state` (default: the start) until every goal is met or `steps` (default
    `spec.steps`) steps have been taken. Returns the final state, why it stopped, and
    whether the goals were met.

    `callback(state, report)` is called after every step with the state the step
    started from and its report; returning True stops the run (as an interrupt does).
    With `checkpoint`, the state is saved every `spec.checkpoint_every` steps, at the
    end, and on an interrupt (Ctrl-C, or the callback), always as it was at the start of
    a step, so that resuming from it repeats the run exactly.
    """
    state = DesignState.init(problem) if state is None else state
    steps = problem.spec.steps if steps is None else steps
    every = problem.spec.checkpoint_every
    reason, met = f"step limit ({steps}) reached", False
    try:
        while state.steps_taken < steps:
            try:
                new, report = step(problem, state)
            except eqx.EquinoxRuntimeError as err:  # a NaN met inside a solve
                raise DesignError(f"{_not_finite(state)}: {_runtime_message(err)}") from None
            if not bool(report.finite):
                raise DesignError(_not_finite(state))
            stop = callback(state, report) if callback is not None else None
            if bool(report.met):
                state = state.with_history(state.history + (record(state, report),))
                reason, met = f"every goal met (margin {problem.spec.margin:g}) at step {state.steps_taken}", True
                break
            if stop:
                raise KeyboardInterrupt
            state = new.with_history(state.history + (record(state, report),))
            if checkpoint is not None and state.steps_taken % every == 0:
                save(checkpoint, problem, state)
    except KeyboardInterrupt:
        if checkpoint is not None:
            save(checkpoint, problem, state)
        raise
    if checkpoint is not None:
        save(checkpoint, problem, state)
    return state, reason, met


def _not_finite(state: DesignState) -> str:
    return (
        f"step {state.steps_taken}: the loss or its gradient is not finite (a tuned law left the bistable "
        "region, or a solve failed); the last checkpoint holds the last good design"
    )


def _runtime_message(err: Exception) -> str:
    """The message of an error raised inside compiled code (equinox wraps it in stack
    traces)."""
    lines = str(err).splitlines()
    for line in lines:
        if line.startswith("equinox.EquinoxRuntimeError: "):
            return line.split(": ", 1)[1]
    return lines[0] if lines else type(err).__name__


def progress(problem: DesignProblem, state: DesignState, report: Report, seconds: float) -> str:
    """One line of progress: step, loss, worst target margin and targets met, and for
    whole-cycle goals the narrowest interval against the one asked."""
    parts = [f"step {state.steps_taken:4d}  loss {float(report.loss):.4e}"]
    spec = problem.spec
    if spec.targets:
        m = np.asarray(report.margins)
        owner = np.asarray(problem.sample_target)
        met = sum(bool(np.all(m[owner == k] > 0)) for k in range(len(spec.targets)))
        parts.append(f"worst margin {float(np.min(m)):+.2e}  targets met {met}/{len(spec.targets)}")
    if problem.stages:
        narrow = float(report.narrowest)
        found = "?" if not np.isfinite(narrow) else f"{narrow:+.2f}"
        parts.append(f"narrowest interval {found} mm/s (goal {1.1 * spec.min_interval:.2f})")
        if int(report.missing):
            parts.append(f"{int(report.missing)} critical rates not bracketed")
        if np.isfinite(float(report.clean_worst)):
            parts.append(f"cascade margin {float(report.clean_worst):+.3f} (goal {0.5 * CLEAN_MARGIN:.3f})")
    return "  ".join(parts) + f"  ({seconds:.0f} s)"


__all__ = ["DesignState", "MARGIN_SCALE", "Report", "run", "step"]
