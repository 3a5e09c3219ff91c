"""A design step, compiled once, and the loop around it.

`step(problem, state) -> (state, report)` is one compiled call (`_step`):

1. the critical rate of every pair that had one is found again by safeguarded Newton,
   warm-started from the last root inside +-3 % of it (`_root`: two or three solves
   with the margin's slope, all pairs vmapped together);
2. only if some pair has no root now, every such pair is searched again in the same
   step: its margin on a log grid of its search range (one vmapped sweep), then Newton
   from the bracket it shows, or an anchor, or a jump (`search`);
3. one batched solve in forward mode gives every target margin and every root's
   margin with their derivatives in u (and the roots' in v, so that the implicit
   function theorem gives dv/du = -(dm/du)/(dm/dv));
4. whole-cycle goals add the anchored and squeezed pairs and the cascade samples,
   each only where there are some (a `lax.cond`);
5. the loss is assembled from what the solves observed (`_loss`), differentiated in
   reverse mode and chained with their tangents, and optax takes the step.

The loop (`run`) is plain Python around it: progress, stop rules, checkpoints.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._critical import tolerances
from .._programs import program
from .._root import newton_root
from .._stage import stage_margin
from ._loss import (
    CLEAN_MARGIN,
    MARGIN_SCALE,
    Observed,
    cascade_speeds,
    clean_margins,
    loss_terms,
    margins_and_tangents,
    member_margins,
    member_starts,
    stage_gaps,
)
from ._problem import SEARCH_POINTS, DesignError, DesignProblem, concat
from ._state import ANCHORED, NONE, ROOT, SQUEEZED, DesignState, save

WARM = 0.03  # a warm root is looked for within +-3 % of the last one
SEARCH_BATCH = 8  # pairs searched at a time when their roots are lost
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


def _newton(problem: DesignProblem, chain, lo, hi, guess, active, index=None):
    """Newton for the roots of the pairs `index` (default all) in their brackets
    (vmapped; inactive pairs take no step): the roots (NaN where unconverged) and
    whether each converged."""
    x_tol, m_tol = tolerances(problem.solver, lo.dtype)
    pairs = problem.pairs.members
    if index is not None:
        pairs = jax.tree.map(lambda x: x[index], pairs)
    _, extrema, y0 = member_starts(problem, chain, pairs)

    def one(extrema, y0, direction, mask, element, lo, hi, guess, active):
        def margin(speed):
            return stage_margin(
                chain, y0, direction * speed, mask, element, direction, problem.solver, extrema, dfx.ForwardMode()
            )

        root = newton_root(margin, lo, hi, guess, x_tol, m_tol, active=active)
        return jnp.where(root.converged, root.speed, jnp.nan), root.converged

    return jax.vmap(one)(extrema, y0, pairs.direction, pairs.mask, pairs.element, lo, hi, guess, active)


def track(problem: DesignProblem, chain, state: DesignState):
    """Each pair's root found again near its last one (where it had one)."""
    active = state.status == ROOT
    r = jnp.where(active, state.roots, 1.0)
    return _newton(problem, chain, r * (1 - WARM), r * (1 + WARM), r, active)


def search(problem: DesignProblem, chain, need):
    """For the pairs in `need`, `SEARCH_BATCH` at a time (a while loop: one lost root
    costs one small batch, not a sweep of every pair): the pair margin on
    `SEARCH_POINTS` log-spaced speeds of the search range and at the motor's edges;
    Newton from the first cell where it changes sign (a wins below, b above); where that
    does not converge the margin jumps (SQUEEZED, at the cell's middle); without such a
    cell, a whole-cycle pair is ANCHORED (its first candidate must win at the motor's low
    edge where it loses there, its second at the high edge). Returns the roots, status
    and anchors of every pair (those not in `need` as NONE)."""
    p = len(problem.pairs)
    k = min(p, SEARCH_BATCH)
    dtype = problem.theta0.dtype

    def body(carry):
        left, roots, status, anchor = carry
        index = jnp.argsort(~left, stable=True)[:k]  # the pairs still to search first
        take = left[index]
        r, st, an = _search_some(problem, chain, index, take)
        roots = roots.at[index].set(jnp.where(take, r, roots[index]))
        status = status.at[index].set(jnp.where(take, st, status[index]))
        anchor = anchor.at[index].set(jnp.where(take[:, None], an, anchor[index]))
        return left.at[index].set(False), roots, status, anchor

    init = (need, jnp.full(p, jnp.nan, dtype), jnp.full(p, NONE), jnp.zeros((p, 2), bool))
    _, roots, status, anchor = jax.lax.while_loop(lambda c: jnp.any(c[0]), body, init)
    return roots, status, anchor


def _search_some(problem: DesignProblem, chain, index, need):
    pairs = jax.tree.map(lambda x: x[index], problem.pairs)
    lo, hi = problem.spec.motor
    unit = jnp.linspace(0.0, 1.0, SEARCH_POINTS)
    grid = pairs.search[:, :1] * (pairs.search[:, 1:] / pairs.search[:, :1]) ** unit
    speeds = jnp.concatenate([grid, jnp.broadcast_to(jnp.asarray([lo, hi]), (len(index), 2))], axis=1)
    k, g = speeds.shape
    members = jax.tree.map(lambda x: jnp.repeat(x, g, axis=0), pairs.members)
    m = member_margins(problem, chain, members, speeds.reshape(-1)).reshape(k, g)
    m_grid, m_lo, m_hi = m[:, :SEARCH_POINTS], m[:, -2], m[:, -1]
    change = (m_grid[:, :-1] > 0) & (m_grid[:, 1:] < 0)
    j = jnp.argmax(change, axis=1)
    bracketed = need & jnp.any(change, axis=1)
    b_lo, b_hi = jnp.take_along_axis(grid, j[:, None], 1)[:, 0], jnp.take_along_axis(grid, j[:, None] + 1, 1)[:, 0]
    roots, converged = _newton(problem, chain, b_lo, b_hi, jnp.full(k, jnp.nan), bracketed, index)
    cycle = pairs.stage >= 0
    squeezed = bracketed & ~converged & cycle
    anchored = need & ~bracketed & cycle
    status = jnp.where(converged, ROOT, jnp.where(squeezed, SQUEEZED, jnp.where(anchored, ANCHORED, NONE)))
    roots = jnp.where(converged, roots, jnp.where(squeezed, jnp.sqrt(b_lo * b_hi), jnp.nan))
    anchor = jnp.stack([anchored & (m_lo < 0), anchored & (m_hi > 0)], axis=1)
    return roots, status, anchor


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


def _maybe(pred, fn, shapes):
    """`fn()` where `pred`, else zeros shaped like `shapes` (a `lax.cond`: under jit
    only one branch runs)."""
    return jax.lax.cond(pred, fn, lambda: jax.tree.map(jnp.zeros_like, shapes))


# -- the step ---------------------------------------------------------------------------


@program
def _step(problem: DesignProblem, state: DesignState):
    TRACES["step"] += 1
    u = state.u
    chain = jax.lax.stop_gradient(problem.chain_of(u))
    roots, found = track(problem, chain, state)
    need = ~found
    status = jnp.where(found, ROOT, NONE)
    anchor = jnp.zeros_like(state.anchor)

    def searched():
        r, s, a = search(problem, chain, need)
        return jnp.where(need, r, roots), jnp.where(need, s, status), a

    roots, status, anchor = jax.lax.cond(jnp.any(need), searched, lambda: (roots, status, anchor))
    found = status == ROOT
    spec = problem.spec

    # target margins and root margins, with their tangents, in one batched solve
    samples, pairs = problem.samples, problem.pairs.members
    if samples.delta is not None:
        pairs = dataclasses.replace(pairs, delta=jnp.zeros((len(pairs), chain.n, 2), u.dtype))
    members = concat(samples, pairs) if len(samples) else pairs
    s = len(samples)
    at = jnp.concatenate([problem.sample_speeds, jnp.where(found, roots, 1.0)])
    m, dm_du, dm_dv = margins_and_tangents(
        problem, u, lambda c, v, adj: member_margins(problem, c, members, v, adj), at, speed_tangent=True
    )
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
            fn = lambda c, v, adj: clean_margins(problem, c, v, adj)  # noqa: E731
            return margins_and_tangents(problem, u, fn, speeds)[:2]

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
    new = DesignState(
        optax.apply_updates(u, updates),
        opt_state,
        state.step + 1,
        jnp.where(found | (status == SQUEEZED), roots, jnp.nan),
        jnp.where(found, ROOT, jnp.where(status == ROOT, NONE, status)),
        anchor,
        cascades,
    )
    report = Report(value, terms, m[:s], obs.roots, found, narrowest, missing, clean_worst, met, finite, grad)
    # strongly typed, as `DesignState.init` makes them: the next step is the same program
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype), new), report


def step(problem: DesignProblem, state: DesignState) -> tuple[DesignState, Report]:
    """One design step from `state`: the next state and what the step saw at `state`
    (one compiled call; the history is carried over, not appended)."""
    new, report = _step(problem, state.arrays())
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
