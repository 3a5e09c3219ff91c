"""The rest-handoff atlas: a chain's cycles as paths through a graph (docs/methods.md,
"Rest handoffs").

With rest handoffs (`_rest`) a stage's outcome depends only on (state, direction,
rate), so the atlas needs each binary state's stages once, not once for every path
that reaches it: N 2^(N-1) stages a direction, against the (N!)^2 cycles of the
moving atlas's tree. `rest_atlas` computes them all, in the batched searches and
stage solves the moving atlas uses (`_tree.options_of`, `_tree.runs_of`): an edge
(state, direction, element) is achievable where its element wins somewhere in the
motor range from rest in the state, snaps alone there, and the state it reaches has a
rest at zero force.

The achievable cycles are then counted exactly, without listing them, by dynamic
programming over the hypercube: the number of extension orders is the number of paths
from 0...0 to 1...1 along achievable extension edges, and likewise back; every
pair is a cycle, because each stage starts from rest whatever came before.
`RestAtlas.draw` draws cycles uniformly among the achievable ones, for plans that
prove them by replay (`_rest.plan_rest_cycle`).

Units: mm, s, mm/s.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from math import factorial
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ._atlas_table import table_key
from ._chain import Chain
from ._complete import RATE_POINTS
from ._errors import ChainDiffError, SolverError
from ._files import write_atomically
from ._plan import CascadeError, Plan, PlanError, StageFailure, StageRunner
from ._replay import replay_states
from ._rest import TOL, RestEdge, handoff_schedule, no_rest, plan_rest_cycle, rest_start
from ._rest_table import RestTable
from ._schedule import DEFAULT_MOTOR
from ._simulate import binary_states as binary_states_of
from ._solver import Solver
from ._stage import CONTRACT, EXTEND
from ._tree import _runs_at, options_of


def binary_states(n: int) -> list[str]:
    """Every binary state of `n` elements ("00...0" to "11...1"), element 1 first."""
    return ["".join(bits) for bits in itertools.product("01", repeat=n)]


@dataclass(frozen=True)
class DrawnCycle:
    """A cycle drawn from the graph (1-based orders), its plan with rest handoffs,
    or why it did not replay."""

    extend: tuple[int, ...]
    contract: tuple[int, ...]
    plan: Plan | None
    reason: str = ""

    @property
    def verified(self) -> bool:
        return self.plan is not None

    def to_dict(self) -> dict:
        out = {"extend": list(self.extend), "contract": list(self.contract), "verified": self.verified}
        if self.plan is not None:
            out |= {
                "stroke": list(self.plan.stroke),
                "duration": self.plan.duration,
                "handoff_time": self.plan.handoff_time,
            }
        return out | ({"reason": self.reason} if self.reason else {})


@dataclass(frozen=True)
class RestAtlas:
    """Every stage from rest of a chain within a motor range (`edges`, keyed by
    `(state, direction, element)`), and what they add up to."""

    n: int
    motor: tuple[float, float]
    edges: dict[tuple[str, int, int], RestEdge]
    drawn: list[DrawnCycle] = field(default_factory=list)

    @property
    def cycles_total(self) -> int:
        return factorial(self.n) ** 2

    def paths_to(self, direction: int) -> dict[str, int]:
        """For each state, how many orders of achievable stages in `direction` lead
        from it to the direction's end (1...1 extending, 0...0 contracting)."""
        end = ("1" if direction == EXTEND else "0") * self.n
        count = {end: 1}
        # states by how many elements are left to snap: those nearest the end first
        left = lambda s: s.count("0" if direction == EXTEND else "1")  # noqa: E731
        for state in sorted(binary_states(self.n), key=left):
            if state == end:
                continue
            count[state] = sum(
                count[e.next_state] for e in self._out(state, direction) if e.achievable and e.next_state in count
            )
        return count

    def paths_from(self, direction: int) -> dict[str, int]:
        """For each state, how many orders of achievable stages in `direction` lead to
        it from the direction's start."""
        start = ("0" if direction == EXTEND else "1") * self.n
        count = dict.fromkeys(binary_states(self.n), 0)
        count[start] = 1
        done = lambda s: s.count("1" if direction == EXTEND else "0")  # noqa: E731
        for state in sorted(count, key=done):
            for e in self._out(state, direction):
                if e.achievable:
                    count[e.next_state] += count[state]
        return count

    def _out(self, state: str, direction: int) -> list[RestEdge]:
        return [self.edges[k] for k in ((state, direction, j + 1) for j in range(self.n)) if k in self.edges]

    @property
    def extension_orders(self) -> int:
        return self.paths_to(EXTEND)["0" * self.n]

    @property
    def contraction_orders(self) -> int:
        return self.paths_to(CONTRACT)["1" * self.n]

    @property
    def cycles_achievable(self) -> int:
        """Exactly how many of the (N!)^2 cycles the motor can drive with rest handoffs."""
        return self.extension_orders * self.contraction_orders

    def on_cycles(self) -> list[RestEdge]:
        """The achievable edges that lie on some achievable cycle."""
        if self.cycles_achievable == 0:
            return []
        out = []
        for d in (EXTEND, CONTRACT):
            before, after = self.paths_from(d), self.paths_to(d)
            out += [
                e for e in self.edges.values()
                if e.direction == d and e.achievable and before[e.state] and after.get(e.next_state, 0)
            ]  # fmt: skip
        return out

    @property
    def failed(self) -> list[RestEdge]:
        """The stages whose solve failed: where there are any, `cycles_achievable` is a
        lower bound (those stages are counted as not achievable)."""
        return [e for e in self.edges.values() if e.failed]

    @property
    def narrowest(self) -> RestEdge | None:
        """The narrowest winning interval (|v|, mm/s) of any stage on an achievable cycle."""
        edges = self.on_cycles()
        return min(edges, key=lambda e: e.width) if edges else None

    def draw(self, k: int, seed: int = 0) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
        """`k` cycles drawn uniformly, with replacement, among the achievable ones
        (1-based orders), with the random `seed`."""
        if k > 0 and self.cycles_achievable == 0:
            raise ChainDiffError("no achievable cycle to draw")
        rng = np.random.default_rng(seed)
        return [(self._draw_order(EXTEND, rng), self._draw_order(CONTRACT, rng)) for _ in range(k)]

    def _draw_order(self, direction: int, rng) -> tuple[int, ...]:
        count = self.paths_to(direction)
        state, order = ("0" if direction == EXTEND else "1") * self.n, []
        for _ in range(self.n):
            edges = [e for e in self._out(state, direction) if e.achievable and count.get(e.next_state, 0)]
            weights = np.array([count[e.next_state] for e in edges], dtype=float)
            edge = edges[rng.choice(len(edges), p=weights / weights.sum())]
            order.append(edge.element)
            state = edge.next_state
        return tuple(order)

    def edge_labels(self) -> dict[tuple[str, str], tuple[float, float]]:
        """`(state, next_state)` -> the |v| interval of every stage on an achievable cycle."""
        return {(e.state, e.next_state): e.interval for e in self.on_cycles()}

    def to_dict(self) -> dict:
        narrow = self.narrowest
        plans = [c.plan for c in self.drawn if c.plan is not None]
        return {
            "handoff": "rest",
            "n": self.n,
            "motor": list(self.motor),
            "cycles_total": self.cycles_total,
            "cycles_achievable": self.cycles_achievable,
            "stages_failed": len(self.failed),
            "extension_orders": self.extension_orders,
            "contraction_orders": self.contraction_orders,
            "narrowest_interval": None if narrow is None else {**narrow.to_dict(), "width": narrow.width},
            "stages": [e.to_dict() for e in self.edges.values()],
            "drawn": [c.to_dict() for c in self.drawn],
            "stroke": None if not plans else [min(p.stroke[0] for p in plans), max(p.stroke[1] for p in plans)],
        }


def _stages(runner: StageRunner, wanted: list, direction: int) -> list:
    """Each stage from rest of `wanted` (`(start, 0, element, interval)`, as
    `_tree.runs_of` takes them) with its rest handoff: `(rate, duration)` of the first
    of `RATE_POINTS` at which its element snaps alone and the handoff after it changes
    no phase, or the `PlanError` of the first point tried. The stages of a point are
    solved together (`_tree._runs_at`), then their handoffs replayed together, each from
    its rest start (`_replay.replay_states`)."""
    chain, slow = runner.chain, runner.motor[0]
    out: list = [None] * len(wanted)
    first: dict[int, PlanError] = {}
    holds: dict[str, float] = {}
    pending = list(range(len(wanted)))
    for point in RATE_POINTS:
        if not pending:
            break
        again, run = [], []
        for k, result in zip(pending, _runs_at(runner, [wanted[k] for k in pending], direction, point)):
            if isinstance(result, CascadeError):
                first.setdefault(k, result)
                again.append(k)
            elif isinstance(result, PlanError):  # (a failed solve: `StageFailure`)
                out[k] = result
            else:
                run.append((k, result[1]))
        schedules, durations = [], []
        for _, stage in run:
            edge = RestEdge(stage.state, direction, stage.element, None, None, 0.0)
            schedule, hold = handoff_schedule(chain, edge, stage.rate, stage.t_end - stage.t_start, slow)
            schedules.append(schedule)
            durations.append(schedule.end + holds.setdefault(edge.next_state, hold))
        starts = np.stack([np.asarray(wanted[k][0].y) for k, _ in run]) if run else None
        visited = replay_states(chain, schedules, durations, runner.solver, starts) if run else []
        for (k, stage), seen in zip(run, visited):
            states = binary_states_of(seen) if seen is not None else None
            if states == [stage.state, stage.next_state]:
                out[k] = (stage.rate, stage.t_end - stage.t_start)
                continue
            why = "could not be replayed" if seen is None else "changed phases: " + " -> ".join(states)
            first.setdefault(
                k, PlanError(f"the rest handoff after the stage from {stage.state} at {stage.rate:g} mm/s {why}")
            )
            again.append(k)
        pending = sorted(again)
    for k in pending:
        out[k] = PlanError(f"{first[k]} (and at every other rate tried in its interval)")
    return out


# States whose stages from rest one round computes (a direction at a time): a table
# member, and a step of the progress bar.
CHUNK = 128


def rest_stages(
    chain: Chain,
    motor: tuple[float, float] = DEFAULT_MOTOR,
    solver: Solver = Solver(),
    share: tuple[int, int] = (0, 1),
    progress: bool = False,
    table: str | Path | None = None,
) -> dict[tuple[str, int, int], RestEdge]:
    """Every stage from rest of `chain` within `motor` (|v| range, mm/s), both ways,
    keyed by `(state, direction, element)`; with `share` = (i, k), only those from
    the states i, i + k, ... of `binary_states` (a process's share of a split run).
    With `table` (`_rest_table.RestTable`), each chunk of `CHUNK` states is written
    there as it is computed, and the stages a table of the same atlas holds are read
    back, not computed."""
    runner = StageRunner(chain, motor, solver)
    n = chain.n
    index, count = share
    store = RestTable(table, table_key(chain, runner.motor, solver)) if table is not None else None
    edges = store.resume() if store is not None else {}
    done = {(k[0], k[1]) for k in edges}
    rounds = []
    for d in (EXTEND, CONTRACT):
        want = "0" if d == EXTEND else "1"
        todo = [s for s in binary_states(n)[index::count] if want in s and (s, d) not in done]
        rounds += [(d, todo[k : k + CHUNK]) for k in range(0, len(todo), CHUNK)]
    total = sum(len(states) for _, states in rounds)
    with tqdm(total=total, desc="stages from rest", unit="state", disable=not progress) as bar:
        for d, states in rounds:
            found = _stages_from(runner, states, d)
            if store is not None:
                store.append(list(found.values()))
            edges.update(found)
            bar.update(len(states))
    edges = _sorted(edges)
    if store is not None:
        store.finish(edges)
    return edges


def _stages_from(runner: StageRunner, states: list[str], d: int) -> dict:
    """The `RestEdge` of every candidate of every state of `states` in direction `d`."""
    chain, n, edges = runner.chain, runner.chain.n, {}
    want = "0" if d == EXTEND else "1"
    rested = []
    for state in states:
        if why := no_rest(chain, state):
            for j in (j for j in range(n) if state[j] == want):
                edges[(state, d, j + 1)] = RestEdge(state, d, j + 1, None, None, 0.0, why)
        else:
            rested.append(state)
    starts = [rest_start(chain, s) for s in rested]
    wanted, keys = [], []
    for state, start, options in zip(rested, starts, options_of(runner, starts, d)):
        for element, (interval, reason) in options.items():
            element = int(element)
            if state[element - 1] != want:
                continue
            key = (state, d, element)
            after = RestEdge(state, d, element, interval, None, 0.0).next_state
            if interval is None or (reason := reason or no_rest(chain, after)):
                edges[key] = RestEdge(state, d, element, interval, None, 0.0, reason)
                continue
            wanted.append((start, 0.0, element, interval))
            keys.append(key)
    for key, (_, _, _, interval), result in zip(keys, wanted, _stages(runner, wanted, d)):
        state, _, element = key
        if isinstance(result, PlanError):
            failed = isinstance(result, StageFailure)
            edges[key] = RestEdge(state, d, element, interval, None, 0.0, str(result), failed)
        else:
            edges[key] = RestEdge(state, d, element, interval, *result)
    return _sorted(edges)


def _sorted(edges: dict) -> dict:
    """`edges` extension first, then by state and element."""
    return dict(sorted(edges.items(), key=lambda kv: (-kv[0][1], kv[0][0], kv[0][2])))


def rest_atlas(
    chain: Chain,
    motor: tuple[float, float] = DEFAULT_MOTOR,
    solver: Solver = Solver(),
    cycles: int = 0,
    seed: int = 0,
    tol: float = TOL,
    progress: bool = False,
    edges: dict | None = None,
    table: str | Path | None = None,
) -> RestAtlas:
    """The rest-handoff atlas of `chain` within `motor` (|v| range, mm/s): every
    stage from rest in every binary state, both ways (`rest_stages`, or `edges` where
    given), the exact count of achievable cycles, and `cycles` of them drawn at random
    (`seed`) and planned with rest handoffs, each proved by replay (`plan_rest_cycle`).
    `table`: where the stages are written as they are computed, and read back from
    to resume (`rest_stages`)."""
    motor = StageRunner(chain, motor, solver).motor
    edges = rest_stages(chain, motor, solver, progress=progress, table=table) if edges is None else edges
    graph = RestAtlas(chain.n, motor, edges)
    drawn = []
    for ext, con in tqdm(graph.draw(cycles, seed), desc="drawn cycles", unit="cycle", disable=not progress):
        try:
            drawn.append(DrawnCycle(ext, con, plan_rest_cycle(chain, ext, con, motor, solver, tol, edges)))
        except (PlanError, SolverError) as err:  # (a solve that fails says so, and where)
            drawn.append(DrawnCycle(ext, con, None, f"{type(err).__name__}: {err}"))
    return RestAtlas(chain.n, motor, edges, drawn)


def distributed_rest_atlas(
    chain: Chain,
    motor: tuple[float, float] = DEFAULT_MOTOR,
    solver: Solver = Solver(),
    parts: str | Path = "rest_stages",
    cycles: int = 0,
    seed: int = 0,
    tol: float = TOL,
    progress: bool = False,
) -> RestAtlas:
    """`rest_atlas` split over the processes of a `jax.distributed` run (after
    `initialize_distributed`, in every process with the same arguments): process i of
    k computes the stages from the states i, i + k, ... on its own devices and writes
    them to `parts`.<i>of<k>.json (on a file system they share); once all are written,
    every process reads them all and returns the whole atlas. Process 0 plans and
    replays the `cycles` drawn ones; the others draw none."""
    import jax
    from jax.experimental import multihost_utils

    from ._sharding import local_devices_only

    index, count = jax.process_index(), jax.process_count()
    files = [Path(f"{parts}.{i}of{count}.json") for i in range(count)]
    with local_devices_only():
        mine = rest_stages(chain, motor, solver, (index, count), progress)
    rows = [[*key, e.interval, e.rate, e.duration, e.reason, e.failed] for key, e in mine.items()]
    write_atomically(files[index], lambda tmp: Path(tmp).write_text(json.dumps(rows)))
    multihost_utils.sync_global_devices("chaindiff rest atlas: every share written")
    edges = {}
    for path in files:
        for state, d, element, interval, rate, duration, reason, failed in json.loads(path.read_text()):
            interval = tuple(interval) if interval is not None else None
            edges[(state, d, element)] = RestEdge(state, d, element, interval, rate, duration, reason, failed)
    with local_devices_only():
        return rest_atlas(chain, motor, solver, cycles if index == 0 else 0, seed, tol, progress, _sorted(edges))
