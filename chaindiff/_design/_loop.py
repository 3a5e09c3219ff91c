"""A design step, a few compiled calls, and the loop around it.

`step(problem, state) -> (state, report)` runs five parts, in three compiled programs
of which two are shared with the rest of chaindiff, so that a design traces and
compiles little that its verification does not use too (docs/design.md, "How a step
runs"):

1. the critical rate of every pair that had one is found again by safeguarded Newton,
   warm-started where the last step predicted it (the last root moved with u to first
   order, by the implicit function theorem), inside +-3 % of that (one to four solves
   with the margin's slope, `WARM_STEPS` at most, all pairs in one vmapped call:
   `critical_speeds`, the program `critical_rates` refines its brackets with);
2. only if some pair has no root now, every such pair is searched again in the same
   step: its margin on a log grid of its search range (the sweeps' program, in its
   batches: `crossings_by_speed`), then Newton from the bracket it shows (all of them in one
   call again, at most `SEARCH_STEPS` evaluations each), or an anchor, or a jump
   (`search`); parts 1 and 2 are `_roots`;
3. one batched solve gives every target margin and every root's margin, and one in
   forward mode their derivatives in u (and the roots' in v, so that the implicit
   function theorem gives dv/du = -(dm/du)/(dm/dv)) where the loss or the step needs
   them: every root, and the samples short of the margin asked (`live_tangents`);
4. whole-cycle goals add the anchored and squeezed pairs and the cascade samples,
   each only where there are some (a `lax.cond`);
5. the loss is assembled from what the solves observed (`_loss`), differentiated in
   reverse mode and chained with their tangents, and optax takes the step.

Parts 3 to 5 are one compiled program (`_update`), traced once per problem shape.
The loop (`run`) is plain Python around the step: progress, stop rules, checkpoints
(what a step reports is `_report`).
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

from .._programs import program
from ._goals import concat
from ._loss import (
    CLEAN_GOAL,
    CLEAN_MARGIN,
    FAILED_MARGIN,
    INTERVAL_GOAL,
    MARGIN_SCALE,
    Observed,
    cascade_speeds,
    clean_margins,
    live_cascades,
    live_tangents,
    live_targets,
    loss_terms,
    margins_and_tangents,
    member_margins,
    rest_states_kept,
    stage_gaps,
)
from ._problem import DesignError, DesignProblem
from ._report import Report, record
from ._roots import PREDICTED, chain_at, compile_newton, find_roots, starts, wins_asked
from ._state import NONE, ROOT, SQUEEZED, DesignState, save

CASCADE_BATCH = 16  # cascade samples differentiated at a time (only the live ones are)
LIVE_SAMPLES = 4  # target samples differentiated with the pairs' roots in one batch
# (only those short of the margin asked are: 0 to 2 of demo 1's 20 at every step)
CASCADE_STEP = 0.02  # once the cascade term is on, no step moves u further (2-norm)
# the trust region that enforces it: updates scaled down to that norm when longer
TRUST_REGION = optax.clip_by_global_norm(CASCADE_STEP)

TRACES = {"step": 0}  # how often the step was traced (a test counts them)


# -- the pieces of a step -------------------------------------------------------------


def _member_margins(problem: DesignProblem, u, chain, members, speeds, s: int, found):
    """The target margins of the `s` samples and the pairs' margins at their roots
    (`members`, at `speeds`), with their derivatives in u `(n, t, d)` and in the speed
    `(n,)`: the margins of all in one plain batched solve, the derivatives only where
    the loss or the step needs them (`live_tangents`): a sample whose margin is short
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

    dm_du, dm_dv = live_tangents(problem, u, fn, speeds, live, p + s_live, speed_tangent=True)
    return m, dm_du, dm_dv


def _cascade_margins(problem: DesignProblem, u, speeds, use):
    """The cascade margins `(c,)` at u and their derivatives `(c, t, d)`, tangents
    only where the loss has a gradient (`live_cascades`: a few of the samples; 4 of
    168 in demo 2), `CASCADE_BATCH` at a time (`live_tangents`)."""
    clean = clean_margins(problem, problem.chain_of(u), speeds)
    live = live_cascades(clean, use)

    def fn(c, v, adj, rows):
        return clean_margins(problem, c, v, adj, rows=rows)

    du, _ = live_tangents(problem, u, fn, speeds, live, CASCADE_BATCH)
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
        none = -jnp.ones(len(pairs), int) if problem.draws is not None else jnp.zeros((len(pairs), chain.n, 2), u.dtype)
        pairs = dataclasses.replace(pairs, delta=none)  # the nominal chain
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
        win_members, win_speeds, win_use, win_kind = wins_asked(problem, status, roots, anchor)

        def win_margins():
            fn = lambda c, v, adj: member_margins(problem, c, win_members, v, adj)  # noqa: E731
            w, w_du, _ = margins_and_tangents(problem, u, fn, win_speeds)
            return jnp.nan_to_num(w, nan=FAILED_MARGIN), jnp.nan_to_num(w_du)

        wins, wins_du = _maybe(jnp.any(win_use), win_margins, (wins, wins_du))
        gaps, valid = stage_gaps(problem, roots, found)
        narrowest = jnp.min(jnp.where(valid, gaps, jnp.inf), initial=jnp.inf)
        narrowest = jnp.where(jnp.isfinite(narrowest), narrowest, jnp.nan)
        cycle = problem.pairs.stage >= 0
        missing = jnp.sum(cycle & ~found)
        intervals_met = (missing == 0) & (narrowest >= INTERVAL_GOAL * spec.min_interval)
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
    met = met & rest_states_kept(problem, problem.chain_of(u).extrema())
    # a design in geometry: within what a printer allows (the box: a start outside it
    # is projected there by the first step) and under the material's strain
    met = met & jnp.all((u >= problem.box[0]) & (u <= problem.box[1]))
    if "strain" in terms:
        met = met & (terms["strain"] == 0.0)
    clean_worst = jnp.min(jnp.where(clean_use, clean, jnp.inf), initial=jnp.inf)
    clean_worst = jnp.where(jnp.isfinite(clean_worst), clean_worst, jnp.nan)
    if problem.stages:
        met = met & intervals_met & (clean_worst >= CLEAN_GOAL * CLEAN_MARGIN)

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
        jnp.clip(optax.apply_updates(u, updates), problem.box[0], problem.box[1]),  # within the printer's bounds
        opt_state,
        state.step + 1,
        jnp.where(found | (status == SQUEEZED), predicted, jnp.nan),
        jnp.where(found, ROOT, jnp.where(status == ROOT, NONE, status)),
        anchor,
        cascades,
        state.u_lin,
    )
    report = Report(value, terms, m[:s], obs.roots, found, narrowest, missing, clean_worst, met, finite, grad)
    # strongly typed, as `DesignState.init` makes them: the next step is the same program
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype), new), report


def prepare(problem: DesignProblem, state: DesignState) -> None:
    """Trace and compile the step's own programs (`_roots.starts`, `_update`, and the
    Newton batches of a problem with many pairs) for `problem`, without taking a
    step: `design` does it in a thread while the checks before the loop run, which
    compile the programs the step shares with them."""
    arrays = state.arrays()
    compile_newton(problem, *starts(problem, arrays.u))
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
    lin = None if problem.beams is None else np.asarray(problem.beams.u_ref)  # where its beams are linearised
    try:
        while state.steps_taken < steps:
            if problem.beams is not None:  # the laws recomputed where u has moved far from them
                state = state.relinearised(problem.spec.relinearise)
                if not np.array_equal(lin, np.asarray(state.u_lin)):
                    problem, lin = problem.linearised(state.u_lin), np.asarray(state.u_lin)
            try:
                new, report = step(problem, state)
            except eqx.EquinoxRuntimeError as err:  # a NaN met inside a solve
                raise DesignError(f"{_not_finite(state)}: {_runtime_message(err)}") from None
            if not bool(report.finite):
                raise DesignError(_not_finite(state))
            if bool(report.met) and lin is not None and not np.array_equal(lin, np.asarray(state.u)):
                state = state.at_own_laws()  # met on laws linearised elsewhere: the step again, on the beams' own
                continue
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


__all__ = ["DesignState", "MARGIN_SCALE", "Report", "chain_at", "prepare", "run", "step"]
