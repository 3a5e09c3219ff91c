"""Equilibria at rest: state counts with and without stable intermediates, the
constrained Hessian against the K_eq criterion, and equilibria at a given length."""

import itertools

import jax.numpy as jnp
import numpy as np
import pytest

import chaindiff as cd


def tri_chain(n, spinodal):
    """n tri-linear elements, k0 = k1 = f_max/2; spinodal slope -k0/n ('shallow': every
    intermediate state has K_eq < 0) or -2 k0 ('steep': none has)."""
    laws = []
    for i in range(n):
        f = 0.3 + 0.05 * i
        k0 = f / 2.0
        slope = k0 / n if spinodal == "shallow" else 2 * k0
        laws.append(cd.Trilinear(2.0, f, 2.0 + 2 * f / slope, -f))
    return cd.Chain(laws, 0.015)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_stable_state_counts(n):
    # Puglisi & Truskinovsky: 2^N binary states; with stable intermediates 2^(N-1)(N+2).
    shallow = cd.stable_states(tri_chain(n, "shallow"))
    steep = cd.stable_states(tri_chain(n, "steep"))
    assert len(steep) == 2**n and all("s" not in s for s in steep)
    assert len(shallow) == 2 ** (n - 1) * (n + 2)
    assert all(s.count("s") <= 1 for s in shallow)


def test_quintic_pair_counts_its_stable_states(quintic_pair):
    """A smooth law's spinodal stiffness vanishes at its extrema, so near them one
    spinodal element in series with stable ones is stable (K_eq > 0): the count is
    Puglisi and Truskinovsky's 2^(N-1) (N + 2) = 8, as for shallow tri-linear laws above."""
    states = cd.stable_states(quintic_pair)
    assert sorted(states) == ["00", "01", "0s", "10", "11", "1s", "s0", "s1"]


def test_hessian_agrees_with_keq_for_intermediate_states():
    """One element in "s": the constrained Hessian is positive definite iff K_eq < 0."""
    rng = np.random.default_rng(3)
    law = cd.Polynomial([0.0, 0.60, -0.158, -0.00185, 0.00174])
    chain = cd.Chain([law, law, law], 0.015)
    ext = law.extrema()
    for _ in range(200):
        j = rng.integers(3)
        p = rng.uniform(-0.5, float(ext.eps_max) * 0.99, 3)
        ones = rng.random(3) < 0.5
        p = np.where(ones, rng.uniform(float(ext.eps_min) * 1.01, 9.0, 3), p)
        p[j] = rng.uniform(float(ext.eps_max), float(ext.eps_min))
        p = jnp.asarray(p)
        keq = float(cd.k_eq(chain, p))
        hmin = float(jnp.min(cd.hessian_eigenvalues(chain, p)))
        assert (hmin > 0) == (keq < 0) == bool(cd.is_stable(chain, p))


def test_hessian_criterion_for_binary_and_double_spinodal_states():
    law = cd.Trilinear(2.0, 0.3, 6.0, -0.3)
    chain = cd.Chain([law, law], 0.015)
    for p, stable in [((1.0, 7.0), True), ((3.0, 4.0), False), ((1.0, 1.5), True)]:
        p = jnp.asarray(p)
        assert bool(cd.is_stable(chain, p)) is stable
        assert (float(jnp.min(cd.hessian_eigenvalues(chain, p))) > 0) is stable


def test_equilibria_at_a_length_have_equal_forces_and_the_right_length(trilinear_pair):
    for length in (1.0, 4.0, 8.0, 12.0):
        eqs = cd.equilibria(trilinear_pair, length)
        assert eqs, length
        for q in eqs:
            np.testing.assert_allclose(q.elongations.sum(), length, atol=1e-9)
            forces = [float(trilinear_pair.law(i).force(q.elongations[i])) for i in range(2)]
            np.testing.assert_allclose(forces, q.force, atol=1e-10)
            assert (
                "".join(cd.PHASE_LABELS[int(c)] for c in trilinear_pair.law(0).phase(jnp.asarray(q.elongations[:1])))
                == q.state[0]
            )
    # At a length inside both spinodal ranges, all nine branch combinations are tested
    # and the states found are unique.
    states = [q.state for q in cd.equilibria(trilinear_pair, 8.0)]
    assert len(states) == len(set(states))


def test_equilibria_closed_form_for_a_linear_pair():
    """Both in phase 0: f (1/k1 + 1/k2) = L."""
    chain = cd.Chain([cd.Trilinear(2.0, 0.3, 6.0, -0.3), cd.Trilinear(2.0, 0.6, 6.0, -0.6)], 0.015)
    (q,) = [q for q in cd.equilibria(chain, 2.0) if q.state == "00"]
    np.testing.assert_allclose(q.force, 2.0 / (2.0 / 0.3 + 2.0 / 0.6), rtol=1e-12)
    assert q.stable


def test_series_spring_enters_the_hessian():
    """A soft series spring makes an otherwise stable intermediate state unstable."""
    law, other = cd.Trilinear(2.0, 0.3, 8.0, -0.3), cd.Trilinear(2.0, 0.5, 8.0, -0.5)
    p = jnp.asarray([5.0, 1.0])  # element 1 in "s" (slope -0.1), element 2 in phase 0 (0.25)
    assert bool(cd.is_stable(cd.Chain([law, other], 0.015), p))
    sprung = cd.Chain([law, cd.Element(other, series_spring=0.12)], 0.015)
    assert not bool(cd.is_stable(sprung, p))  # 1/0.25 + 1/0.12 > 1/0.1
    assert float(jnp.min(cd.hessian_eigenvalues(sprung, p))) < 0


def test_states_enumerate_three_branches_per_element():
    curves = cd.branches(tri_chain(2, "shallow"))
    assert {b.state for b in curves} == {"".join(c) for c in itertools.product("0s1", repeat=2)}
