"""Robust design: the fabrication-error model moves exactly the extrema it says, the
Monte-Carlo probability matches a closed form, and the robust loss has the gradient
finite differences give."""

import jax.numpy as jnp
import numpy as np
import pytest
from test_design import scene_with

import chaindiff as cd
from chaindiff._design import DesignProblem
from chaindiff._design._robust import fabrication_errors, monte_carlo, perturbed, perturbed_extrema

DELTA = np.asarray([[0.05, -0.03], [-0.04, 0.02]])


@pytest.mark.parametrize("pair", ["trilinear_pair", "quintic_pair"])
def test_perturbed_chain_has_the_drawn_extrema_at_the_same_elongations(pair, request):
    chain = request.getfixturevalue(pair)
    e0, e1 = chain.extrema(), perturbed(chain, jnp.asarray(DELTA)).extrema()
    # The quartic is built so that the extrema stay put and change by exactly delta:
    # agreement to the Newton polish of the extrema (1e-10).
    np.testing.assert_allclose(e1.eps_max, e0.eps_max, rtol=1e-10)
    np.testing.assert_allclose(e1.eps_min, e0.eps_min, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(e1.f_max) / np.asarray(e0.f_max) - 1, DELTA[:, 0], atol=1e-10)
    np.testing.assert_allclose(np.asarray(e1.f_min) / np.asarray(e0.f_min) - 1, DELTA[:, 1], atol=1e-10)
    # ... so the loss and the Monte-Carlo check take them without a search
    e2 = perturbed_extrema(e0, jnp.asarray(DELTA))
    for name in ("eps_max", "f_max", "eps_min", "f_min"):
        np.testing.assert_allclose(getattr(e2, name), getattr(e1, name), rtol=1e-10, atol=1e-13)
    same = perturbed(chain, jnp.zeros((2, 2)))
    x = jnp.linspace(0.0, 9.0, 19)
    for a, b in zip(same.laws, chain.laws):
        np.testing.assert_allclose(a.force(x[:, None]), b.force(x[:, None]), atol=1e-15)


def test_fabrication_errors_are_uniform_within_the_bounds():
    r = cd.Robust(f_max=0.05, f_min=0.02)
    d = fabrication_errors(r, 3, 4000, seed=0)
    assert d.shape == (4000, 3, 2)
    assert np.all(np.abs(d[..., 0]) <= 0.05) and np.all(np.abs(d[..., 1]) <= 0.02)
    # mean 0 and variance b^2/3 of a uniform on [-b, b], to 4 standard errors
    np.testing.assert_allclose(d[..., 0].mean(), 0.0, atol=4 * 0.05 / np.sqrt(3 * 12000))
    np.testing.assert_allclose(d[..., 0].var(), 0.05**2 / 3, rtol=0.05)


def test_monte_carlo_probability_matches_the_closed_form_of_a_motor_error(trilinear_pair):
    # With only motor error (uniform +-1 mm/s), the target "element 1 on [5, v_c - 0.5]"
    # holds exactly when the offset is below 0.5: probability 3/4.
    v_c = cd.two_element_closed_form(trilinear_pair, +1)["transcendental"]
    target = cd.Target(+1, 1, (5.0, v_c - 0.5))
    r = cd.Robust(f_max=0.0, f_min=0.0, motor=1.0)
    mc = monte_carlo(trilinear_pair, (target,), r, count=400, seed=3)
    assert mc.failed == 0
    assert abs(mc.probability - 0.75) < 4 * np.sqrt(0.75 * 0.25 / 400)
    # and the other stage's target, far from any critical rate, always holds
    far = cd.Target(+1, 2, (v_c + 5.0, 60.0))
    assert monte_carlo(trilinear_pair, (far,), r, count=50).probability == 1.0


ROBUST = {
    "targets": [
        {"direction": "extend", "element": 1, "rates": [5.0, 27.0]},
        {"direction": "extend", "element": 2, "rates": [32.0, 60.0]},
    ],
    "robust": {"f_max": 0.05, "f_min": 0.05, "motor": 1.0, "samples": 2},
    "samples": 2,
    "margin": 0.02,
}


@pytest.mark.slow  # 13 s on 2 cores: compiles a robust design's step
def test_robust_loss_gradient_matches_finite_differences():
    """The robust loss (every target sample on every drawn chain) through the step,
    against central differences along two random directions (tight loop solves)."""
    from test_design import assert_directional_derivatives, warm_state

    scene = scene_with({**ROBUST, "rtol": 1.0e-11})
    problem = DesignProblem(scene.chain, scene.design, scene.solver)
    # (targets x sample rates) x drawn chains
    assert len(problem.samples) == 2 * 2 * 2 and problem.samples.delta.shape == (8, 2, 2)
    state = warm_state(problem, np.random.default_rng(1).normal(0, 0.01, problem.shape))
    report = assert_directional_derivatives(problem, state, seed=6)
    assert float(report.terms["targets"]) > 0  # the drawn chains miss the margin: the term is live
