"""Fits: least squares recovers a known law; tri-linear and constrained quintics keep
their extrema; a fit's report shows the noise of its data as its residual, over every
loading cycle together; a fitted law is trusted only where its data are, and a chain
driven past them says so (docs/scenes.md, "The trusted range")."""

import json
from pathlib import Path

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


# -- the fit report and the trusted range ------------------------------------------------

DATA = Path(__file__).resolve().parent / "data"
CYCLIC = DATA / "cyclic_export.csv"  # written by tests/data/make_cyclic_export.py
CYCLIC_LAW = [0.0, 0.45, -0.1104, -0.001331, -0.0002315, 0.0001881]  # its law (N, mm)
SIGMA = 0.002  # its noise: (-1)^j SIGMA on the load of row j (N)


def _cyclic():
    return cd.read_force_curve(CYCLIC, eps="Extension", force="Load", units={"force": "kN"})


def test_the_report_of_a_noisy_export_shows_its_noise_as_the_residual():
    eps, force = _cyclic()
    law, report = cd.fit_force_curve(eps, force, source=str(CYCLIC))
    assert (report.points, report.cycles, report.degree, report.through_origin) == (250, 3, 5, True)
    assert report.eps_range == (0.0, 8.002)  # the stroke, and the dwell's highest reading
    # The true law leaves exactly SIGMA (plus the file's rounding, <= 5e-7 N = 2.5e-4 SIGMA)
    # and least squares can only do better; it cannot do much better, since a quintic
    # cannot follow a sign that alternates with the rows: within 0.1 %.
    np.testing.assert_allclose(report.rms_residual, SIGMA, rtol=1e-3)
    np.testing.assert_allclose(report.max_residual, SIGMA, rtol=1e-2)
    np.testing.assert_allclose(report.relative_rms, SIGMA / (force.max() - force.min()), rtol=1e-3)
    np.testing.assert_allclose(np.sqrt(np.mean(report.residuals**2)), report.rms_residual, rtol=1e-12)
    # and so it finds the law under the noise: to 1 % of SIGMA over the stroke (a
    # random noise of the same size would leave ~SIGMA sqrt(5/250) = 14 %)
    e = np.linspace(0.0, 8.0, 401)
    truth = np.polynomial.polynomial.polyval(e, CYCLIC_LAW)
    assert np.max(np.abs(np.asarray(law.force(e)) - truth)) < 0.01 * SIGMA
    np.testing.assert_array_equal(np.asarray(law.coeffs), report.coefficients)


def test_the_report_as_data():
    _, report = cd.fit_force_curve(*_cyclic(), source="cyclic_export.csv")
    doc = report.to_dict()
    assert set(doc) == {
        "coefficients", "degree", "through_origin", "points", "cycles", "eps_range", "force_range", "trusted",
        "rms_residual", "max_residual", "relative_rms", "source",
    }  # fmt: skip
    assert doc["cycles"] == 3 and doc["points"] == 250 and doc["source"] == "cyclic_export.csv"
    assert doc["eps_range"] == [0.0, 8.002] and len(doc["coefficients"]) == 6
    # the data's range, from the origin (the fit goes through it), 2 % of its span wider
    np.testing.assert_allclose(doc["trusted"], [-0.02 * 8.002, 8.002 * 1.02], rtol=1e-12)
    assert "3 loading cycles" in report.summary() and "[-0.16, 8.162] mm" in report.summary()
    assert json.loads(json.dumps(doc)) == doc  # plain JSON


def test_every_loading_cycle_is_fitted_together(tmp_path):
    """Four cycles whose loads drift +d, -d, +d, -d about the law: a fit of all of
    them is the law itself (the drift averages out at every elongation), a fit of the
    first cycle alone is off by about d (through the origin it cannot take up a
    constant near e = 0, hence 10 %; measured 5 % mid-stroke)."""
    up = np.linspace(0.0, 8.0, 41)
    one = np.concatenate([up, up[::-1][1:]])
    d = 0.01
    eps = np.tile(one, 4)
    drift = np.repeat([d, -d, d, -d], one.size)
    force = np.polynomial.polynomial.polyval(eps, CYCLIC_LAW) + drift
    law, report = cd.fit_force_curve(eps, force)
    assert report.cycles == 4 and report.points == 4 * one.size
    np.testing.assert_allclose(np.asarray(law.coeffs), CYCLIC_LAW, atol=1e-12)
    np.testing.assert_allclose(report.rms_residual, d, rtol=1e-9)  # the drift, all of it
    first, _ = cd.fit_force_curve(eps[: one.size], force[: one.size])
    assert abs(float(first.force(4.0)) - np.polynomial.polynomial.polyval(4.0, CYCLIC_LAW) - d) < 0.1 * d


def test_a_fitted_law_is_trusted_where_its_data_are_and_other_laws_everywhere():
    eps, force = _cyclic()
    law = cd.fit_polynomial(eps, force)
    np.testing.assert_allclose(np.asarray(law.trusted), [-0.02 * 8.002, 1.02 * 8.002], rtol=1e-12)
    lo, hi = law.valid_range(law.extrema())
    np.testing.assert_allclose([float(lo), float(hi)], [-0.02 * 8.002, 1.02 * 8.002], rtol=1e-12)
    # Laws from coefficients are unbounded: the same range as before there was a trusted
    # range (where the law turns over, or +-NEVER), to the bit.
    for other in (cd.Polynomial(TRUE), cd.polynomial_with_extrema(2.0, 0.33, 6.0, -0.35), cd.Polynomial(law.coeffs)):
        assert np.all(np.abs(np.asarray(other.trusted)) == 1e9)
    free = cd.Polynomial(law.coeffs)
    assert [float(x) for x in free.valid_range(free.extrema())] == [-1e9, 1e9]  # it never turns over
    with pytest.raises(cd.LawError, match="lo < hi"):
        cd.Polynomial(TRUE, trusted=(3.0, 1.0))


# A pair whose element 1 is fitted to the export (trusted on [-0.160, 8.162] mm) and whose
# element 2 is twice as strong, so that element 1, in phase 1, is pulled past the end of
# its data before element 2 snaps, unless the motor outruns it.
STRONG = (2.0, 1.5, 6.0, -0.6)


def _pair(fitted: bool):
    law = cd.fit_polynomial(*_cyclic())
    law = law if fitted else cd.Polynomial(law.coeffs)
    return cd.Chain([law, cd.polynomial_with_extrema(*STRONG)], 0.015), law


def test_a_chain_driven_past_its_data_says_so_and_one_within_them_is_unaffected():
    fitted, law = _pair(True)
    free, _ = _pair(False)
    rates = [1.0, 5.0, 20.0, 100.0, 400.0]
    # from rest at e = 0 every stage ends at a force maximum (2 mm), inside the data:
    # the same crossings as the unbounded law's (the guard only adds an event that
    # never fires; to rounding of the differently compiled solve)
    a, b = cd.sweep(fitted, rates, "extend"), cd.sweep(free, rates, "extend")
    assert a.ok.all() and b.ok.all()
    np.testing.assert_array_equal(a.element, b.element)
    np.testing.assert_allclose(a.time, b.time, rtol=1e-12)
    # from 10 (element 1 at rest in phase 1, 7.15 mm), element 1 climbs its phase-1
    # branch towards element 2's f_max = 1.5 N, F = 1.38 N at the data's end
    rest = float(law.rest_phase1())
    swept = cd.sweep(fitted, rates, "extend", initial=[rest, 0.0])
    unbounded = cd.sweep(free, rates, "extend", initial=[rest, 0.0])
    assert unbounded.ok.all() and list(unbounded.element) == [2] * 5  # what it would say untrusted
    np.testing.assert_array_equal(swept.ok, [False, False, False, True, True])
    for reason in swept.reason[:3]:
        assert "element 1 left the range its law is trusted on" in reason, reason
        assert "e in [-0.16, 8.162] mm" in reason and "upper end" in reason
        e = float(reason.split("e = ")[1].split(" mm")[0])
        assert abs(e - 1.02 * 8.002) < 1e-3  # stopped where it leaves the range
    np.testing.assert_allclose(swept.time[3:], unbounded.time[3:], rtol=1e-12)
    with pytest.raises(cd.SolverError, match=r"element 1 left the range its law is trusted on: e = 8\.162 mm"):
        cd.simulate(fitted, cd.Schedule.constant(10.0, cd.default_duration(fitted, 10.0)))
