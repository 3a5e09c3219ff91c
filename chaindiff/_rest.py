"""Rest handoffs: plans whose stages do not depend on their history (docs/methods.md,
"Rest handoffs").

A moving handoff starts each stage from the state the one before left: still moving
and loaded, so a stage's outcome depends on every stage before it. A rest handoff
brings the chain back to rest at zero force in the binary state it reached before the
next stage starts:

1. the motor moves at a slow rate (the motor's lowest, `motor[0]`) to the zero-force
   length of that state (`rest_length`: each element at the zero of its branch);
2. it holds still until every node moves slower than `tol` (mm/s, default `TOL`);
3. it drives the next stage.

Each stage then starts from `rest_start(chain, state)`, so its outcome depends only on
(state, direction, rate): the stages the design loss asks, and the edges of the rest
atlas's graph (`_rest_atlas`). The proof is the same as a moving plan's: the schedule
replayed alone from rest at e = 0 must visit the planned states.

Units: mm, s, mm/s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ._chain import Chain
from ._direction import Direction
from ._errors import ChainDiffError
from ._plan import Plan, PlanError, Stage, StageRunner, check_orders, plan_cycle
from ._programs import program
from ._schedule import DEFAULT_MOTOR, Schedule, Segment
from ._simulate import STROKE, UNTIL, Pieces, binary_states, simulate
from ._solver import Solver
from ._start import Handoff, next_state

TOL = 1e-3  # mm/s: a rest handoff holds until every node moves slower than this
WAIT_LIMIT = 1e4  # relaxation times a handoff may hold before it is called stuck


def phase1_of(state: str) -> list[bool]:
    """Which elements are in phase 1 in the binary `state` ("0101": elements 2 and 4)."""
    if set(state) - {"0", "1"}:
        raise ChainDiffError(f"a rest state is binary (0 and 1 only), got {state!r}")
    return [c == "1" for c in state]


def no_rest(chain: Chain, state: str) -> str:
    """Why `state` has no rest at zero force ("" where it has one): an element in
    phase 1 whose phase-1 branch has no zero (f_min >= 0, or it turns over first)."""
    rest = np.asarray(chain.rest_phase1())
    bad = [i + 1 for i, one in enumerate(phase1_of(state)) if one and not np.isfinite(rest[i])]
    if not bad:
        return ""
    return f"state {state} has no rest at zero force: element(s) {', '.join(map(str, bad))} have no zero in phase 1"


def rest_start(chain: Chain, state: str) -> Handoff:
    """The start of a stage from rest at zero force in the binary `state` (shape
    `(chain.state_size,)`, every element at the zero of its branch). Raises
    `ChainDiffError` where the state has none (`no_rest`)."""
    if len(state) != chain.n:
        raise ChainDiffError(f"state {state!r} needs {chain.n} phases, one per element")
    if why := no_rest(chain, state):
        raise ChainDiffError(why)
    phase1 = phase1_of(state)
    return Handoff(np.asarray(chain.rest_state(phase1)), [2 if one else 0 for one in phase1])


def rest_length(chain: Chain, state: str) -> float:
    """The chain's length (mm) at rest at zero force in the binary `state`."""
    return float(chain.length(chain.rest_state(phase1_of(state))))


def slowest_relaxation(chain: Chain, state: str) -> float:
    """The slowest relaxation time (s) of the chain at rest in the binary `state` with
    the driven end held: 1 / the smallest decay rate of its linearised dynamics (the
    zero mode that would change the chain's length excluded)."""
    jac = np.asarray(field_jacobian(chain, jnp.asarray(rest_start(chain, state).y)))
    rates = -np.linalg.eigvals(jac).real
    decaying = rates[rates > 1e-9 * rates.max()]
    return float(1.0 / decaying.min())


def handoff_schedule(chain: Chain, edge: RestEdge, rate: float, duration: float, slow: float):
    """The schedule of `edge`'s stage from rest at `rate` (mm/s) for `duration` (s),
    then its rest handoff's move at `slow` (mm/s) to the zero-force length of the state
    it reaches; and how long (s) the hold after it must last for the chain to relax
    from the move's speed to `TOL` (three slowest relaxation times per decade)."""
    travel = rest_length(chain, edge.next_state) - (rest_length(chain, edge.state) + rate * duration)
    move = max(abs(travel) / slow, 1e-9)
    sign = 1.0 if travel >= 0 else -1.0
    schedule = Schedule((Segment(0.0, duration, rate), Segment(duration, duration + move, sign * slow)))
    hold = 3 * slowest_relaxation(chain, edge.next_state) * max(np.log10(slow / TOL), 1.0)
    return schedule, hold


@program
def field_jacobian(chain: Chain, y):
    """d(dy/dt)/dy at state `y` with the driven end held still, `(state, state)`."""
    return jax.jacfwd(lambda y: chain.vector_field(jnp.asarray(0.0), y, jnp.asarray(0.0)))(y)


@program
def node_speed(chain: Chain, y):
    """The fastest node's speed (mm/s) at state `y` with the driven end held still."""
    f = chain.vector_field(jnp.asarray(0.0), y, jnp.asarray(0.0))
    _, de = jax.jvp(chain.elongations, (y,), (f,))
    return jnp.max(jnp.abs(jnp.cumsum(de)))


@dataclasses.dataclass(frozen=True)
class RestEdge:
    """A stage from rest: `element` (1-based) snaps in `direction` from the binary
    `state`. `interval`: its widest winning interval of |v| within the motor range
    (mm/s), None where it never wins; `rate`: the signed rate (mm/s) at which its
    stage from rest was run and snapped alone, None where none did; `duration` (s)
    that stage's; `reason` why the edge is not achievable ("" where it is); `failed`:
    where that is because a solve failed (`StageFailure`), not the chain's physics."""

    state: str
    direction: int
    element: int
    interval: tuple[float, float] | None
    rate: float | None
    duration: float
    reason: str = ""
    failed: bool = False

    @property
    def achievable(self) -> bool:
        return self.rate is not None

    @property
    def next_state(self) -> str:
        return next_state(self.state, self.element - 1, self.direction)

    @property
    def width(self) -> float:
        return self.interval[1] - self.interval[0] if self.interval else 0.0

    def to_dict(self) -> dict:
        return {
            "state": self.state,
            "direction": Direction(self.direction).word,
            "element": self.element,
            "rates": list(self.interval) if self.interval else None,
            "rate": self.rate,
            "achievable": self.achievable,
            **({"reason": self.reason} if self.reason else {}),
            **({"failed": True} if self.failed else {}),
        }


def rest_edge(runner: StageRunner, state: str, direction: int, element: int) -> RestEdge:
    """The `RestEdge` of one stage from rest, searched on its own (`StageRunner`)."""
    if why := no_rest(runner.chain, state):
        return RestEdge(state, direction, element, None, None, 0.0, why)
    start = rest_start(runner.chain, state)
    interval, reason = runner.options(start, direction)[element]
    if interval is None:
        return RestEdge(state, direction, element, None, None, 0.0, reason)
    try:
        _, stage = runner.run(start, 0.0, element, direction, interval)
    except PlanError as err:
        return RestEdge(state, direction, element, interval, None, 0.0, str(err))
    return RestEdge(state, direction, element, interval, stage.rate, stage.t_end)


class RestHandoffs:
    """A planning run with rest handoffs, a stage at a time (`stage`), from rest at
    e = 0: it keeps the schedule's segments, the stages and the time the handoffs took."""

    def __init__(self, chain: Chain, motor, solver: Solver, tol: float = TOL):
        if not tol > 0:
            raise ChainDiffError(f"the rest handoff's velocity tolerance must be > 0 (mm/s), got {tol}")
        self.chain, self.slow, self.tol = chain, float(motor[0]), float(tol)
        self.run = Pieces(chain, chain.rest_state(), np.zeros(1), solver)
        self.segments: list[Segment] = []
        self.stages: list[Stage] = []
        self.handoff_time = 0.0
        self.relax = chain.relaxation_time()

    def stage(self, edge: RestEdge) -> None:
        """Drive `edge`'s stage at its rate until its element has entered its new
        phase, then the rest handoff. Raises `PlanError` where another element changes
        phase, or the chain does not come to rest."""
        run, number = self.run, len(self.stages) + 1
        what = f"stage {number} ({Direction(edge.direction)}, element {edge.element})"
        if not edge.achievable:
            raise PlanError(f"{what}: {edge.reason}")
        t0, seen, target = run.t, len(run.states), edge.next_state
        horizon = t0 + 4 * edge.duration + 20 * self.relax
        if run.advance(horizon, edge.rate, until=lambda s: s == target) != UNTIL:
            raise PlanError(
                f"{what} from rest in {edge.state} at {edge.rate:g} mm/s did not reach {target}: {run.stopped}"
            )
        visited = binary_states(run.states[seen - 1 :])
        if visited != [edge.state, target]:
            raise PlanError(f"{what} from rest in {edge.state} at {edge.rate:g} mm/s visits {' -> '.join(visited)}")
        self.segments.append(Segment(t0, run.t, edge.rate))
        signed = (edge.direction * edge.interval[0], edge.direction * edge.interval[1])
        self.stages.append(Stage(edge.element, edge.direction, edge.state, target, signed, edge.rate, t0, run.t))
        self._to_rest(target, what)

    def _to_rest(self, state: str, what: str) -> None:
        """The handoff: to `state`'s zero-force length at the slow rate, then hold."""
        run, t0, seen = self.run, self.run.t, len(self.run.states)
        travel = rest_length(self.chain, state) - float(self.chain.length(run.y))
        if abs(travel) > 1e-12:
            rate = float(np.sign(travel)) * self.slow
            if run.advance(run.t + abs(travel) / self.slow, rate) == STROKE:
                raise PlanError(f"the rest handoff after {what}: {run.stopped}")
            self.segments.append(Segment(t0, run.t, rate))
        held = 0.0
        while float(node_speed(self.chain, run.y)) > self.tol:
            if held > WAIT_LIMIT * self.relax:
                raise PlanError(f"after {what} the chain did not come to rest within {held:.4g} s")
            step = max(5 * self.relax, held / 4)
            run.advance(run.t + step, 0.0)
            held += step
        # (binary states, as the replay that proves the plan compares them: an element
        # that enters its spinodal region and returns has not changed the state)
        if (moved := binary_states(run.states[seen - 1 :])) != [state]:
            raise PlanError(f"the rest handoff after {what} changed the state: {' -> '.join(moved)}")
        self.handoff_time += run.t - t0


def plan_rest_cycle(
    chain: Chain,
    extend_order: Sequence[int],
    contract_order: Sequence[int] | None = None,
    motor: tuple[float, float] = DEFAULT_MOTOR,
    solver: Solver = Solver(),
    tol: float = TOL,
    edges: dict | None = None,
) -> Plan:
    """A verified schedule with rest handoffs (the module's docstring) that snaps the
    elements in `extend_order` (1-based) from rest at e = 0, then in `contract_order`.

    Each stage is held at the rate its stage from rest snaps alone at (`rest_edge`,
    the first of `RATE_POINTS` in its winning interval); `edges` (a rest atlas's,
    `RestAtlas.edges`) gives them without a search. The cycle ends at rest at zero
    force; `Plan.handoff_time` says how long its handoffs took (s).

    Raises `PlanError` naming the first stage that cannot be selected and why, or if
    the schedule does not replay."""
    orders = check_orders(chain.n, extend_order, contract_order)
    runner = StageRunner(chain, motor, solver)
    run = RestHandoffs(chain, runner.motor, solver, tol)
    state = "0" * chain.n
    for order, d in orders:
        for element in order:
            key = (state, d, element)
            edge = edges.get(key) if edges is not None else None
            edge = edge or rest_edge(runner, state, d, element)
            run.stage(edge)
            state = edge.next_state
    schedule = Schedule(tuple(run.segments))
    wanted = [run.stages[0].state] + [s.next_state for s in run.stages]
    replay = simulate(chain, schedule, initial=np.zeros(chain.n), duration=run.run.t, solver=solver)
    if replay.binary_states != wanted:
        raise PlanError(
            f"the schedule does not replay: it visits {' -> '.join(replay.binary_states)} instead of {' -> '.join(wanted)}"
        )
    return Plan(schedule, wanted, run.stages, replay, handoff="rest", handoff_time=run.handoff_time, end=run.run.t)


def plan_auto_cycle(
    chain: Chain,
    extend_order: Sequence[int],
    contract_order: Sequence[int] | None = None,
    motor: tuple[float, float] = DEFAULT_MOTOR,
    solver: Solver = Solver(),
    ramp: float = 0.0,
    tol: float = TOL,
) -> Plan:
    """`handoff: auto`: the plan with moving handoffs (`plan_cycle`, every stage
    snapping alone) where it is proved, the quicker one; else the plan with rest
    handoffs (`plan_rest_cycle`, ideal motor only). `Plan.handoff` says which,
    `Plan.chosen` why. Raises `PlanError` with both reasons where neither is proved."""
    try:
        return dataclasses.replace(
            plan_cycle(chain, extend_order, contract_order, motor, solver, ramp=ramp, alone=True),
            chosen="the plan with moving handoffs is proved by its replay",
        )
    except PlanError as err:
        moving = str(err)
    if ramp > 0:
        raise PlanError(f"with moving handoffs: {moving}; rest handoffs are planned for an ideal motor (ramp 0)")
    try:
        plan = plan_rest_cycle(chain, extend_order, contract_order, motor, solver, tol)
    except PlanError as err:
        raise PlanError(f"with moving handoffs: {moving}; with rest handoffs: {err}") from None
    return dataclasses.replace(plan, chosen=f"with moving handoffs: {moving}")
