"""Simulate a chain under a rate schedule, with every phase change located by an event.

The schedule is integrated piece by piece (one constant rate per piece). Within a
piece, one scalar event condition, the smallest normalised distance of any element
to the boundary of the phase region it is in, stops the solve at each threshold
crossing; the crossing element's phase is updated and the solve restarts from the
event state. The condition is written to be positive inside the region and uses
`direction=False` (down-crossings only), so a restart exactly on a threshold never
re-triggers, while an element that turns straight back across it does (`EDGE` in
`_stage`).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ._chain import Chain
from ._errors import ChainDiffError, SolverError
from ._laws import PHASE_LABELS, Extrema, phase_of
from ._programs import program
from ._results import RESULTS, message
from ._schedule import Schedule
from ._solve import solve_until
from ._solver import Solver
from ._stage import edge_offset, guarded, outcome, range_guard, stop_message
from ._start import check_default_contraction_start, state_string
from ._stiffness import solve_stiff_again

MAX_TRANSITIONS = 10_000
SAMPLES = 2001  # uniform output times of a simulation


def region_distances(p: Float[Array, " n"], phase: Int[Array, " n"], extrema: Extrema) -> Float[Array, " n"]:
    """Normalised distance of each element to the boundary of its current phase region
    (positive inside it)."""
    width = extrema.eps_min - extrema.eps_max
    below = (extrema.eps_max - p) / width
    above = (p - extrema.eps_min) / width
    inside = jnp.minimum(p - extrema.eps_max, extrema.eps_min - p) / width
    return jnp.where(phase == 0, below, jnp.where(phase == 2, above, inside))


def ramp_term(chain: Chain) -> dfx.ODETerm:
    """The vector field under a ramped rate, args = (v_from, v_to, t_start, ramp):
    v(t) = v_from + (v_to - v_from) clip((t - t_start) / ramp, 0, 1)."""

    def field(t, y, args):
        v_from, v_to, t_start, ramp = args
        return chain.vector_field(t, y, v_from + (v_to - v_from) * jnp.clip((t - t_start) / ramp, 0.0, 1.0))

    return dfx.ODETerm(field)


def piece_until(chain: Chain, extrema: Extrema, guard, term, args, y0, t0, t1, phase, solver: Solver, ts=None):
    """Integrate `term` (with `args`) from `(t0, y0)` to `t1` or the first phase change
    of an element from its `phase` (codes 0 / 1 / 2), or until an element leaves the
    range of the law `guard` watches (traced). Returns `(t_end, y_end, saved,
    element, event, ok, result)`: `saved` the solution at `ts` (None without), the
    element nearest its edge (0-based; the one that crossed where `event`), and `ok`
    where the piece ran to `t1` or to a phase change. `simulate` runs it a piece at a
    time, `_replay` many schedules in one loop."""
    p = chain.phase_coordinates
    offset = edge_offset(region_distances(p(y0), phase, extrema))
    stop = guarded(guard, lambda y: jnp.min(region_distances(p(y), phase, extrema) + offset))
    t_end, y_end, solved, saved = solve_until(
        term, solver, t0, t1, y0, args, stop, ts=ts, tridiagonal=chain.tridiagonal
    )
    dist = region_distances(p(y_end), phase, extrema) + offset
    event, result = outcome(solved, y_end, t_end, guard, jnp.min(dist))
    ok = event | (result == RESULTS.successful)
    return t_end, y_end, saved, jnp.argmin(dist), event, ok, result


def next_phase(before, p, extrema: Extrema, j):
    """The phase (code) element `j` enters when it crosses an edge of its phase
    `before` at elongation `p` (mm): the spinodal region (1) from a stable phase, from
    the spinodal region the stable phase on the nearer side (0 or 2)."""
    nearer_max = jnp.abs(p - extrema.eps_max[j]) < jnp.abs(p - extrema.eps_min[j])
    return jnp.where(before != 1, 1, jnp.where(nearer_max, 0, 2))


@program
def _solve_piece(chain: Chain, y0, t0, t1, rate, phase, grid, solver: Solver, ramp=None):
    """One piece from t0 to t1 (or the first phase change): at constant `rate`, or with
    `ramp` = (v_from, t_start, ramp time) under the ramped rate."""
    extrema = chain.extrema()
    guard = range_guard(chain, y0, extrema)  # the range where each law is valid bounds every region
    if ramp is None:
        term, args = dfx.ODETerm(chain.vector_field), rate
    else:
        v_from, t_start, tau = ramp
        term, args = ramp_term(chain), (v_from, rate, t_start, tau)
    t_end, y_end, (ts_out, ys_out), j, event, ok, result = piece_until(
        chain, extrema, guard, term, args, y0, t0, t1, phase, solver, ts=jnp.clip(grid, t0, t1)
    )
    return ts_out, ys_out, t_end, y_end, j, event, ok, result


def binary_states(states: list[str]) -> list[str]:
    """The states of `states` that have no element in "s", consecutive repeats merged."""
    out: list[str] = []
    for s in states:
        if "s" not in s and (not out or out[-1] != s):
            out.append(s)
    return out


@dataclass(frozen=True)
class Transition:
    """A phase change: `element` (1-based) went from phase `before` to `after` at
    `time` (s), leaving the chain in `state`."""

    time: float
    element: int
    before: str
    after: str
    state: str

    def to_dict(self) -> dict:
        """JSON-ready: `time` (s), `element` (1-based), `from`, `to` (phase labels), `state`."""
        return {"time": self.time, "element": self.element, "from": self.before, "to": self.after, "state": self.state}


@dataclass(frozen=True)
class Simulation:
    """A simulated time response. Arrays are numpy, time-major.

    - `times` `(T,)` s; `rates` `(T,)` mm/s; `elongations`, `forces`,
      `phase_coordinates` `(T, N)` in mm, N, mm (the last is the bistable part's
      elongation, equal to `elongations` without series springs); `phases` `(T, N)`
      phase codes 0, 1, 2 ("0", "s", "1").
    - `transitions`: every threshold crossing, in time order.
    - `states`: the sequence of states visited, starting with the initial one.
    - `thresholds`: `(N, 2)` elongations (mm) of each whole element at its force
      maximum and minimum, for marking plots.
    - `note`: where the run did not do what it was for, why: the motor reached the end
      of its stroke, a cycle did not return to its start state, a driven run did not
      reach the state it was driven to ("" where it did).
    """

    times: np.ndarray
    rates: np.ndarray
    elongations: np.ndarray
    forces: np.ndarray
    phase_coordinates: np.ndarray
    phases: np.ndarray
    transitions: list[Transition]
    states: list[str]
    thresholds: np.ndarray
    note: str = ""

    @property
    def binary_states(self) -> list[str]:
        """The visited states that have no element in "s", consecutive repeats merged."""
        return binary_states(self.states)

    @property
    def lengths(self) -> np.ndarray:
        """The chain's length L = sum e_i (mm) at each time `(T,)`: the driven end's position."""
        return self.elongations.sum(axis=1)

    @property
    def stroke(self) -> tuple[float, float]:
        """The motor travel the run needed, `(L_min, L_max)` (mm): the extremes of the
        chain's length (at every rate switch and transition, where they lie)."""
        return float(self.lengths.min()), float(self.lengths.max())

    def to_dict(self) -> dict:
        """JSON-ready summary (what `chaindiff simulate --json` prints, less the scene
        and files): `states`, `binary_states`, `transitions` (`Transition.to_dict`),
        `duration`, the last time (s), `stroke` ([L_min, L_max], mm), `end_state`
        (the last binary state) and `note` (`Simulation.note`, null where empty)."""
        return {
            "states": self.states,
            "binary_states": self.binary_states,
            "transitions": [tr.to_dict() for tr in self.transitions],
            "duration": float(self.times[-1]),
            "stroke": list(self.stroke),
            "end_state": self.binary_states[-1] if self.binary_states else None,
            "note": self.note or None,
        }

    def to_csv(self) -> str:
        """The time series as CSV text, one row a saved time: `t_s`, `rate_mm_per_s`,
        `e1_mm` .. `eN_mm`, `force1_N` .. `forceN_N` and the `state` string."""
        buf = io.StringIO()
        n = self.elongations.shape[1]
        w = csv.writer(buf)
        w.writerow(
            ["t_s", "rate_mm_per_s"]
            + [f"e{i + 1}_mm" for i in range(n)]
            + [f"force{i + 1}_N" for i in range(n)]
            + ["state"]
        )
        for k in range(self.times.size):
            w.writerow(
                [f"{self.times[k]:.9g}", f"{self.rates[k]:.9g}"]
                + [f"{x:.9g}" for x in self.elongations[k]]
                + [f"{x:.9g}" for x in self.forces[k]]
                + [state_string(self.phases[k])]
            )
        return buf.getvalue()


def simulate(
    chain: Chain,
    schedule: Schedule,
    initial: ArrayLike | None = None,
    duration: float | None = None,
    solver: Solver = Solver(),
    samples: int = SAMPLES,
) -> Simulation:
    """Integrate `chain` under `schedule` from `initial` (elongations in mm at rest)
    until `duration` (s; default the schedule's end).

    The default start (docs/model.md, "Stages"): rest at e = 0 if the first non-zero rate
    extends, rest in 1...1 at zero force if it contracts.

    `samples` uniform output times, plus the state at every transition. With the
    default solver ("auto"), a piece that fails with Tsit5 as a stiff one does (slow
    rates: `_stiffness`) is solved again with Kvaerno5. Raises `SolverError` if a
    solve fails. Where the chain has a stroke (`Chain.stroke`) and the schedule would
    drive it past an end, the simulation ends there, and `Simulation.note` says so;
    it also says when a schedule that extends and contracts (a cycle) does not bring
    the chain back to its start state, and why.
    """
    first = next((seg.rate for seg in schedule.segments if seg.rate != 0), 1.0)
    y = start_of(chain, first, initial)
    pieces = schedule.pieces(duration)
    run = Pieces(chain, y, jnp.linspace(0.0, pieces[-1].t_end, samples), solver)
    for piece, v_from in schedule.ramps(duration):
        ramp = None if schedule.ramp == 0 else (v_from, piece.t_start, schedule.ramp)
        if run.advance(piece.t_end, piece.rate, ramp) == STROKE:
            break
    note = run.stopped
    rates = {np.sign(seg.rate) for seg in schedule.segments} - {0}
    start, end = run.states[0], binary_states(run.states)[-1]
    if not note and rates == {-1, 1} and "s" not in start and end != start:
        note = short_of(chain, run.y, run.phase, start, "the cycle did not return to its start state")
    return run.simulation(schedule, note)


def start_of(chain: Chain, rate: float, initial: ArrayLike | None = None):
    """The ODE state a run at `rate` (mm/s, its first non-zero rate) starts from:
    `initial` (elongations `(N,)` in mm, at rest), or by default rest at e = 0
    extending, rest in 1...1 at zero force contracting (docs/model.md, "Stages")."""
    if initial is not None:
        initial = jnp.asarray(initial, dtype=float)
        if initial.shape != (chain.n,):
            raise ChainDiffError(f"initial configuration needs {chain.n} elongations")
        return chain.state_from_elongations(initial)
    if rate < 0:
        check_default_contraction_start(chain)
        return chain.rest_state(phase1=[True] * chain.n)
    return chain.rest_state()


END, UNTIL, STROKE = "end", "until", "stroke"  # how `Pieces.advance` ended


class Pieces:
    """A run of `chain` from the state `y` at t = 0, a piece at a time (`advance`):
    each piece holds one rate (or a ramp to it) and is solved to its end one phase
    change at a time, so that every transition is located by an event. It keeps what
    a `Simulation` is made of: the solution at the times of `grid` (s) inside each
    piece and at every piece end and transition, the transitions and the states
    visited; `stopped` says why a run ended early (the motor's stroke)."""

    def __init__(self, chain: Chain, y, grid, solver: Solver):
        self.chain, self.solver, self.grid = chain, solver, grid
        self._grid = np.asarray(grid)
        self.extrema = jax.tree.map(np.asarray, chain.extrema())
        self.t, self.y = 0.0, y
        self.phase = np.asarray(phase_of(np.asarray(chain.phase_coordinates(y)), self.extrema))
        self.states = [state_string(self.phase)]
        self.transitions: list[Transition] = []
        self.out_t, self.out_y = [np.array([0.0])], [np.asarray(y)[None]]
        self.stopped = ""

    def advance(self, t_end: float, rate: float, ramp=None, until=None) -> str:
        """Run at `rate` (mm/s; with `ramp` = (v_from, t_start, ramp time), ramping
        there from v_from) until `t_end` (s): `END`. With `until` (a predicate of the
        state string), stop at the first transition after which it holds: `UNTIL`.
        Where the motor reaches the end of its stroke: `STROKE` (and `stopped` says
        where). Raises `SolverError` where a solve fails."""
        chain = self.chain
        if ramp is not None:
            ramp = tuple(jnp.asarray(x) for x in ramp)
        while True:
            args = (chain, self.y, jnp.asarray(self.t), jnp.asarray(t_end), jnp.asarray(rate), jnp.asarray(self.phase))
            ts, ys, t1, y1, j, event, ok, result = solve_stiff_again(
                lambda chosen, a=args: _solve_piece(*a, self.grid, chosen, ramp), self.solver
            )
            ts, ys = np.asarray(ts), np.asarray(ys)
            if not bool(ok):
                if result == RESULTS.stroke_ended:
                    self._keep(ts, ys, float(t1), y1)
                    self.stopped = stop_message(chain, result, y1, rate, float(t1), "run")
                    return STROKE
                if result == RESULTS.law_range_left:
                    raise SolverError(f"simulation stopped: {stop_message(chain, result, y1, rate, float(t1))}")
                raise SolverError(_failure(chain, np.concatenate([ys, np.asarray(y1)[None]]), self.t, rate, result))
            self._keep(ts, ys, float(t1), y1)
            if not bool(event):
                return END
            self._transition(int(j))
            if until is not None and until(self.states[-1]):
                return UNTIL

    def _keep(self, ts, ys, t1: float, y1) -> None:
        keep = (self._grid > self.t) & (self._grid < t1)
        self.out_t += [ts[keep], np.array([t1])]
        self.out_y += [ys[keep], np.asarray(y1)[None]]
        self.t, self.y = t1, y1

    def _transition(self, j: int) -> None:
        before = self.phase[j]
        self.phase = self.phase.copy()
        p = float(self.chain.phase_coordinates(self.y)[j])
        self.phase[j] = int(next_phase(before, p, self.extrema, j))
        self.states.append(state_string(self.phase))
        self.transitions.append(
            Transition(self.t, j + 1, PHASE_LABELS[before], PHASE_LABELS[self.phase[j]], self.states[-1])
        )
        if len(self.transitions) > MAX_TRANSITIONS:
            raise SolverError(f"more than {MAX_TRANSITIONS} phase changes: an element is chattering on a threshold")

    def simulation(self, schedule: Schedule, note: str = "") -> Simulation:
        """The `Simulation` of the run so far under `schedule`."""
        times, ys = np.concatenate(self.out_t), np.concatenate(self.out_y)
        return _assemble(self.chain, schedule, times, ys, self.transitions, self.states, note)


def short_of(chain: Chain, y, phase, wanted: str, what: str) -> str:
    """Why the chain, at state `y` in phases `phase`, is not in the binary state
    `wanted`: `what`, the state it is in, its length, and for each element still in
    the wrong phase the force at which it would snap there and the force it carries."""
    now = state_string(phase)
    ext = jax.tree.map(np.asarray, chain.extrema())
    force = np.asarray(chain.forces(y))
    length = float(chain.length(y))
    why = []
    for i, (a, b) in enumerate(zip(now, wanted)):
        if a == b:
            continue
        if b == "0":
            need = f"it snaps back to phase 0 when it carries f_min = {ext.f_min[i]:.4g} N"
        else:
            need = f"it snaps to phase 1 when it carries f_max = {ext.f_max[i]:.4g} N"
        why.append(f"element {i + 1} is in phase {a}: {need}, and it carries {force[i]:.4g} N")
    return f"{what} {wanted}: it ended in {now} at L = {length:.4g} mm; " + "; ".join(why)


def _failure(chain: Chain, ys: np.ndarray, t: float, rate: float, result) -> str:
    """Why a piece failed: an element driven past where its law turns over (the
    fitted polynomial's third critical point: there the element runs away, and more
    steps cannot help), or the solver's own reason."""
    where = f"simulation failed after t = {t:.6g} s (rate {rate:g} mm/s)"
    turn = chain.turnovers()
    if np.all(np.isinf(turn)):
        return f"{where}: {message(result)}"
    ys = ys[np.all(np.isfinite(ys), axis=1)]
    p = np.asarray(jax.vmap(chain.phase_coordinates)(jnp.asarray(ys))) if len(ys) else np.zeros((0, chain.n))
    reach = p.max(axis=0) if len(p) else np.zeros(chain.n)
    past = [i for i in range(chain.n) if reach[i] >= 0.97 * turn[i]]
    if past:
        i = past[0]
        return (
            f"{where}: element {i + 1} reached e = {reach[i]:.4g} mm, at or past e = {turn[i]:.4g} mm where its "
            "polynomial law turns over (a third critical point: beyond it the stiffness is negative again and the "
            "element runs away); the law is not valid there: refit it over the range the chain reaches, or keep "
            "the input within it"
        )
    return f"{where}: {message(result)}"


@eqx.filter_jit
def _observables(chain: Chain, ys):
    return (
        jax.vmap(chain.elongations)(ys),
        jax.vmap(chain.forces)(ys),
        jax.vmap(chain.phase_coordinates)(ys),
        chain.extrema(),
    )


def _assemble(chain, schedule, times, ys, transitions, states, note="") -> Simulation:
    # padded to a power of two (at least 4096 rows): simulations with any number of
    # transitions share one compilation
    size = max(4096, 1 << (len(ys) - 1).bit_length())
    padded = np.concatenate([ys, np.repeat(ys[-1:], size - len(ys), axis=0)])
    out = _observables(chain, jnp.asarray(padded))
    elong, forces, p = (np.asarray(x)[: len(ys)] for x in out[:3])
    ext = jax.tree.map(np.asarray, out[3])
    thresholds = np.stack([np.asarray(x) for x in chain.elongation_thresholds()], axis=1)
    phases = np.asarray(phase_of(p, ext))
    return Simulation(times, schedule.rate_at(times), elong, forces, p, phases, transitions, states, thresholds, note)
