"""chaindiff's Tsit5 with its stages written out (`_tsit5.Tsit5Unrolled`) is diffrax's
Tsit5 step for step: same steps accepted and rejected, same dense output, same
forward-mode derivative, to rounding."""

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
