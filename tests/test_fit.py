"""Fits: least squares recovers a known law; tri-linear and constrained quintics keep
their extrema."""

import numpy as np
import pytest

import chaindiff as cd

TRUE = np.array([0.0, 0.60, -0.158, -0.00185, 0.00174, 0.0])


def test_least_squares_fit_recovers_a_known_law_from_exact_samples():
    eps = np.linspace(0.0, 9.0, 60)
    force = np.polynomial.polynomial.polyval(eps, TRUE)
    law = cd.fit_polynomial(eps, force, degree=5)
    np.testing.assert_allclose(np.asarray(law.coeffs), TRUE, atol=1e-10)


def test_fit_of_noisy_samples_stays_within_the_noise():
    rng = np.random.default_rng(0)
    eps = np.linspace(0.0, 9.0, 400)
    clean = np.polynomial.polynomial.polyval(eps, TRUE)
    law = cd.fit_polynomial(eps, clean + rng.normal(0, 0.005, eps.size), degree=5)
    fitted = np.asarray(law.force(eps))
    # The fit's error at the samples is well below the noise level (sigma = 5 mN).
    assert np.sqrt(np.mean((fitted - clean) ** 2)) < 0.002
    assert float(law.coeffs[0]) == 0.0  # through the origin by default
    free = cd.fit_polynomial(eps, clean + 0.01, degree=5, through_origin=False)
    np.testing.assert_allclose(float(free.coeffs[0]), 0.01, atol=1e-9)


def test_fit_refuses_too_few_points():
    with pytest.raises(cd.LawError, match="cannot determine"):
        cd.fit_polynomial([0.0, 1.0, 2.0], [0.0, 0.1, 0.1], degree=5)


def test_trilinear_approximation_has_the_extrema_of_the_law():
    law = cd.Polynomial(TRUE)
    tri = cd.trilinear_approximation(law)
    a, b = law.extrema(), tri.extrema()
    for name in ("eps_max", "f_max", "eps_min", "f_min"):
        np.testing.assert_allclose(float(getattr(b, name)), float(getattr(a, name)), rtol=1e-12)
    np.testing.assert_allclose(float(tri.k1), float(a.f_max / a.eps_max))


@pytest.mark.parametrize("f_max,f_min", [(0.33, -0.35), (0.58, -0.61), (0.4, -0.1)])
def test_polynomial_with_extrema_has_exactly_those_extrema(f_max, f_min):
    law = cd.polynomial_with_extrema(2.0, f_max, 6.0, f_min)
    ext = law.extrema()
    np.testing.assert_allclose([float(ext.eps_max), float(ext.eps_min)], [2.0, 6.0], rtol=1e-10)
    np.testing.assert_allclose([float(ext.f_max), float(ext.f_min)], [f_max, f_min], rtol=1e-10)
    assert float(law.stiffness(0.0)) >= 2 * f_max / 2.0 * (1 - 1e-12)
    assert float(law.coeffs[-1]) > 0  # the phase-1 branch keeps rising


def test_polynomial_with_extrema_refuses_a_turning_phase1_branch():
    with pytest.raises(cd.LawError, match="turns over"):
        cd.polynomial_with_extrema(2.0, 0.33, 6.0, -0.35, k_initial=0.2)
