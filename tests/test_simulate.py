"""Simulation: event-located crossings against the closed form, the paper's slow and
fast cycles on either side of the critical rate, schedules, and solver failures."""

import numpy as np
import pytest
from conftest import PAPER_C, PAPER_F_MAX
from scipy.optimize import brentq

import chaindiff as cd


def closed_form_first_crossing(f1, f2, c, v, eps_max=2.0):
    """Time element 1 (the weaker one, below the critical rate) reaches eps_max,
    from the paper's Eq. (EOM2)."""
    k1, k2 = f1 / eps_max, f2 / eps_max
    k = k1 + k2

    def e1(t):
        return (k2 / k * t - c * k2 / k**2 * (1 - np.exp(-k * t / c))) * v - eps_max

    return brentq(e1, 1e-6, 10.0, xtol=1e-15, rtol=1e-15)


def test_a_stage_run_drives_at_its_rate_until_it_ends(trilinear_pair):
    """`stage_run` (the critical-rate figure's runs) holds its rate for its whole
    duration, so a slow stage still reaches the first crossing (at 2 mm/s about 1.6 s
    in: it once stopped the motor after 1 s), at the closed-form time."""
    from chaindiff._drive import stage_run

    v = 2.0
    run = stage_run(trilinear_pair, v)
    assert np.all(run.rates[:-1] == v)  # (the rate at the end itself is the motor stopped)
    first = run.transitions[0]
    assert (first.element, first.after) == (1, "s")
    assert abs(first.time - closed_form_first_crossing(*PAPER_F_MAX, PAPER_C, v)) < 1e-8


def test_first_crossing_is_located_by_the_event_at_the_closed_form_time(trilinear_pair):
    v = 20.0
    sim = cd.simulate(trilinear_pair, cd.Schedule.constant(v, 0.3))
    first = sim.transitions[0]
    assert (first.element, first.before, first.after, first.state) == (1, "0", "s", "s0")
    t_ref = closed_form_first_crossing(*PAPER_F_MAX, PAPER_C, v)
    assert abs(first.time - t_ref) < 1e-10
    # the recorded state at the event has element 1 exactly at its threshold
    k = np.flatnonzero(sim.times == first.time)[0]
    assert abs(sim.elongations[k, 0] - 2.0) < 1e-10


def test_slow_and_fast_cycles_lie_on_either_side_of_the_critical_rates(trilinear_pair):
    """Paper Fig. 3: at 24 mm/s (below both critical rates) element 1 snaps first both
    ways; at 29 mm/s (above both) element 2 does."""
    slow = cd.simulate(trilinear_pair, cd.Schedule.from_list([(0.0, 0.8, 24.0), (0.8, 1.6, -24.0)]))
    fast = cd.simulate(trilinear_pair, cd.Schedule.from_list([(0.0, 0.8, 29.0), (0.8, 1.6, -29.0)]))
    assert slow.binary_states == ["00", "10", "11", "01", "00"]
    assert fast.binary_states == ["00", "01", "11", "10", "00"]
    # every transition passes through the spinodal phase, one element at a time
    for sim in (slow, fast):
        for tr in sim.transitions:
            assert {tr.before, tr.after} in ({"0", "s"}, {"s", "1"})
        assert np.all(np.diff(sim.times) >= 0)
        np.testing.assert_allclose(sim.elongations.sum(axis=1)[-1], 0.0, atol=1e-9)


def test_schedule_holds_between_segments(trilinear_pair):
    sched = cd.Schedule.from_list([(0.0, 0.1, 20.0), (0.3, 0.4, 20.0)])
    sim = cd.simulate(trilinear_pair, sched, duration=0.5)
    length = sim.elongations.sum(axis=1)
    hold = (sim.times > 0.1) & (sim.times < 0.3)
    np.testing.assert_allclose(length[hold], 2.0, atol=1e-9)
    np.testing.assert_allclose(length[-1], 4.0, atol=1e-9)
    assert sim.times[-1] == pytest.approx(0.5)


@pytest.mark.parametrize(
    "rows,message",
    [
        ([(0.0, 0.0, 1.0)], "t_end must be greater"),
        ([(0.0, 1.0, 1.0), (0.5, 2.0, 1.0)], "must not overlap"),
        ([(-1.0, 1.0, 1.0)], "t_start must be >= 0"),
        ([(0.0, 1.0, float("nan"))], "finite"),
    ],
)
def test_bad_schedules_are_refused(rows, message):
    with pytest.raises(ValueError, match=message):
        cd.Schedule.from_list(rows)


def test_solver_failure_is_an_error_with_a_message(trilinear_pair):
    with pytest.raises(cd.SolverError, match="max_steps"):
        cd.simulate(trilinear_pair, cd.Schedule.constant(24.0, 0.5), solver=cd.Solver(max_steps=3))


def test_contraction_schedules_start_from_rest_in_phase1(trilinear_pair):
    sim = cd.simulate(trilinear_pair, cd.Schedule.constant(-24.0, 0.6))
    assert sim.states[0] == "11"
    np.testing.assert_allclose(sim.forces[0], 0.0, atol=1e-12)
    assert sim.binary_states[:2] == ["11", "01"]
