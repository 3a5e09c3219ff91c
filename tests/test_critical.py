"""Critical rates: the paper's Table 1, the tri-linear closed forms, a tight-tolerance
reference for polynomial laws, and gradients against finite differences."""

from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    PAPER_C,
    PAPER_F_MAX,
    central_difference,
    linear_chain_critical_rate,
    linear_pair_crossing,
    linear_pair_threshold_times,
    paper_pair,
)

import chaindiff as cd


def test_paper_table1_rows_1_and_2(trilinear_pair):
    ext = cd.critical_rates(trilinear_pair, "extend")
    con = cd.critical_rates(trilinear_pair, "contract")
    # The pair is derived from these four numbers (docs/paper.md, "Table 1").
    assert ext.analytic["asymptotic"] == pytest.approx(26.17, abs=0.01)
    assert ext.analytic["transcendental"] == pytest.approx(26.44, abs=0.01)
    assert con.analytic["asymptotic"] == pytest.approx(-27.51, abs=0.01)
    assert con.analytic["transcendental"] == pytest.approx(-27.79, abs=0.01)
    # The integrated root reproduces the exact tri-linear closed form.
    for result in (ext, con):
        assert len(result.critical_rates) == 1
        np.testing.assert_allclose(result.critical_rates[0], result.analytic["transcendental"], rtol=1e-8)
    assert [iv.element for iv in ext.intervals] == [1, 2]
    assert [iv.next_state for iv in ext.intervals] == ["10", "01"]
    assert [iv.next_state for iv in con.intervals] == ["01", "10"]
    assert ext.initial_state == "00" and con.initial_state == "11"
    assert con.intervals[-1].rates == (con.critical_rates[0], -1000.0)


def test_random_trilinear_pairs_match_the_transcendental_root():
    """Random pairs, unequal eps_max included, in both directions: 1e-6 relative."""
    rng = np.random.default_rng(7)
    for _ in range(4):
        f1 = rng.uniform(0.2, 0.5)
        f2 = f1 * rng.uniform(1.1, 1.8)
        g1 = -f1 * rng.uniform(0.6, 1.2)
        g2 = g1 - abs(g1) * rng.uniform(0.1, 0.8)
        em = rng.uniform(1.5, 3.0, 2)
        chain = paper_pair(
            (f1, f2), (g1, g2), tuple(em), tuple(em + rng.uniform(2.0, 5.0, 2)), rng.uniform(0.005, 0.03)
        )
        for direction in ("extend", "contract"):
            result = cd.critical_rates(chain, direction, rates=(0.0, 5000.0))
            assert result.analytic is not None
            assert len(result.critical_rates) == 1
            np.testing.assert_allclose(result.critical_rates[0], result.analytic["transcendental"], rtol=1e-6)


def test_no_critical_rate_when_the_driven_element_is_weaker():
    chain = paper_pair(f_max=(0.58, 0.33), f_min=(-0.61, -0.35))
    result = cd.critical_rates(chain, "extend")
    assert result.critical_rates == []
    assert [iv.element for iv in result.intervals] == [2]
    assert result.analytic is None


# One tight solver shared by the tests that need a reference, so it compiles once.
TIGHT = cd.Solver(rtol=1e-13, atol=1e-15)


def test_polynomial_critical_rate_agrees_with_a_tight_reference(quintic_pair):
    default = cd.critical_rates(quintic_pair, "extend")
    v = default.critical_rates[0]
    reference = cd.critical_rate(quintic_pair, (0.98 * v, 1.02 * v), 1, 2, +1, solver=TIGHT)
    assert default.analytic is None
    np.testing.assert_allclose(v, float(reference), rtol=1e-8)


@pytest.mark.slow
def test_polynomial_critical_rates_agree_with_a_tight_reference_both_directions(quintic_pair):
    # 1-1000 mm/s: at rtol 1e-13 the slowest default sweep rates (~0.02 mm/s) need more
    # than the default step budget, which is reported, not what is tested here
    for direction in ("extend", "contract"):
        default = cd.critical_rates(quintic_pair, direction, rates=(1.0, 1000.0))
        reference = cd.critical_rates(quintic_pair, direction, rates=(1.0, 1000.0), solver=TIGHT)
        np.testing.assert_allclose(default.critical_rates, reference.critical_rates, rtol=1e-8)


def _leaves(chain):
    params, static = eqx.partition(chain, eqx.is_inexact_array)
    leaves, treedef = jax.tree.flatten(params)
    return leaves, treedef, static


def _check_gradient(chain, bracket, direction, rtol, solver=cd.Solver(), rel_step=1e-6):
    f = lambda c: cd.critical_rate(c, bracket, 1, 2, direction, solver=solver)  # noqa: E731
    grad = eqx.filter_grad(f)(chain)
    leaves, treedef, static = _leaves(chain)
    g_leaves = jax.tree.leaves(eqx.filter(grad, eqx.is_inexact_array))
    # Components that are truly zero (e.g. eps_min in extension) are compared with an
    # absolute tolerance of 1e-8 times the largest gradient component.
    scale = max(float(np.max(np.abs(g))) for g in g_leaves if g.size)
    for k, (leaf, g) in enumerate(zip(leaves, g_leaves)):
        if leaf.size == 0:  # no series springs in this chain
            continue

        def at(x, k=k, leaf=leaf):
            new = list(leaves)
            new[k] = jnp.asarray(x).reshape(leaf.shape)
            return float(f(eqx.combine(jax.tree.unflatten(treedef, new), static)))

        fd = central_difference(at, np.asarray(leaf), rel=rel_step)
        np.testing.assert_allclose(np.asarray(g), fd, rtol=rtol, atol=1e-8 * scale)


def test_critical_rate_gradient_trilinear_extension(trilinear_pair):
    # Every law parameter and the damping. The kink of the tri-linear law at the
    # threshold makes the root noisy at ~1e-9 relative with default tolerances, so the
    # finite differences use the tight solver and a step of 1e-4 (truncation ~1e-8).
    _check_gradient(trilinear_pair, (24.0, 28.0), +1, rtol=1e-6, solver=TIGHT, rel_step=1e-4)


@pytest.mark.slow  # 20 s on 2 cores (the tri-linear and three-element gradients run in the quick tier)
def test_critical_rate_gradient_polynomial_contraction_from_moving_default_start(quintic_pair):
    # The default contraction start (zero force in phase 1) moves with the coefficients.
    v = cd.critical_rates(quintic_pair, "contract").critical_rates[0]
    # Smooth laws: default tolerances, step 1e-6 relative; agreement to 1e-5.
    _check_gradient(quintic_pair, (abs(v) * 0.97, abs(v) * 1.03), -1, rtol=1e-5)


def test_critical_rate_is_exactly_the_stage_tie(trilinear_pair):
    """At the root, both candidates reach their thresholds at the same instant, by the
    paper's closed form (Eq. (EOM2), `linear_pair_threshold_times`), not by chaindiff's
    own margin: from rest both elements stay on their phase-0 branches (k = f_max /
    eps_max) until the first one reaches eps_max, so the dynamics are exactly linear.
    Measured: the two times agree to 5e-13 relative at chaindiff's root; asserted 1e-9
    ((t1 - t2) / t2 moves 0.56 per relative change of v here, so this pins the root to
    2e-9 of v, above the default solver's rtol 1e-11 and Newton's step 1e-12).
    At 1e-3 below and above the root the closed form puts element 1, then element 2
    first (there their times differ by 5.6e-4 relative, far outside 1e-9)."""
    v = cd.critical_rates(trilinear_pair, "extend").critical_rates[0]
    k = [f / 2.0 for f in PAPER_F_MAX]  # eps_max = 2 mm for both elements
    t1, t2 = linear_pair_threshold_times(v, k, (2.0, 2.0), PAPER_C)
    np.testing.assert_allclose(t1, t2, rtol=1e-9)
    assert linear_pair_crossing(v * (1 - 1e-3), k, (2.0, 2.0), PAPER_C)[0] == 1
    assert linear_pair_crossing(v * (1 + 1e-3), k, (2.0, 2.0), PAPER_C)[0] == 2


def test_contraction_needs_an_explicit_start_when_there_is_no_zero_force_rest():
    chain = paper_pair(f_min=(0.05, -0.2))
    with pytest.raises(cd.ChainDiffError, match="explicit start"):
        cd.critical_rates(chain, "contract")
    result = cd.critical_rates(chain, "contract", initial=[7.0, 7.0])
    assert result.initial_state == "11"
    assert result.analytic is None


def test_two_element_linear_closed_form_is_the_papers_formula():
    """For equal eps_max the general linear-pair form is the paper's Eq. (vc)."""
    f1, f2, c = 0.33, 0.58, PAPER_C
    out = cd.two_element_linear(f1 / 2.0, f2 / 2.0, 2.0, 2.0, c)
    fbar, beta = (f1 + f2) / 2, f1 / f2
    vt = out["transcendental"] * c / fbar
    np.testing.assert_allclose(vt * (1 - np.exp(-4 / vt)), 2 * (1 - beta), rtol=1e-13)
    np.testing.assert_allclose(out["asymptotic"] * c / fbar, 2 * (1 - beta), rtol=1e-13)


def _chain(f_max, laws="trilinear"):
    return cd.Chain([cd.Trilinear(2.0, f, 6.0, -f) for f in f_max], PAPER_C)


# four elements: 12 s on 2 cores, in the slow tier (three in the quick tier)
@pytest.mark.parametrize("f_max", [(0.30, 0.33, 0.42), pytest.param((0.30, 0.33, 0.42, 0.62), marks=pytest.mark.slow)])
def test_n_element_critical_rates_agree_with_a_tight_reference(f_max):
    """Against chaindiff at rtol 1e-13 (1e-8), and against a reference without
    chaindiff: from rest in 0...0 every element stays on its phase-0 branch (k = f_max
    / eps_max) until the first reaches eps_max, so e' = A e + b v exactly; the
    exponential of the node balance gives e(t), a brentq root each element's threshold
    time, and a brentq root in v of t_k - t_{k+1} the critical rate
    (`linear_chain_critical_rate`, bracketed at 1e-3 either side of chaindiff's).
    Measured: 5e-13 to 1.4e-12 relative; asserted 1e-10 (the default solver's rtol is
    1e-11 and Newton stops at a step of 1e-12 of v)."""
    chain = _chain(f_max)
    result = cd.critical_rates(chain, "extend", rates=(0.0, 300.0))
    n = len(f_max)
    assert [iv.element for iv in result.intervals] == list(range(1, n + 1))  # every element wins somewhere
    assert result.unreachable == []
    k, a = [f / 2.0 for f in f_max], [2.0] * n  # _chain: eps_max = 2 mm
    for i, v in enumerate(result.critical_rates):
        ref = cd.critical_rate(chain, (0.98 * v, 1.02 * v), i + 1, i + 2, +1, solver=TIGHT)
        np.testing.assert_allclose(v, float(ref), rtol=1e-8)
        linear = linear_chain_critical_rate(k, a, PAPER_C, i, (v * (1 - 1e-3), v * (1 + 1e-3)))
        np.testing.assert_allclose(v, linear, rtol=1e-10)


def test_the_five_element_scene_lets_every_element_win_both_ways():
    """configs/five_element.yaml, tuned by the quasi-steady rule: from rest every element
    wins an interval, extending and contracting, and the extension's critical rates
    equal the expm reference of the linear phase-0 dynamics (measured ~1e-12; asserted
    1e-10, as above). Its laws mirror (|f_min| = f_max, eps_min - eps_max = eps_max), so
    contraction's rates are extension's, negated (asserted 1e-9: two solves).
    The atlas of its 14 400 cycles takes 10 minutes (docs/methods.md, "The atlas")."""
    scene = cd.load_scene(Path(__file__).resolve().parents[1] / "configs" / "five_element.yaml")
    ext = cd.critical_rates(scene.chain, "extend", rates=(0.0, 200.0))
    con = cd.critical_rates(scene.chain, "contract", rates=(0.0, 200.0))
    for result in (ext, con):
        assert [iv.element for iv in result.intervals] == [1, 2, 3, 4, 5] and result.unreachable == []
    np.testing.assert_allclose(con.critical_rates, -np.asarray(ext.critical_rates), rtol=1e-9)
    f_max = [0.30, 0.33, 0.42, 0.62, 1.02]  # the scene's, eps_max = 2 mm
    np.testing.assert_allclose(np.asarray(scene.chain.extrema().f_max), f_max, rtol=1e-15)
    k, a = [f / 2.0 for f in f_max], [2.0] * 5
    for i, v in enumerate(ext.critical_rates):
        linear = linear_chain_critical_rate(k, a, PAPER_C, i, (v * (1 - 1e-3), v * (1 + 1e-3)))
        np.testing.assert_allclose(v, linear, rtol=1e-10)


def test_candidates_that_never_win_are_reported_unreachable():
    # Element 2 is much stronger than element 3: the driven-end element takes over
    # straight from element 1 and element 2 never snaps first from 000.
    chain = _chain((0.30, 0.60, 0.62))
    result = cd.critical_rates(chain, "extend", rates=(0.0, 300.0))
    assert result.unreachable == [2]
    assert [iv.element for iv in result.intervals] == [1, 3]


def test_critical_rate_gradient_three_elements():
    chain = _chain((0.30, 0.33, 0.42))
    v = cd.critical_rates(chain, "extend", rates=(0.0, 300.0)).critical_rates[1]
    f = lambda c: cd.critical_rate(c, (0.97 * v, 1.03 * v), 2, 3, +1, solver=TIGHT)  # noqa: E731
    grad = eqx.filter_grad(f)(chain)
    law = grad.laws[0]
    # Between elements 2 and 3 the result depends on their thresholds (and on element 1
    # through the dynamics), not on eps_min or f_min, which no stage reaches.
    fd_fmax = central_difference(
        lambda x: float(f(eqx.tree_at(lambda c: c.laws[0].f_max, chain, jnp.asarray(x)))),
        np.asarray(chain.laws[0].f_max),
        rel=1e-4,
    )
    fd_c = central_difference(
        lambda x: float(f(eqx.tree_at(lambda c: c.damping, chain, jnp.asarray(x)))), np.asarray(chain.damping), rel=1e-4
    )
    fd_emax = central_difference(
        lambda x: float(f(eqx.tree_at(lambda c: c.laws[0].eps_max, chain, jnp.asarray(x)))),
        np.asarray(chain.laws[0].eps_max),
        rel=1e-4,
    )
    scale = float(np.max(np.abs(np.asarray(law.f_max))))
    np.testing.assert_allclose(np.asarray(law.f_max), fd_fmax, rtol=1e-6, atol=1e-8 * scale)
    np.testing.assert_allclose(np.asarray(law.eps_max), fd_emax, rtol=1e-6, atol=1e-8 * scale)
    np.testing.assert_allclose(np.asarray(grad.damping), fd_c, rtol=1e-6, atol=1e-8 * scale)
    np.testing.assert_allclose(np.asarray(law.f_min), 0.0, atol=1e-8 * scale)


def test_brackets_refined_in_several_batches_give_the_roots_of_one(monkeypatch):
    """`critical_speeds` splits more than ROOTS_BATCH brackets into batches side by
    side (an atlas's level, a rest atlas's states): the same roots, member by member
    (the same arithmetic in a batch of another size: 1e-12 relative allows for its
    vectorisation)."""
    from chaindiff import _brackets

    chain = cd.load_scene(Path(__file__).resolve().parents[1] / "configs" / "four_element.yaml").chain
    one = cd.critical_rates(chain, "extend", rates=(1.0, 100.0))
    monkeypatch.setattr(_brackets, "ROOTS_BATCH", 2)
    split = cd.critical_rates(chain, "extend", rates=(1.0, 100.0))
    assert len(one.critical_rates) == 3
    np.testing.assert_allclose(split.critical_rates, one.critical_rates, rtol=1e-12)
