"""Derivatives of critical rates in both modes: `jax.grad`, `jax.jvp`, `jax.jacfwd`
and `jax.hessian` of `critical_rate` (a `custom_jvp` by the implicit function theorem)
against central differences of the rate itself, or of its gradient."""

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import central_difference

import chaindiff as cd

TIGHT = cd.Solver(rtol=1e-13, atol=1e-15)
BRACKET = (20.0, 35.0)  # the quintic pair's critical extension rate is 25.9 mm/s


def _rate_of_f_max(chain):
    """The critical extension rate as a function of both elements' f_max (a polynomial
    law's f_max is derived; the tri-linear pair's is a parameter)."""

    def rate(f_max):
        laws = eqx.tree_at(lambda c: c.laws[0].f_max, chain, f_max)
        return cd.critical_rate(laws, BRACKET, 1, 2, "extend", solver=TIGHT)

    return rate


def _flat_rate(chain):
    """The critical extension rate of `chain` as a function of its parameters, flat."""
    params, static = eqx.partition(chain, eqx.is_inexact_array)
    flat, unravel = jax.flatten_util.ravel_pytree(params)

    def rate(x):
        return cd.critical_rate(eqx.combine(unravel(x), static), BRACKET, 1, 2, "extend", solver=TIGHT)

    return rate, np.asarray(flat)


def test_forward_and_reverse_mode_agree_with_central_differences(quintic_pair):
    """`jax.jvp` and `jax.grad` of the critical rate along a random direction in every
    coefficient of both quintics and the damping, against a central difference along
    it (step 1e-6 relative; the root is accurate to ~1e-13, so the difference to ~1e-7,
    and its truncation error is ~1e-12): to 1e-6 relative."""
    rate, x0 = _flat_rate(quintic_pair)
    direction = np.random.default_rng(0).normal(size=x0.size) * np.maximum(np.abs(x0), 1e-3)
    h = 1e-6
    fd = (float(rate(jnp.asarray(x0 + h * direction))) - float(rate(jnp.asarray(x0 - h * direction)))) / (2 * h)
    assert abs(fd) > 1e-2  # the rate moves with the laws
    value, tangent = jax.jvp(rate, (jnp.asarray(x0),), (jnp.asarray(direction),))
    np.testing.assert_allclose(float(value), float(rate(jnp.asarray(x0))), rtol=1e-14)
    np.testing.assert_allclose(float(tangent), fd, rtol=1e-6)
    grad = np.asarray(jax.grad(rate)(jnp.asarray(x0)))
    np.testing.assert_allclose(grad @ direction, fd, rtol=1e-6)


@pytest.mark.slow  # 50-80 s on 2 cores: compiles reverse, forward and vmapped forward passes
def test_jacfwd_and_grad_agree_with_central_differences_in_every_parameter(quintic_pair):
    """`jax.grad` and `jax.jacfwd` component by component against central differences
    (step 1e-6 relative): to 1e-6 of the largest component; and to each other to 1e-9."""
    rate, x0 = _flat_rate(quintic_pair)
    fd = central_difference(lambda x: float(rate(jnp.asarray(x))), x0, rel=1e-6)
    scale = np.max(np.abs(fd))
    grad = np.asarray(jax.grad(rate)(jnp.asarray(x0)))
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6 * scale)
    np.testing.assert_allclose(np.asarray(jax.jacfwd(rate)(jnp.asarray(x0))), grad, rtol=1e-9, atol=1e-9 * scale)


@pytest.mark.slow  # 60-70 s on 2 cores: the second derivative compiles forward over forward solves
def test_hessian_agrees_with_central_differences_of_the_gradient(trilinear_pair):
    """`jax.hessian` (forward over reverse) of the critical extension rate of the
    tri-linear pair in both f_max, against central differences of `jax.grad` (step
    1e-4 relative, truncation ~1e-8 relative): to 1e-6 of its largest entry; and
    symmetric."""
    rate = _rate_of_f_max(trilinear_pair)
    x0 = trilinear_pair.laws[0].f_max
    hessian = np.asarray(jax.hessian(rate)(x0))
    grad = jax.grad(rate)
    steps = 1e-4 * np.asarray(x0)
    fd = np.stack(
        [
            (np.asarray(grad(x0 + steps[k] * jnp.eye(2)[k])) - np.asarray(grad(x0 - steps[k] * jnp.eye(2)[k])))
            / (2 * steps[k])
            for k in range(2)
        ]
    )
    scale = np.max(np.abs(hessian))
    assert scale > 10.0
    np.testing.assert_allclose(hessian, fd, atol=1e-6 * scale)
    np.testing.assert_allclose(hessian, hessian.T, atol=1e-9 * scale)
