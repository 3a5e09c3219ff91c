"""Slow, stiff stages with the default solver ("auto", `chaindiff._stiffness`): the
members of a batch that reach Tsit5's step budget are solved again with Kvaerno5, so a
sweep down to 1e-4 f_max/c answers, and agrees with an independent stiff solver
(scipy's Radau with the exact Jacobian, a terminal event per element)."""

from pathlib import Path

import jax
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import chaindiff as cd
from chaindiff._scene import load_scene

DESIGNED = Path(__file__).parent / "data" / "four_element_designed.yaml"


@pytest.fixture(scope="module")
def quintic_four():
    """The designed four-element quintic chain (c = 0.015 N s/mm, f_max/c = 17 mm/s)."""
    return load_scene(DESIGNED).chain


@pytest.fixture(scope="module")
def paper_poly():
    """The paper's quintic pair (configs/paper_two_element_poly.yaml)."""
    return load_scene(Path(__file__).parents[1] / "configs" / "paper_two_element_poly.yaml").chain


def radau_crossing(chain, speed, rtol=1e-10):
    """Extension from rest at `speed` mm/s to the first element at its eps_max: (winner
    1-based, time s), by scipy's Radau at `rtol` (atol rtol / 100 mm) with the exact
    Jacobian."""
    field = jax.jit(lambda y: chain.vector_field(0.0, y, speed))
    jac = jax.jit(jax.jacfwd(field))
    phase = jax.jit(lambda y: chain.phase_coordinates(y))  # the bistable parts' elongations
    e_max = np.asarray(chain.extrema().eps_max)
    events = []
    for i in range(chain.n):
        event = lambda t, y, i=i: e_max[i] - float(phase(y)[i])  # noqa: E731
        event.terminal, event.direction = True, -1
        events.append(event)
    sol = solve_ivp(
        lambda t, y: np.asarray(field(y)), (0.0, 1e7), np.zeros(chain.state_size), method="Radau",
        jac=lambda t, y: np.asarray(jac(y)), events=events, rtol=rtol, atol=rtol / 100,
    )  # fmt: skip
    fired = [i for i, t in enumerate(sol.t_events) if t.size]
    assert len(fired) == 1
    return fired[0] + 1, float(sol.t_events[fired[0]][0])


def test_slow_stages_are_solved_implicitly_and_agree_with_a_stiff_reference(quintic_four):
    """At 1e-4 and 3e-4 f_max/c the stage lasts hours of model time (4000 s and more):
    Tsit5 reaches its budget, Kvaerno5 answers. Its crossing time agrees with Radau's to
    1e-7 relative (the default rtol is 1e-11; the reference's own error is ~1e-9, and
    the event is located on the dense interpolant), with the same winner. A fast rate
    in the same sweep stays explicit."""
    f_max_over_c = float(np.min(quintic_four.extrema().f_max)) / float(np.min(quintic_four.damping))
    speeds = np.array([1e-4, 3e-4]) * f_max_over_c
    swept = cd.sweep(quintic_four, [*speeds, 30.0], "extend")
    assert swept.ok.all()
    np.testing.assert_array_equal(swept.implicit, [True, True, False])
    for k, v in enumerate(speeds):
        winner, t = radau_crossing(quintic_four, v)
        assert swept.element[k] == winner
        np.testing.assert_allclose(swept.time[k], t, rtol=1e-7)


def test_a_named_explicit_solver_keeps_its_limit(quintic_four):
    """The choice is chaindiff's only where the solver is "auto": a scene that names
    Tsit5 gets Tsit5, and its step budget is reported as such."""
    swept = cd.sweep(quintic_four, [0.0017], "extend", solver=cd.Solver(name="tsit5"))
    assert not swept.ok[0]
    assert "max_steps" in swept.reason[0]
    assert not swept.implicit[0]


def graded_chain(n):
    """n quintic elements, f_max rising from 0.30 N with growing gaps (the quasi-steady
    design rule), |f_min| = f_max, eps_max = 2 mm, eps_min = 6 mm, c = 0.015 N s/mm."""
    f = 0.30 + 0.02 * np.arange(n) + 0.004 * np.arange(n) ** 2
    return cd.Chain([cd.polynomial_with_extrema(2.0, fi, 6.0, -fi) for fi in f], 0.015)


def f_max_over_c(chain):
    return float(np.min(chain.extrema().f_max)) / float(np.min(chain.damping))


# N = 32: 26 s on 2 cores (N = 4 runs in the quick tier)
@pytest.mark.parametrize("n", [4, pytest.param(32, marks=pytest.mark.slow)])
def test_both_ends_of_the_rate_range_answer_for_four_and_thirty_two_elements(n):
    """|v| = 1e-4 and 1e4 f_max/c (the weakest element's f_max over the smallest
    damping): the slow end is stiff (solved implicitly), the fast end is a snap of
    the driven element in about eps_max / |v|. Winner and crossing time against Radau
    (rtol 1e-10) to 1e-7, as above."""
    chain = graded_chain(n)
    speeds = np.array([1e-4, 1e4]) * f_max_over_c(chain)
    swept = cd.sweep(chain, speeds, "extend")
    assert swept.ok.all(), swept.reason
    np.testing.assert_array_equal(swept.implicit, [True, False])
    for k, v in enumerate(speeds):
        winner, t = radau_crossing(chain, v)
        assert swept.element[k] == winner
        np.testing.assert_allclose(swept.time[k], t, rtol=1e-7)
    assert swept.element[1] == n  # the driven end snaps first when damping dominates


def test_a_slow_simulation_switches_to_the_implicit_solver(quintic_four):
    """`simulate` at 1e-4 f_max/c: a named Tsit5 stops at its step budget, the default
    re-solves the piece with Kvaerno5; its first transition is the stage's crossing
    (Radau, 1e-7 as above)."""
    v = 1e-4 * f_max_over_c(quintic_four)
    winner, t = radau_crossing(quintic_four, v)
    schedule = cd.Schedule.constant(v, 1.02 * t)
    with pytest.raises(cd.SolverError, match="max_steps"):
        cd.simulate(quintic_four, schedule, solver=cd.Solver(name="tsit5"), samples=11)
    sim = cd.simulate(quintic_four, schedule, samples=11)
    assert sim.transitions[0].element == winner and sim.transitions[0].before == "0"
    np.testing.assert_allclose(sim.transitions[0].time, t, rtol=1e-7)


@pytest.mark.slow  # 11 s on 2 cores (the other fallbacks run in the quick tier)
def test_an_event_root_find_defeated_by_stiff_steps_falls_back_too(paper_poly):
    """At rtol 1e-4 and 0.001 mm/s Tsit5 (with budget to spare) reaches the crossing,
    but its steps at the stability limit leave the event's root find unconverged
    (`nonlinear_max_steps_reached`); "auto" takes that as stiffness too, and
    Kvaerno5's crossing agrees with Radau's to the tolerance (3e-4: rtol 1e-4, with
    the event located on the interpolant)."""
    loose = dict(rtol=1e-4, atol=1e-6, max_steps=1_000_000)
    named = cd.sweep(paper_poly, [1e-3], solver=cd.Solver(name="tsit5", **loose), progress=False)
    assert named.result == ["nonlinear_max_steps_reached"]
    swept = cd.sweep(paper_poly, [1e-3], solver=cd.Solver(**loose), progress=False)
    assert swept.ok[0] and swept.implicit[0]
    winner, t = radau_crossing(paper_poly, 1e-3)
    assert swept.element[0] == winner
    np.testing.assert_allclose(swept.time[0], t, rtol=3e-4)


@pytest.mark.slow  # 14 s on 2 cores (the folding-spring hard cases run in the quick tier)
def test_folding_series_springs_at_both_ends_of_the_rate_range():
    """The paper's pair behind series springs below their spinodal stiffness (k_s =
    0.1 N/mm: both fold, each with an internal state and damping 1e-2 c), at 1e-4 and
    1e4 f_max/c, against Radau on the same state (1e-7, as above)."""
    laws = [cd.Trilinear(2.0, f, 6.0, -f) for f in (0.32936, 0.57969)]
    chain = cd.Chain([cd.Element(law, series_spring=0.1) for law in laws], 0.015)
    assert chain.fold_index == (0, 1)
    speeds = np.array([1e-4, 1e4]) * f_max_over_c(chain)
    swept = cd.sweep(chain, speeds, "extend")
    assert swept.ok.all(), swept.reason
    assert swept.implicit[0]
    for k, v in enumerate(speeds):
        winner, t = radau_crossing(chain, v)
        assert swept.element[k] == winner
        np.testing.assert_allclose(swept.time[k], t, rtol=1e-7)


def test_the_implicit_crossing_is_not_the_interpolants():
    """Kvaerno5's dense output is a cubic Hermite, and its steps on a slow stage last
    seconds: at 0.001 mm/s on the quintic pair the interpolated crossing was off by
    1.6e-9 relative at rtol 1e-10. The refined end (`_solve`: the solve again to the
    event's time, and a Newton step on the event) agrees with Radau at rtol 1e-12 to
    2e-10 (rtol 1e-10 with a factor two for the reference's and the event's errors)."""
    chain = load_scene(Path(__file__).parents[1] / "configs" / "paper_two_element_poly.yaml").chain
    solver = cd.Solver(name="kvaerno5", rtol=1e-10, atol=1e-12)
    swept = cd.sweep(chain, [1e-3], solver=solver, progress=False)
    winner, t = radau_crossing(chain, 1e-3, rtol=1e-12)
    assert swept.element[0] == winner
    np.testing.assert_allclose(swept.time[0], t, rtol=2e-10)


@pytest.mark.slow  # 15 s on 2 cores: a simulation that switches to Kvaerno5 (the switching test below runs in the quick tier)
def test_a_designed_pair_simulates_through_a_slow_relaxation():
    """Demo 1's designed pair extended at 0.05 mm/s (about 2e-3 f_max/c): element 1
    snaps, is pushed back into its spinodal region, and the chain relaxes for 190 s in
    which Kvaerno5's chord iteration failed every other step (max_steps). With Newton
    it answers; its states agree with Radau over the whole run (rtol 1e-10, exact
    Jacobian) to 1e-6 mm (a snap moves an element at up to 25 mm/s, so this is the
    snap times to 4e-8 s)."""
    chain = load_scene(Path(__file__).parent / "data" / "paper_pair_designed.yaml").chain
    sim = cd.simulate(chain, cd.Schedule.constant(0.05, 440.0), samples=201)
    assert sim.binary_states[:2] == ["00", "10"] and sim.states[-1] == "11"
    field = jax.jit(lambda y: chain.vector_field(0.0, y, 0.05))
    jac = jax.jit(jax.jacfwd(field))
    ref = solve_ivp(
        lambda t, y: np.asarray(field(y)), (0.0, 440.0), np.zeros(chain.state_size), method="Radau",
        jac=lambda t, y: np.asarray(jac(y)), rtol=1e-10, atol=1e-12, dense_output=True,
    )  # fmt: skip
    elongations = np.stack([np.asarray(chain.elongations(y)) for y in ref.sol(sim.times).T])
    np.testing.assert_allclose(sim.elongations, elongations, atol=1e-6)
