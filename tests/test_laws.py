"""Force laws: extrema against closed forms, differentiability, bistability checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import central_difference

import chaindiff as cd


def cubic(a, b, c):
    """F = a e - b e^2 + c e^3: F' = a - 2 b e + 3 c e^2, roots in closed form."""
    return cd.Polynomial([0.0, a, -b, c])


def cubic_roots(a, b, c):
    disc = np.sqrt(b * b - 3 * a * c)
    return (b - disc) / (3 * c), (b + disc) / (3 * c)


@pytest.mark.parametrize("a,b,c", [(0.6, 0.2, 0.015), (1.0, 0.5, 0.07), (0.3, 0.09, 0.0075)])
def test_polynomial_extrema_match_closed_form(a, b, c):
    law = cubic(a, b, c)
    ext = law.extrema()
    eps_max, eps_min = cubic_roots(a, b, c)
    np.testing.assert_allclose(float(ext.eps_max), eps_max, rtol=1e-12)
    np.testing.assert_allclose(float(ext.eps_min), eps_min, rtol=1e-12)
    f = lambda e: a * e - b * e**2 + c * e**3  # noqa: E731
    np.testing.assert_allclose(float(ext.f_max), f(eps_max), rtol=1e-12)
    np.testing.assert_allclose(float(ext.f_min), f(eps_min), rtol=1e-10, atol=1e-14)


def test_polynomial_extrema_gradient_matches_finite_differences():
    coeffs = np.array([0.0, 0.6, -0.158, -0.00185, 0.00174])
    span = float(cd.Polynomial(coeffs).span)

    def fields(c):
        ext = cd.Polynomial(c, span).extrema()
        return jnp.stack([ext.eps_max, ext.f_max, ext.eps_min, ext.f_min])

    jac = np.asarray(jax.jacrev(fields)(jnp.asarray(coeffs)))
    for k in range(4):
        fd = central_difference(lambda c, k=k: float(fields(jnp.asarray(c))[k]), coeffs)
        np.testing.assert_allclose(jac[k], fd, rtol=1e-6, atol=1e-9)


def test_polynomial_rest_length_matches_numpy_and_finite_differences():
    # the zero of the phase-1 branch: against numpy's roots of F, and its derivative in
    # the coefficients (the implicit function theorem) against central differences
    coeffs = np.array([0.0, 0.6, -0.158, -0.00185, 0.00174])
    span = float(cd.Polynomial(coeffs).span)
    eps_min = float(cd.Polynomial(coeffs).extrema().eps_min)
    roots = np.polynomial.polynomial.polyroots(coeffs)
    real = np.sort(roots[np.abs(roots.imag) < 1e-12].real)
    rest = lambda c: cd.Polynomial(c, span).rest_phase1()  # noqa: E731
    np.testing.assert_allclose(float(rest(jnp.asarray(coeffs))), real[real > eps_min][0], rtol=1e-12)
    grad = np.asarray(jax.grad(rest)(jnp.asarray(coeffs)))
    fd = central_difference(lambda c: float(rest(jnp.asarray(c))), coeffs)
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9)
    # a law whose force stays positive past its minimum (f_min = +0.37 N) has none
    assert np.isnan(float(cubic(1.0, 0.5, 0.07).rest_phase1()))


def test_trilinear_law_is_continuous_and_has_its_parameters_as_extrema():
    law = cd.Trilinear(2.0, 0.33, 6.0, -0.35, k1=0.2)
    for e in (2.0, 6.0):
        np.testing.assert_allclose(float(law.force(e - 1e-12)), float(law.force(e + 1e-12)), atol=1e-11)
    ext = law.extrema()
    assert [float(x) for x in (ext.eps_max, ext.f_max, ext.eps_min, ext.f_min)] == [2.0, 0.33, 6.0, -0.35]
    np.testing.assert_allclose(float(law.rest_phase1()), 6.0 + 0.35 / 0.2)
    assert float(law.k0) == pytest.approx(0.165)
    assert [int(p) for p in law.phase(jnp.array([1.0, 3.0, 7.0]))] == [0, 1, 2]


def test_law_without_a_zero_in_phase1_has_nan_rest():
    assert np.isnan(float(cd.Trilinear(2.0, 0.33, 6.0, 0.05).rest_phase1()))


@pytest.mark.parametrize(
    "coeffs,missing",
    [
        ([0.0, 1.0, 0.0, 0.1], "no force maximum"),  # monotonic
        ([0.0, -1.0, 0.0, 0.1], "not a force maximum"),  # first critical point is a minimum
        ([0.0, 1.0, 0.0, -0.1], "no force minimum"),  # a maximum, then falls forever
        ([-5.0, 1.0, -0.3, 0.02], "f_max"),  # bistable shape but f_max < 0
    ],
)
def test_non_bistable_polynomials_are_refused_with_the_reason(coeffs, missing):
    with pytest.raises(cd.LawError, match=missing):
        cd.Polynomial(coeffs)


@pytest.mark.parametrize(
    "kwargs,message",
    [
        (dict(eps_max=2.0, f_max=0.3, eps_min=1.0, f_min=-0.1), "eps_min must be greater"),
        (dict(eps_max=2.0, f_max=-0.3, eps_min=6.0, f_min=-0.5), "f_max must be positive"),
        (dict(eps_max=0.0, f_max=0.3, eps_min=6.0, f_min=-0.5), "eps_max must be positive"),
        (dict(eps_max=2.0, f_max=0.3, eps_min=6.0, f_min=0.4), "f_min must be less"),
        (dict(eps_max=2.0, f_max=0.3, eps_min=6.0, f_min=-0.5, k1=-1.0), "k1 must be positive"),
    ],
)
def test_bad_trilinear_laws_are_refused(kwargs, message):
    with pytest.raises(cd.LawError, match=message):
        cd.Trilinear(**kwargs)


def test_phase_labels():
    assert cd.state_string([0, 1, 2, 0]) == "0s10"
