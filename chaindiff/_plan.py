"""Cycle plans: one motor, a piecewise-constant rate schedule that makes the elements
snap in a requested order (docs/model.md, "Stages"), proved by replay.

A plan starts at rest at e = 0 at t = 0. Stage k starts from the state stage k-1
actually left (the dynamic handoff, still moving) and holds one rate, chosen at the
geometric middle of the interval in which the requested element wins from that
state (within the motor's range). The stage ends, and the rate switches, when that
element has entered its new phase (`_complete`). The proof: `simulate` under the
schedule alone must visit the requested binary states in order; a plan that does not
replay is not returned.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ._alone import alone_around
from ._chain import Chain
from ._complete import RATE_POINTS, choose_rate, complete_stage
from ._critical import critical_rates
from ._direction import Direction
from ._errors import ChainDiffError
from ._replay import replay_states
from ._schedule import DEFAULT_MOTOR, Schedule, Segment
from ._simulate import Simulation, binary_states, simulate
from ._solver import Solver
from ._stage import CONTRACT, EXTEND, stop_message
from ._start import Handoff, next_state, stage_candidates, state_string
from ._stiffness import solve_stiff_again


class PlanError(ChainDiffError):
    """An order that cannot be driven: names the first stage that fails and why."""


class StageFailure(PlanError):
    """A stage whose solve failed (`StageRunner.handoff`): the solver's, not the
    chain's, answer; its message says where and why."""


class CascadeError(PlanError):
    """A stage whose element did not snap alone at the rate tried: another element
    changed phase too (`StageRunner.handoff`). Another rate of the interval may do."""


@dataclass(frozen=True)
class Stage:
    """One stage of a plan: `element` (1-based) snaps in `direction` (+1/-1) from
    `state` to `next_state`; `rates` is its winning interval (signed, by increasing
    |v|, clipped to the motor range), `rate` the rate held, `t_start`/`t_end` in s;
    `alone`, where asked for (`plan_cycle(..., alone=True)`), the rates around `rate`
    at which the element still snaps alone from the same handoff (signed)."""

    element: int
    direction: int
    state: str
    next_state: str
    rates: tuple[float, float]
    rate: float
    t_start: float
    t_end: float
    alone: tuple[float, float] | None = None


@dataclass(frozen=True)
class Plan:
    """A verified plan: the schedule, the binary states it visits, its stages, and
    the replay that proves it (None for an atlas's cycles, which are replayed in
    batches that keep only the states visited: `verify_all`)."""

    schedule: Schedule
    states: list[str]
    stages: list[Stage]
    replay: Simulation | None
    verified: bool = True
    handoff: str = "moving"  # how each stage hands over to the next: "moving" or "rest" (`_rest`)
    handoff_time: float = 0.0  # s the rest handoffs took (0 for moving ones)
    end: float | None = None  # s: where the cycle ends, at rest, after its last handoff (rest handoffs)
    chosen: str = ""  # handoff: auto: why this handoff (`_rest.plan_auto_cycle`); "" otherwise

    @property
    def duration(self) -> float:
        """How long (s) the cycle takes: to the end of its last stage, with rest
        handoffs to the end of the last one (the chain at rest at zero force)."""
        return self.schedule.end if self.end is None else self.end

    @property
    def stroke(self) -> tuple[float, float]:
        """The motor travel the plan needs, `(L_min, L_max)` (mm): the extremes of the
        chain's length under its schedule from zero length (`Schedule.stroke`)."""
        return self.schedule.stroke()

    @property
    def narrowest(self) -> Stage:
        """The stage whose winning interval is narrowest (in |v|)."""
        return min(self.stages, key=lambda s: abs(s.rates[1] - s.rates[0]))

    def to_dict(self) -> dict:
        return {
            "schedule": self.schedule.to_list(),
            "states": self.states,
            "stages": [
                {
                    "element": s.element,
                    "direction": Direction(s.direction).word,
                    "rates": list(s.rates),
                    "rate": s.rate,
                    **({"alone": list(s.alone)} if s.alone is not None else {}),
                }
                for s in self.stages
            ],
            "stroke": list(self.stroke),
            "handoff": self.handoff,
            "duration": self.duration,
            "handoff_time": self.handoff_time,
            **({"handoff_chosen": self.chosen} if self.chosen else {}),
            "verified": self.verified,
        }


# Rates swept to bracket a stage's changes of winner over the motor range (`options`).
SWEPT = 24


def _widest(intervals, element: int, motor) -> tuple[float, float] | None:
    """The widest (in log |v|) interval within `motor` in which `element` wins."""
    best = None
    for iv in intervals:
        if iv.element != element:
            continue
        a, b = sorted(abs(r) for r in iv.rates)
        a, b = max(a, motor[0]), min(b, motor[1])
        if b > a and (best is None or b / a > best[1] / best[0]):
            best = (a, b)
    return best


class StageRunner:
    """Runs stages from handoffs: the shared step of `plan_cycle` and the atlas."""

    def __init__(self, chain: Chain, motor=DEFAULT_MOTOR, solver: Solver = Solver(), ramp: float = 0.0):
        lo, hi = float(motor[0]), float(motor[1])
        if not 0 < lo < hi:
            raise ChainDiffError(f"motor range must satisfy 0 < lo < hi, got {lo}:{hi}")
        if not ramp >= 0:
            raise ChainDiffError(f"motor ramp must be a time >= 0 (s), got {ramp}")
        self.chain, self.motor, self.solver, self.ramp = chain, (lo, hi), solver, float(ramp)

    def options(self, start: Handoff, direction: int) -> dict[int, tuple[tuple[float, float] | None, str]]:
        """For each element (1-based): its winning interval of speeds from `start`
        within the motor range and an empty reason, or `None` and why not. One
        critical-rate search serves every candidate."""
        phases = np.asarray(start.phases)
        state = state_string(phases)
        mask = stage_candidates(phases, direction)
        out = self.not_candidates(state, mask, direction)
        if mask.sum() == 1:
            out[int(np.flatnonzero(mask)[0]) + 1] = (self.motor, "")
            return out
        result = critical_rates(self.chain, direction, start, rates=self.motor, solver=self.solver, count=SWEPT)
        return {**out, **self.winning(state, mask, result.intervals)}

    def not_candidates(self, state: str, mask, direction: int) -> dict[int, tuple[None, str]]:
        """`options` of the elements outside the candidates `mask` from `state`: why not."""
        want = "0" if direction == EXTEND else "1"
        return {
            j + 1: (None, f"element {j + 1} is in phase {state[j]} in state {state}, not {want}")
            for j in range(len(mask))
            if not mask[j]
        }

    def winning(self, state: str, mask, intervals) -> dict[int, tuple[tuple[float, float] | None, str]]:
        """`options` of the candidates `mask` from `state`, given the stage's winning
        `intervals` over the motor range (`CriticalRates.intervals`)."""
        out = {}
        winners = ", ".join(
            f"element {iv.element} for |v| in [{abs(iv.rates[0]):.4g}, {abs(iv.rates[1]):.4g}]" for iv in intervals
        )
        for j in np.flatnonzero(mask):
            interval = _widest(intervals, j + 1, self.motor)
            reason = (
                ""
                if interval
                else (
                    f"element {j + 1} never snaps first from {state} for |v| in "
                    f"[{self.motor[0]:g}, {self.motor[1]:g}] mm/s ({winners})"
                )
            )
            out[j + 1] = (interval, reason)
        return out

    def run(
        self, start: Handoff, t0: float, element: int, direction: int, interval, v_from: float = 0.0
    ) -> tuple[Handoff, Stage]:
        """Hold a rate of `interval` until `element` has entered its new phase; with a
        motor ramp, ramping there from the rate `v_from` the motor had. The rate is the
        interval's middle (`choose_rate`), or where another element snaps too there, the
        first of the other `RATE_POINTS` at which `element` snaps alone."""
        handoff, stage, _ = self.run_ahead(start, t0, element, direction, interval, (), v_from)
        return handoff, stage

    def run_at(
        self, start: Handoff, t0: float, element: int, direction: int, interval, point: float, v_from: float = 0.0
    ) -> tuple[Handoff, Stage]:
        """`run` at the one rate at `point` of `interval` (`choose_rate`)."""
        rate = direction * choose_rate(interval, point)
        ramp = None if self.ramp == 0 else (jnp.asarray(float(v_from)), jnp.asarray(self.ramp))
        t, y, ok, result = solve_stiff_again(
            lambda chosen: complete_stage(
                self.chain, start.y, jnp.asarray(rate), jnp.asarray(element - 1), direction, chosen, ramp
            ),
            self.solver,
        )
        return self.handoff(start, t0, element, direction, interval, rate, (t, y, ok, result))

    def run_ahead(
        self, start, t0, element, direction, interval, remaining, v_from=0.0, first=None, after=-1
    ) -> tuple[Handoff, Stage, dict | None]:
        """`run`, looking one stage ahead: of the `RATE_POINTS` at which `element` snaps
        alone, the first from whose handoff every element of `remaining` (1-based, the
        rest of this direction's order) wins the next stage at some rate of the motor
        range; where none does, the first at which it snaps alone. Returns the handoff,
        the stage, and the next stage's `options` from that handoff (None where
        `remaining` is empty). The atlas, which has tried the points up to
        `RATE_POINTS[after]` in its batches, goes on from the next one, with `first` the
        `(handoff, stage, options)` of the first point at which `element` snapped alone."""
        cascade = None
        for point in RATE_POINTS[after + 1 :]:
            try:
                handoff, stage = self.run_at(start, t0, element, direction, interval, point, v_from)
            except CascadeError as err:
                cascade = cascade or err
                continue
            options = self.options(handoff, direction) if remaining else None
            if first is None:
                first = (handoff, stage, options)
            if not remaining or all(options[e][0] is not None for e in remaining):
                return handoff, stage, options
        if first is None:
            raise cascades_throughout(cascade)
        return first

    def handoff(
        self, start: Handoff, t0: float, element: int, direction: int, interval, rate: float, solved, actual=None
    ):
        """`run`'s outcome from its stage solve `solved` = `complete_stage`'s `(t, y, ok,
        result)` at `rate`: the handoff and the stage, or the `PlanError`. `actual`: the
        phases of the end state `y` where already computed (`Chain.phases`)."""
        t, y, ok, result = solved
        state = state_string(start.phases)
        if not bool(ok):
            why = stop_message(self.chain, result, y, rate, float(t))
            raise StageFailure(f"stage from {state} at {rate:g} mm/s never completed: {why}")
        phases = [int(x) for x in np.asarray(start.phases)]
        phases[element - 1] = 2 if direction == EXTEND else 0
        actual = np.asarray(self.chain.phases(y) if actual is None else actual)
        others = [j for j in range(len(phases)) if j != element - 1 and actual[j] != phases[j]]
        if others:
            moved = ", ".join(f"element {j + 1} ({state[j]} -> {state_string([actual[j]])})" for j in others)
            raise CascadeError(
                f"while element {element} snapped from {state} at {rate:g} mm/s, {moved} changed phase too"
            )
        signed = (direction * interval[0], direction * interval[1])
        stage = Stage(
            element, direction, state, next_state(state, element - 1, direction), signed, rate, t0, t0 + float(t)
        )
        return Handoff(y, phases), stage


def cascades_throughout(first: CascadeError) -> CascadeError:
    """The error of a stage that cascaded at every one of `RATE_POINTS`: the middle's."""
    return CascadeError(f"{first} (and at every other rate tried in its interval)")


def plan_cycle(
    chain: Chain,
    extend_order: Sequence[int],
    contract_order: Sequence[int] | None = None,
    motor: tuple[float, float] = DEFAULT_MOTOR,
    solver: Solver = Solver(),
    ramp: float = 0.0,
    alone: bool = False,
) -> Plan:
    """A verified schedule that snaps the elements in `extend_order` (1-based, e.g.
    (3, 2, 4, 1): element 3 first) from rest at e = 0, then in `contract_order`.

    With `ramp` > 0 (s) the motor has finite acceleration: every stage is run, and the
    schedule replayed, with the rate ramping from the previous stage's (see
    `Schedule`). The winning intervals are those of constant rates from each
    handoff; the ramped run and the replay prove that the chosen rate still works.

    Each stage is held at the first rate of its interval (`RATE_POINTS`) at which its
    element snaps alone and from whose handoff every element left in the order can win
    the next stage (`StageRunner.run_ahead`), as the atlas chooses it.

    With `alone`, each stage also says over which rates around its own its element
    still snaps alone from the same handoff (`Stage.alone`, `_alone.alone_around`):
    how far the motor may be off.

    Raises `PlanError` naming the first stage that cannot be selected and why, or
    if the schedule does not replay.
    """
    n = chain.n
    orders = check_orders(n, extend_order, contract_order)
    runner = StageRunner(chain, motor, solver, ramp)
    start = Handoff(chain.rest_state(), (0,) * n)
    t, stages, v, starts = 0.0, [], 0.0, []
    for order, d in orders:
        options = runner.options(start, d)
        for k, element in enumerate(order):
            interval, reason = options[element]
            if interval is None:
                raise PlanError(f"stage {len(stages) + 1} ({Direction(d)}, element {element}): {reason}")
            starts.append(start)
            start, stage, options = runner.run_ahead(start, t, element, d, interval, order[k + 1 :], v)
            stages.append(stage)
            t, v = stage.t_end, _rate_reached(v, stage, ramp)
    plan = verify(chain, stages, solver, ramp)
    if not alone:
        return plan
    around = alone_around(chain, starts, stages, runner.motor, solver)
    return dataclasses.replace(plan, stages=[dataclasses.replace(s, alone=a) for s, a in zip(stages, around)])


def check_orders(n: int, extend_order, contract_order=None) -> list[tuple[list[int], int]]:
    """`[(extend_order, EXTEND), (contract_order, CONTRACT)]` (the second where given),
    each checked to be a permutation of 1..`n`."""
    orders = [(list(extend_order), EXTEND)] + ([(list(contract_order), CONTRACT)] if contract_order is not None else [])
    for order, d in orders:
        if sorted(order) != list(range(1, n + 1)):
            raise ChainDiffError(f"{Direction(d)} order must be a permutation of 1..{n}, got {order}")
    return orders


def _rate_reached(v_from: float, stage: Stage, ramp: float) -> float:
    """The motor's rate at the end of `stage` (the ramp may not have finished)."""
    if ramp == 0:
        return stage.rate
    return v_from + (stage.rate - v_from) * min((stage.t_end - stage.t_start) / ramp, 1.0)


def verify(chain: Chain, stages: list[Stage], solver: Solver, ramp: float = 0.0) -> Plan:
    """Replay the schedule of `stages` alone (with the motor's ramp) and check the
    binary states visited."""
    schedule, wanted = schedule_of(stages, ramp), states_of(stages)
    replay = simulate(chain, schedule, initial=np.zeros(chain.n), duration=schedule.end + _settle(chain), solver=solver)
    if replay.binary_states != wanted:
        raise _not_replayed(replay.binary_states, wanted)
    return Plan(schedule, wanted, stages, replay)


def verify_all(chain: Chain, plans: list[list[Stage]], solver: Solver) -> list[Plan | PlanError]:
    """`verify` of many plans' stages (no motor ramp), replayed together
    (`_replay.replay_states`): a `Plan` for each that replays, whose `replay` is None
    (the batched replay keeps the states visited, not the time response), or the
    `PlanError` that `verify` would raise. A plan the batched replay cannot answer is
    replayed by `verify`."""
    schedules = [schedule_of(stages) for stages in plans]
    settle = _settle(chain)
    visited = replay_states(chain, schedules, [s.end + settle for s in schedules], solver)
    out: list[Plan | PlanError] = []
    for stages, schedule, states in zip(plans, schedules, visited):
        wanted = states_of(stages)
        if states is None:
            try:
                out.append(verify(chain, stages, solver))
            except PlanError as err:
                out.append(err)
        elif (seen := binary_states(states)) != wanted:
            out.append(_not_replayed(seen, wanted))
        else:
            out.append(Plan(schedule, wanted, stages, None))
    return out


def schedule_of(stages: list[Stage], ramp: float = 0.0) -> Schedule:
    """The motor input that holds each stage's rate from its start to its end (s)."""
    return Schedule(tuple(Segment(s.t_start, s.t_end, s.rate) for s in stages), ramp)


def states_of(stages: list[Stage]) -> list[str]:
    """The binary states the stages visit: the first one's start, then each one's end."""
    return [stages[0].state] + [s.next_state for s in stages]


def _settle(chain: Chain) -> float:
    """How long (s) a replay holds v = 0 after the last switch, so that the last snap,
    which the schedule ends on, completes in the replay too."""
    return 20 * chain.relaxation_time()


def _not_replayed(visited: list[str], wanted: list[str]) -> PlanError:
    return PlanError(f"the schedule does not replay: it visits {' -> '.join(visited)} instead of {' -> '.join(wanted)}")
