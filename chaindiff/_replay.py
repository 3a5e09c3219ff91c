"""Replays of many schedules at once: the states each one drives the chain through.

`verify` (in `_plan`) replays one schedule with `simulate`: piece by piece from Python,
one compiled call per piece and per phase change, keeping the whole time response. An
atlas replays every cycle it finds (14 400 of a five-element chain, some twenty calls
each) and needs only the states each visits. `replay_states` replays a batch of
schedules in one compiled call: per member a loop over its legs, each a
`_simulate.piece_until` from the last phase change to the end of its piece or the next
phase change, as `simulate` runs it, then `simulate`'s phase update (`next_phase`);
vmapped over the members, which share one chain.

A member that fails (a solve failure, or more phase changes than it records) is
reported as such, and its caller replays it with `verify`, which says why.

Units: mm, s, mm/s.
"""

from __future__ import annotations

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np

from ._batch import Members, bucket, in_batches
from ._chain import Chain
from ._laws import phase_of
from ._programs import program
from ._results import RESULTS, codes
from ._results import code as result_code
from ._schedule import Schedule
from ._simulate import next_phase, piece_until
from ._solver import Solver
from ._stage import range_guard
from ._start import state_string
from ._stiffness import first_choice

# Phase changes a replay records per element: a cycle snaps each element twice, each
# snap two phase changes (into the spinodal region and out of it). A replay with more
# (an element pushed back across a threshold) is left to `verify`.
CHANGES_PER_ELEMENT = 6


@program
def _replay_batch(chains: Chain, extrema, bounds, y0, t_end, rate, solver: Solver):
    """Member k replays the pieces `(t_end[k, i], rate[k, i])` (end time, s, and rate,
    mm/s, of each piece in order) from `y0[k]` at t = 0 on `chains[k]` (its `extrema[k]`
    and law range `bounds[k]`, as `_batch.Members` prepares them): the phases after each
    phase change `(m, changes, n)`, how many there were `(m,)`, and the result code
    `(m,)`: `RESULTS.successful` where every piece was run; `RESULTS.max_steps_reached`
    where the phase changes outnumbered the record."""
    n = chains.n
    changes = CHANGES_PER_ELEMENT * n
    pieces = t_end.shape[-1]

    def one(chain, extrema, bounds, y0, t_end, rate):
        p = chain.phase_coordinates
        phase0 = phase_of(p(y0), extrema)
        zero = jnp.zeros((), int)
        init = (
            jnp.zeros((), y0.dtype),
            y0,
            phase0,
            zero,
            zero,
            jnp.zeros((changes, n), phase0.dtype),
            RESULTS.successful,
        )

        def running(s):
            _, _, _, k, count, _, result = s
            return (k < pieces) & (result == RESULTS.successful)

        def leg(s):
            t, y, phase, k, count, visited, _ = s
            guard = range_guard(chain, y, extrema, bounds)
            # (a member already done runs on in lock step with the batch: to no time)
            t1 = jnp.where(running(s), t_end[k], t)
            t_new, y_new, _, j, event, ok, result = piece_until(
                chain, extrema, guard, dfx.ODETerm(chain.vector_field), rate[k], y, t, t1, phase, solver
            )
            # the crossing element's new phase, as `simulate` sets it
            after = next_phase(phase[j], p(y_new)[j], extrema, j).astype(phase.dtype)
            phase_new = jnp.where(event, phase.at[j].set(after), phase)
            full = event & (count >= changes)
            visited = jnp.where(event & ~full, visited.at[jnp.minimum(count, changes - 1)].set(phase_new), visited)
            result = RESULTS.where(ok, RESULTS.where(full, RESULTS.max_steps_reached, RESULTS.successful), result)
            return (
                t_new,
                y_new,
                phase_new,
                jnp.where(ok & ~event, k + 1, k),
                count + event.astype(int),
                visited,
                result,
            )

        *_, count, visited, result = jax.lax.while_loop(running, leg, init)
        return visited, jnp.minimum(count, changes), result

    return jax.vmap(one)(chains, extrema, bounds, y0, t_end, rate)


def replay_states(chain: Chain, schedules: list[Schedule], durations, solver: Solver = Solver(), starts=None):
    """The states each of `schedules` drives `chain` through from rest at e = 0 (or
    from `starts[k]`, full ODE states `(len(schedules), chain.state_size)`), run
    until `durations[k]` (s), as `simulate` visits them (`Simulation.states`: the
    start and the state after every phase change): a list per schedule, or None where
    the batched replay could not answer (a solve failure, a stiff piece, or more than
    `CHANGES_PER_ELEMENT` phase changes per element), for the caller to replay with
    `simulate`, which says why.

    The schedules must have no motor ramp and the same number of pieces. They run in
    batches of `BATCH` (fewer in one batch of a few shapes, `bucket`), side by side
    (`_workers.run_tasks`)."""
    if not schedules:
        return []
    if any(s.ramp > 0 for s in schedules):
        raise ValueError("replay_states: schedules with a motor ramp are replayed by simulate")
    pieces = [s.pieces(d) for s, d in zip(schedules, durations)]
    if len({len(p) for p in pieces}) != 1:
        raise ValueError("replay_states: every schedule needs the same number of pieces")
    t_end = np.array([[q.t_end for q in p] for p in pieces])
    rate = np.array([[q.rate for q in p] for p in pieces])
    size = min(bucket(len(schedules), least=8), BATCH)
    members = Members(chain, size)
    if starts is None:
        y0 = np.asarray(chain.state_from_elongations(np.zeros(chain.n)))
        starts = np.broadcast_to(y0, (len(schedules), y0.size))
    starts = np.asarray(starts)
    first = [state_string(phase_of(np.asarray(chain.phase_coordinates(y)), members.own[1])) for y in starts]
    visited, count, result = in_batches(_replay_part, (members, first_choice(solver)), (starts, t_end, rate), size)
    ok = result == result_code("successful")
    return [[first[k]] + [state_string(v) for v in visited[k, : count[k]]] if ok[k] else None for k in range(len(ok))]


# Schedules per batch. A batch runs in lock step until its longest replay is done, so
# small batches waste less: the 576 cycles of configs/four_element.yaml took 0.57 s
# in batches of 32, 0.60 s of 64, 0.71 s of 128, 1.0 s of 256 and 2.4 s of 1024 (warm,
# 2-core CPU), against 23.5 s replayed one by one by `simulate`.
BATCH = 64


def _replay_part(members: Members, solver: Solver, part):
    """`_replay_batch` of one batch `(y0, t_end, rate)`, numpy out."""
    y0, t_end, rate = part
    chains, extrema, bounds = members.shared
    visited, count, result = _replay_batch(chains, extrema, bounds, y0, t_end, rate, solver)
    return np.asarray(visited), np.asarray(count), codes(result)
