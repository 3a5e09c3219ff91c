"""The atlas's trees of orders, explored a level at a time.

The orders of a stage sequence form a tree: the handoff after "3, 2" is the same
whatever comes next, so each node needs one winning-interval computation (which
element wins from its handoff at which rates, `StageRunner.options`) and one stage
solve per child (`StageRunner.run`). Node by node that is some ten compiled calls a
node: 25 000 nodes for the contraction trees of a five-element chain. `explore` takes
every node of one depth together: one sweep of all their bracketing rates, one Newton
batch of all their changes of winner, one check of all the roots, one batch of all
their children's stage solves (`_batch.solve_members`, `_brackets.refine_brackets`,
a vmapped `_complete.complete_stage`). A node whose search needs more than that (a
bracket hiding a third winner, a failed solve) is searched on its own by `options` or
`run`, which say why where it fails.

Units: mm, s, mm/s.
"""

from __future__ import annotations

import itertools

import jax
import numpy as np

from ._batch import Members, bucket, in_batches, solve_members
from ._brackets import checked_roots
from ._complete import RATE_POINTS, choose_rate, complete_stage
from ._critical import intervals_from, sweep_speeds
from ._direction import Direction
from ._plan import SWEPT, CascadeError, PlanError, StageRunner, cascades_throughout
from ._programs import program
from ._results import codes
from ._stage import EXTEND
from ._start import Handoff, stage_candidates, state_string
from ._stiffness import failed_as_stiff, fallback, first_choice

BATCH = 64  # members per compiled call: the sweeps' smallest batch shape (`bucket`)


def explore(runner: StageRunner, start: Handoff, t0: float, direction: int, remaining: tuple[int, ...]):
    """Every order of `remaining` from `start` (at time `t0`, s): order -> (stages, end
    handoff), or order -> the reason (str) naming the first stage that fails; in the
    order of a depth-first walk, as `_atlas` expects. Each stage is run as
    `StageRunner.run_ahead` runs it: where some element left cannot win the next stage
    from a node's handoff, the stage into the node is run again at the next rates of
    its interval (`_look_ahead`)."""
    out: dict[tuple[int, ...], object] = {}
    frontier = [(start, t0, remaining, (), [], None)]
    while frontier:
        inner = []
        for node_start, t, left, prefix, stages, came in frontier:
            if left:
                inner.append((node_start, t, left, prefix, stages, came))
            else:
                out[prefix] = (stages, node_start)
        options = options_of(runner, [node[0] for node in inner], direction)
        inner, options = _look_ahead(runner, inner, options, direction)
        wanted = []
        for (node_start, t, left, prefix, stages, _), opts in zip(inner, options):
            for element in left:
                rest = tuple(e for e in left if e != element)
                interval, reason = opts[element]
                if interval is None:
                    n = runner.chain.n
                    number = len(stages) + 1 if direction == EXTEND else n + len(stages) + 1
                    why = f"stage {number} ({Direction(direction)}, element {element}): {reason}"
                    for tail in itertools.permutations(rest):
                        out[prefix + (element,) + tail] = why
                    continue
                wanted.append((node_start, t, element, interval, rest, prefix, stages))
        done = runs_of(runner, [(w[0], w[1], w[2], w[3]) for w in wanted], direction)
        frontier = []
        for (node_start, t, element, interval, rest, prefix, stages), result in zip(wanted, done):
            if isinstance(result, PlanError):
                for tail in itertools.permutations(rest):
                    out[prefix + (element,) + tail] = str(result)
                continue
            nxt, stage, point = result
            came = (node_start, t, element, interval, point)
            frontier.append((nxt, stage.t_end, rest, prefix + (element,), stages + [stage], came))
    return dict(sorted(out.items()))


def _look_ahead(runner: StageRunner, inner: list, options: list[dict], direction: int):
    """The nodes `inner` with their `options`, where a node from which some element
    left cannot win is reached again as `StageRunner.run_ahead` would: the stage into
    it run at the next `RATE_POINTS` (one node at a time: few nodes need it)."""
    nodes, out = [], []
    for node, opts in zip(inner, options):
        node_start, t, left, prefix, stages, came = node
        if came is not None and any(opts[e][0] is None for e in left):
            start, t0, element, interval, point = came
            first = (node_start, stages[-1], opts)
            handoff, stage, opts = runner.run_ahead(
                start, t0, element, direction, interval, left, first=first, after=point
            )
            node = (handoff, stage.t_end, left, prefix, stages[:-1] + [stage], came)
        nodes.append(node)
        out.append(opts)
    return nodes, out


def options_of(runner: StageRunner, starts: list[Handoff], direction: int) -> list[dict]:
    """`runner.options(start, direction)` of every start, the critical-rate searches of
    all of them together (`_winning_intervals`)."""
    out: list[dict | None] = [None] * len(starts)
    searched = []
    for k, start in enumerate(starts):
        if stage_candidates(np.asarray(start.phases), direction).sum() == 1:
            out[k] = runner.options(start, direction)  # no search: one candidate
        else:
            searched.append(k)
    intervals = _winning_intervals(runner, [starts[k] for k in searched], direction)
    for k, found in zip(searched, intervals):
        if found is None:  # searched on its own (it says why where it fails)
            out[k] = runner.options(starts[k], direction)
            continue
        phases = np.asarray(starts[k].phases)
        state, mask = state_string(phases), stage_candidates(phases, direction)
        out[k] = {**runner.not_candidates(state, mask, direction), **runner.winning(state, mask, found)}
    return out


def _winning_intervals(runner: StageRunner, starts: list[Handoff], direction: int) -> list[list | None]:
    """`critical_rates(chain, direction, start, rates=motor, count=SWEPT).intervals` of
    every start, or None where its search needs more than one round (a bracket that
    hides a third winner, a failed solve or root)."""
    if not starts:
        return []
    chain, solver, d = runner.chain, runner.solver, direction
    lo, hi = runner.motor
    speeds = sweep_speeds(chain, lo, hi, SWEPT)
    y0 = np.stack([np.asarray(s.y) for s in starts])
    masks = np.stack([stage_candidates(np.asarray(s.phases), d) for s in starts])
    k = len(starts)
    node = np.repeat(np.arange(k), speeds.size)
    members = Members(chain, BATCH)  # (once for both searches below)
    winner, ok, implicit = _crossings(members, y0[node], masks[node], np.tile(speeds, k), d, solver)
    element = (winner + 1).reshape(k, speeds.size)
    good = ok.reshape(k, speeds.size).all(axis=1)
    stiff_at = implicit.reshape(k, speeds.size)
    # every change of winner between neighbouring swept rates, of every start whose
    # sweep succeeded, refined and checked as `critical_rates` does
    searched = np.flatnonzero(good)

    def classify(rows, near):
        at = searched[rows]
        check, check_ok, _ = _crossings(members, y0[at], masks[at], near, d, solver)
        return check + 1, check_ok

    rows, a, b, _, _, found, sound = checked_roots(
        chain, y0[searched], element[searched], np.broadcast_to(speeds, (searched.size, speeds.size)), d,
        stiff_at[searched], solver, classify,
    )  # fmt: skip
    rows = searched[rows]
    out: list[list | None] = []
    for i in range(k):
        mine = rows == i
        if not good[i] or not sound[mine].all():
            out.append(None)
            continue
        roots = sorted(zip(found[mine].tolist(), a[mine].tolist(), b[mine].tolist()))
        state = state_string(np.asarray(starts[i].phases))
        out.append(intervals_from(roots, int(element[i, 0]), (lo, hi), d, state))
    return out


def _crossings(members: Members, y0, mask, speeds, direction: int, solver):
    """Winner (0-based), ok and whether solved implicitly, numpy `(m,)`, of the stages
    from `y0[k]` over `mask[k]` at `speeds[k]` (`members`: the chain side of a batch of
    `BATCH`), in batches of `BATCH` side by side."""
    if speeds.size == 0:
        return np.zeros(0, int), np.zeros(0, bool), np.zeros(0, bool)
    return in_batches(_crossings_part, (members, direction, solver), (y0, mask, speeds), BATCH)


def _crossings_part(members: Members, direction: int, solver, part):
    y0, mask, speeds = part
    crossing, implicit = solve_members(members, y0, mask, speeds, np.full(speeds.size, direction), solver)
    return crossing.winner, crossing.ok, implicit


def runs_of(runner: StageRunner, wanted: list[tuple[Handoff, float, int, tuple]], direction: int) -> list:
    """`runner.run(start, t0, element, direction, interval)` of every `(start, t0,
    element, interval)` in `wanted` (the handoff, the stage and the index of its rate in
    `RATE_POINTS`, or the `PlanError`), their stage solves together (`_complete_stages`),
    a round for each of `RATE_POINTS` that some stage still cascades at; where a solve
    failed as a stiff one does, `run_at` again, which solves it implicitly."""
    out: list = [None] * len(wanted)
    first: dict[int, CascadeError] = {}  # the middle rate's error of the stages that cascade
    pending = list(range(len(wanted)))
    for j, point in enumerate(RATE_POINTS):
        if not pending:
            break
        again = []
        for k, result in zip(pending, _runs_at(runner, [wanted[k] for k in pending], direction, point)):
            if isinstance(result, CascadeError):
                first.setdefault(k, result)
                again.append(k)
            else:
                out[k] = result if isinstance(result, PlanError) else (*result, j)
        pending = again
    for k in pending:
        out[k] = cascades_throughout(first[k])
    return out


def _runs_at(runner: StageRunner, wanted: list[tuple[Handoff, float, int, tuple]], direction: int, point: float):
    """One round of `runs_of`: every stage of `wanted` at `point` of its interval."""
    if not wanted:
        return []
    chain, solver = runner.chain, runner.solver
    size = min(bucket(len(wanted), least=8), BATCH)
    y0 = np.stack([np.asarray(w[0].y) for w in wanted])
    rate = np.array([direction * choose_rate(w[3], point) for w in wanted])
    element = np.array([w[2] - 1 for w in wanted])
    shared = (chain, direction, first_choice(solver))
    t, y, ok, result, phases = in_batches(_runs_part, shared, (y0, rate, element), size)
    # (in numpy for the whole round: per stage, these checks and the end phases' own
    # compiled call took about a fifth of a five-element atlas, in Python)
    again = failed_as_stiff(result) if fallback(solver) is not None else np.zeros(len(wanted), bool)
    out = []
    for k, (start, t0, el, interval) in enumerate(wanted):
        try:
            if again[k]:
                out.append(runner.run_at(start, t0, el, direction, interval, point))
            else:
                solved = (t[k], y[k], ok[k], result[k])
                out.append(runner.handoff(start, t0, el, direction, interval, rate[k], solved, phases[k]))
        except PlanError as err:
            out.append(err)
    return out


def _runs_part(chain, direction: int, solver, part):
    y0, rate, element = part
    # (the direction traced: one program serves the extension and the contraction
    # trees; a static one compiled each batch shape twice, 1-2 s each)
    t, y, ok, result, phases = _complete_stages(chain, y0, rate, element, np.asarray(int(direction)), solver)
    return np.asarray(t), np.asarray(y), np.asarray(ok), codes(result), np.asarray(phases)


@program
def _complete_stages(chain, y0, rate, element, direction, solver):
    """`complete_stage` of every member `(y0[k], rate[k], element[k])` on one chain, in
    `direction` (traced +1 / -1), and the phases of its end state (`Chain.phases`)."""

    def one(y, r, e):
        t, y_end, ok, result = complete_stage(chain, y, r, e, direction, solver)
        return t, y_end, ok, result, chain.phases(y_end)

    return jax.vmap(one)(y0, rate, element)
