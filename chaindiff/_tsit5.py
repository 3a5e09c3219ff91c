"""Tsitouras' 5(4) pair with its stages written out: diffrax's `Tsit5`, step for step.

diffrax runs the stages of a Runge-Kutta step in a loop that writes each stage into a
buffer of all seven (`(7, state)` per member) and reads the whole buffer back for the
next stage's combination. Under `vmap` on the CPU every stage then copies and
transposes that buffer (measured in the compiled sweep: three passes over the
`(batch, 7, state)` buffer per stage), which made most of a sweep step's cost. Here
the stages are a Python loop unrolled in the trace, so XLA fuses each stage's
combination with the vector field. Same tableau, same error estimate, same dense
output (diffrax's Tsit5 interpolation): results agree with `diffrax.Tsit5` to
rounding (tests/test_solver.py).
"""

from __future__ import annotations

from typing import ClassVar

import diffrax as dfx
import jax
import jax.numpy as jnp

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
        h = t1 - t0
        fs = [f0]
        for a, c in zip(_A, _C):
            fs.append(terms.vf(t0 + c * h, _combine(y0, h, a, fs), args))
        y1 = _combine(y0, h, _B, fs)
        y_error = _combine(jnp.zeros_like(y0), h, _E, fs)
        dense_info = dict(y0=y0, y1=y1, k=jnp.stack([h * f for f in fs]))
        return y1, y_error, dense_info, fs[-1], dfx.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)
