"""The transition atlas: every extension order and every contraction order of a chain,
which complete cycles one motor can drive, and with which rate intervals.

Plans share prefixes: the handoff after "3, 2" is the same whatever comes next, so the
orders are explored as a tree, one winning-interval computation per node (one sweep
plus a bisection per change of winner). Each complete cycle found this way is then
replayed (its schedule alone, from rest) and counted only if the replay visits its
states: the count is exact because every counted cycle was proved by replay. The
cycles after one extension order are replayed together (`_plan.verify_all`, batched
replays that keep the states visited, not the time responses).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from math import factorial
from pathlib import Path

from tqdm.auto import tqdm

from ._atlas_table import CycleTable, table_key
from ._chain import Chain
from ._plan import Plan, PlanError, Stage, StageRunner, verify_all
from ._schedule import DEFAULT_MOTOR
from ._solver import Solver
from ._stage import CONTRACT, EXTEND
from ._start import Handoff
from ._tree import explore
from ._workers import Workers, run_tasks


@dataclass(frozen=True)
class Cycle:
    """One complete cycle: its orders, whether it replays, and why not if not."""

    extend: tuple[int, ...]
    contract: tuple[int, ...]
    verified: bool
    reason: str = ""
    plan: Plan | None = None


@dataclass(frozen=True)
class Atlas:
    """All (N!)^2 cycles of a chain within a motor range."""

    n: int
    motor: tuple[float, float]
    cycles: list[Cycle]
    edges: dict[tuple[str, str], list[tuple[float, float]]] = field(default_factory=dict)

    @property
    def cycles_total(self) -> int:
        return factorial(self.n) ** 2

    @property
    def achievable(self) -> list[Cycle]:
        return [c for c in self.cycles if c.verified]

    @property
    def narrowest(self) -> tuple[Cycle, Stage] | None:
        """The achievable cycle stage with the narrowest winning interval."""
        best = None
        for c in self.achievable:
            s = c.plan.narrowest
            if best is None or abs(s.rates[1] - s.rates[0]) < abs(best[1].rates[1] - best[1].rates[0]):
                best = (c, s)
        return best

    @property
    def stroke(self) -> tuple[tuple[float, float], Cycle] | None:
        """The motor travel the achievable cycles need: the range of the chain's length
        `(L_min, L_max)` (mm) over all of them (`Plan.stroke`), and the cycle whose own
        range is the widest; None where no cycle is achievable."""
        strokes = [(c.plan.stroke, c) for c in self.achievable]
        if not strokes:
            return None
        lo = min(s[0] for s, _ in strokes)
        hi = max(s[1] for s, _ in strokes)
        widest = max(strokes, key=lambda sc: sc[0][1] - sc[0][0])[1]
        return (lo, hi), widest

    def extension_orders(self) -> dict[tuple[int, ...], bool]:
        """Whether each extension order is part of some achievable cycle."""
        out: dict[tuple[int, ...], bool] = {}
        for c in self.cycles:
            out[c.extend] = out.get(c.extend, False) or c.verified
        return out

    def achievable_cycle(self, extend: tuple[int, ...] | None = None, contract: tuple[int, ...] | None = None):
        """The first achievable cycle with these orders (1-based elements; `None`: any
        order), or `None` if there is none."""
        return next(
            (
                c
                for c in self.achievable
                if (extend is None or c.extend == tuple(extend)) and (contract is None or c.contract == tuple(contract))
            ),
            None,
        )

    def edge_labels(self) -> dict[tuple[str, str], tuple[float, float]]:
        """The transitions (state, next state) that some rates (|v|, mm/s) select from
        every handoff seen (`edge_label`), with those rates."""
        labels = {edge: edge_label(ivs) for edge, ivs in self.edges.items()}
        return {edge: label for edge, label in labels.items() if label}

    def to_dict(self) -> dict:
        """JSON-ready: the counts, the `narrowest_interval`, the `stroke` (the range of
        lengths, mm, all achievable cycles need, and the widest cycle with its own), the
        extension orders, and every cycle with its stages and `stroke` (or why not)."""
        narrow = self.narrowest
        stroke = self.stroke
        return {
            "n": self.n,
            "motor": list(self.motor),
            "cycles_total": self.cycles_total,
            "cycles_achievable": len(self.achievable),
            "narrowest_interval": None
            if narrow is None
            else {
                "rates": list(narrow[1].rates),
                "width": abs(narrow[1].rates[1] - narrow[1].rates[0]),
                "element": narrow[1].element,
                "state": narrow[1].state,
                "extend": list(narrow[0].extend),
                "contract": list(narrow[0].contract),
            },
            "stroke": None
            if stroke is None
            else {
                "range": list(stroke[0]),
                "widest": {
                    "extend": list(stroke[1].extend),
                    "contract": list(stroke[1].contract),
                    "stroke": list(stroke[1].plan.stroke),
                },
            },
            "extension_orders": [{"order": list(k), "achievable": v} for k, v in self.extension_orders().items()],
            "cycles": [
                {
                    "extend": list(c.extend),
                    "contract": list(c.contract),
                    "verified": c.verified,
                    **(
                        {
                            "stages": [
                                {"element": s.element, "rates": list(s.rates), "rate": s.rate} for s in c.plan.stages
                            ],
                            "stroke": list(c.plan.stroke),
                        }
                        if c.plan
                        else {"reason": c.reason}
                    ),
                }
                for c in self.cycles
            ],
        }


def atlas(
    chain: Chain,
    motor: tuple[float, float] = DEFAULT_MOTOR,
    solver: Solver = Solver(),
    progress: bool = False,
    workers: Workers | None = None,
    table: str | Path | None = None,
    share: tuple[int, int] | None = None,
) -> Atlas:
    """Explore every extension and contraction order of `chain` within `motor` (|v|
    range, mm/s) and replay every cycle found. Progress on stderr if `progress`.

    With `workers` (a `Workers` pool), the contractions after each extension order,
    and their replays, run in the worker processes: the same atlas, in a fraction of
    the time for a chain with many orders (each worker compiles once).

    With `table` (a path, e.g. "cycles.csv.gz"), every cycle is written there as it is
    found (`_atlas_table.CycleTable`), and an atlas interrupted (Ctrl-C) resumes from
    the table when called again with the same arguments: the extension orders already
    in it are read back, not computed. The finished table is the same file either way.

    `share` = (i, k): only the extension orders i, i + k, i + 2k, ... (of those whose
    extension completes) are explored and replayed, and the atlas returned holds only
    their cycles, its table only theirs: one process's part of `distributed_atlas`."""
    runner = StageRunner(chain, motor, solver)
    n = chain.n
    start = Handoff(chain.rest_state(), [0] * n)
    extensions = explore(runner, start, 0.0, EXTEND, tuple(range(1, n + 1)))
    contract_orders = list(itertools.permutations(range(1, n + 1)))
    cycles: list[Cycle] = []
    reached = []
    for ext_order, ext_result in extensions.items():
        if isinstance(ext_result, str):
            cycles += [Cycle(ext_order, c, False, ext_result) for c in contract_orders]
        else:
            reached.append((ext_order, *ext_result))
    store = None if table is None else CycleTable(table, table_key(chain, runner.motor, solver))
    stored = {} if store is None else store.resume()
    found: list[list[Cycle] | None] = [stored.get(r[0]) for r in reached]
    mine = range(len(reached)) if share is None else range(share[0], len(reached), share[1])
    todo = [k for k in mine if found[k] is None]
    results = run_tasks(workers, _contract_cycles, (chain, runner.motor, solver), [reached[k] for k in todo])
    done = len(cycles) + sum(len(part) for part in found if part is not None)
    with tqdm(total=factorial(n) ** 2, initial=done, desc="atlas", unit="cycle", disable=not progress) as bar:
        for j, part in results:
            found[todo[j]] = part
            if store is not None:
                store.append(part)
            bar.update(len(part))
    if share is not None:
        cycles = [] if share[0] else cycles  # the extensions that fail: in the first share
        found = [found[k] for k in mine]
    edges: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for part in found:  # in extension order, whatever order the workers finished in
        cycles += part
        for c in part:
            for s in c.plan.stages if c.plan else ():
                edges.setdefault((s.state, s.next_state), []).append(s.rates)
    cycles.sort(key=lambda c: (c.extend, c.contract))
    if store is not None and share is None:
        store.finish(cycles)
    return Atlas(n, runner.motor, cycles, edges)


def distributed_atlas(
    chain: Chain, motor=DEFAULT_MOTOR, solver: Solver = Solver(), table: str | Path = "cycles.csv.gz", progress=False
) -> Atlas | None:
    """`atlas` split over the processes of a `jax.distributed` run (after
    `initialize_distributed`, in every process with the same arguments): process i of k
    explores and replays the extension orders i, i + k, ... on its own devices, into
    its own table beside `table` (`cycles.part<i>of<k>.csv.gz`, on a file system they
    share); once all are done, process 0 merges the parts into `table` and returns the
    whole atlas (the merged table read back: the same table as one process would
    write), the others None. An interrupted run resumes from the parts."""
    import jax
    from jax.experimental import multihost_utils

    from ._sharding import local_devices_only

    index, count = jax.process_index(), jax.process_count()
    table = Path(table)
    parts = [table.with_name(f"{table.name.split('.')[0]}.part{i}of{count}.csv.gz") for i in range(count)]
    with local_devices_only():
        atlas(chain, motor, solver, progress, table=parts[index], share=(index, count))
    multihost_utils.sync_global_devices("chaindiff atlas: every share written")
    if index != 0:
        return None
    with local_devices_only():
        CycleTable(table, table_key(chain, motor, solver)).merge(parts)
        return atlas(chain, motor, solver, progress, table=table)


def _contract_cycles(chain: Chain, motor, solver: Solver, reached) -> list[Cycle]:
    """Every contraction order after one extension order (`reached` = the order, its
    stages and the handoff it ends in), each cycle found replayed."""
    ext_order, ext_stages, handoff = reached
    runner = StageRunner(chain, motor, solver)
    n = chain.n
    contractions = explore(runner, handoff, ext_stages[-1].t_end, CONTRACT, tuple(range(1, n + 1)))
    found = [order for order, result in contractions.items() if not isinstance(result, str)]
    replays = dict(zip(found, verify_all(chain, [ext_stages + contractions[o][0] for o in found], solver)))
    cycles = []
    for con_order, con_result in contractions.items():
        replay = replays.get(con_order)
        if replay is None:
            cycles.append(Cycle(ext_order, con_order, False, con_result))
        elif isinstance(replay, PlanError):
            cycles.append(Cycle(ext_order, con_order, False, str(replay)))
        else:
            cycles.append(Cycle(ext_order, con_order, True, plan=replay))
    return cycles


def edge_label(intervals: list[tuple[float, float]]) -> tuple[float, float] | None:
    """The rates (|v|) that select a transition from every handoff seen: the
    intersection of its intervals, or `None` if they share none."""
    lo = max(min(abs(a), abs(b)) for a, b in intervals)
    hi = min(max(abs(a), abs(b)) for a, b in intervals)
    return (lo, hi) if hi > lo else None
