"""chaindiff's Tsit5 with its stages written out (`_tsit5.Tsit5Unrolled`) is diffrax's
Tsit5 step for step: same steps accepted and rejected, same dense output, same
forward-mode derivative, to rounding. And Kvaerno5's stage iteration
(`_solver.StageNewton`) on a stage whose predictor is right to rounding."""

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import chaindiff as cd
from chaindiff._solve import solve_until
from chaindiff._tsit5 import Tsit5Unrolled


def solve(solver, chain, rate, y0, adjoint=dfx.RecursiveCheckpointAdjoint()):
    term = dfx.ODETerm(chain.vector_field)
    sol = dfx.diffeqsolve(
        term, solver, t0=0.0, t1=0.5, dt0=1e-3, y0=y0, args=rate,
        saveat=dfx.SaveAt(ts=jnp.linspace(0.0, 0.5, 11), dense=True),
        stepsize_controller=dfx.PIDController(rtol=1e-9, atol=1e-11), adjoint=adjoint,
    )  # fmt: skip
    return sol.ys, sol.evaluate(0.1234), sol.stats["num_steps"], sol.stats["num_rejected_steps"]


def test_unrolled_tsit5_is_diffrax_tsit5(quintic_pair):
    y0 = jnp.array([1.5, 1.2])
    ours = solve(Tsit5Unrolled(), quintic_pair, 20.0, y0)
    theirs = solve(dfx.Tsit5(), quintic_pair, 20.0, y0)
    assert int(ours[2]) == int(theirs[2]) > 10 and int(ours[3]) == int(theirs[3])
    np.testing.assert_allclose(ours[0], theirs[0], rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(ours[1], theirs[1], rtol=1e-13, atol=1e-14)
    # forward mode through the solve, as the design's tangents take it
    tangent = [
        jax.jvp(lambda v, s=s: solve(s, quintic_pair, v, y0, dfx.ForwardMode())[0], (20.0,), (1.0,))[1]
        for s in (Tsit5Unrolled(), dfx.Tsit5())
    ]
    np.testing.assert_allclose(tangent[0], tangent[1], rtol=1e-10, atol=1e-12)


def test_stage_newton_does_not_read_rounding_noise_as_divergence():
    """The pair with 1e-5 of the paper's damping, contracting at 1e-5 f_max/c from rest
    in 11: Kvaerno5 with optimistix's Newton rejected every other step (two increments
    of rounding noise, their ratio read as divergence) and reached 16384 steps from a
    first step of 1e-9 s, but not from 1e-7 s; `StageNewton` takes 19-22 steps from
    either (docs/development.md), alone and vmapped. Asserted: fewer than 100 steps,
    the same crossing time (the solves agree with each other to 1e-12), and that time
    against the closed form of the linear branch, 0.150686 s (to 1e-10)."""
    from conftest import PAPER_C, PAPER_F_MAX, PAPER_F_MIN, linear_pair_crossing, paper_pair

    import chaindiff as cd
    from chaindiff._stage import branch_codes

    c = PAPER_C * 1e-5
    chain = paper_pair(damping=c)
    rate = -1e-5 * PAPER_F_MAX[0] / c
    y0 = chain.rest_state(phase1=[True, True])
    mask = jnp.ones(2, bool)
    solver = cd.Solver(name="kvaerno5")
    ext = chain.extrema()
    # phase-1 branches k1 = k0 = f_max / eps_max from their zero-force rest down to
    # eps_min, where the force is f_min: a displacement of -f_min / k
    k = [f / 2.0 for f in PAPER_F_MAX]
    a = [-f / ki for f, ki in zip(PAPER_F_MIN, k)]

    def solve(rate, dt0):
        def cond_fn(t, y, args, **kwargs):
            return jnp.min((chain.phase_coordinates(y) - ext.eps_min) / (ext.eps_min - ext.eps_max))

        sol = dfx.diffeqsolve(
            dfx.ODETerm(chain.stage_vector_field), solver.diffrax_solver(), 0.0, 1.0, dt0, y0,
            args=(rate, branch_codes(mask, -1)), stepsize_controller=solver.controller(),
            event=dfx.Event(cond_fn, root_finder=solver.root_finder()), max_steps=16384, throw=False,
        )  # fmt: skip
        return sol.ts[-1], sol.stats["num_steps"], sol.result == dfx.RESULTS.event_occurred

    alone = jax.jit(solve)
    batched = jax.jit(jax.vmap(solve, in_axes=(0, None)))
    times = []
    for dt0 in (1e-9, 1e-7):
        for t, steps, fired in (alone(rate, dt0), *zip(*batched(jnp.array([rate, rate]), dt0))):
            assert bool(fired) and int(steps) < 100
            times.append(float(t))
    np.testing.assert_allclose(times, times[0], rtol=1e-12)
    # The closed form of the linear branch (the paper's Eq. (EOM2)): element 1 first,
    # at 0.150686 s. Measured: 3e-15 relative (the relaxation time c / (k1 + k2) is
    # 3.3e-7 s, so the stage is nearly a ramp); asserted 1e-10, ten times the default
    # rtol 1e-11 with the event's time tolerance (1e-12 s) inside it.
    winner, t_ref = linear_pair_crossing(-rate, k, a, c)
    assert winner == 1 and abs(t_ref - 0.150686) < 1e-6
    np.testing.assert_allclose(times, t_ref, rtol=1e-10)


def _stage(chain, rate, max_steps=16384, first=1.0):
    """The extension stage of `chain` from rest at `rate` (mm/s): its vector field,
    arguments, event distance and first step (times `first`), as `_solve.solve_until`
    sets them up."""
    import chaindiff as cd
    from chaindiff._stage import branch_codes, distances

    mask = jnp.ones(chain.n, bool)
    ext = chain.extrema()
    solver = cd.Solver(max_steps=max_steps)
    args = (rate, branch_codes(mask, 1))
    y0 = jnp.zeros(chain.state_size)
    dt0 = first * jnp.clip(solver.initial_step(chain.stage_vector_field, 0.0, y0, args), 1e-12, 100.0)
    stop = lambda y: jnp.min(distances(chain.phase_coordinates(y), ext, 1))  # noqa: E731
    return solver, args, y0, dt0, stop


def _lean(chain, rate, t1=100.0, max_steps=16384, first=1.0, reverse=True):
    from chaindiff._tsit5 import tsit5_until

    solver, args, y0, dt0, stop = _stage(chain, rate, max_steps, first)
    return tsit5_until(
        chain.stage_vector_field,
        0.0,
        t1,
        y0,
        args,
        stop,
        dt0,
        solver.controller(),
        max_steps,
        solver.root_finder(),
        reverse,
    )


def _diffrax(chain, rate, t1=100.0, max_steps=16384, first=1.0, adjoint=dfx.RecursiveCheckpointAdjoint()):
    solver, args, y0, dt0, stop = _stage(chain, rate, max_steps, first)
    event = dfx.Event(lambda t, y, args, **kw: stop(y), solver.root_finder(), direction=False)
    sol = dfx.diffeqsolve(
        dfx.ODETerm(chain.stage_vector_field), Tsit5Unrolled(), 0.0, t1, dt0, y0, args,
        stepsize_controller=solver.controller(), event=event, max_steps=max_steps, throw=False, adjoint=adjoint,
    )  # fmt: skip
    return sol.ts[-1], sol.ys[-1], sol.result, sol.stats["num_steps"], sol.stats["num_rejected_steps"]


@pytest.mark.slow  # 28 s on 2 cores: compiles diffrax's loop beside the lean one (the unrolled Tsit5 test runs in the quick tier)
def test_the_lean_loop_takes_diffraxs_steps(quintic_pair):
    """`_tsit5.tsit5_until` is `diffeqsolve` with Tsit5, the PI controller and the
    terminal event, step for step: the same number of steps (rejected ones included:
    a first step 1e4 times too long is rejected until it fits), the same crossing time and state to rounding (1e-13:
    the same arithmetic in another order), the same result codes where the event
    fires, where `t1` comes first and where the step budget runs out; and its
    derivatives are diffrax's, in forward mode (`ForwardMode`) and in reverse mode
    (the checkpointed loop) alike (to 1e-9: the step sizes are not differentiated in
    either, but the event root's tangent is found by different linear solves)."""
    rates, first = jnp.array([0.3, 5.0, 20.0, 60.0]), jnp.array([1.0, 1.0, 1e4, 1.0])
    t, y, result, steps = jax.jit(jax.vmap(lambda v, f: _lean(quintic_pair, v, first=f)))(rates, first)
    t_d, y_d, result_d, steps_d, rejected = jax.jit(jax.vmap(lambda v, f: _diffrax(quintic_pair, v, first=f)))(
        rates, first
    )
    assert np.all(result == dfx.RESULTS.event_occurred) and np.all(result_d == dfx.RESULTS.event_occurred)
    np.testing.assert_array_equal(steps, steps_d)
    assert int(np.max(rejected)) > 0  # the rejection path is exercised
    np.testing.assert_allclose(t, t_d, rtol=1e-13)
    np.testing.assert_allclose(y, y_d, rtol=1e-13, atol=1e-13)
    # t1 before the event, and the budget spent
    for kwargs in (dict(t1=0.01), dict(max_steps=5)):
        ours = jax.jit(lambda v, kw=kwargs: _lean(quintic_pair, v, **kw))(20.0)
        theirs = jax.jit(lambda v, kw=kwargs: _diffrax(quintic_pair, v, **kw))(20.0)
        assert ours[2] == theirs[2], kwargs
        np.testing.assert_allclose(ours[1], theirs[1], rtol=1e-13, atol=1e-13)
        if "max_steps" in kwargs:
            assert ours[2] == dfx.RESULTS.max_steps_reached
    tangents = [
        jax.jit(lambda v: jax.jvp(lambda v: _lean(quintic_pair, v, reverse=False)[0], (v,), (1.0,))[1])(20.0),
        jax.jit(lambda v: jax.jvp(lambda v: _diffrax(quintic_pair, v, adjoint=dfx.ForwardMode())[0], (v,), (1.0,))[1])(
            20.0
        ),
    ]
    np.testing.assert_allclose(tangents[0], tangents[1], rtol=1e-9)
    # and reverse mode, through the checkpointed loop, as diffrax's checkpointed adjoint
    grads = [
        jax.jit(jax.grad(lambda v: _lean(quintic_pair, v)[0]))(20.0),
        jax.jit(jax.grad(lambda v: _diffrax(quintic_pair, v)[0]))(20.0),
    ]
    np.testing.assert_allclose(grads[0], grads[1], rtol=1e-9)
    np.testing.assert_allclose(grads[0], tangents[0], rtol=1e-9)


def test_reverse_mode_differentiates_the_forward_passs_steps():
    """Reverse mode through a stage solve differentiates the steps its forward pass took,
    even where the backward program's arithmetic differs in the last bits (another XLA
    fusion): with every vector-field evaluation perturbed by 1e-15 relative, its
    gradient equals forward mode's. (With a run of steps integrated again on the way
    back, the step control amplified the last bits into other steps, and the gradient
    of the cascade margins was 8e-5 off: docs/development.md.)"""
    laws = [cd.polynomial_with_extrema(2.0, f, 6.0, -f) for f in (0.30, 0.33, 0.42)]
    chain = cd.Chain(laws, 0.015)
    solver = cd.Solver(rtol=1e-11, atol=1e-13)
    rng = np.random.default_rng(0)

    def jitter(t):
        return rng.uniform(-1.0, 1.0, np.shape(t))

    def field(t, y, args):
        ch, rate = args
        shape = jax.ShapeDtypeStruct((), y.dtype)
        e = jax.pure_callback(jitter, shape, jax.lax.stop_gradient(t), vmap_method="expand_dims")
        return ch.vector_field(t, y, rate) * (1 + 1e-15 * jax.lax.stop_gradient(e))

    def entered(coeffs, speeds, adjoint):
        """Where the first element has entered its new phase, at each of `speeds`."""
        ch = eqx.tree_at(lambda c: c.laws[0].coeffs, chain, coeffs)
        ext = ch.extrema()

        def one(speed):
            def stop(y):
                return jnp.min((ext.eps_min - ch.phase_coordinates(y)) / (ext.eps_min - ext.eps_max)) + 1e-3

            term, y0 = dfx.ODETerm(field), ch.rest_state()
            _, y, _, _ = solve_until(term, solver, 0.0, 10.0, y0, (ch, speed), stop, adjoint=adjoint)
            return jnp.sum(ch.phase_coordinates(y))

        return jax.vmap(one)(speeds)

    coeffs, speeds = chain.laws[0].coeffs, jnp.array([24.38668916572225, 32.134602943799194])
    d = jnp.asarray(np.random.default_rng(1).normal(size=coeffs.shape)) * jnp.abs(coeffs)
    fwd = jax.jit(lambda c, d: jax.jvp(lambda c: entered(c, speeds, dfx.ForwardMode()), (c,), (d,))[1])(coeffs, d)
    jac = jax.jit(jax.jacrev(lambda c: entered(c, speeds, None)))(coeffs)
    rev = jnp.tensordot(jac, d, axes=2)
    # measured 4e-10 (the two runs' jitter differs); 1e-6 off where runs were recomputed
    np.testing.assert_allclose(rev, fwd, rtol=1e-8)
