"""Tsitouras' 5(4) pair with its stages written out, as a diffrax solver and as
chaindiff's own integration loop.

`Tsit5Unrolled` is diffrax's `Tsit5`, step for step. diffrax runs the stages of a
Runge-Kutta step in a loop that writes each stage into a buffer of all seven
(`(7, state)` per member) and reads the whole buffer back for the next stage's
combination. Under `vmap` on the CPU every stage then copies and transposes that
buffer (measured in the compiled sweep: three passes over the `(batch, 7, state)`
buffer per stage), which made most of a sweep step's cost. Here the stages are a
Python loop unrolled in the trace, so XLA fuses each stage's combination with the
vector field. Same tableau, same error estimate, same dense output (diffrax's Tsit5
interpolation): results agree with `diffrax.Tsit5` to rounding (tests/test_solver.py).

`tsit5_until` is the same method, step control and event as `diffrax.diffeqsolve`
with `Tsit5Unrolled`, its PID controller and a terminal event, written as one lean
`lax.while_loop` whose state is only what a stage needs: the time, the next time,
the state, the vector field there (FSAL), the controller's last error, the event
distance and a step count. diffrax's loop carries and updates far more per step
(its solver, controller, event and saving states, the dense information of the
step, a progress meter, result codes): on the CPU a vmapped sweep step of 16 elements
took 1.86 us a member in diffrax's loop and takes 0.72-0.91 us in this one
(docs/development.md, "Where a sweep's step goes" and "A lean loop for explicit
stages"). The steps are diffrax's: same step sizes, same accepted and rejected
steps, same event root find on the same interpolant, so results agree with
`diffeqsolve` to rounding, and so do its derivatives in either mode
(tests/test_solver.py).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import diffrax as dfx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import optimistix as optx

_TABLEAU = dfx.Tsit5.tableau
_A = [tuple(float(x) for x in row) for row in _TABLEAU.a_lower]
_C = tuple(float(x) for x in _TABLEAU.c)
_B = tuple(float(x) for x in _TABLEAU.b_sol)
_E = tuple(float(x) for x in _TABLEAU.b_error)


def _combine(y, h, weights, fs):
    """y + h sum_j weights[j] fs[j], skipping zero weights."""
    acc = None
    for w, f in zip(weights, fs):
        if w != 0.0:
            acc = w * f if acc is None else acc + w * f
    return y if acc is None else y + h * acc


def _stages(field, t0, y0, f0, h, args):
    """One Tsit5 step of size `h` from `(t0, y0)` with `f0 = field(t0, y0, args)`: the
    new state, its error estimate and the seven stage derivatives (the last is the
    field at the new state, FSAL)."""
    fs = [f0]
    for a, c in zip(_A, _C):
        fs.append(field(t0 + c * h, _combine(y0, h, a, fs), args))
    y1 = _combine(y0, h, _B, fs)
    y_error = _combine(jnp.zeros_like(y0), h, _E, fs)
    return y1, y_error, fs


class Tsit5Unrolled(dfx.AbstractAdaptiveSolver):
    """Tsit5 for an `ODETerm` (a vector field in time), its stages unrolled; FSAL: the
    solver state is the vector field at the step's start."""

    term_structure: ClassVar = dfx.AbstractTerm
    interpolation_cls: ClassVar = dfx.Tsit5.interpolation_cls

    def order(self, terms):
        return 5

    def init(self, terms, t0, t1, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        f0 = jax.lax.cond(made_jump, lambda: terms.vf(t0, y0, args), lambda: solver_state)
        y1, y_error, fs = _stages(terms.vf, t0, y0, f0, t1 - t0, args)
        dense_info = dict(y0=y0, y1=y1, k=jnp.stack([(t1 - t0) * f for f in fs]))
        return y1, y_error, dense_info, fs[-1], dfx.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


# The order diffrax's PID controller gives Tsit5Unrolled's error estimate (its
# `error_order`), so that the lean loop takes diffrax's steps.
ERROR_ORDER = 5


def tsit5_until(
    field: Callable,
    t0,
    t1,
    y0,
    args,
    stop: Callable,
    dt0,
    controller: dfx.PIDController,
    max_steps: int,
    root_finder: optx.AbstractRootFinder,
    reverse: bool = True,
):
    """Integrate `field(t, y, args)` from `(t0, y0)` with Tsit5 and `controller`'s
    step control (its rtol, atol, pcoeff, icoeff, safety and factor bounds), first
    step `dt0` (s), until `stop(y)` (a scalar, positive before) falls to zero or
    below on an accepted step, or `t1`, or `max_steps` steps (accepted and rejected).

    Returns `(t, y, result, steps)`: where the event fired, the time and state
    located by `root_finder` on the last step's dense interpolant (diffrax's event
    root find); else the last accepted time and state. `result` is diffrax's code:
    `event_occurred`, `successful` (`t1` reached), `max_steps_reached`, or the root
    find's failure; `steps` the steps taken, accepted and rejected.

    `reverse`: the loop is equinox's checkpointed while loop, which reverse mode can
    differentiate (as diffrax's `RecursiveCheckpointAdjoint`) but forward mode cannot;
    else `lax.while_loop`, which forward mode can (as diffrax's `ForwardMode`).
    Undifferentiated, both run the same loop. In reverse mode every step is a
    checkpoint (`checkpoints=max_steps`: max_steps carries, two states and six scalars,
    a member), so the way back never integrates a run of steps again. The backward
    program is compiled apart and need not repeat the forward pass's last bits; the
    step control amplifies them (the error estimate is a difference of nearly equal
    stage sums, so an ulp in a stage is ~1e-8 of the next step), and a recomputed run
    took steps the forward pass never took (times off by up to 2.5e-6 s): the
    backward pass joined cotangents of one trajectory to steps of another, and
    gradients were 1e-6 to 1e-4 relative off where forward mode was right (the
    cascade margins' 8e-5, docs/development.md)."""
    rtol, atol = controller.rtol, controller.atol
    coeff1 = (controller.icoeff + controller.pcoeff) / ERROR_ORDER
    coeff2 = -controller.pcoeff / ERROR_ORDER
    floor = jax.lax.stop_gradient(t1)  # diffrax's t1 - 100 ULP: a next time beyond it is t1
    for _ in range(100):
        floor = jnp.nextafter(floor, -jnp.inf)
    f0 = field(t0, y0, args)
    one = jnp.ones((), jnp.result_type(y0))
    init = (t0, jnp.minimum(t0 + dt0, t1), y0, f0, stop(y0), one, jnp.zeros((), bool), jnp.zeros((), int))

    def running(state):
        t, _, _, _, _, _, fired, steps = state
        return (t < t1) & ~fired & (steps < max_steps)

    def step(state):
        t, t_next, y, f, g, inv_prev, _, steps = state
        h = t_next - t
        y1, y_error, fs = _stages(field, t, y, f, h, args)
        y_error = jnp.where(jnp.isnan(y_error), jnp.inf, y_error)
        y1_scale = jnp.where(jnp.isnan(y1).any(), y, y1)
        scaled = y_error / (atol + rtol * jnp.maximum(jnp.abs(y), jnp.abs(y1_scale)))
        error = jnp.sqrt(jnp.mean(scaled**2))
        keep = error < 1
        inv = 1 / error
        factor = jnp.clip(
            controller.safety * inv**coeff1 * inv_prev**coeff2,
            jnp.where(keep, 1.0, controller.factormin),
            jnp.where(keep, controller.factormax, controller.safety),
        )
        dt = jax.lax.stop_gradient(h * factor)
        inv = jnp.where((inv == 0) | jnp.isinf(inv), 1.0, inv)
        g1 = stop(y1)
        fired = keep & (g > 0) & (g1 <= 0)
        move = keep & ~fired  # a step where the event fires is kept, to be redone
        t_new = jnp.where(move, jnp.minimum(t_next, t1), t)
        t_after = t_new + dt
        t_after = jnp.where(t_after > floor, jnp.where(keep, t1, t_new + 0.5 * (t1 - t_new)), t_after)
        t_after = jnp.where(fired, t_next, t_after)
        return (
            t_new,
            t_after,
            jnp.where(move, y1, y),
            jnp.where(move, fs[-1], f),
            jnp.where(move, g1, g),
            jnp.where(keep, inv, inv_prev),
            fired,
            steps + 1,
        )

    kind = "checkpointed" if reverse else "lax"
    checkpoints = max_steps if reverse else None  # every step: nothing recomputed on the way back
    t, t_next, y, f, _, _, fired, steps = eqxi.while_loop(
        running, step, init, max_steps=max_steps, kind=kind, checkpoints=checkpoints
    )
    # The event: the step that crossed, again (it is the same arithmetic), and the
    # crossing on its dense output.
    h = t_next - t
    y1, _, fs = _stages(field, t, y, f, h, args)
    interp = dfx.Tsit5.interpolation_cls(t0=t, t1=t_next, y0=y, y1=y1, k=jnp.stack([h * f for f in fs]))
    # (where nothing fired the root is put at the step's end, found at once, as
    # diffrax does: a batch's root find runs in lock step)
    root = optx.root_find(
        lambda s, _: jnp.where(fired, stop(interp.evaluate(s)), t_next - s),
        root_finder,
        y0=t_next,
        options=dict(lower=t, upper=t_next),
        throw=False,
    )
    t_end = jnp.where(fired, root.value, t)
    y_end = jnp.where(fired, interp.evaluate(t_end), y)
    found = dfx.RESULTS.where(
        root.result == optx.RESULTS.successful, dfx.RESULTS.event_occurred, dfx.RESULTS.promote(root.result)
    )
    ended = dfx.RESULTS.where(t < t1, dfx.RESULTS.max_steps_reached, dfx.RESULTS.successful)
    return t_end, y_end, dfx.RESULTS.where(fired, found, ended), steps
