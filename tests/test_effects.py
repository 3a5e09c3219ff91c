"""Effects on demand: cart masses and material damping against the exact solution of
the linear chain (matrix exponential of equations written here, independently of the
chain's code), the overdamped chain as the m -> 0 limit of the critical rate, and a
bare chain that carries no trace of either."""

import jax
import numpy as np
import pytest
from scipy.linalg import expm

import chaindiff as cd
from chaindiff._chain import MASS_UNIT

K = np.array([0.16, 0.2, 0.25])  # phase-0 slopes f_max/eps_max (N/mm), eps_max = 2 mm
C = np.array([0.015, 0.02])  # node damping (N s/mm)
ETA = np.array([0.004, 0.0, 0.006])  # material damping per element (N s/mm); 0: none
V = 4.0  # mm/s: e stays below eps_max = 2 mm over T
T = 0.25  # s


def linear_chain(masses=None, eta=ETA):
    elements = [
        cd.Element(cd.Trilinear(2.0, 2.0 * k, 6.0, -0.3), material_damping=(float(h) if h > 0 else None))
        for k, h in zip(K, eta)
    ]
    return cd.Chain(elements, C, masses=masses)


def exact_elongations(times, masses=None, eta=ETA):
    """Nodes x_0 = 0, x_1, x_2, x_3 = v t. Element i: k_i e_i + eta_i de_i/dt with
    e_i = x_i+1 - x_i. Inner nodes: m_j x_j'' + c_j x_j' = f_j - f_j-1 (or m = 0).
    Linear with constant input: exact by the matrix exponential of the augmented system."""
    n = len(K)
    d = np.zeros((n, n + 1))
    for i in range(n):
        d[i, i], d[i, i + 1] = -1.0, 1.0
    stiff = -d.T @ np.diag(K) @ d  # nodal force per nodal displacement
    visc = -d.T @ np.diag(eta) @ d
    inner = slice(1, n)
    if masses is None:
        # (C - visc_ii) x_i' = stiff_i: X + visc_in v, state [x_1, x_2, x_3]
        a_mat = np.diag(C) - visc[inner, inner]
        a = np.zeros((n + 1, n + 1))  # [x1, x2, x3, 1]
        a[0:2, 0:3] = np.linalg.solve(a_mat, stiff[inner, 1:])
        a[0:2, 3] = np.linalg.solve(a_mat, visc[inner, n] * V)
        a[2, 3] = V
        s0 = np.array([0.0, 0.0, 0.0, 1.0])
        xs = np.stack([expm(a * t) @ s0 for t in times])[:, :3]
    else:
        m = np.asarray(masses) * MASS_UNIT
        # state [x1, x2, x3, u1, u2, 1]
        a = np.zeros((6, 6))
        a[0:2, 3:5] = np.eye(2)
        a[2, 5] = V
        a[3:5, 0:3] = stiff[inner, 1:] / m[:, None]
        a[3:5, 3:5] = (visc[inner, inner] - np.diag(C)) / m[:, None]
        a[3:5, 5] = visc[inner, n] * V / m
        s0 = np.array([0, 0, 0, 0, 0, 1.0])
        xs = np.stack([expm(a * t) @ s0 for t in times])[:, :3]
    full = np.concatenate([np.zeros((len(times), 1)), xs], 1)
    return full @ d.T


TIGHT = cd.Solver(rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("masses", [None, [0.5, 0.8]], ids=["overdamped", "masses"])
def test_material_damping_and_masses_match_the_exact_linear_solution(masses):
    chain = linear_chain(masses)
    sim = cd.simulate(chain, cd.Schedule.constant(V, T), solver=TIGHT, samples=11)
    assert sim.elongations.max() < 2.0 and not sim.transitions  # still on the linear branch
    want = exact_elongations(sim.times, masses)
    # tight solve (rtol 1e-12) against expm (double precision): 1e-9 of the largest e
    np.testing.assert_allclose(sim.elongations, want, atol=1e-9 * np.abs(want).max())
    assert chain.state_size == (3 if masses is None else 5)


def test_masses_alone_match_the_exact_solution():
    chain = linear_chain([0.5, 0.8], eta=np.zeros(3))
    assert chain.material_index == ()
    sim = cd.simulate(chain, cd.Schedule.constant(V, T), solver=TIGHT, samples=11)
    want = exact_elongations(sim.times, [0.5, 0.8], eta=np.zeros(3))
    np.testing.assert_allclose(sim.elongations, want, atol=1e-9 * np.abs(want).max())


def test_the_overdamped_chain_is_the_massless_limit_of_the_critical_rate(trilinear_pair):
    exact = cd.two_element_closed_form(trilinear_pair, +1)["transcendental"]
    errors = []
    for m in (0.02, 0.01, 0.005):  # kg: inertial times m/c of 1.3, 0.67, 0.33 ms
        laws = [trilinear_pair.law(i) for i in range(2)]
        heavy = cd.Chain(laws, trilinear_pair.damping, masses=m)
        v = cd.critical_rate(heavy, (0.8 * exact, 1.2 * exact), 1, 2, +1)
        errors.append(abs(float(v) - exact))
    # first order in m: halving m halves the error (ratios 2 within 15 %), and the
    # smallest mass is within 1 % of the overdamped rate
    ratios = np.asarray(errors[:-1]) / np.asarray(errors[1:])
    np.testing.assert_allclose(ratios, 2.0, rtol=0.15)
    assert errors[-1] < 0.01 * exact


def test_a_bare_chain_has_no_trace_of_the_effects():
    laws = [cd.Trilinear(2.0, 2.0 * k, 6.0, -0.3) for k in K]
    bare = cd.Chain(laws, C)
    damped = linear_chain()
    heavy = linear_chain([0.5, 0.8], eta=np.zeros(3))
    args = (0.0, np.full(3, 0.5), 4.0)
    jaxpr = {name: str(jax.make_jaxpr(c.vector_field)(*args[:1], c.state_from_elongations(args[1]), args[2]))
             for name, c in (("bare", bare), ("damped", damped), ("heavy", heavy))}  # fmt: skip
    assert "tridiagonal_solve" not in jaxpr["bare"] and "tridiagonal_solve" in jaxpr["damped"]
    assert bare.masses is None and bare.material_index == () and bare.state_size == 3
    assert heavy.state_size == 5
    assert len(jaxpr["bare"]) < len(jaxpr["damped"]) and len(jaxpr["bare"]) < len(jaxpr["heavy"])


def test_bad_effects_are_refused():
    law = cd.Trilinear(2.0, 0.3, 6.0, -0.3)
    with pytest.raises(cd.LawError, match="material_damping"):
        cd.Element(law, material_damping=-1.0)
    with pytest.raises(cd.LawError, match="series spring"):
        cd.Element(law, series_spring=1.0, material_damping=0.01)
    with pytest.raises(cd.LawError, match="masses"):
        cd.Chain([law, law], 0.015, masses=[0.1, 0.2])
    with pytest.raises(cd.LawError, match="masses"):
        cd.Chain([law, law], 0.015, masses=0.0)


def test_scenes_declare_the_effects_and_write_them_back():
    data = {
        "chain": {
            "damping": [0.015, 0.02],
            "masses": [0.5, 0.8],
            "elements": [
                {"law": "trilinear", "eps_max": 2.0, "f_max": 2 * float(k), "eps_min": 6.0, "f_min": -0.3}
                | ({"material_damping": float(h)} if h > 0 else {})
                for k, h in zip(K, ETA)
            ],
        }
    }
    scene = cd.parse_scene(data)
    assert scene.chain.material_index == (0, 2) and scene.chain.state_size == 5
    again = cd.parse_scene(cd.scene_dict(scene))
    np.testing.assert_array_equal(again.chain.masses, scene.chain.masses)
    np.testing.assert_array_equal(again.chain.material_damping, [0.004, 0.006])
    for bad, where in (
        ({"masses": [0.5]}, "chain.masses"),
        ({"masses": -1.0}, "chain.masses"),
    ):
        with pytest.raises(cd.SceneError, match=where.replace(".", r"\.")):
            cd.parse_scene({"chain": {**data["chain"], **bad}})
    elements = [dict(e) for e in data["chain"]["elements"]]
    elements[1]["material_damping"] = 0.0
    with pytest.raises(cd.SceneError, match=r"chain\.elements\[1\]\.material_damping"):
        cd.parse_scene({"chain": {**data["chain"], "elements": elements}})


def test_a_single_element_with_material_damping_is_driven_directly():
    # one element: no inner node, the element's elongation is L itself (de/dt = v)
    chain = cd.Chain([cd.Element(cd.Trilinear(2.0, 0.3, 6.0, -0.3), material_damping=0.01)], [])
    np.testing.assert_allclose(chain.vector_field(0.0, np.array([0.5]), 3.0), [3.0])
