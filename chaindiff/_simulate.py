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
from ._stage import edge_offset, guarded, law_range_message, outcome, range_guard
from ._start import check_default_contraction_start, state_string
from ._stiffness import solve_stiff_again

MAX_TRANSITIONS = 10_000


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
    t_end, y_end, solved, saved = solve_until(term, solver, t0, t1, y0, args, stop, ts=ts)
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

    @property
    def binary_states(self) -> list[str]:
        """The visited states that have no element in "s", consecutive repeats merged."""
        return binary_states(self.states)

    def to_dict(self) -> dict:
        """JSON-ready summary (what `chaindiff simulate --json` prints, less the scene
        and files): `states`, `binary_states`, `transitions` (`Transition.to_dict`) and
        `duration`, the last time (s)."""
        return {
            "states": self.states,
            "binary_states": self.binary_states,
            "transitions": [tr.to_dict() for tr in self.transitions],
            "duration": float(self.times[-1]),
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
    samples: int = 2001,
) -> Simulation:
    """Integrate `chain` under `schedule` from `initial` (elongations in mm at rest)
    until `duration` (s; default the schedule's end).

    The default start (docs/model.md, "Stages"): rest at e = 0 if the first non-zero rate
    extends, rest in 1...1 at zero force if it contracts.

    `samples` uniform output times, plus the state at every transition. With the
    default solver ("auto"), a piece that fails with Tsit5 as a stiff one does (slow
    rates: `_stiffness`) is solved again with Kvaerno5. Raises `SolverError` if a
    solve fails.
    """
    if initial is None:
        first = next((seg.rate for seg in schedule.segments if seg.rate != 0), 1.0)
        if first < 0:
            check_default_contraction_start(chain)
            y = chain.rest_state(phase1=[True] * chain.n)
        else:
            y = chain.rest_state()
    else:
        initial = jnp.asarray(initial, dtype=float)
        if initial.shape != (chain.n,):
            raise ChainDiffError(f"initial configuration needs {chain.n} elongations")
        y = chain.state_from_elongations(initial)
    pieces = schedule.pieces(duration)
    t_final = pieces[-1].t_end
    grid = jnp.linspace(0.0, t_final, samples)
    grid_np = np.asarray(grid)
    extrema = jax.tree.map(np.asarray, chain.extrema())
    phase = np.asarray(phase_of(np.asarray(chain.phase_coordinates(y)), extrema))
    states = [state_string(phase)]
    transitions: list[Transition] = []
    out_t, out_y = [np.array([0.0])], [np.asarray(y)[None]]
    for piece, v_from in schedule.ramps(duration):
        t = piece.t_start
        ramp = None
        if schedule.ramp > 0:
            ramp = (jnp.asarray(v_from), jnp.asarray(piece.t_start), jnp.asarray(schedule.ramp))
        while True:
            args = (chain, y, jnp.asarray(t), jnp.asarray(piece.t_end), jnp.asarray(piece.rate), jnp.asarray(phase))
            ts, ys, t_end, y_end, j, event, ok, result = solve_stiff_again(
                lambda chosen, a=args, r=ramp: _solve_piece(*a, grid, chosen, r), solver
            )
            ts, ys = np.asarray(ts), np.asarray(ys)
            if not bool(ok):
                if result == RESULTS.law_range_left:
                    p_end = np.asarray(chain.phase_coordinates(y_end))
                    raise SolverError(
                        f"simulation stopped: {law_range_message(chain, p_end, piece.rate, float(t_end))}"
                    )
                raise SolverError(_failure(chain, np.concatenate([ys, np.asarray(y_end)[None]]), t, piece.rate, result))
            keep = (grid_np > t) & (grid_np < float(t_end))
            out_t.append(ts[keep])
            out_y.append(ys[keep])
            out_t.append(np.array([float(t_end)]))
            out_y.append(np.asarray(y_end)[None])
            t, y = float(t_end), y_end
            if not bool(event):
                break
            j = int(j)
            before = phase[j]
            phase = phase.copy()
            phase[j] = int(next_phase(before, float(chain.phase_coordinates(y)[j]), extrema, j))
            states.append(state_string(phase))
            transitions.append(Transition(t, j + 1, PHASE_LABELS[before], PHASE_LABELS[phase[j]], states[-1]))
            if len(transitions) > MAX_TRANSITIONS:
                raise SolverError(f"more than {MAX_TRANSITIONS} phase changes: an element is chattering on a threshold")
    times = np.concatenate(out_t)
    ys = np.concatenate(out_y)
    return _assemble(chain, schedule, times, ys, transitions, states)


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


def default_duration(chain: Chain, rate: float, initial: ArrayLike | None = None) -> float:
    """A duration (s) long enough for a constant `rate` to drive the chain through
    every transition of its stage sequence: extending until the total length is 1.5
    times that of the zero-force rest in 1...1 (2 sum eps_min where that rest does not
    exist), contracting until the length is back to 0."""
    if initial is not None:
        length0 = float(np.sum(initial))
    elif rate < 0:
        length0 = float(jnp.sum(chain.elongations(chain.rest_state(phase1=[True] * chain.n))))
    else:
        length0 = 0.0
    if rate > 0:
        rest = np.asarray(chain.rest_phase1())
        _, eps_min = chain.elongation_thresholds()
        target = 1.5 * float(np.sum(rest)) if np.all(np.isfinite(rest)) else 2.0 * float(jnp.sum(eps_min))
        return max(target - length0, 0.1 * target) / rate
    return max(length0, 1e-9) / abs(rate)


HOLD = 0.25  # a default contraction holds at zero length for this fraction of its time,
SETTLE = 3.0  # ... and at least this many times the chain's `snap_time`


def snap_time(chain: Chain) -> float:
    """How long (s) an element takes to snap through on its own force, the motor
    stopped: the largest node damping times the widest spinodal branch over the
    weakest force extremum (the speed a damper lets that force drive). A hold at the
    end of a fast contraction must last a few of these, whatever the rate was."""
    ext = jax.tree.map(np.asarray, chain.extrema())
    c = float(np.max(np.asarray(chain.damping))) if chain.n > 1 else 1.0
    force = float(np.min(np.minimum(ext.f_max, np.abs(ext.f_min))))
    return c * float(np.max(ext.eps_min - ext.eps_max)) / max(force, 1e-12)


def hold_time(chain: Chain, moving: float) -> float:
    """The hold (s) after `moving` seconds of motion that end at zero length: `HOLD`
    of it, and at least `SETTLE` snap times, so that a snap under way completes."""
    return max(HOLD * moving, SETTLE * snap_time(chain))


def default_schedule(chain: Chain, rate: float, initial: ArrayLike | None = None) -> Schedule:
    """The input of a simulation at constant `rate` (mm/s) given no duration: the rate
    for `default_duration`, and for a contraction, which that ends at zero length where
    the last snap may still be under way, a hold there (`hold_time`, as `cycle`
    holds), so that the chain ends at rest in its last state."""
    t = default_duration(chain, rate, initial)
    if rate > 0:
        return Schedule.constant(rate, t)
    return Schedule.from_list([(0.0, t, rate), (t, t + hold_time(chain, t), 0.0)])


def input_schedule(
    chain: Chain,
    initial: ArrayLike | None = None,
    *,
    rate: float | None = None,
    duration: float | None = None,
    schedule: Schedule | None = None,
    ramp: float = 0.0,
) -> tuple[Schedule, float | None]:
    """The input of a simulation and its duration (s, `None`: the schedule's end),
    from what a scene and the command line give.

    A constant `rate` (mm/s) wins over a `schedule`: for `duration` seconds, or without
    one `default_schedule` (long enough for the whole stage sequence, with its hold
    after a contraction). Either way the motor's `ramp` (s) is applied to it. Without a
    rate, `schedule` is used as it is, for `duration` (or to its end). `initial` is the
    start (elongations `(N,)` in mm, `None`: the default start of `rate`'s direction).
    Raises `ChainDiffError` when neither a rate nor a schedule is given.
    """
    if rate is not None:
        if duration is None:
            return default_schedule(chain, rate, initial).with_ramp(ramp), None
        return Schedule.constant(rate, duration).with_ramp(ramp), duration
    if schedule is not None:
        return schedule, duration
    raise ChainDiffError("no input: give --rate, or input.rate or input.schedule in the scene")


STAGE_FRACTION = 0.75  # a stage run lasts this fraction of `default_duration`: enough
# for the first snap of the stage (later snaps of the sequence may show too)


def stage_run(chain: Chain, rate: float, initial: ArrayLike | None = None, solver: Solver = Solver()) -> Simulation:
    """One stage at constant `rate` (mm/s) from `initial` (elongations `(N,)` in mm,
    `None`: the default start): a simulation for `STAGE_FRACTION` of `default_duration`,
    long enough to see which element snaps first (the critical-rate figure runs it
    just below and above a critical rate)."""
    duration = STAGE_FRACTION * default_duration(chain, rate, initial)
    return simulate(chain, Schedule.constant(rate, duration), initial, duration, solver)


@eqx.filter_jit
def _observables(chain: Chain, ys):
    return (
        jax.vmap(chain.elongations)(ys),
        jax.vmap(chain.forces)(ys),
        jax.vmap(chain.phase_coordinates)(ys),
        chain.extrema(),
    )


def _assemble(chain, schedule, times, ys, transitions, states) -> Simulation:
    # padded to a power of two (at least 4096 rows): simulations with any number of
    # transitions share one compilation
    size = max(4096, 1 << (len(ys) - 1).bit_length())
    padded = np.concatenate([ys, np.repeat(ys[-1:], size - len(ys), axis=0)])
    out = _observables(chain, jnp.asarray(padded))
    elong, forces, p = (np.asarray(x)[: len(ys)] for x in out[:3])
    ext = jax.tree.map(np.asarray, out[3])
    thresholds = np.stack([np.asarray(x) for x in chain.elongation_thresholds()], axis=1)
    phases = np.asarray(phase_of(p, ext))
    return Simulation(times, schedule.rate_at(times), elong, forces, p, phases, transitions, states, thresholds)
