"""Where a stage's winner snaps alone (docs/model.md, "Stages").

The winner of a stage is the first candidate to reach its threshold. That does not
make it the only element that snaps: near a critical rate two candidates are in their
spinodal regions at once, and the one that crossed second can overtake the first,
which then turns back (the stage ends in the other element's state), or a neighbour
snaps too before the winner has entered its new phase (a cascade). A plan only uses
rates at which the winner snaps alone (`_complete.RATE_POINTS`); `snaps_alone` says
where those rates are within each winning interval of a `CriticalRates` result.

The test is the plan's: run the stage at the rate until its winner has entered its
new phase (`complete_stage`); the winner snapped alone where every other element is
still in the phase it started in. `alone_margin` is that test as a number, the
smallest normalised distance of any other element to the edge of its phase region
then (positive: alone), which the design loss also follows (`cycle_cascades`).
`snaps_alone` runs each stage until the first candidate has entered its new phase
(`entry_margin`): where that is the winner, the same test at the same instant; where
it is another element, that one snapped instead (`_Stages.alone` says why that is no
loss).

What it costs (benchmarks/alone_cost.py). The stages of a call are members of a few
vmapped programs, sorted by speed into batches that run side by side on every core
(`_batch.in_batches`): every interval's rates in one go, every change narrowed
together (`_narrow`, each round as many points as run at once), every note in one
batch. Each stage is solved in two parts that meet at its first crossing (`_Stages`):
the approach is the critical-rate search's own stage program, which the search
compiled, and the snap after it the one program this module compiles
(`_margins_batch`). An interval's rates are the search's own swept rates where it holds
enough of them: their approaches are the search's first sweep's, which it keeps
(`CriticalRates.crossings`), so only their snaps are solved. A slow stage's approach
is stiff (`_stiffness`): it goes on with Kvaerno5 from where the explicit method
stopped (or, no faster than a stage already found stiff or than the search's fastest
stiff swept rate, starts with it: `_Stages.stiff_edge`), in the shapes the search
compiled for its own slow rates, on a thread of its own while the other changes are
narrowed. So the check costs one compilation and about what the search's own slow
rates cost it, less what it takes over from the search.
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import NamedTuple

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np

from ._batch import Members, _with_rows, bucket, in_batches
from ._chain import Chain
from ._complete import complete_stage, to_enter
from ._critical import CriticalRates, sweep_speeds
from ._direction import Direction
from ._errors import ChainDiffError
from ._laws import PHASE_LABELS, Extrema
from ._programs import program
from ._results import code as result_code
from ._results import codes, message
from ._sharding import padded_size
from ._simulate import region_distances
from ._solve import solve_until
from ._solver import Solver
from ._stage import guarded, horizon, outcome, range_guard, stage_result
from ._start import Handoff, stage_candidates, start_phases, start_state, state_string
from ._stiffness import failed_as_stiff, fallback, first_choice
from ._workers import in_process_threads

FAILED_MARGIN = -1.0  # the margin of a stage whose winner never entered its new phase

# Rates tried in each winning interval, log-spaced strictly inside it (and its ends
# that are not critical rates). Each change between a rate where the winner snaps
# alone and one where it does not is then narrowed to RESOLUTION of |v| (`_narrow`;
# the critical rates themselves are verified to 1e-6 relative, `_critical`), each
# round in at least SECTIONS parts. Stages
# are solved BATCH at a time (the critical-rate search's sweeps' shape); a snap that
# fails as a stiff stage does with the explicit method, IMPLICIT_BATCH at a time.
SAMPLES = 17
SIDE = 8  # rates tried between a plan stage's rate and each end of its interval (`alone_around`)
SECTIONS, RESOLUTION = 8, 1e-6
BATCH, IMPLICIT_BATCH = 64, 8
# Where a batch of snaps spans more than SLOW_SPREAD in speed, its SLOW_BATCH slowest
# run in a batch of their own: a slow stage's snap lingers by its fold (at 0.04 mm/s,
# 35 s of stage time on benchmarks/_long_chain.py's four-element chain) and the rest
# of a batch of BATCH would step in lock step with it (`_Stages._snaps`).
SLOW_BATCH, SLOW_SPREAD = 8, 10.0


def alone_margin(chain: Chain, y0, phases, speed, element, direction, solver: Solver, extrema: Extrema, adjoint=None):
    """The stage from `y0` (phases `phases` `(n,)`) at |v| = `speed` (mm/s) in
    `direction` (+1 / -1), run until `element` (0-based, traced) has entered its new
    phase: `(margin, result, phases_end, time)`. `margin` is the smallest normalised
    distance of any other element to the edge of its phase region then (positive where
    `element` snapped alone; `FAILED_MARGIN` where it never entered its new phase),
    `result` the stage's result code, `phases_end` `(n,)` the phases at the end and
    `time` (s) when it ended. (The design loss's form; `entry_margin` is the same test
    for a mask of elements, which `snaps_alone` batches.)"""
    t, y_end, ok, result = complete_stage(chain, y0, direction * speed, element, direction, solver, None, adjoint)
    d = region_distances(chain.phase_coordinates(y_end), phases, extrema)
    margin = jnp.min(jnp.where(jnp.arange(chain.n) == element, jnp.inf, d))
    return jnp.where(ok, margin, FAILED_MARGIN), result, chain.phases(y_end), t


class Entry(NamedTuple):
    """How stages ended (`entry_margin`; numpy with a leading member axis in `_Stages.entries`):
    the `margin`, the result `code`, the `phases` `(n,)` and state `y` at the end, the
    `time` (s) it ended and the `element` (0-based) that entered its new phase."""

    margin: np.ndarray
    code: np.ndarray
    phases: np.ndarray
    y: np.ndarray
    time: np.ndarray
    element: np.ndarray


def entry_margin(chain: Chain, y0, phases, speed, mask, direction, solver: Solver, extrema: Extrema) -> Entry:
    """`alone_margin` of the stage from `y0` (start phases `phases` `(n,)`) at |v| =
    `speed` (mm/s) in `direction`, run until the first element of `mask` `(n,)` has
    entered its new phase: that element, and the margin of every other element then.
    With `mask` one element, the same solve and event as `complete_stage`'s for it
    (tests/test_alone.py checks they agree); with every candidate, which of them gets
    there first (a note)."""
    guard = range_guard(chain, y0, extrema)

    def masked(y):  # (n,): each masked element's distance to entering its new phase
        return jnp.where(mask, to_enter(chain, y, extrema, direction), jnp.inf)

    def own(y):
        return jnp.min(masked(y))

    rate = direction * speed
    t1 = horizon(chain, y0, speed, extrema)
    term = dfx.ODETerm(chain.vector_field)
    t, y, solved, _ = solve_until(term, solver, 0.0, t1, y0, rate, guarded(guard, own), tridiagonal=chain.tridiagonal)
    event, result = outcome(solved, y, t, guard, own(y))
    element = jnp.argmin(masked(y))
    d = region_distances(chain.phase_coordinates(y), phases, extrema)
    margin = jnp.min(jnp.where(jnp.arange(chain.n) == element, jnp.inf, d))
    return Entry(jnp.where(event, margin, FAILED_MARGIN), stage_result(event, result), chain.phases(y), y, t, element)


@program
def _margins_batch(chain: Chain, y0, phases, speeds, mask, direction, solver: Solver) -> Entry:
    """`entry_margin` of every member (a leading axis on every argument but `chain` and
    `solver`; `direction` traced): the one program of the alone checks, their snaps
    from a first crossing and their notes, in both directions."""
    extrema = chain.extrema()

    def one(y0, phases, speed, mask, direction):
        return entry_margin(chain, y0, phases, speed, mask, direction, solver, extrema)

    return jax.vmap(one)(y0, phases, speeds, mask, direction)


def _entries(chain: Chain, solver: Solver, part: tuple) -> Entry:
    """`_margins_batch` of one batch of members `(y0, phases, speeds, mask, direction)`
    (numpy in, numpy out, result codes as integers)."""
    out = _margins_batch(chain, *(jnp.asarray(x) for x in part), solver)
    return Entry(*(np.asarray(x) for x in out._replace(code=codes(out.code))))


class _Near(NamedTuple):
    """The first crossings of a batch of stages (numpy, a leading member axis): whether
    one was found, the result code, the state and the time (s) there."""

    ok: np.ndarray
    code: np.ndarray
    y: np.ndarray
    time: np.ndarray


def _approach(members: Members, solver: Solver, part: tuple) -> _Near:
    """The first crossing of one batch of stages `(y0, candidates, speeds, direction)`
    (`Members.solve`: `_batch.stage_batch`, numpy in and out)."""
    cross = members.solve(solver, *part)
    return _Near(np.asarray(cross.ok), codes(cross.result), np.asarray(cross.y), np.asarray(cross.time))


class _Stages:
    """The stages of one call (`snaps_alone`, `alone_at`, `alone_around`) of one chain
    and solver, solved in batches: `entries` of any number of them.

    Each stage is solved in two parts that meet at its first crossing (every candidate
    crosses its threshold before it enters its new phase). The approach is the
    critical-rate search's own stage program (`_batch.stage_batch`, which the search
    compiled in these shapes); the snap after it, short, is `_margins_batch`'s, the
    one program this module compiles (the two parts together cost 0.6 s where one
    `_margins_batch` solve of the whole stage cost 0.8 s: 42 stages of the 32-element
    chain at 0.9-12 mm/s, warm). A slow stage is stiff (`_stiffness`): where its
    approach fails with "auto"'s explicit method as stiff stages do, it is solved
    again with Kvaerno5 in the shapes the search compiled for its own slow rates
    (`_implicit_size`), on a thread of its own, while the caller goes on (`begin`);
    its snap, short, with the explicit method again. The stiff approaches of a call's
    first batch (every interval's rates) so run while `_margins_batch` compiles."""

    def __init__(self, chain: Chain, solver: Solver, swept: np.ndarray | None = None, one_start: bool = False):
        """`swept`: the speeds (|v|, mm/s) of the critical-rate search's first sweep of
        these stages, where they are known (`_implicit_size`). `one_start`: every stage
        starts from one state in one direction (`snaps_alone`), so that a stage slower
        than one that was stiff is stiff too (`stiff_edge`)."""
        self.chain, self.solver, self.swept, self.one_start = chain, solver, swept, one_start
        self.size = padded_size(BATCH)
        self.members = Members(chain, self.size)  # the chain side of every approach batch, made once
        self.implicit = fallback(solver) is not None
        # |v| (mm/s) at and below which a stage of `one_start` is taken as stiff: the
        # fastest whose explicit approach failed as stiff stages do (its explicit step
        # count grows as the speed falls). Such stages skip the explicit attempt, which
        # runs to its step budget (2.5-3 s a batch of the 64-element chain, where the
        # implicit approach from rest costs 1-2 s: benchmarks/alone_cost.py).
        self.stiff_edge = 0.0
        self.implicit_size = 0  # the batch shape of the last implicit approaches (`_implicit_size`)

    def entries(self, y0, phases, speeds, mask, direction) -> Entry:
        """`entry_margin` of the stages from `y0` (`(state,)`, or `(m, state)` one a
        member) in phases `phases` (`(n,)` or `(m, n)`) in `direction` (one, or
        `(m,)`) at `speeds` (numpy `(m,)`, |v| in mm/s), each until the first element
        of `mask` (`(m, n)`, candidates) has entered its new phase: numpy, in the
        members' order (`begin`, then its result)."""
        return self.begin(y0, phases, speeds, mask, direction).result()

    def begin(self, y0, phases, speeds, mask, direction, known=None) -> _Pending:
        """`entries` of these stages (the same arguments), returned as soon as every
        stage but the stiff ones is done: those go on beside the caller (`_Pending`).
        `known`: the first crossings already found, `(found (m,), y (m, state), time
        (m,))` (numpy, the members' order: the critical-rate search's sweep's), from
        which those stages go on without their approach.

        Sorted by speed into batches (a batch runs in lock step until its slowest
        member is done), side by side on every core (`_batch.in_batches`)."""
        m, n = len(speeds), self.chain.n
        y0 = np.broadcast_to(np.asarray(y0, float), (m, np.shape(y0)[-1]))
        phases = np.broadcast_to(np.asarray(phases, int), (m, n))
        direction = np.broadcast_to(np.asarray(direction, int), (m,))
        mask = np.broadcast_to(np.asarray(mask, bool), (m, n))
        order = np.argsort(np.asarray(speeds, float), kind="stable")
        rows = tuple(np.ascontiguousarray(x[order]) for x in (y0, phases, np.asarray(speeds, float), mask, direction))
        # a member whose approach fails keeps its result (FAILED_MARGIN, its start phases)
        out = Entry(np.full(m, FAILED_MARGIN), np.zeros(m, int), rows[1].copy(), rows[0], np.zeros(m), np.full(m, -1))
        if m == 0:
            return _Pending(self, out, rows, order, np.zeros(0, int), None)
        found = np.zeros(m, bool) if known is None else np.asarray(known[0], bool)[order]
        near = self._explicit_approaches(rows, found)
        if found.any():
            cross = _Near(found, np.full(m, result_code("event_occurred")), known[1][order], known[2][order])
            near = _Near(*(np.where(found.reshape((-1,) + (1,) * (a.ndim - 1)), c, a) for a, c in zip(near, cross)))
        stiff = failed_as_stiff(near.code) & self.implicit
        if self.one_start and stiff.any():
            self.stiff_edge = max(self.stiff_edge, float(np.max(rows[2][stiff])))
        slow = self._begin_implicit(rows, near, stiff, near.ok & ~stiff)
        out = out._replace(code=near.code, y=near.y, time=near.time)
        crossed = np.flatnonzero(near.ok & ~stiff)
        out = self._snaps(out, rows, crossed, near.y[crossed], near.time[crossed])
        return _Pending(self, out, rows, order, np.flatnonzero(stiff), slow)

    def _explicit_approaches(self, rows: tuple, found: np.ndarray) -> _Near:
        """The first crossings of the sorted `rows` with the explicit method, but for
        those `found` already (left as they are) and the stages at or below
        `stiff_edge`: those are returned as out of steps where they start (no state
        reached), so that their implicit approach starts from rest (`_begin_implicit`)."""
        known = (rows[2] <= self.stiff_edge) if self.implicit else np.zeros(len(rows[2]), bool)
        known = known | found
        m = len(rows[2])
        near = _Near(
            np.zeros(m, bool), np.full(m, result_code("max_steps_reached")), np.full(rows[0].shape, np.nan), np.zeros(m)
        )
        todo = np.flatnonzero(~known)
        if len(todo):
            part = self._approaches(tuple(x[todo] for x in rows), first_choice(self.solver), self.size)
            near = _Near(*(_with_rows(a, todo, b) for a, b in zip(near, part)))
        return near

    def _approaches(self, rows: tuple, solver: Solver, size: int, members: Members | None = None) -> _Near:
        """The first crossings of the sorted `rows` with `solver`, in batches of `size`."""
        y0, phases, speeds, _, direction = rows
        part = (y0, stage_candidates(phases, direction), speeds, direction)
        return in_batches(_approach, (members or self.members, solver), part, size)

    def _begin_implicit(self, rows: tuple, near: _Near, stiff: np.ndarray, explicit: np.ndarray):
        """The implicit approaches of the `stiff` members of the sorted `rows`, started
        on the side thread (a future of their `_Near`), or None where there are none;
        `explicit`: the members the explicit method solved (`_implicit_size`).

        A stage whose explicit approach ran out of steps goes on from where it stopped
        (`near`: a point of the stage, to the solver's tolerance; the vector field does
        not depend on time), not from its start: Kvaerno5 then skips the transient
        from rest, 40 % of its cost (10 stages of the 32-element chain at 0.04-0.2
        mm/s, warm: 13.5 s against 22.7 s from rest; crossing times within 3e-13)."""
        if not stiff.any():
            return None
        speeds = rows[2]
        size = self.implicit_size = self._implicit_size(speeds[stiff], speeds[explicit])
        members = self.members.rows(np.zeros(size, int))
        part = tuple(x[stiff] for x in rows)
        went_on = (near.code[stiff] == result_code("max_steps_reached")) & np.all(np.isfinite(near.y[stiff]), axis=1)
        start = np.where(went_on[:, None], near.y[stiff], part[0])
        elapsed = np.where(went_on, near.time[stiff], 0.0)  # s, the time the explicit steps covered
        return _side().submit(self._resumed, (start, *part[1:]), elapsed, size, members)

    def _resumed(self, part: tuple, elapsed: np.ndarray, size: int, members: Members) -> _Near:
        """The implicit approaches of `part` (sorted rows, starting `elapsed` (s) into
        their stages), their times counted from the stages' start."""
        near = self._approaches(part, fallback(self.solver), size, members)
        return near._replace(time=near.time + elapsed)

    def _implicit_size(self, stiff: np.ndarray, explicit: np.ndarray) -> int:
        """The batch shape of the implicit approaches at the `stiff` speeds (|v|, mm/s),
        the explicit method having solved the stages at `explicit`: the shape
        `_batch.solve_members` gave the critical-rate search's stiff rates (`bucket(k,
        8)` for k of them, up to a batch), which it compiled (for N = 32 a Kvaerno5
        program compiles in 20-35 s on the 2-core CPU). The search's first sweep
        (`swept`) solved implicitly its rates slower than the stiffness threshold,
        which lies between the fastest `stiff` speed and the slowest `explicit` one
        above it (a stage's explicit step count grows as its speed falls): k is the
        number of swept rates below their geometric middle. Where `swept` is not
        known, or none of it is below, the shape of k = the stiff speeds' own number."""
        fastest = float(np.max(stiff))
        slower = explicit[explicit > fastest]
        edge = np.sqrt(fastest * float(np.min(slower))) if slower.size else fastest
        k = len(stiff) if self.swept is None else int(np.count_nonzero(self.swept <= edge)) or len(stiff)
        return min(padded_size(bucket(k, least=IMPLICIT_BATCH)), self.size)

    def _snaps(self, out: Entry, rows: tuple, idx: np.ndarray, y: np.ndarray, time: np.ndarray) -> Entry:
        """`out` with the members `idx` of the sorted `rows` solved on from their first
        crossings, states `y` at times `time` (s), with `_margins_batch` (implicitly,
        `IMPLICIT_BATCH` at a time, where a snap fails with the explicit method as
        stiff stages do)."""
        if len(idx) == 0:
            return out
        _, phases, speeds, mask, direction = rows
        part = (y, phases[idx], speeds[idx], mask[idx], direction[idx])
        slowest = padded_size(SLOW_BATCH) if speeds[idx[-1]] > SLOW_SPREAD * speeds[idx[0]] else 0
        after = in_batches(_entries, (self.chain, first_choice(self.solver)), part, self.size, slowest)
        stuck = np.flatnonzero(failed_as_stiff(after.code) & self.implicit)
        if len(stuck):
            again = in_batches(
                _entries, (self.chain, fallback(self.solver)), tuple(x[stuck] for x in part), IMPLICIT_BATCH
            )
            after = Entry(*(_with_rows(a, stuck, b) for a, b in zip(after, again)))
        after = after._replace(time=after.time + time)
        return Entry(*(_with_rows(a, idx, b) for a, b in zip(out, after)))

    def alone(self, y0, phases, speeds, elements, direction) -> np.ndarray:
        """Whether `elements` (0-based, numpy `(m,)`) snap alone in the stages from
        `y0` (phases `phases`) at `speeds` (|v|, mm/s, `(m,)`) in `direction` (as
        `entries` takes them): numpy bool `(m,)`.

        Each stage is run until the first candidate has entered its new phase: the
        element snapped alone where it is that candidate and every other element is
        still in the phase it started in (`entry_margin` > 0). Where it enters first
        this is `alone_margin`'s test at the same instant. Where another candidate
        enters first, that one snapped instead (a note's "overtakes") and the element
        is not alone: `alone_margin` follows the stage on until the element itself has
        entered, after the cascade that follows (on the 32-element chain of
        benchmarks/alone_cost.py about ten times the stage's own cost), and could only
        call it alone if the other had snapped back across its whole spinodal region
        meanwhile."""
        return _alone_in(self.begin_alone(y0, phases, speeds, direction).result(), elements)

    def begin_alone(self, y0, phases, speeds, direction, known=None) -> _Pending:
        """`begin` of the stages `alone` runs (the same arguments, less `elements`):
        each until the first candidate has entered its new phase."""
        phases = np.broadcast_to(np.asarray(phases, int), (len(speeds), self.chain.n))
        return self.begin(y0, phases, speeds, stage_candidates(phases, direction), direction, known)


class _Pending:
    """Stages of `_Stages.begin` whose stiff approaches may still run: `entry` (numpy,
    the members' order) holds every stage's `Entry` that is final, `known` (numpy
    bool) says which; `result()` waits for the rest and returns them all."""

    def __init__(self, stages: _Stages, out: Entry, rows: tuple, order: np.ndarray, stiff: np.ndarray, slow):
        self._stages, self._out, self._rows, self._stiff, self._slow = stages, out, rows, stiff, slow
        self._inverse = np.empty_like(order)
        self._inverse[order] = np.arange(order.size)
        self.known = np.ones(order.size, bool)
        self.known[order[stiff]] = False
        self.entry = self._unsorted(out)

    def _unsorted(self, out: Entry) -> Entry:
        return Entry(*(x[self._inverse] for x in out))

    def result(self) -> Entry:
        if self._slow is None:
            return self.entry
        stiff, near = self._stiff, self._slow.result()
        out = self._out
        out = out._replace(
            margin=_with_rows(out.margin, stiff, FAILED_MARGIN),
            code=_with_rows(out.code, stiff, near.code),
            phases=_with_rows(out.phases, stiff, self._rows[1][stiff]),
            y=_with_rows(out.y, stiff, near.y),
            time=_with_rows(out.time, stiff, near.time),
            element=_with_rows(out.element, stiff, -1),
        )
        crossed = np.flatnonzero(near.ok)
        out = self._stages._snaps(out, self._rows, stiff[crossed], near.y[crossed], near.time[crossed])
        self._slow, self.entry, self.known[:] = None, self._unsorted(out), True
        return self.entry


@functools.cache
def _side() -> ThreadPoolExecutor:
    """The thread the stiff approaches run on beside the caller (one for the process:
    it waits on the batches' own threads, `_workers.run_tasks`, and nothing waits on
    it but the caller)."""
    return ThreadPoolExecutor(1, thread_name_prefix="chaindiff-stiff")


def _alone_in(entry: Entry, elements) -> np.ndarray:
    """Whether `elements` (0-based, `(m,)`) snapped alone in the stages of `entry`
    (`_Stages.alone`): each was the first candidate to enter its new phase, with every
    other element still in the phase it started in."""
    return (entry.element == np.asarray(elements, int)) & (entry.margin > 0)


@dataclass(frozen=True)
class Alone:
    """Where the winner `element` (1-based) of a winning interval snaps alone: the
    signed sub-ranges `rates` (mm/s, by increasing |v|; empty: nowhere) and, where it
    does not everywhere, `note`: what happens at the signed rate `note_at` (mm/s), in
    the widest part of the interval where it does not: of the rates tried there, the
    nearest to its middle in log |v| (or the middle, where none was tried)."""

    element: int
    rates: list[tuple[float, float]]
    note: str = ""
    note_at: float | None = None


def snaps_alone(chain: Chain, result: CriticalRates, initial=None, solver: Solver = Solver()) -> list[Alone]:
    """For each winning interval of `result` (the stage from `initial`, as
    `critical_rates` was given it): the rates where its winner snaps alone.

    `SAMPLES` rates strictly inside each interval are tried, and each change between a
    rate where the winner snaps alone and one where it does not is narrowed (`_narrow`,
    to `RESOLUTION` of |v|). A critical rate is never one (two candidates cross at once
    there); an end of the searched range is tried as it is (below the lowest swept
    rate, where `critical_rates` takes the winner as the one found there, the lowest
    swept rate stands for it). Each stage runs until the first candidate has entered
    its new phase (`_Stages.alone`), all of them batched (the module docstring). A
    note is told from a stage already run where one was run in its gap (`Alone`)."""
    d = Direction.of(result.direction)
    y0 = start_state(chain, d, initial)
    phases = start_phases(chain, d, initial, y0)
    lo, hi = result.rate_range
    floor = sweep_speeds(chain, lo, hi, max(result.swept, 2))[0]
    critical = {abs(r) for r in result.critical_rates}
    # the rates tried: each interval's ends, and SAMPLES inside it, by increasing |v|:
    # the search's swept rates, whose crossings it found (`CriticalRates.crossings`),
    # where the interval holds as many, else log-spaced
    swept = _swept(result)
    grids, elements = [], []
    for iv in result.intervals:
        a, b = max(abs(iv.rates[0]), floor), abs(iv.rates[1])
        inside = swept[(swept > a) & (swept < b)]
        if inside.size >= SAMPLES:
            inside = inside[np.round(np.linspace(0, inside.size - 1, SAMPLES)).astype(int)]
        else:
            inside = np.exp(np.log(a) + (np.arange(SAMPLES) + 0.5) / SAMPLES * np.log(b / a))
        grids.append(np.concatenate([[a], inside, [b]]))
        elements.append(iv.element - 1)
    stages = _Stages(chain, solver, sweep_speeds(chain, lo, hi, result.swept) if result.swept else None, one_start=True)
    stages.stiff_edge = result.stiff_below  # the search's sweep found its stages stiff up to there
    ok, edges, seen = _tried(stages, y0, phases, d, np.stack(grids), np.asarray(elements), critical, result.crossings)
    ranges = [_runs(grids[k], ok[k], {j: e for (r, j), e in edges.items() if r == k}) for k in range(len(grids))]
    # what happens where a winner does not snap alone: at the rate tried in its widest
    # gap nearest the gap's middle (`_Seen.nearest`), or, where none was, at the middle
    gaps = {k: g for k in range(len(grids)) if (g := _widest_gap(grids[k][0], grids[k][-1], ranges[k]))}
    at = {k: seen.nearest(k, *g) for k, g in gaps.items()}
    solve = [k for k, got in at.items() if got is None]
    if solve:
        speeds = np.array([np.sqrt(gaps[k][0] * gaps[k][1]) for k in solve])
        entry = stages.begin_alone(y0, phases, speeds, d).result()
        at |= {k: (float(speeds[i]), _row(entry, i)) for i, k in enumerate(solve)}
    notes = {k: _note(phases, speed, entry, elements[k]) for k, (speed, entry) in at.items()}
    out = []
    for k, iv in enumerate(result.intervals):
        signed = [(d * x, d * y) for x, y in ranges[k]]
        if signed and abs(iv.rates[0]) < floor and ranges[k][0][0] == floor:
            signed[0] = (iv.rates[0], signed[0][1])  # alone from the lowest swept rate down
        out.append(Alone(iv.element, signed, notes.get(k, ""), d * at[k][0] if k in at else None))
    return out


def _swept(result: CriticalRates) -> np.ndarray:
    """The search's swept speeds (|v|, mm/s) whose crossings it found (none where it
    kept none)."""
    if result.crossings is None:
        return np.zeros(0)
    speeds, _, _, ok = result.crossings
    return np.asarray(speeds)[np.asarray(ok, bool)]


def _known(crossings, speeds: np.ndarray):
    """The first crossings of `crossings` (`CriticalRates.crossings`) at `speeds`
    (|v|), as `_Stages.begin` takes them: found where a speed is a swept one."""
    if crossings is None:
        return None
    swept, y, time, ok = crossings
    index = {float(v): k for k, v in enumerate(np.asarray(swept)) if ok[k]}
    rows = np.array([index.get(float(v), -1) for v in speeds], int)
    found = rows >= 0
    if not found.any():
        return None
    take = np.where(found, rows, 0)
    return found, np.asarray(y)[take], np.where(found, np.asarray(time)[take], 0.0)


def _tried(stages: _Stages, y0, phases, d: int, grid: np.ndarray, elements: np.ndarray, critical: set, crossings=None):
    """Whether each interval's winner `elements[k]` (0-based) snaps alone at the rates
    `grid[k]` (|v|, mm/s, `(intervals, points)`) of the stage from `y0` (phases
    `phases`) in direction `d`: `ok` (bool, `grid`'s shape), and the narrowed edge of
    each change `(k, j)` between `grid[k, j]` and `grid[k, j + 1]` (a dict).

    Every rate in one batched solve (a critical rate is not tried: two candidates
    cross at once there, never alone). The changes between rates already solved are
    narrowed while the stiff stages go on (the slowest: they neighbour each other and
    the slow end of the lowest intervals only), then the changes next to those.
    `seen` (`_Seen`): every stage tried where its winner did not snap alone."""
    speeds, element = grid.ravel(), np.repeat(elements, grid.shape[1])
    seen = _Seen()
    tried = ~np.isin(speeds, list(critical))
    pending = stages.begin_alone(y0, phases, speeds[tried], d, _known(crossings, speeds[tried]))
    known = np.ones(speeds.size, bool)
    known[tried] = pending.known
    known = known.reshape(grid.shape)

    def verdicts(entry):
        ok = np.zeros(speeds.size, bool)
        ok[tried] = _alone_in(entry, element[tried])
        return ok.reshape(grid.shape)

    def narrowed(ok, changes):
        rows, cols = (np.array([c[i] for c in changes], int) for i in (0, 1))
        a, b, a_ok = grid[rows, cols], grid[rows, cols + 1], ok[rows, cols]
        stiff = a <= stages.stiff_edge  # (a part of) the bracket is solved implicitly
        toward = np.isin(b, list(critical)).astype(int) - np.isin(a, list(critical))

        def alone(k, v):
            entry = stages.begin_alone(y0, phases, v, d).result()
            ok = _alone_in(entry, elements[rows][k])
            seen.add(rows[k], v, entry, ok)
            return ok

        a, b = _narrow(a, b, a_ok, alone, stiff, stages.implicit_size, toward)
        return {(r, c): (x if flag else y) for r, c, x, y, flag in zip(rows, cols, a, b, a_ok)}

    ok = verdicts(pending.entry)
    edges = narrowed(ok, [(r, c) for r, c in _changes(ok) if known[r, c] and known[r, c + 1]])
    entry = pending.result()
    ok = verdicts(entry)
    seen.add(np.repeat(np.arange(grid.shape[0]), grid.shape[1])[tried], speeds[tried], entry, ok.ravel()[tried])
    edges |= narrowed(ok, [c for c in _changes(ok) if c not in edges])
    return ok, edges, seen


def _changes(ok: np.ndarray) -> list[tuple[int, int]]:
    """Where `ok` `(rows, points)` changes along a row: `(row, j)` between points j and
    j + 1."""
    return [(int(r), int(c)) for r, c in zip(*np.nonzero(ok[:, 1:] != ok[:, :-1]))]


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
    out[won] = _Stages(chain, solver).alone(y0, phases, np.abs(rates[won]), elements[won] - 1, d)
    return out


def _narrow(a, b, a_ok, alone, stiff=None, stiff_room: int = 0, toward=None):
    """Brackets [`a`, `b`] (numpy `(k,)`, |v|) of a change between snapping alone and
    not (`a_ok`: alone at `a`), each narrowed to `RESOLUTION` of |v| (its width in log
    |v|). `alone(rows, speeds)`: whether the stage of bracket `rows[i]` snaps alone at
    `speeds[i]` (numpy). `stiff` (bool `(k,)`): the brackets whose stages are solved
    implicitly (`_Stages.stiff_edge`), `stiff_room` of them a batch
    (`_Stages.implicit_size`). `toward` (int `(k,)`): +1 where the bracket's `b` is a
    critical rate, -1 where its `a` is (never tried: two candidates cross at once
    there), else 0. The narrowed `(a, b)`.

    Each round tries points inside every bracket and keeps the part next to the run
    of alone rates the bracket bounds: where `a` is alone, the part that ends at the
    first point that is not; else the part that starts at the last point that is not
    (a bracket can hold several changes: every point tried in a run is alone, and a
    thin band of alone rates inside a bracket may be missed, never claimed; on the
    designed five-element chain, contracting, element 4 snaps alone at 21.636-21.656
    mm/s and again from 21.966 mm/s, and the range reported starts at 21.966). A round is
    as long as its slowest batch, and rounds run one after the other, so each round
    tries as many points as the batches that run at once hold (`_parts`): the
    explicit brackets share `BATCH` points on each core (one bracket: 129 parts a
    round), the stiff ones `stiff_room` points, since implicit programs run one at a
    time on the CPU (`_programs`): four stiff brackets of the 64-element chain, 32 a
    batch, take rounds of one batch each. The points are spread evenly in log |v|;
    toward a critical rate, half of them geometrically, down to `RESOLUTION` / 2 from it:
    a winner that snaps alone up to the critical rate, the commonest such edge, is
    then found in one round (docs/development.md)."""
    a, b = np.array(a, float), np.array(b, float)
    x0, x1 = np.log(a), np.log(b)  # a bracket may run either way (`alone_around`'s lower sides run down)
    k = x0.size
    stiff = np.zeros(k, bool) if stiff is None else np.asarray(stiff, bool)
    toward = np.zeros(k, int) if toward is None else np.asarray(toward, int)
    while np.any(np.abs(x1 - x0) > RESOLUTION):
        width = x1 - x0
        active = np.abs(width) > RESOLUTION
        parts = np.ones(k, int)
        for group, room in ((active & stiff, stiff_room), (active & ~stiff, BATCH * in_process_threads())):
            if group.any():
                parts[group] = _parts(np.ceil(np.abs(width[group]) / RESOLUTION).astype(int), room)
        inner = [
            x0[i] + width[i] * _fractions(parts[i] - 1, toward[i], RESOLUTION / abs(width[i])) if active[i] else []
            for i in range(k)
        ]
        rows = np.repeat(np.arange(k), [len(p) for p in inner])
        ok = np.asarray(alone(rows, np.exp(np.concatenate(inner))), bool)
        for i in np.flatnonzero(active):
            mine = rows == i
            x = np.concatenate([[x0[i]], inner[i], [x1[i]]])
            if a_ok[i]:  # the run from a: up to the first point that is not alone
                first = int(np.argmax(np.concatenate([~ok[mine], [True]])))
            else:  # the run to b: from the last point that is not alone (a is not)
                first = int(np.flatnonzero(np.concatenate([[True], ~ok[mine]]))[-1])
            toward[i] *= (first == 0 and toward[i] < 0) or (first == x.size - 2 and toward[i] > 0)
            x0[i], x1[i] = x[first], x[first + 1]
    # an end that stayed is returned as given (not through log and exp)
    return np.where(x0 == np.log(a), a, np.exp(x0)), np.where(x1 == np.log(b), b, np.exp(x1))


def _fractions(count: int, toward: int, resolution: float) -> np.ndarray:
    """`count` points strictly inside a bracket of `_narrow`, as fractions of the way
    from its `a` to its `b` (in log |v|), increasing: evenly spaced, or, `toward` an
    end (+1 `b`, -1 `a`), half of them geometrically toward it, the nearest half
    `resolution` (`RESOLUTION` as a fraction of the bracket) from it, unless evenly
    spaced points are that close already (a last round)."""
    if toward == 0 or count < 4 or resolution * (count + 1) >= 1:  # even points reach it
        return np.arange(1, count + 1) / (count + 1)
    even, steep = count - count // 2, count // 2
    gaps = (resolution / 2) ** (np.arange(1, steep + 1) / steep)  # from the end: down to resolution / 2
    s = np.unique(np.concatenate([np.arange(1, even + 1) / (even + 1), 1 - gaps if toward > 0 else gaps]))
    return s[(s > 0) & (s < 1)]


def _parts(need: np.ndarray, room: int) -> np.ndarray:
    """The parts each bracket is split into by one round of `_narrow`, `need[i]` (int
    `(k,)`) to reach `RESOLUTION`: their inner points fill `room` (the batches that run
    at once: a batch costs as much padded as full). Each gets its need where all fit;
    else the brackets that need least get theirs and the rest share what is left
    evenly, never fewer than `SECTIONS` parts (or their need): a last round ends
    every bracket it can."""
    parts, left = np.empty(need.size, int), room
    for count, i in enumerate(np.argsort(need, kind="stable")):
        parts[i] = min(need[i], max(SECTIONS, left // (need.size - count) + 1))
        left -= parts[i] - 1
    return parts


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


def _widest_gap(a: float, b: float, ranges) -> tuple[float, float] | None:
    """The widest part (lo, hi) of [a, b] outside `ranges` (in log |v|), or None where
    they cover it (up to the narrowing's precision, `RESOLUTION`)."""
    bounds = [a] + [x for r in ranges for x in r] + [b]
    gaps = [(np.log(bounds[i + 1] / bounds[i]), i) for i in range(0, len(bounds), 2)]
    width, i = max(gaps)
    return (float(bounds[i]), float(bounds[i + 1])) if width > RESOLUTION * (1 + 1e-9) else None


class _Seen:
    """The stages `_tried` ran where the winner did not snap alone: the interval (row)
    of each, its rate (|v|, mm/s) and its `Entry`, for the notes."""

    def __init__(self):
        self.rows, self.speeds, self.entries = [], [], []

    def add(self, rows, speeds, entry: Entry, ok):
        """Stages of `rows` at `speeds` (numpy `(m,)`), how they ended (`entry`) and
        whether each winner snapped alone (`ok`, bool `(m,)`): those that did not are kept."""
        keep = ~np.asarray(ok, bool)
        self.rows.append(np.asarray(rows)[keep])
        self.speeds.append(np.asarray(speeds, float)[keep])
        self.entries.append(Entry(*(np.asarray(x)[keep] for x in entry)))

    def nearest(self, row: int, lo: float, hi: float):
        """The stage of `row` tried strictly inside (lo, hi) (|v|) nearest its middle
        in log |v|: `(speed, entry)` (one member's `Entry`), or None where none was."""
        if not self.rows:
            return None
        if len(self.rows) > 1:  # the batches as one, once
            self.rows, self.speeds = [np.concatenate(self.rows)], [np.concatenate(self.speeds)]
            self.entries = [Entry(*(np.concatenate(x) for x in zip(*self.entries)))]
        rows, speeds = self.rows[0], self.speeds[0]
        inside = np.flatnonzero((rows == row) & (speeds > min(lo, hi)) & (speeds < max(lo, hi)))
        if inside.size == 0:
            return None
        j = inside[np.argmin(np.abs(np.log(speeds[inside] / np.sqrt(lo * hi))))]
        return float(speeds[j]), _row(self.entries[0], j)


def _row(entry: Entry, i: int) -> Entry:
    """Member `i` of the `Entry` of a batch (numpy)."""
    return Entry(*(np.asarray(x)[i] for x in entry))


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

    solves = _Stages(chain, solver)

    def alone(rows, speeds):
        st = side[rows]
        return solves.alone(y0[st], phases[st], speeds, element[st], d[st])

    ok = alone(np.repeat(np.arange(side.size), SIDE), grid.ravel()).reshape(grid.shape)
    ok[:, -1] &= at_motor  # a critical rate: two candidates cross at once
    bad = ~ok.all(axis=1)
    first = np.argmin(ok, axis=1)  # the first rate, outward, at which it does not
    inner = np.where(first > 0, grid[np.arange(side.size), np.maximum(first - 1, 0)], rate[side])
    a, b = inner[bad], grid[np.flatnonzero(bad), first[bad]]
    critical_end = (first[bad] == SIDE - 1) & ~at_motor[bad]  # never tried there
    a, _ = _narrow(a, b, np.ones(a.size, bool), lambda r, v: alone(np.flatnonzero(bad)[r], v), toward=critical_end)
    edge = end.copy()
    edge[bad] = a
    return [tuple(sorted((st.direction * edge[j], st.direction * edge[j + k]), key=abs)) for j, st in enumerate(stages)]


def _note(phases, speed: float, entry: Entry, winner: int) -> str:
    """What happens at `speed` (|v|, mm/s) where the winner `winner` (0-based) of the
    stage from phases `phases` `(n,)` does not snap alone, from `entry` (that stage's,
    run until the first candidate has entered its new phase, `_Stages.alone`): which
    candidate that is tells overtaking (another element gets there first; the winner
    turns back or is still snapping) from a cascade (the winner first, another element
    snapped too or still in its spinodal region)."""
    at, w = f"at |v| = {speed:.6g} mm/s", winner
    if int(entry.code) != result_code("event_occurred"):
        return f"{at} no candidate entered its new phase: {message(int(entry.code))}"
    j, final = int(entry.element), entry.phases
    state = state_string(final)
    if j != w:
        winner = "turns back" if final[w] == phases[w] else f"is in phase {PHASE_LABELS[int(final[w])]}"
        return f"{at} element {j + 1} overtakes element {w + 1}, which {winner}, and snaps instead (-> {state})"
    moved = [i for i in range(len(phases)) if i != w and final[i] != phases[i]]
    snapping = [f"element {i + 1}" for i in moved if PHASE_LABELS[int(final[i])] == "s"]
    snapped = [f"element {i + 1}" for i in moved if PHASE_LABELS[int(final[i])] != "s"]
    said = ([f"{', '.join(snapped)} snapped too"] if snapped else []) + (
        [_still_snapping(snapping)] if snapping else []
    )
    return f"{at} when element {w + 1} has snapped, " + "; ".join(said or ["another element moved"]) + f" ({state})"


def _still_snapping(elements: list[str]) -> str:
    if len(elements) == 1:
        return f"{elements[0]} is still in its spinodal region (it may yet turn back)"
    return f"{', '.join(elements)} are still in their spinodal regions (they may yet turn back)"
