"""Runs driven until the chain gets somewhere: a constant rate until a state, complete
cycles, and the motor travel (stroke) they need (docs/model.md, "Cycles and the
stroke").

A leg holds one rate until the chain reaches a binary state (`Leg.until`; `NEXT`:
the first binary state other than the one it started in), however far the motor must
travel for it, below zero length included; then, by default, the motor stops for
`hold_time`, so that a snap under way completes and the next leg starts from rest.
A leg that cannot get there ends where the motor reaches the end of its stroke
(`Chain.stroke`), or at a horizon no chain that snaps at all reaches; the run then
says why (`Simulation.note`).

The switch times are found by a first pass (events only); the run itself is then
`simulate` under that schedule alone, as a plan's replay, so that the `Simulation` it
returns is its own proof. A simulation at a constant rate without a duration
(`default_schedule`), the safety check's complete cycles and the critical-rate
figure's stage runs all run this way.

Units: mm, N, s; rates in mm/s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from ._chain import Chain
from ._errors import ChainDiffError, InputError
from ._schedule import Schedule
from ._simulate import END, SAMPLES, STROKE, UNTIL, Pieces, Simulation, short_of, simulate, start_of
from ._solver import Solver
from ._start import state_string

NEXT = None  # `Leg.until`: the first binary state other than the one the leg starts in

HOLD = 0.25  # a leg's hold lasts this fraction of its motion,
SETTLE = 3.0  # ... and at least this many times the chain's `snap_time`
OVERRUN = 0.05  # a leg without a hold runs on this fraction of its time past its state
HORIZON = 10.0  # a leg gives up after this many times the time to cross every spinodal region


@dataclass(frozen=True)
class Leg:
    """Hold `rate` (mm/s, non-zero) until the chain is in the binary state `until`
    (a phase string, element 1 first; `NEXT`: any binary state but the start's)."""

    rate: float
    until: str | None = NEXT


def snap_time(chain: Chain) -> float:
    """How long (s) an element takes to snap through on its own force, the motor
    stopped: the largest node damping times the widest spinodal branch over the
    weakest force extremum (the speed a damper lets that force drive). A hold at the
    end of a fast leg must last a few of these, whatever the rate was."""
    ext = jax.tree.map(np.asarray, chain.extrema())
    c = float(np.max(np.asarray(chain.damping))) if chain.n > 1 else 1.0
    force = float(np.min(np.minimum(ext.f_max, np.abs(ext.f_min))))
    return c * float(np.max(ext.eps_min - ext.eps_max)) / max(force, 1e-12)


def hold_time(chain: Chain, moving: float) -> float:
    """The hold (s) after `moving` seconds of motion: `HOLD` of it, and at least
    `SETTLE` snap times, so that a snap under way completes."""
    return max(HOLD * moving, SETTLE * snap_time(chain))


def leg_horizon(chain: Chain, y, speed: float) -> float:
    """A time (s) by which a leg at |v| = `speed` from the state `y` has reached any
    state it can: `HORIZON` times the time to drive every element across its whole
    spinodal region from where it is, plus 200 relaxation times."""
    ext = jax.tree.map(np.asarray, chain.extrema())
    p = np.asarray(chain.phase_coordinates(y))
    span = float(np.sum(np.abs(ext.eps_min - p) + np.abs(ext.eps_max - p)))
    return HORIZON * span / speed + 200 * chain.relaxation_time()


def drive(
    chain: Chain,
    legs: Sequence[Leg],
    initial: ArrayLike | None = None,
    solver: Solver = Solver(),
    samples: int = SAMPLES,
    hold: bool = True,
    ramp: float = 0.0,
) -> Simulation:
    """Run `legs` in turn from `initial` (elongations `(N,)` in mm at rest; `None`: the
    default start of the first leg's direction), each followed by a hold (`hold_time`)
    where `hold`, else running on `OVERRUN` of its time past its state; with the motor's
    `ramp` (s) at every rate change. Stops at the first leg that does not reach its
    state, and says why in `Simulation.note`. `samples` uniform output times."""
    if not legs:
        raise InputError("drive: give at least one leg")
    for leg in legs:
        if not float(leg.rate) != 0:
            raise InputError(f"drive: a leg's rate must be non-zero (mm/s), got {leg.rate}")
        if leg.until is not None and (len(leg.until) != chain.n or set(leg.until) - {"0", "1"}):
            raise InputError(f"drive: a leg's state must be {chain.n} phases 0 or 1, got {leg.until!r}")
    schedule, note = _switches(chain, legs, start_of(chain, legs[0].rate, initial), solver, samples, hold, ramp)
    sim = simulate(chain, schedule, initial, schedule.end, solver, samples)
    if note:  # the first pass says why better than the replay can
        sim = dataclasses.replace(sim, note=note)
    return sim


def _switches(chain: Chain, legs, y, solver: Solver, samples: int, hold: bool, ramp: float) -> tuple[Schedule, str]:
    """The first pass of `drive`: the schedule its legs give (each leg's rate from its
    start to when the chain reached its state, the holds between), with the time the
    run ends, and why it stopped early ("" where every leg got there)."""
    run = Pieces(chain, y, jnp.zeros(samples), solver)  # a grid at t = 0: nothing saved
    segments, v, note = [], 0.0, ""
    for leg in legs:
        t0, start = run.t, run.states[-1]
        if leg.until == start:
            continue  # there already: the motor does not move
        if leg.until is NEXT:

            def arrived(s, start=start):
                return "s" not in s and s != start
        else:

            def arrived(s, want=leg.until):
                return s == want

        limit = t0 + leg_horizon(chain, run.y, abs(leg.rate))
        how = run.advance(limit, leg.rate, _ramp(ramp, v, t0), until=arrived)
        if how == UNTIL and not hold:
            how = run.advance(run.t + OVERRUN * (run.t - t0), leg.rate, _ramp(ramp, v, t0))
            how = UNTIL if how == END else how
        segments.append((t0, run.t, leg.rate))
        v = leg.rate
        if how != UNTIL:
            why = f"the run at {leg.rate:g} mm/s did not reach"
            if leg.until is NEXT:
                note = f"{why} another binary state than {start}: it ended in {state_string(run.phase)}"
            else:
                note = short_of(chain, run.y, run.phase, leg.until, why)
            note += f" ({run.stopped})" if how == STROKE else f" (after {run.t - t0:.4g} s)"
            break
        if hold:
            t1 = run.t + hold_time(chain, run.t - t0)
            if run.advance(t1, 0.0, _ramp(ramp, v, run.t)) == STROKE:  # (a ramp may overrun the stroke)
                note = run.stopped
                break
            v = 0.0
    schedule = Schedule.from_list(segments, ramp)
    return _ending_at(schedule, run.t), note


def _ramp(ramp: float, v_from: float, t_start: float):
    return None if ramp == 0 else (v_from, t_start, ramp)


def _ending_at(schedule: Schedule, t_end: float) -> Schedule:
    """`schedule` lasting until `t_end` (s): a hold after its last segment if needed."""
    if t_end <= schedule.end:
        return schedule
    rows = [(s.t_start, s.t_end, s.rate) for s in schedule.segments] + [(schedule.end, t_end, 0.0)]
    return Schedule.from_list(rows, schedule.ramp)


def end_state(chain: Chain, rate: float) -> str:
    """The state a constant `rate` drives the chain to: every element open (1...1)
    extending, every one closed (0...0) contracting."""
    return ("1" if rate > 0 else "0") * chain.n


def cycle(chain: Chain, speed: float, solver: Solver = Solver(), samples: int = SAMPLES) -> Simulation:
    """A complete cycle at |v| = `speed` (mm/s) from rest at e = 0: extend until every
    element is open (1...1), hold while the chain settles, contract until every element
    is closed again (0...0), however far below zero length that takes, and hold again
    (`drive`). Its `stroke` is the motor travel it needed; where it could not come back
    (the motor's stroke ended first), its `note` says why."""
    if not speed > 0:
        raise ChainDiffError(f"a cycle needs a positive speed |v| (mm/s), got {speed}")
    legs = [Leg(speed, end_state(chain, speed)), Leg(-speed, end_state(chain, -speed))]
    return drive(chain, legs, None, solver, samples)


def default_schedule(
    chain: Chain, rate: float, initial: ArrayLike | None = None, solver: Solver = Solver()
) -> Schedule:
    """The input of a simulation at constant `rate` (mm/s) given no duration: the rate
    until the chain is in the state it drives to (`end_state`: 1...1 extending, 0...0
    contracting), however far that is, then a hold (`hold_time`), so that the chain
    ends at rest there; where the motor's stroke ends first, the schedule ends there."""
    if not float(rate) != 0:
        raise InputError(f"a constant rate must be non-zero (mm/s), got {rate}")
    leg = Leg(rate, end_state(chain, rate))
    schedule, _ = _switches(chain, [leg], start_of(chain, rate, initial), solver, SAMPLES, True, 0.0)
    return schedule


def default_duration(chain: Chain, rate: float, initial: ArrayLike | None = None, solver: Solver = Solver()) -> float:
    """How long (s) a simulation at constant `rate` (mm/s) given no duration lasts: the
    end of `default_schedule`."""
    return default_schedule(chain, rate, initial, solver).end


def stage_run(chain: Chain, rate: float, initial: ArrayLike | None = None, solver: Solver = Solver()) -> Simulation:
    """One stage at constant `rate` (mm/s) from `initial` (elongations `(N,)` in mm,
    `None`: the default start): the rate held until the first element to snap has
    entered its new phase, and a little past it (`OVERRUN`), without a hold: which
    element snaps first (the critical-rate figure runs it just below and above a
    critical rate)."""
    return drive(chain, [Leg(rate, NEXT)], initial, solver, hold=False)


def run_input(
    chain: Chain,
    initial: ArrayLike | None = None,
    *,
    rate: float | None = None,
    duration: float | None = None,
    schedule: Schedule | None = None,
    ramp: float = 0.0,
    solver: Solver = Solver(),
) -> Simulation:
    """The simulation a scene and the command line ask for.

    A constant `rate` (mm/s) wins over a `schedule`: for `duration` seconds, or without
    one until the chain is in the state it drives to (`end_state`) and at rest there
    (`drive`, the same rule as `default_schedule`). Either way the motor's `ramp` (s)
    is applied to it. Without a rate, `schedule` is run as it is, for `duration` (or to
    its end). `initial` is the start (elongations `(N,)` in mm, `None`: the default
    start of the input's direction). Raises `ChainDiffError` when neither a rate nor
    a schedule is given.
    """
    if rate is not None and duration is None:
        return drive(chain, [Leg(rate, end_state(chain, rate))], initial, solver, ramp=ramp)
    if rate is not None:
        return simulate(chain, Schedule.constant(rate, duration).with_ramp(ramp), initial, duration, solver)
    if schedule is not None:
        return simulate(chain, schedule, initial, duration, solver)
    raise ChainDiffError("no input: give --rate, or input.rate or input.schedule in the scene")
