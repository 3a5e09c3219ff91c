"""Cases that break naive code. Each test asserts a finite, correct answer against a
reference (the exact tri-linear closed form, re-derived here with scipy so that it does
not depend on chaindiff's own; or a tight-tolerance solve), or that a failure is
reported (`ok` False, `SolverError`, NaN where documented), never a silent wrong answer.

1. Stiff chains: node damping 1e-5 of the paper's (every rate scales with 1/c), very
   stiff phase-1 branches (k1 = 100 and 1e4 times k0) and phase-0 branches (k0 x 100).
2. Rates within 1e-9 relative of a critical rate: the winner per the reference, or
   flagged; with the default solver and with the "fast" preset.
3. N = 32 and N = 64 chains (slightly increasing f_max): a sweep, the critical rate
   against a tight solve, and the swap of winners at rate * (1 +- 1e-6).
4. Series springs in the fold regime (k_s below the spinodal stiffness): the critical
   rate converges to the quasi-static closed form as the internal damping vanishes,
   first crossings are finite and sensible; a stable intermediate state ("s0") crept
   through at 1e-3 mm/s; the implicit solver on such slow stiff stages.
5. Rates from 1e-3 to 1e4 times the characteristic rate f_max/c: winners and crossing
   times against the closed-form linear solution, failure reported further out.
6. A quintic that turns over past its working range, and a law that turns over in
   compression: the solve stops where the element leaves the range where its law is
   valid, naming it, never at max_steps.
7. Gradients of `critical_rate` with a bracket hugging the root, through folding series
   springs and through stiff (non-folding) series springs near the fold threshold.
8. float32 (in a subprocess: x64 cannot be switched off once on) and float64, with the
   accuracy each gives.

These cases first exposed eight bugs, each fixed since (git log): a closed form that
could not converge above ~100 mm/s, a series-spring scatter JAX could not
differentiate, sweeps with no notion of a near tie (now `Sweep.ambiguous`), an implicit
solver that stalled (its Newton now at 100 x the step tolerances, one batch member at
a time), tolerances below float32 resolution (now raised to 10 eps), a bisection that
could not finish in float32, and two misleading messages for a law that turns over.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import PAPER_C, PAPER_F_MAX, PAPER_F_MIN, central_difference, linear_pair_crossing, paper_pair
from scipy.optimize import brentq

import chaindiff as cd

REPO = Path(__file__).resolve().parents[1]
# Shared by the tests that need a reference: tolerances are arrays, so one compilation.
TIGHT = cd.Solver(rtol=1e-13, atol=1e-15)


# -- references, independent of chaindiff ----------------------------------------------
# (linear_pair_crossing, the paper's Eq. (EOM2) closed form, is in conftest.py: the
# critical-rate and solver tests share it.)


def linear_pair_vc(k, a, c):
    """Exact critical speed of two linear elements (stiffness k_i, threshold
    displacement a_i from a zero-force rest, node damping c): the root of
    v [1 - exp(-A/v)] = v_asym (docs/model.md, "The closed forms"), solved in u = v / v_asym."""
    f1, f2 = k[0] * a[0], k[1] * a[1]
    v_asym = (f2 - f1) * (k[0] + k[1]) / (c * k[1])
    big_a = (k[0] + k[1]) * (a[0] + a[1]) / c
    u = brentq(lambda u: u * -np.expm1(-big_a / (v_asym * u)) - 1.0, 1.0, 1e8, xtol=1e-16, rtol=1e-15)
    return u * v_asym


def paper_linear(direction, f_max=PAPER_F_MAX, f_min=PAPER_F_MIN, eps_max=2.0, k1=None):
    """(k, a) of the paper pair's linear branch used by a stage from its default start."""
    k0 = [f / eps_max for f in f_max]
    if direction > 0:
        return k0, [eps_max, eps_max]
    k = k0 if k1 is None else k1
    return k, [-f / ki for f, ki in zip(f_min, k)]


def quintic_coefficients(eps_max, f_max, eps_min, f_min, k_initial):
    """The quintic with F(0) = 0, F'(0) = k_initial and exactly these extrema (six
    linear conditions). With a small k_initial its phase-1 branch turns over."""
    p = np.arange(6)
    rows = [
        p == 0,
        p == 1,
        eps_max**p,
        p * eps_max ** np.maximum(p - 1, 0),
        eps_min**p,
        p * eps_min ** np.maximum(p - 1, 0),
    ]
    return np.linalg.solve(np.array(rows, float), [0.0, k_initial, f_max, 0.0, f_min, 0.0])


PAPER_VC = {d: linear_pair_vc(*paper_linear(d), PAPER_C) for d in (+1, -1)}  # 26.44, 27.79 mm/s


# -- 1. stiff chains --------------------------------------------------------------------

LOW_C = PAPER_C * 1e-5  # damping 1e-5 of the paper's: critical rates ~2.6e6 mm/s


@pytest.mark.parametrize("direction", [+1, -1])
def test_low_damping_critical_rate_scales_with_one_over_damping(direction):
    """c -> 1e-5 c is an exact rescaling of time, so v_c -> 1e5 v_c. Default tsit5.
    Measured: 6e-13 (extend) and 2.5e-12 (contract) relative; asserted 1e-10."""
    chain = paper_pair(damping=LOW_C)
    ref = linear_pair_vc(*paper_linear(direction), LOW_C)
    np.testing.assert_allclose(ref * 1e-5, PAPER_VC[direction], rtol=1e-13)
    v = float(cd.critical_rate(chain, (0.9 * ref, 1.1 * ref), 1, 2, direction))
    np.testing.assert_allclose(abs(v), ref, rtol=1e-10)
    check = cd.sweep(chain, [ref * (1 - 1e-6), ref * (1 + 1e-6)], direction)
    assert list(check.element) == [1, 2]


def test_critical_rates_of_a_low_damping_pair_with_its_closed_form():
    chain = paper_pair(damping=LOW_C)
    ref = linear_pair_vc(*paper_linear(+1), LOW_C)
    closed = cd.two_element_closed_form(chain, +1)  # fails first, cheaply
    np.testing.assert_allclose(closed["transcendental"], ref, rtol=1e-12)
    result = cd.critical_rates(chain, "extend", rates=(0.0, 1000.0 / 1e-5))
    np.testing.assert_allclose(result.critical_rates, [ref], rtol=1e-10)
    assert [iv.element for iv in result.intervals] == [1, 2]


@pytest.mark.parametrize(
    "k1_factor, eps_max, direction, rtol",
    [
        # Measured 1.7e-10: the start sits |f_min|/k1 = 0.02 mm from eps_min, and the
        # solver's error is relative to |e| ~ 6 mm, so accuracy drops ~ k1/k0.
        (1e2, 2.0, -1, 2e-9),
        (1e4, 2.0, -1, 2e-7),  # measured 2.2e-8
        (1.0, 0.02, +1, 1e-10),  # k0 x 100 through eps_max = 0.02 mm; measured 9e-13
    ],
)
def test_stiff_branches_match_the_closed_form(k1_factor, eps_max, direction, rtol):
    """Default tsit5 through the whole critical_rates pipeline; the tolerance is the
    measured error times ~10 (the error grows with k1/k0, see the parameters)."""
    k0 = [f / eps_max for f in PAPER_F_MAX]
    k1 = [k1_factor * k for k in k0]
    laws = [cd.Trilinear(eps_max, PAPER_F_MAX[i], 6.0, PAPER_F_MIN[i], k1=k1[i]) for i in range(2)]
    chain = cd.Chain(laws, PAPER_C)
    ref = direction * linear_pair_vc(*paper_linear(direction, eps_max=eps_max, k1=k1), PAPER_C)
    result = cd.critical_rates(chain, "extend" if direction > 0 else "contract")
    assert [iv.element for iv in result.intervals] == [1, 2]
    np.testing.assert_allclose(result.critical_rates, [ref], rtol=rtol)
    # Tighter tolerances recover the accuracy (measured 1.2e-12 and 2.5e-10).
    tight = float(cd.critical_rate(chain, (0.98 * abs(ref), 1.02 * abs(ref)), 1, 2, direction, solver=TIGHT))
    np.testing.assert_allclose(tight, ref, rtol=rtol / 10)


# -- 2. rates within 1e-9 of a critical rate ------------------------------------------


@pytest.mark.parametrize("direction", [+1, -1])
def test_rates_a_billionth_from_the_critical_rate_trilinear(direction):
    """Default solver, reference the closed form. Measured: right down to 1e-11 (the
    integrated root sits 4e-13 / 1.5e-12 from the closed form)."""
    vc = PAPER_VC[direction]
    result = cd.sweep(paper_pair(), [vc * (1 - 1e-9), vc * (1 + 1e-9)], direction)
    assert result.ok.all()
    assert list(result.element) == [1, 2]


@pytest.mark.slow
def test_rates_a_billionth_from_the_critical_rate_quintic(quintic_pair):
    """Smooth laws (slow: the trilinear case above covers the default run).
    Reference: a tight solve (agrees with dopri8 at the same tolerance to 5e-13)."""
    vc = float(cd.critical_rate(quintic_pair, (20.0, 35.0), 1, 2, +1, solver=TIGHT))
    result = cd.sweep(quintic_pair, [vc * (1 - 1e-9), vc * (1 + 1e-9)], +1)
    assert result.ok.all()
    assert list(result.element) == [1, 2]


def test_fast_preset_flags_a_billionth_from_the_critical_rate_as_a_tie():
    vc = PAPER_VC[+1]
    result = cd.sweep(paper_pair(), [vc * (1 - 1e-9), vc * (1 + 1e-9)], +1, solver=cd.ACCURACY["fast"])
    assert result.ambiguous.all()  # a billionth from the critical rate is a tie at rtol 1e-6
    far = cd.sweep(paper_pair(), [0.9 * vc, 1.1 * vc], +1, solver=cd.ACCURACY["fast"])
    assert list(far.element) == [1, 2] and not far.ambiguous.any()  # 10 % away is not


# -- 3. long chains ---------------------------------------------------------------------


# 15 s at N = 32 on 2 cores: both in the slow tier, beside N = 32 at both ends of the rate range
@pytest.mark.parametrize("n", [pytest.param(32, marks=pytest.mark.slow), pytest.param(64, marks=pytest.mark.slow)])
def test_long_chain_critical_rate(n):
    """f_max,i = 0.30 + 0.01 (i-1) N: the extra load c v i(i-1)/(2N) is convex in i, so
    only elements 1 and N can win, with one critical rate between them (~1.2 mm/s).
    Reference: a tight solve (measured 4e-12 from the default); the swap of winners at
    v (1 +- 1e-6). Below ~0.1 mm/s a stage needs more than 16384 tsit5 steps."""
    f_max = 0.30 + 0.01 * np.arange(n)
    chain = cd.Chain([cd.Trilinear(2.0, f, 6.0, -f) for f in f_max], PAPER_C)
    rates = np.array([0.3, 0.6, 1.2, 2.4, 5.0, 10.0, 40.0, 160.0])
    swept = cd.sweep(chain, rates, "extend")
    assert swept.ok.all()
    k = int(np.flatnonzero(swept.element == n)[0])
    assert k > 0 and list(swept.element) == [1] * k + [n] * (rates.size - k)
    v = float(cd.critical_rate(chain, (rates[k - 1], rates[k]), 1, n, +1))
    ref = float(cd.critical_rate(chain, (0.99 * v, 1.01 * v), 1, n, +1, solver=TIGHT))
    np.testing.assert_allclose(v, ref, rtol=1e-10)
    assert list(cd.sweep(chain, [v * (1 - 1e-6), v * (1 + 1e-6)], "extend").element) == [1, n]
    # The whole pipeline (same compiled shapes) finds the same root.
    result = cd.critical_rates(chain, "extend", rates=(0.3, 160.0), count=8)
    np.testing.assert_allclose(result.critical_rates, [ref], rtol=1e-10)
    assert [iv.element for iv in result.intervals] == [1, n]
    assert result.unreachable == list(range(2, n))


# -- 4. series springs that fold, stable intermediates at low rates ---------------------

K_S = 0.1  # below both spinodal stiffnesses (0.169, 0.298 N/mm): both elements fold


def _fold_pair(series_damping=None, k_s=K_S):
    laws = [cd.Trilinear(2.0, PAPER_F_MAX[i], 6.0, PAPER_F_MIN[i]) for i in range(2)]
    return cd.Chain([cd.Element(law, series_spring=k_s, series_damping=series_damping) for law in laws], PAPER_C)


def _quasi_static_fold_vc(k_s=K_S):
    """eta -> 0: each element is its phase-0 branch in series with k_s (compliances add)."""
    k = [1.0 / (2.0 / f + 1.0 / k_s) for f in PAPER_F_MAX]
    return linear_pair_vc(k, [f / ki for f, ki in zip(PAPER_F_MAX, k)], PAPER_C)


def test_folding_springs_converge_to_the_quasi_static_closed_form():
    """The internal damping eta of a folding spring is a regularisation: the critical
    rate is off by O(eta/c) and converges at first order. Measured deviations:
    -1.607e-3 (eta = 1e-2 c, the default), -1.6100e-4 (1e-3 c), -1.6103e-5 (1e-4 c).
    eta = 1e-4 c needs ~2e4 tsit5 steps (default max_steps gives NaN, as documented)."""
    ref = _quasi_static_fold_vc()
    chain = _fold_pair()
    assert chain.fold_index == (0, 1)
    dev = float(cd.critical_rate(chain, (25.0, 40.0), 1, 2, +1)) / ref - 1
    assert abs(dev) < 1e-2  # O(eta/c) = 1e-2 by construction
    solver = cd.Solver(max_steps=65536)
    v3, v4 = (
        float(cd.critical_rate(_fold_pair(f * PAPER_C), (25.0, 40.0), 1, 2, +1, solver=solver)) for f in (1e-3, 1e-4)
    )
    d3, d4 = v3 / ref - 1, v4 / ref - 1
    assert 9.5 < d3 / d4 < 10.5  # first order in eta
    # Richardson extrapolation to eta = 0 hits the closed form (measured ~3e-9).
    np.testing.assert_allclose(v4 + (v4 - v3) / 9.0, ref, rtol=1e-7)


def test_folding_springs_first_crossing_is_finite_and_sensible():
    """Below (10 mm/s) and above (60 mm/s) v_c ~ 31 the weaker / driven-end element
    snaps first; at the crossing its bistable part is at eps_max, its spring carries
    f_max up to the internal lag (measured 1e-3 relative; bound eta/c = 1e-2), and its
    whole elongation is at the folded threshold eps_max + f_max/k_s."""
    chain = _fold_pair()
    for rate, winner in ((10.0, 1), (60.0, 2)):
        sim = cd.simulate(chain, cd.Schedule.constant(rate, cd.default_duration(chain, rate)))
        assert np.all(np.isfinite(sim.elongations)) and np.all(np.isfinite(sim.forces))
        assert sim.binary_states[:3] == (["00", "10", "11"] if winner == 1 else ["00", "01", "11"])
        first = sim.transitions[0]
        assert first.element == winner and first.after == "s"
        k = int(np.flatnonzero(sim.times == first.time)[0])
        j = winner - 1
        np.testing.assert_allclose(sim.phase_coordinates[k, j], 2.0, rtol=1e-9)
        np.testing.assert_allclose(sim.forces[k, j], PAPER_F_MAX[j], rtol=1e-2)
        np.testing.assert_allclose(sim.elongations[k, j], 2.0 + PAPER_F_MAX[j] / K_S, rtol=1e-2)


def _slow_times(rate):
    """Paper pair, quasi-static with relaxation lags: element 1 reaches eps_max at
    t1 = (eps_max + f_max,1/k2)/v + c/(k1+k2), creeps through the stable "s0" (k2 >
    |k_s,1|) and reaches eps_min at t2 = (eps_min + f_min,1/k2)/v + c/(k2+k_s,1).
    The transients decay as exp(-t/0.03 s), long gone at these times."""
    k1, k2 = PAPER_F_MAX[0] / 2.0, PAPER_F_MAX[1] / 2.0
    k_s = (PAPER_F_MIN[0] - PAPER_F_MAX[0]) / 4.0
    t1 = (2.0 + PAPER_F_MAX[0] / k2) / rate + PAPER_C / (k1 + k2)
    t2 = (6.0 + PAPER_F_MIN[0] / k2) / rate + PAPER_C / (k2 + k_s)
    return t1, t2


# tsit5 is held at its stability limit dt ~ 0.1 s here: ~3e4 steps for a stage at 1e-3 mm/s.
SLOW = cd.Solver(max_steps=65536)


@pytest.mark.slow  # 12 s on 2 cores: a 65536-step budget
def test_stable_intermediate_at_a_thousandth_of_a_millimetre_per_second(trilinear_pair):
    """At 1e-3 mm/s element 1 creeps through "s0" for ~1665 s. Measured: t1 and t2 to
    7e-11 and 3.5e-10 (simulate), the sweep's crossing time to 9e-13. The default
    step budget is too small for explicit tsit5: named, it is reported, never
    misclassified; the default solver ("auto") solves the stage again implicitly
    (Kvaerno5), to the exact time within 1e-8 as `test_implicit_solver_...` below."""
    t1, t2 = _slow_times(1e-3)
    sim = cd.simulate(trilinear_pair, cd.Schedule.constant(1e-3, 5000.0), solver=SLOW, samples=11)
    assert sim.states == ["00", "s0", "10"]
    np.testing.assert_allclose([tr.time for tr in sim.transitions], [t1, t2], rtol=1e-8)
    swept = cd.sweep(trilinear_pair, [1e-3], "extend", solver=SLOW)
    assert swept.ok.all() and list(swept.element) == [1]
    np.testing.assert_allclose(swept.time, [t1], rtol=1e-10)
    named = cd.sweep(trilinear_pair, [1e-3], "extend", solver=cd.Solver(name="tsit5"))
    assert not named.ok[0] and named.element[0] == 0 and named.result[0] == "max_steps_reached"
    default = cd.sweep(trilinear_pair, [1e-3], "extend")
    assert default.ok[0] and default.implicit[0] and default.element[0] == 1
    np.testing.assert_allclose(default.time, [t1], rtol=1e-8)


def test_implicit_solver_handles_slow_stiff_stages(trilinear_pair):
    rates = [1e-3, 2.2e-3, 1e-2]
    swept = cd.sweep(trilinear_pair, rates, "extend", solver=cd.Solver(name="kvaerno5"))
    assert swept.ok.all() and list(swept.element) == [1, 1, 1]
    np.testing.assert_allclose(swept.time, [_slow_times(v)[0] for v in rates], rtol=1e-8)


# -- 5. rates over seven decades -------------------------------------------------------


@pytest.mark.parametrize("scale", [1.0, 1e-5])
@pytest.mark.parametrize("direction", [+1, -1])
def test_rates_from_1e_minus_5_to_1e4_times_the_characteristic_rate(scale, direction):
    """Winners and crossing times against the closed-form linear solution at
    m * f_max,1/c, m = 1e-5 ... 1e4 (default solver), with the paper's damping and with
    1e-5 of it. Measured time errors <= 2e-11 where Tsit5 answers, asserted 1e-9. At
    m = 1e-5 the stage needs more Tsit5 steps than the default budget: a named Tsit5
    reports it, never a winner, and the default ("auto") solves it with Kvaerno5,
    asserted 1e-8 as the other implicit cases (with 1e-5 of the damping this needed
    Kvaerno5's own step controller: docs/development.md)."""
    c = PAPER_C * scale
    chain = paper_pair(damping=c)
    multiples = np.array([1e-5, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 1e2, 1e3, 1e4])
    rates = multiples * PAPER_F_MAX[0] / c
    swept = cd.sweep(chain, rates, direction)
    k, a = paper_linear(direction)
    ref = [linear_pair_crossing(v, k, a, c) for v in rates]
    assert swept.ok.all()
    np.testing.assert_array_equal(swept.implicit, multiples < 1e-4)
    np.testing.assert_array_equal(swept.element, [w for w, _ in ref])
    np.testing.assert_allclose(swept.time[1:], [t for _, t in ref[1:]], rtol=1e-9)
    np.testing.assert_allclose(swept.time[0], ref[0][1], rtol=1e-8)
    named = cd.sweep(chain, rates[:1], direction, solver=cd.Solver(name="tsit5"))
    assert not named.ok[0] and named.element[0] == 0 and named.result[0] == "max_steps_reached"


@pytest.mark.parametrize("k1_factor", [1e2, 1e4])
def test_stiff_phase_one_branches_at_both_ends_of_the_rate_range(k1_factor):
    """Contraction from rest in 11 on phase-1 branches k1 = 1e2 and 1e4 k0 (relaxation
    times c / k1 down to 1e-5 s) at 1e-4 and 1e4 f_max,1/c: both answer with the
    default solver (Tsit5 within its budget: the stage is short, |f_min| / k1), against
    the closed-form linear solution.
    The error grows with k1/k0 as in `test_stiff_branches_match_the_closed_form`
    (2.2e-8 at 1e4 there); asserted 2e-7."""
    k0 = [f / 2.0 for f in PAPER_F_MAX]
    k1 = [k1_factor * k for k in k0]
    chain = cd.Chain([cd.Trilinear(2.0, PAPER_F_MAX[i], 6.0, PAPER_F_MIN[i], k1=k1[i]) for i in range(2)], PAPER_C)
    rates = np.array([1e-4, 1e4]) * PAPER_F_MAX[0] / PAPER_C
    swept = cd.sweep(chain, rates, "contract")
    k, a = paper_linear(-1, k1=k1)
    ref = [linear_pair_crossing(v, k, a, PAPER_C) for v in rates]
    assert swept.ok.all(), swept.reason
    np.testing.assert_array_equal(swept.element, [w for w, _ in ref])
    np.testing.assert_allclose(swept.time, [t for _, t in ref], rtol=2e-7)


# -- 6. a quintic past its working range ----------------------------------------------

# k_initial = 0.23 N/mm: the phase-1 branch rises to a maximum of 0.709 N at 9.73 mm and
# falls to -infinity after it (negative leading coefficient). polynomial_with_extrema
# refuses such a law; Polynomial (and fit_polynomial) accept it.
TURNING = quintic_coefficients(2.0, 0.33, 6.0, -0.35, 0.23)


def _turning_pair(coeffs=TURNING):
    return cd.Chain([cd.Polynomial(coeffs), cd.polynomial_with_extrema(2.0, 0.58, 6.0, -0.61)], PAPER_C)


def _turnover(coeffs):
    P = np.polynomial.polynomial
    roots = P.polyroots(P.polyder(coeffs))
    return float(max(r.real for r in roots if abs(r.imag) < 1e-9))


def test_stages_that_end_before_the_turnover_are_unaffected():
    """Both default stages end at a threshold below the turnover (contraction starts at
    the phase-1 zero, 7.68 mm < 9.73 mm), so their critical rates are sound: default
    against a tight solve, 1e-9 (measured <1e-11)."""
    e_turn = _turnover(TURNING)
    chain = _turning_pair()
    rest = float(chain.rest_phase1()[0])
    assert 6.0 < rest < e_turn and abs(np.polynomial.polynomial.polyval(rest, TURNING)) < 1e-12
    for d in (+1, -1):
        v = float(cd.critical_rate(chain, (20.0, 40.0), 1, 2, d))
        ref = float(cd.critical_rate(chain, (20.0, 40.0), 1, 2, d, solver=TIGHT))
        assert np.isfinite(ref)
        np.testing.assert_allclose(v, ref, rtol=1e-9)


def test_a_quintic_turning_over_past_eps_min_stops_before_it_and_says_where():
    """Element 1's quintic turns over past eps_min (numpy's roots of F': 9.728 mm); the
    simulation stops as the element nears it, and names the element, the turnover and
    the stop, which lies before the turnover."""
    e_turn = _turnover(TURNING)
    chain = _turning_pair()
    with pytest.raises(cd.SolverError, match="element 1 left the range where its force law is valid") as err:
        cd.simulate(chain, cd.Schedule.constant(10.0, cd.default_duration(chain, 10.0)))
    stop, turn = (float(x) for x in re.findall(r"e = ([0-9.]+) mm", str(err.value))[:2])
    assert turn == pytest.approx(e_turn, abs=1e-3)  # the message's turnover is numpy's (to its 4 digits)
    assert stop < e_turn


def test_missing_contraction_start_names_the_real_reason():
    coeffs = quintic_coefficients(2.0, 0.33, 6.0, -0.35, 0.2)
    chain = _turning_pair(coeffs)
    assert float(chain.extrema().f_min[0]) < 0
    with pytest.raises(cd.ChainDiffError) as err:
        cd.critical_rates(chain, "contract")
    assert "f_min" not in str(err.value) and "turns over" in str(err.value)


# The pair an earlier design run wrote (degree 7, Table 1 row 3): element 2's law turns
# over in compression, at e = -0.298 mm (F(-1 mm) = +0.46 N while F(0) = 0). When
# element 1 snaps through, element 2 is pushed below zero, into that region.
TURNING_IN_COMPRESSION = [
    [0.0, 0.4212604855773092, -0.24510490869485513, 0.11492528650096717, -0.039641892789994575,
     0.006932039918824001, -0.0005643100322637158, 1.75780915812501e-05],
    [0.0, 0.2898688235554973, 0.3323310925069667, -0.30445688055113196, 0.09390571606401703,
     -0.014984476395529732, 0.001206428495915898, -3.576025419682402e-05],
]  # fmt: skip


def test_a_law_turning_over_in_compression_stops_with_its_element_not_max_steps():
    """Where the polynomial turns over (numpy's roots of F'), the solve stops as the
    element leaves the range where its law is valid, and says which element, at what
    elongation, rate and time; it used to run away to max_steps (at +5 mm/s: t = 1.05 s)."""
    chain = cd.Chain([cd.Polynomial(c) for c in TURNING_IN_COMPRESSION], PAPER_C)
    lo, hi = chain.turnover_points()[1]
    P = np.polynomial.polynomial
    roots = P.polyroots(P.polyder(TURNING_IN_COMPRESSION[1]))
    below = max(r.real for r in roots if abs(r.imag) < 1e-9 and r.real < 0)
    np.testing.assert_allclose(lo, below, atol=1e-9)  # the root of F' below zero (-0.298 mm)
    assert float(chain.law(1).force(-1.0)) > 0.4
    with pytest.raises(cd.SolverError) as err:
        cd.simulate(chain, cd.Schedule.constant(5.0, cd.default_duration(chain, 5.0)))
    text = str(err.value)
    assert "max_steps" not in text and "element 2 left the range where its force law is valid" in text
    assert "rate 5 mm/s" in text and "in compression" in text and "t = 1.0" in text
    e = float(text.split("e = ")[1].split(" mm")[0])
    assert lo < e < 0 and e - lo < 0.05  # stopped where it leaves the range (grid cell 0.047 mm)
    # A stage from element 1 just past eps_min (carrying f_min < 0) and element 2 at
    # rest: element 1 pulls element 2 into compression before either crosses, unless
    # the motor outruns it. Failed rates are masked, each with the same reason.
    swept = cd.sweep(chain, [1.0, 5.0, 27.6, 200.0], "extend", initial=[6.1, 0.0])
    np.testing.assert_array_equal(swept.ok, [False, False, True, True])
    assert all("element 2 left the range where its force law is valid" in r for r in swept.reason[:2])
    assert swept.reason[2:] == ["", ""] and list(swept.element) == [0, 0, 2, 2]


def test_laws_that_never_turn_over_carry_no_guard():
    """Tri-linear laws cannot turn over: their chains' solves compile without the range
    guard (`Chain.law_range` is None), and a quintic that does not turn over has the
    whole searched window as its range."""
    assert paper_pair().law_range() is None
    lo, hi = cd.Chain([cd.polynomial_with_extrema(2.0, 0.33, 6.0, -0.35)] * 2, PAPER_C).law_range()
    assert np.all(np.asarray(lo) < -10) and np.all(np.asarray(hi) > 20)


# -- 7. gradients near critical rates and near folds ------------------------------------


def _closed_form_extension(f_max, eps_max):
    k = [f / e for f, e in zip(f_max, eps_max)]
    return linear_pair_vc(k, list(eps_max), PAPER_C)


@pytest.mark.slow  # 15 s on 2 cores, as its contraction twin below
@pytest.mark.parametrize("width", [1e-2, 1e-9])
def test_gradient_with_a_bracket_hugging_the_critical_rate(trilinear_pair, width):
    """The bisection runs on a bracket v_c (1 +- width); the implicit-function gradient
    must not care. Reference: central differences of the exact closed form (step 1e-5,
    error ~1e-10). Measured 4e-11 (f_max), asserted 1e-8."""
    vc = PAPER_VC[+1]
    f = lambda c: cd.critical_rate(c, (vc * (1 - width), vc * (1 + width)), 1, 2, +1)  # noqa: E731
    grad = eqx.filter_grad(f)(trilinear_pair)
    law = grad.laws[0]
    fd_fmax = central_difference(lambda x: _closed_form_extension(x, (2.0, 2.0)), np.array(PAPER_F_MAX), rel=1e-5)
    fd_emax = central_difference(lambda x: _closed_form_extension(PAPER_F_MAX, x), np.array([2.0, 2.0]), rel=1e-5)
    np.testing.assert_allclose(np.asarray(law.f_max), fd_fmax, rtol=1e-8)
    np.testing.assert_allclose(np.asarray(law.eps_max), fd_emax, rtol=1e-8)
    np.testing.assert_allclose(np.asarray(grad.damping), [-vc / PAPER_C], rtol=1e-9)  # v_c ~ 1/c exactly


@pytest.mark.slow
@pytest.mark.parametrize("width", [1e-2, 1e-9])
def test_contraction_gradient_with_a_bracket_hugging_the_critical_rate(trilinear_pair, width):
    """As above, contracting, w.r.t. f_min: k = k1 (held), a_i = -f_min,i / k1,i.
    Measured 1.6e-9 against central differences of the closed form; asserted 1e-8."""
    vcc = PAPER_VC[-1]
    g = jax.grad(
        lambda fm: cd.critical_rate(
            eqx.tree_at(lambda c: c.laws[0].f_min, trilinear_pair, fm), (vcc * (1 - width), vcc * (1 + width)), 1, 2, -1
        )
    )(trilinear_pair.laws[0].f_min)
    k1 = [f / 2.0 for f in PAPER_F_MAX]
    fd = central_difference(
        lambda x: -linear_pair_vc(*paper_linear(-1, f_min=x, k1=k1), PAPER_C), np.array(PAPER_F_MIN), rel=1e-5
    )
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-8)


def _one_spring_pair(k_s):
    laws = [cd.Trilinear(2.0, PAPER_F_MAX[i], 6.0, PAPER_F_MIN[i]) for i in range(2)]
    return cd.Chain([cd.Element(laws[0], series_spring=k_s), laws[1]], PAPER_C)


K_STAR = abs((PAPER_F_MIN[0] - PAPER_F_MAX[0]) / 4.0)  # element 1's spinodal stiffness, 0.1692 N/mm


@pytest.mark.slow  # 26 s on 2 cores (the stiff spring's gradient below runs in the quick tier)
def test_gradient_through_a_folding_spring_near_the_fold_threshold():
    """k_s = 0.99 k*: folds (internal state). Gradients w.r.t. f_max and k_s against
    central differences of critical_rate (step 1e-4: the root is accurate to ~1e-10
    mm/s, its noise at the margin's, which a step of 1e-5 amplifies to ~5e-6; measured
    9e-7, asserted 3e-6).
    Just across the threshold the exact stiff-spring model (k_s = 1.01 k*, which
    matches its closed form to 6e-13) differs by O(eta/c): measured 0.5 %."""
    chain = _one_spring_pair(0.99 * K_STAR)
    assert chain.fold_index == (0,)
    f = lambda c: cd.critical_rate(c, (15.0, 40.0), 1, 2, +1)  # noqa: E731
    grad = eqx.filter_grad(f)(chain)
    for get in (lambda c: c.laws[0].f_max, lambda c: c.fold_stiffness):
        fd = central_difference(
            lambda x, get=get: float(f(eqx.tree_at(get, chain, jnp.asarray(x)))), np.asarray(get(chain)), rel=1e-4
        )
        assert np.all(np.isfinite(np.asarray(get(grad))))
        np.testing.assert_allclose(np.asarray(get(grad)), fd, rtol=3e-6)
    stiff = float(f(_one_spring_pair(1.01 * K_STAR)))
    k_c = 1.0 / (2.0 / PAPER_F_MAX[0] + 1.0 / (1.01 * K_STAR))
    np.testing.assert_allclose(
        stiff, linear_pair_vc([k_c, PAPER_F_MAX[1] / 2.0], [PAPER_F_MAX[0] / k_c, 2.0], PAPER_C), rtol=1e-10
    )
    np.testing.assert_allclose(float(f(chain)), stiff, rtol=1e-2)  # O(eta/c), eta = 1e-2 c


def test_gradient_through_a_stiff_spring_near_the_fold_threshold():
    k_s = 1.01 * K_STAR
    chain = _one_spring_pair(k_s)
    assert chain.spring_index == (0,)
    g = jax.grad(
        lambda fm: cd.critical_rate(eqx.tree_at(lambda c: c.laws[0].f_max, chain, fm), (15.0, 40.0), 1, 2, +1)
    )(chain.laws[0].f_max)

    def closed(f_max):
        k = [1.0 / (2.0 / f_max[0] + 1.0 / k_s), f_max[1] / 2.0]
        return linear_pair_vc(k, [f_max[0] / k[0], 2.0], PAPER_C)

    np.testing.assert_allclose(np.asarray(g), central_difference(closed, np.array(PAPER_F_MAX), rel=1e-5), rtol=1e-7)


# -- 8. float32 and float64 -------------------------------------------------------------

FLOAT32_SCRIPT = r"""
import json, jax
jax.config.update("jax_enable_x64", False)
import numpy as np, chaindiff as cd
F_MAX, F_MIN = {f_max}, {f_min}
chain = cd.Chain([cd.Trilinear(2.0, F_MAX[i], 6.0, F_MIN[i]) for i in range(2)], {c})
# float32-sized tolerances: the defaults (rtol 1e-11, event_tol 1e-12 s) are below its eps.
solver = cd.Solver(rtol=1e-6, atol=1e-8, event_tol=1e-6)
out = {{"dtype": str(chain.damping.dtype)}}
for d, vc in (("1", {vc_ext}), ("-1", {vc_con})):
    rates = [vc * (1 - 1e-5), vc * (1 + 1e-5), 5.0, 100.0]
    s = cd.sweep(chain, rates, int(d), solver=solver)
    out["sweep" + d] = dict(element=s.element.tolist(), ok=s.ok.tolist(), time=s.time.tolist())
    s = cd.sweep(chain, rates, int(d))
    out["default" + d] = dict(element=s.element.tolist(), ok=s.ok.tolist())
    out["critical" + d] = float(cd.critical_rate(chain, (20.0, 35.0), 1, 2, int(d), solver=solver))
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def float32_run():
    script = FLOAT32_SCRIPT.format(
        f_max=PAPER_F_MAX, f_min=PAPER_F_MIN, c=PAPER_C, vc_ext=PAPER_VC[+1], vc_con=PAPER_VC[-1]
    )
    env = dict(os.environ, JAX_ENABLE_X64="0", PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu")
    proc = subprocess.run(
        [sys.executable, "-c", script], cwd=REPO, env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_float32_sweeps_with_float32_tolerances(float32_run, trilinear_pair):
    """float32 with rtol 1e-6, event_tol 1e-6 s: classification right at v_c (1 +- 1e-5)
    (measured right down to 1e-6), crossing times within 4e-6 of float64 (measured
    3.6e-7). float64 (default solver): critical rates to 2e-11 of the closed form (measured
    5e-13 extension, 1.5e-12 contraction)."""
    assert float32_run["dtype"] == "float32"
    for d in (+1, -1):
        run = float32_run[f"sweep{d}"]
        assert all(run["ok"])
        assert run["element"] == [1, 2, 1, 2]
        f64 = cd.sweep(trilinear_pair, [5.0, 100.0], d)
        np.testing.assert_allclose(run["time"][2:], f64.time, rtol=4e-6)
        v64 = float(cd.critical_rate(trilinear_pair, (20.0, 35.0), 1, 2, d))
        np.testing.assert_allclose(v64, d * PAPER_VC[d], rtol=2e-11)


def test_float32_with_the_default_tolerances_is_right(float32_run):
    """The float64 defaults are raised to 10 eps of float32 (1.2e-6): right again."""
    for d in (+1, -1):
        default = float32_run[f"default{d}"]
        assert all(default["ok"]) and default["element"] == [1, 2, 1, 2], d


def test_float32_critical_rate(float32_run):
    for d in (+1, -1):
        # In float32 the contraction margin is exactly 0 over +-5e-7 of v_c (measured:
        # a flat band of quantised distances), so no method places the root closer than
        # that; Newton stops at a step shorter than x_tol = 10 eps = 1.2e-6 of the speed.
        # Measured 4.8e-7 (extend) and 6.5e-7 (contract); asserted at 2 x_tol.
        np.testing.assert_allclose(float32_run[f"critical{d}"], d * PAPER_VC[d], rtol=2.4e-6)
