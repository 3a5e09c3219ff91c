"""The chain's vector field: the paper's W matrix, conservation of length, the linear
closed form (EOM2), and effects that exist only when asked for."""

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import PAPER_C, PAPER_F_MAX

import chaindiff as cd


def w_matrix(damping):
    """The paper's W for per-node damping c_j (uniform c gives its Eq. (W))."""
    c = np.asarray(damping)
    n = c.size + 1
    w = np.zeros((n, n))
    for j in range(n - 1):  # node j+1 between elements j+1 and j+2 (1-based)
        # x_{j+1}' = (F_{j+2} - F_{j+1}) / c_j contributes + to e_{j+1}', - to e_{j+2}'
        row = np.zeros(n)
        row[j], row[j + 1] = -1.0 / c[j], 1.0 / c[j]
        w[j] += row
        w[j + 1] -= row
    return w


@pytest.mark.parametrize("damping", [0.015, [0.01, 0.02, 0.015]])
def test_vector_field_is_w_f_plus_v_en(damping):
    laws = [cd.Polynomial([0.0, 0.6 + 0.05 * i, -0.158, -0.00185, 0.00174]) for i in range(4)]
    chain = cd.Chain(laws, damping)
    c = np.broadcast_to(np.asarray(damping, float), (3,))
    if np.ndim(damping) == 0:
        # the paper's tri-diagonal form, Eq. (W)
        expected_w = (np.diag([-1, -2, -2, -1]) + np.diag([1, 1, 1], 1) + np.diag([1, 1, 1], -1)) / damping
        np.testing.assert_allclose(w_matrix(c), expected_w)
    rng = np.random.default_rng(1)
    for _ in range(5):
        e = rng.uniform(0, 8, 4)
        v = rng.uniform(-50, 50)
        f = np.asarray(chain.bistable_force(jnp.asarray(e)))
        expected = w_matrix(c) @ f + np.array([0, 0, 0, v])
        got = np.asarray(chain.vector_field(0.0, jnp.asarray(e), v))
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
        assert abs(got.sum() - v) < 1e-10  # the total length moves at exactly v


def test_linear_pair_follows_the_papers_closed_form():
    """Both elements on their phase-0 branch: the paper's Eq. (EOM2)."""
    f1, f2 = PAPER_F_MAX
    chain = cd.Chain([cd.Trilinear(2.0, f1, 6.0, -0.3), cd.Trilinear(2.0, f2, 6.0, -0.6)], PAPER_C)
    k1, k2, c, v = f1 / 2.0, f2 / 2.0, PAPER_C, 20.0
    ts = jnp.linspace(0.0, 0.09, 10)  # before either reaches eps_max = 2 mm
    sol = dfx.diffeqsolve(
        dfx.ODETerm(chain.vector_field),
        dfx.Dopri8(),
        0.0,
        0.09,
        None,
        jnp.zeros(2),
        v,
        saveat=dfx.SaveAt(ts=ts),
        stepsize_controller=dfx.PIDController(rtol=1e-12, atol=1e-14),
    )
    t = np.asarray(ts)
    k = k1 + k2
    transient = c * k2 / k**2 * (1 - np.exp(-k * t / c))
    e1 = (k2 / k * t - transient) * v
    e2 = (k1 / k * t + transient) * v
    assert np.asarray(sol.ys)[:, 0].max() < 2.0
    # global error of an rtol = 1e-12 solve, plus cancellation in e1 = (k2/k) t v - transient at small t
    np.testing.assert_allclose(np.asarray(sol.ys), np.stack([e1, e2], 1), rtol=1e-9, atol=1e-10)


def _minimal_field(chain):
    """The bare model de/dt = W F(e) + v e_N, written out with no effect machinery."""

    def field(t, e, v):
        f = chain.bistable_force(e)
        v = jnp.reshape(v, (1,)).astype(f.dtype)
        g = (f[1:] - f[:-1]) / chain.damping  # the inner nodes' velocities
        return jnp.concatenate([g[:1], g[1:] - g[:-1], v - g[-1:]])

    return field


def test_a_bare_chain_compiles_to_exactly_the_minimal_model():
    laws = [cd.Polynomial([0.0, 0.6, -0.158, -0.00185, 0.00174])] * 3
    chain = cd.Chain(laws, 0.015)
    args = (0.0, jnp.ones(3), 10.0)
    bare = str(jax.make_jaxpr(chain.vector_field)(*args))
    minimal = str(jax.make_jaxpr(_minimal_field(chain))(*args))
    assert bare == minimal
    assert chain.state_size == 3
    # and it is the node balance: numpy's differences of the node velocities (0, the
    # inner nodes' (F_{i+1} - F_i)/c, v)
    e = np.array([0.5, 3.0, 7.0])
    f = np.asarray(chain.bistable_force(jnp.asarray(e)))
    nodes = np.concatenate([[0.0], (f[1:] - f[:-1]) / 0.015, [10.0]])
    np.testing.assert_allclose(np.asarray(chain.vector_field(0.0, jnp.asarray(e), 10.0)), np.diff(nodes), rtol=1e-14)
    sprung = cd.Chain([cd.Element(laws[0], series_spring=2.0)] + laws[1:], 0.015)
    assert sprung.state_size == 3 and sprung.spring_index == (0,)
    assert len(str(jax.make_jaxpr(sprung.vector_field)(*args))) > len(bare)  # the spring costs work
    folding = cd.Chain([cd.Element(laws[0], series_spring=0.05)] + laws[1:], 0.015)
    assert folding.state_size == 4 and folding.fold_index == (0,)  # and one internal state


def test_stiff_series_spring_keeps_extrema_and_shifts_elongations():
    law = cd.Trilinear(2.0, 0.33, 6.0, -0.35)
    k_s = 0.5  # steeper than the spinodal slope |(-0.35 - 0.33) / 4| = 0.17
    chain = cd.Chain([cd.Element(law, series_spring=k_s), law], 0.015)
    assert chain.spring_index == (0,) and not chain.fold_index
    eps_max_e, eps_min_e = (np.asarray(x) for x in chain.elongation_thresholds())
    np.testing.assert_allclose(eps_max_e, [2.0 + 0.33 / k_s, 2.0])
    np.testing.assert_allclose(eps_min_e, [6.0 - 0.35 / k_s, 6.0])
    # At rest the spring and the bistable part carry the same force.
    e = jnp.array([3.0, 1.0])
    y = chain.state_from_elongations(e)
    np.testing.assert_allclose(np.asarray(chain.elongations(y)), np.asarray(e), atol=1e-12)
    f_b = float(law.force(y[0]))
    np.testing.assert_allclose(f_b, k_s * (3.0 - float(y[0])), rtol=1e-12)


def test_folding_series_spring_is_well_posed_and_converges_as_internal_damping_vanishes():
    law1, law2 = cd.Trilinear(2.0, 0.33, 6.0, -0.35), cd.Trilinear(2.0, 0.58, 6.0, -0.61)
    k_s = 0.12  # softer than the spinodal slope 0.17: the combined law snaps back
    runs = []
    for eta in (2e-4, 1e-4):
        chain = cd.Chain([cd.Element(law1, k_s, eta), cd.Element(law2, k_s, eta)], 0.015)
        assert chain.fold_index == (0, 1)
        sim = cd.simulate(
            chain, cd.Schedule.constant(20.0, 1.5), solver=cd.Solver(name="kvaerno5", rtol=1e-8, atol=1e-10)
        )
        assert np.all(np.isfinite(sim.elongations))
        assert sim.binary_states[:3] == ["00", "10", "11"]
        runs.append(sim)
    # Snap onsets (crossing eps_max) hardly depend on eta; the snap itself, set by the
    # internal relaxation time eta / k, gets shorter as eta shrinks.
    onsets = [[tr.time for tr in sim.transitions if tr.after == "s"] for sim in runs]
    assert len(onsets[0]) == len(onsets[1]) >= 2
    np.testing.assert_allclose(onsets[0], onsets[1], rtol=1e-3)
    snap = [[b.time - a.time for a, b in zip(sim.transitions[::2], sim.transitions[1::2])] for sim in runs]
    assert all(s1 < s0 for s0, s1 in zip(snap[0], snap[1]))


def test_a_folding_element_starts_on_the_branch_its_elongation_selects():
    # k_s = 0.5 < spinodal slope 1.5: the element folds. Whole-element thresholds:
    # eps_max + f_max/k_s = 3 mm and eps_min + f_min/k_s = 1 mm; e = 1, 2 are closed
    # (bistable part at e k_s / (k_s + k0) = e/3), e = 4 is open (phase 1: z = 3).
    law = cd.Trilinear(1.0, 1.0, 2.0, -0.5)
    chain = cd.Chain([cd.Element(law, series_spring=0.5), law], 0.015)
    for e, z, state in ((1.0, 1 / 3, "00"), (2.0, 2 / 3, "00"), (4.0, 3.0, "10")):
        y = chain.state_from_elongations(np.array([e, 0.0]))
        np.testing.assert_allclose(y[2], z, rtol=1e-12)
        assert cd.state_string(np.asarray(chain.phases(y))) == state
        np.testing.assert_allclose(chain.elongations(y), [e, 0.0], atol=1e-12)


def test_a_law_replaced_inside_a_chain_is_the_chain_built_with_it():
    """`Chain.with_law` (0-based, as `Chain.law`) gives the chain `Chain(...)` builds
    with the new law (forces equal to the last bit, a lower degree padded), under `jit`
    with the law traced, and refuses a law of another class."""
    laws = [cd.Polynomial([0.0, 0.6, -0.158, -0.00185, 0.00174]), cd.Trilinear(0.5, 1.0, 3.0, -0.5)]
    chain = cd.Chain(laws, 0.015)
    new = cd.Polynomial([0.0, 0.7, -0.2, 0.01])
    expected = cd.Chain([new, laws[1]], 0.015)
    p = jnp.array([0.8, 2.0])
    np.testing.assert_array_equal(chain.with_law(0, new).bistable_force(p), expected.bistable_force(p))
    traced = jax.jit(lambda c: chain.with_law(0, eqx.tree_at(lambda law: law.coeffs, new, c)).bistable_force(p))
    scaled = traced(new.coeffs)
    np.testing.assert_array_equal(scaled, expected.bistable_force(p))
    with pytest.raises(TypeError, match="Trilinear"):
        chain.with_law(1, new)
