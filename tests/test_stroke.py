"""The stroke a cycle needs: the motor's travel, cycles that run until the chain is
back in its start state however far below zero length that takes, and a motor whose
stroke ends first (docs/model.md, "Cycles and the stroke")."""

from pathlib import Path

import numpy as np
from conftest import PAPER_C, PAPER_F_MAX, PAPER_F_MIN, paper_pair

import chaindiff as cd


def test_the_travel_of_a_schedule_is_the_integral_of_its_rate():
    """Piecewise-constant rates: the travel at each switch by hand; with a motor ramp of
    0.2 s, the rate from +10 to -20 mm/s passes through zero 1/15 s into the ramp, where
    the travel turns: 9 + 10 / 2 * (1/15) mm (the area of a triangle)."""
    schedule = cd.Schedule.from_list([(0, 1, 10.0), (1, 2, -20.0), (2.5, 3, 5.0)])
    times, travel = schedule.travel()
    np.testing.assert_allclose(times, [0, 1, 2, 2.5, 3])
    np.testing.assert_allclose(travel, [0, 10, -10, -10, -7.5])
    assert schedule.stroke(start=2.0) == (-8.0, 12.0)
    lo, hi = schedule.with_ramp(0.2).stroke()
    np.testing.assert_allclose(hi, 9 + 10 / 2 / 15, rtol=1e-12)
    np.testing.assert_allclose(lo, -10.0, rtol=1e-12)


FIVE = Path(__file__).resolve().parent / "data" / "five_element_designed.yaml"  # demo 4's output


def test_a_cycle_runs_below_zero_length_until_the_chain_is_back_in_its_start_state():
    """Demo 4's designed chain at 7 mm/s: element 5 snaps back only when it carries its
    f_min = -1.32 N, which compresses every closed element: a schedule that contracts
    back to zero length ends in 00001 and says so; the complete cycle goes on to 00000,
    with the motor below zero length (measured: L down to -9.69 mm, element 1 at
    -6.86 mm). Its stroke is the range of lengths it visited. With a stroke ending at
    L = -5 mm the cycle stops there in 00001, and says which element did not snap back,
    what force it needs, and where the motor stopped."""
    chain = cd.load_scene(FIVE).chain
    sim = cd.cycle(chain, 7.0)
    assert sim.binary_states[0] == sim.binary_states[-1] == "00000" and "11111" in sim.binary_states
    assert sim.note == ""
    lo, hi = sim.stroke
    assert (lo, hi) == (sim.lengths.min(), sim.lengths.max())
    assert lo < -5.0 and sim.phase_coordinates[:, 0].min() < -5.0
    t = hi / 7.0  # the old rule: back to zero length, then stop
    short = cd.simulate(chain, cd.Schedule.from_list([(0.0, t, 7.0), (t, 2 * t, -7.0)]))
    assert short.binary_states[-1] == "00001"
    assert short.note.startswith("the cycle did not return to its start state 00000: it ended in 00001")
    assert "element 5 is in phase 1: it snaps back to phase 0 when it carries f_min = -1.321 N" in short.note
    bounded = cd.Chain([chain.law(i) for i in range(5)], chain.damping, stroke=(-5.0, 60.0))
    cut = cd.cycle(bounded, 7.0)
    assert cut.binary_states[-1] == "00001"
    np.testing.assert_allclose(cut.stroke[0], -5.0, atol=1e-9)
    assert "did not reach 00000" in cut.note and "element 5 is in phase 1" in cut.note
    assert "the motor reached the lower end of its stroke [-5, 60] mm" in cut.note


def paper_pair_with_stroke(stroke):
    laws = [cd.Trilinear(2.0, PAPER_F_MAX[i], 6.0, PAPER_F_MIN[i]) for i in range(2)]
    return cd.Chain(laws, PAPER_C, stroke=stroke)


def test_a_stage_that_needs_more_travel_than_the_stroke_is_not_achievable():
    """Extending from rest, element 1 reaches eps_max = 2 mm when element 2 carries
    f_max,1 too, at e_2 = 2 f_max,1 / f_max,2 = 1.14 mm (quasi-static): a stroke ending
    at 2.5 mm is too short at a slow rate; the sweep says so for that rate, with the
    stroke, and answers at a fast one (element 2 first: e_1 < 0.5 mm when it snaps)."""
    chain = paper_pair_with_stroke((-5.0, 2.5))
    result = cd.sweep(chain, [1.0, 200.0], "extend")
    assert result.ok.tolist() == [False, True]
    assert result.result[0] == "stroke_ended"
    assert "upper end of its stroke [-5, 2.5] mm" in result.reason[0]
    assert result.element[1] == 2


def test_a_cycle_schedule_that_does_not_return_says_why(trilinear_pair):
    """A schedule that extends and contracts is a cycle: where it stops short of the
    start state, the simulation says so, with each element still out and its force."""
    sim = cd.simulate(trilinear_pair, cd.Schedule.from_list([(0.0, 0.8, 24.0), (0.8, 1.2, -24.0)]))
    assert sim.binary_states[-1] != "00"
    assert sim.note.startswith("the cycle did not return to its start state 00")
    assert sim.to_dict()["note"] == sim.note
    assert sim.to_dict()["stroke"] == list(sim.stroke)


def test_a_plans_stroke_is_its_replays():
    """`Plan.stroke`, from the schedule alone, equals the replay's range of lengths."""
    chain = paper_pair()
    plan = cd.plan_cycle(chain, (1, 2), (2, 1), motor=(10.0, 60.0))
    np.testing.assert_allclose(plan.stroke, plan.replay.stroke, atol=1e-8)
    assert plan.stroke[0] == 0.0 and plan.stroke[1] > 8.0  # from rest; both open: beyond 2 eps_min


def test_the_atlas_reports_each_cycles_stroke_and_the_largest():
    """Each achievable cycle of the pair's atlas needs the travel its own plan needs
    (`plan_cycle` chooses the same rates: to 1e-9 mm), and the atlas's range is the
    envelope of them all."""
    chain = paper_pair()
    result = cd.atlas(chain, (10.0, 60.0))
    doc = result.to_dict()
    cycles = [c for c in doc["cycles"] if c["verified"]]
    assert len(cycles) == 4
    for c in cycles:
        plan = cd.plan_cycle(chain, c["extend"], c["contract"], motor=(10.0, 60.0))
        np.testing.assert_allclose(c["stroke"], plan.stroke, atol=1e-9)
    lows, highs = zip(*(c["stroke"] for c in cycles))
    assert doc["stroke"]["range"] == [min(lows), max(highs)]
    widths = [c["stroke"][1] - c["stroke"][0] for c in cycles]
    assert doc["stroke"]["widest"]["stroke"][1] - doc["stroke"]["widest"]["stroke"][0] == max(widths)
