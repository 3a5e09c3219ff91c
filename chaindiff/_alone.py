"""Where a stage's winner snaps alone (docs/model.md, "Stages").

The winner of a stage is the first candidate to reach its threshold. That does not
make it the only element that snaps: near a critical rate two candidates are in their
spinodal regions at once, and the one that crossed second can overtake the first,
which then turns back (the stage ends in the other element's state), or a neighbour
snaps too before the winner has entered its new phase (a cascade). A plan only uses
rates at which the winner snaps alone (`_complete.RATE_POINTS`); `snaps_alone` says
where those rates are within each winning interval of a `CriticalRates` result.

The test is the plan's own: run the stage at the rate until its winner has entered its
new phase (`complete_stage`); the winner snapped alone where every other element is
still in the phase it started in. `alone_margin` is that test as a number, the
smallest normalised distance of any other element to the edge of its phase region
then (positive: alone), which the design loss also follows (`cycle_cascades`).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ._chain import Chain
from ._complete import complete_stage
from ._critical import CriticalRates, sweep_speeds
from ._direction import Direction
from ._errors import ChainDiffError
from ._laws import PHASE_LABELS, Extrema
from ._programs import program
from ._results import code as result_code
from ._results import codes, message
from ._simulate import region_distances
from ._solver import Solver
from ._start import Handoff, stage_candidates, start_phases, start_state, state_string
from ._stiffness import failed_as_stiff, fallback, first_choice

FAILED_MARGIN = -1.0  # the margin of a stage whose winner never entered its new phase

# Rates tried in each winning interval, log-spaced strictly inside it. Each change
# between a rate where the winner snaps alone and one where it does not is then
# narrowed ROUNDS times to one of SECTIONS equal parts (in log |v|): to 8^-8 = 2^-24
# of the spacing, about 1e-8 of |v|. Stages are solved BATCH at a time, and the few
# slow ones solved again implicitly IMPLICIT_BATCH at a time (each batch runs as long
# as its slowest member: 1.8 s for 64 members of which 2 were slow, 0.3 s for 8).
SAMPLES = 17
SIDE = 8  # rates tried between a plan stage's rate and each end of its interval (`alone_around`)
SECTIONS, ROUNDS = 8, 8
BATCH, IMPLICIT_BATCH = 64, 8


def alone_margin(chain: Chain, y0, phases, speed, element, direction, solver: Solver, extrema: Extrema, adjoint=None):
    """The stage from `y0` (phases `phases` `(n,)`) at |v| = `speed` (mm/s) in
    `direction` (+1 / -1), run until `element` (0-based, traced) has entered its new
    phase: `(margin, result, phases_end, time)`. `margin` is the smallest normalised
    distance of any other element to the edge of its phase region then (positive where
    `element` snapped alone; `FAILED_MARGIN` where it never entered its new phase),
    `result` the stage's result code, `phases_end` `(n,)` the phases at the end and
    `time` (s) when it ended."""
    t, y_end, ok, result = complete_stage(chain, y0, direction * speed, element, direction, solver, None, adjoint)
    d = region_distances(chain.phase_coordinates(y_end), phases, extrema)
    margin = jnp.min(jnp.where(jnp.arange(chain.n) == element, jnp.inf, d))
    return jnp.where(ok, margin, FAILED_MARGIN), result, chain.phases(y_end), t


@program
def _margins_batch(chain: Chain, y0, phases, speeds, element, direction, solver: Solver):
    extrema = chain.extrema()

    def one(y0, phases, speed, element, direction):
        return alone_margin(chain, y0, phases, speed, element, direction, solver, extrema)

    return jax.vmap(one)(y0, phases, speeds, element, direction)


def _margins(chain, y0, phases, speeds, element, direction, solver):
    """`alone_margin` of the stages from `y0` (`(state,)`, or `(m, state)` one a
    member) in phases `phases` (`(n,)` or `(m, n)`) in `direction` (one, or `(m,)`) at
    `speeds` (numpy `(m,)`) of `element` `(m,)` (numpy): margins, result codes, end
    phases and times, in batches of `BATCH` (one compiled shape for every call, both
    directions); members that failed as stiff stages do with "auto"'s explicit method
    are solved again implicitly (`_stiffness`)."""
    m = len(speeds)
    if m == 0:
        return np.zeros(0), np.zeros(0, int), np.zeros((0, chain.n), int), np.zeros(0)
    y0 = np.broadcast_to(np.asarray(y0, float), (m, np.shape(y0)[-1]))
    phases = np.broadcast_to(np.asarray(phases, int), (m, chain.n))
    direction = np.broadcast_to(np.asarray(direction, int), (m,))
    rows = (y0, phases, np.asarray(speeds, float), np.asarray(element, int), direction)

    def solve(chosen, which, size):
        out = []
        for k in range(0, which.size, size):
            idx = np.resize(which[k : k + size], size)  # the last batch padded with its own members
            res = _margins_batch(chain, *(jnp.asarray(x[idx]) for x in rows), chosen)
            out.append([np.array(x)[: len(which[k : k + size])] for x in (res[0], codes(res[1]), res[2], res[3])])
        return [np.concatenate(x) for x in zip(*out)]

    out = solve(first_choice(solver), np.arange(m), BATCH)
    again = failed_as_stiff(out[1]) & (fallback(solver) is not None)
    if again.any():
        for whole, part in zip(out, solve(fallback(solver), np.flatnonzero(again), IMPLICIT_BATCH)):
            whole[again] = part
    return tuple(out)


@dataclass(frozen=True)
class Alone:
    """Where the winner `element` (1-based) of a winning interval snaps alone: the
    signed sub-ranges `rates` (mm/s, by increasing |v|; empty: nowhere) and, where it
    does not everywhere, `note`: what happens at the signed rate `note_at` (mm/s), the
    middle (in log |v|) of the widest part of the interval where it does not."""

    element: int
    rates: list[tuple[float, float]]
    note: str = ""
    note_at: float | None = None


def snaps_alone(chain: Chain, result: CriticalRates, initial=None, solver: Solver = Solver()) -> list[Alone]:
    """For each winning interval of `result` (the stage from `initial`, as
    `critical_rates` was given it): the rates where its winner snaps alone.

    `SAMPLES` rates strictly inside each interval are tried, and each change between a
    rate where the winner snaps alone and one where it does not is narrowed (`_narrow`,
    to about 1e-8 of |v|). A critical
    rate is never one (two candidates cross at once there); an end of the searched range
    is tried as it is (below the lowest swept rate, where `critical_rates` takes the
    winner as the one found there, the lowest swept rate stands for it)."""
    d = Direction.of(result.direction)
    y0 = start_state(chain, d, initial)
    phases = start_phases(chain, d, initial, y0)
    lo, hi = result.rate_range
    floor = sweep_speeds(chain, lo, hi, max(result.swept, 2))[0]
    critical = {abs(r) for r in result.critical_rates}
    # the rates tried: each interval's ends, and SAMPLES inside it, by increasing |v|
    grids, elements = [], []
    for iv in result.intervals:
        a, b = max(abs(iv.rates[0]), floor), abs(iv.rates[1])
        inside = np.exp(np.log(a) + (np.arange(SAMPLES) + 0.5) / SAMPLES * np.log(b / a))
        grids.append(np.concatenate([[a], inside, [b]]))
        elements.append(iv.element - 1)
    speeds = np.concatenate(grids)
    element = np.repeat(elements, SAMPLES + 2)
    margin, *_ = _margins(chain, y0, phases, speeds, element, d, solver)
    ok = margin > 0
    ok[np.isin(speeds, list(critical))] = False  # a critical rate: two candidates cross at once
    # narrow every change along each interval's grid, all at once
    ok, grid = ok.reshape(len(grids), -1), np.stack(grids)
    rows, cols = np.nonzero(ok[:, 1:] != ok[:, :-1])
    a, b = grid[rows, cols], grid[rows, cols + 1]
    a_ok = ok[rows, cols]
    el = np.asarray(elements)
    a, b = _narrow(a, b, a_ok, lambda k, v: _margins(chain, y0, phases, v, el[rows][k], d, solver)[0] > 0)
    edges = {(r, c): (x if flag else y) for r, c, x, y, flag in zip(rows, cols, a, b, a_ok)}
    ranges = [_runs(grids[k], ok[k], {j: e for (r, j), e in edges.items() if r == k}) for k in range(len(grids))]
    # what happens where a winner does not snap alone: at the middle of its widest gap
    gaps = [_widest_gap(grids[k][0], grids[k][-1], ranges[k]) for k in range(len(grids))]
    shown = [k for k, g in enumerate(gaps) if g is not None]
    notes = _notes(chain, y0, phases, d, solver, [gaps[k] for k in shown], [elements[k] for k in shown])
    notes = dict(zip(shown, notes))
    out = []
    for k, iv in enumerate(result.intervals):
        signed = [(d * x, d * y) for x, y in ranges[k]]
        if signed and abs(iv.rates[0]) < floor and ranges[k][0][0] == floor:
            signed[0] = (iv.rates[0], signed[0][1])  # alone from the lowest swept rate down
        at = None if gaps[k] is None else d * gaps[k]
        out.append(Alone(iv.element, signed, notes.get(k, ""), at))
    return out


def alone_at(chain: Chain, rates, elements, initial=None, solver: Solver = Solver()) -> np.ndarray:
    """Whether the element `elements[k]` (1-based; 0: a failed solve, never alone) snaps
    alone in the stage from `initial` (elongations `(N,)` in mm, a `Handoff`, or `None`:
    the default start) at the signed rate `rates[k]` (mm/s, all of one direction): a
    `Sweep`'s winners checked, numpy bool `(m,)`."""
    rates, elements = np.asarray(rates, float), np.asarray(elements, int)
    if rates.size == 0:
        return np.zeros(0, bool)
    d = Direction.of(int(np.sign(rates[0])) or 1)
    if not np.all(np.sign(rates) == d):
        raise ChainDiffError("alone_at: the rates must all extend or all contract")
    y0 = start_state(chain, d, initial)
    phases = start_phases(chain, d, initial, y0)
    out = np.zeros(rates.size, bool)
    won = elements > 0
    margin, *_ = _margins(chain, y0, phases, np.abs(rates[won]), elements[won] - 1, d, solver)
    out[won] = margin > 0
    return out


def _narrow(a, b, a_ok, alone):
    """Brackets [`a`, `b`] (numpy `(k,)`, |v|) of a change between snapping alone and
    not (`a_ok`: alone at `a`), each narrowed `ROUNDS` times to one of its `SECTIONS`
    parts in log |v|. `alone(rows, speeds)`: whether the stage of bracket `rows[i]`
    snaps alone at `speeds[i]` (numpy). The narrowed `(a, b)`."""
    frac = np.arange(1, SECTIONS) / SECTIONS
    rows = np.repeat(np.arange(a.size), frac.size)
    for _ in range(ROUNDS if a.size else 0):
        inner = a[:, None] * (b / a)[:, None] ** frac  # (brackets, SECTIONS - 1)
        ok = alone(rows, inner.ravel()).reshape(inner.shape)
        points = np.concatenate([a[:, None], inner, b[:, None]], axis=1)
        same = np.concatenate([np.ones((a.size, 1), bool), ok == a_ok[:, None], np.zeros((a.size, 1), bool)], axis=1)
        first = np.argmin(same, axis=1)  # the first point whose status differs from a's
        a, b = points[np.arange(a.size), first - 1], points[np.arange(a.size), first]
    return a, b


def _runs(grid, ok, edges) -> list[tuple[float, float]]:
    """The ranges of |v| over which `ok` holds along `grid`, each ending at the grid's
    end or at the narrowed edge `edges[j]` of the change between `grid[j]` and
    `grid[j + 1]`."""
    out, start = [], None
    for j in range(len(grid)):
        if ok[j] and start is None:
            start = grid[j] if j == 0 else edges[j - 1]
        if start is not None and (j == len(grid) - 1 or not ok[j + 1]):
            out.append((float(start), float(grid[j] if j == len(grid) - 1 else edges[j])))
            start = None
    return out


def _widest_gap(a: float, b: float, ranges) -> float | None:
    """The middle (in log |v|) of the widest part of [a, b] outside `ranges`, or None
    where they cover it (up to the narrowing's precision, 1e-6 relative)."""
    bounds = [a] + [x for r in ranges for x in r] + [b]
    gaps = [(np.log(bounds[i + 1] / bounds[i]), i) for i in range(0, len(bounds), 2)]
    width, i = max(gaps)
    return float(np.sqrt(bounds[i] * bounds[i + 1])) if width > 1e-6 else None


def alone_around(chain: Chain, starts: list[Handoff], stages: list, motor, solver: Solver = Solver()) -> list:
    """For each plan stage `stages[k]` (`_plan.Stage`), run from the handoff
    `starts[k]`: the range of |v| (mm/s) around its rate, within its winning interval,
    over which its element still snaps alone from that handoff, signed like the stage:
    how far the motor may be off that rate at that stage. An interval's end that is
    not an end of the `motor` range is a critical rate, never included.

    `SIDE` rates are tried between the stage's rate and each end of its interval, and
    the first at which the element does not snap alone is narrowed as `snaps_alone`
    narrows. Rates are held constant (a ramped motor's stage is not modelled here)."""
    lo_m, hi_m = float(motor[0]), float(motor[1])
    y0, phases = np.stack([np.asarray(s.y) for s in starts]), np.stack([np.asarray(s.phases) for s in starts])
    k = len(stages)
    d = np.array([st.direction for st in stages])
    element = np.array([st.element - 1 for st in stages])
    rate = np.array([abs(st.rate) for st in stages])
    ends = np.array([sorted(abs(r) for r in st.rates) for st in stages])  # (k, 2)
    # each side of each stage: SIDE rates from its rate out to the interval's end
    side = np.concatenate([np.arange(k), np.arange(k)])  # the stage of each side
    end = np.concatenate([ends[:, 0], ends[:, 1]])
    at_motor = np.isclose(end, lo_m, rtol=1e-12) | np.isclose(end, hi_m, rtol=1e-12)
    grid = rate[side][:, None] * (end / rate[side])[:, None] ** (np.arange(1, SIDE + 1) / SIDE)

    def alone(rows, speeds):
        st = side[rows]
        return _margins(chain, y0[st], phases[st], speeds, element[st], d[st], solver)[0] > 0

    ok = alone(np.repeat(np.arange(side.size), SIDE), grid.ravel()).reshape(grid.shape)
    ok[:, -1] &= at_motor  # a critical rate: two candidates cross at once
    bad = ~ok.all(axis=1)
    first = np.argmin(ok, axis=1)  # the first rate, outward, at which it does not
    inner = np.where(first > 0, grid[np.arange(side.size), np.maximum(first - 1, 0)], rate[side])
    a, b = inner[bad], grid[np.flatnonzero(bad), first[bad]]
    a, _ = _narrow(a, b, np.ones(a.size, bool), lambda r, v: alone(np.flatnonzero(bad)[r], v))
    edge = end.copy()
    edge[bad] = a
    return [tuple(sorted((st.direction * edge[j], st.direction * edge[j + k]), key=abs)) for j, st in enumerate(stages)]


def _notes(chain, y0, phases, direction, solver, speeds, winners) -> list[str]:
    """What happens at each of `speeds` (|v|, mm/s) where the winner `winners[k]`
    (0-based) of the stage from `y0` does not snap alone: every candidate's stage is
    run until that candidate has entered its new phase, and the first to get there
    tells overtaking (another element gets there first; the winner turns back or is
    still snapping) from a cascade (the winner first, another element snapped too or
    still in its spinodal region)."""
    cands = np.flatnonzero(stage_candidates(phases, direction))
    if not speeds:
        return []
    v = np.repeat(np.asarray(speeds, float), cands.size)
    e = np.tile(cands, len(speeds))
    _, code, end, t = _margins(chain, y0, phases, v, e, direction, solver)
    done = code == result_code("event_occurred")
    t = np.where(done, t, np.inf).reshape(len(speeds), cands.size)
    end = end.reshape(len(speeds), cands.size, -1)
    out = []
    for k, (speed, w) in enumerate(zip(speeds, winners)):
        at = f"at |v| = {speed:.6g} mm/s"
        if not np.isfinite(t[k]).any():
            why = message(int(code.reshape(len(speeds), -1)[k, 0]))
            out.append(f"{at} no candidate entered its new phase: {why}")
            continue
        first = int(np.argmin(t[k]))
        j, final = int(cands[first]), end[k, first]
        state = state_string(final)
        if j != w:
            winner = "turns back" if final[w] == phases[w] else f"is in phase {PHASE_LABELS[int(final[w])]}"
            out.append(
                f"{at} element {j + 1} overtakes element {w + 1}, which {winner}, and snaps instead (-> {state})"
            )
            continue
        moved = [i for i in range(len(phases)) if i != w and final[i] != phases[i]]
        snapping = [f"element {i + 1}" for i in moved if PHASE_LABELS[int(final[i])] == "s"]
        snapped = [f"element {i + 1}" for i in moved if PHASE_LABELS[int(final[i])] != "s"]
        said = ([f"{', '.join(snapped)} snapped too"] if snapped else []) + (
            [_still_snapping(snapping)] if snapping else []
        )
        out.append(
            f"{at} when element {w + 1} has snapped, " + "; ".join(said or ["another element moved"]) + f" ({state})"
        )
    return out


def _still_snapping(elements: list[str]) -> str:
    if len(elements) == 1:
        return f"{elements[0]} is still in its spinodal region (it may yet turn back)"
    return f"{', '.join(elements)} are still in their spinodal regions (they may yet turn back)"
