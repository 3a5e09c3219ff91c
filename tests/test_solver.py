"""chaindiff's Tsit5 with its stages written out (`_tsit5.Tsit5Unrolled`) is diffrax's
Tsit5 step for step: same steps accepted and rejected, same dense output, same
forward-mode derivative, to rounding. And Kvaerno5's stage iteration
(`_solver.StageNewton`) on a stage whose predictor is right to rounding."""

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np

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
    and the same crossing time (0.150686 s by the closed form of the linear branch is
    tested in test_hard_cases; here the solves agree with each other to 1e-12)."""
    from conftest import PAPER_C, PAPER_F_MAX, paper_pair

    import chaindiff as cd
    from chaindiff._stage import branch_codes

    c = PAPER_C * 1e-5
    chain = paper_pair(damping=c)
    rate = -1e-5 * PAPER_F_MAX[0] / c
    y0 = chain.rest_state(phase1=[True, True])
    mask = jnp.ones(2, bool)
    solver = cd.Solver(name="kvaerno5")
    ext = chain.extrema()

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
