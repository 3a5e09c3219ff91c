"""Cycle plans and the atlas: every plan is proved by replay; unreachable orders say
which stage fails and why; the atlas counts only replayed cycles."""

import itertools
from math import factorial
from pathlib import Path

import numpy as np
import pytest
from conftest import linear_chain_critical_rate

import chaindiff as cd

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.fixture(scope="module")
def three():
    return cd.load_scene(CONFIGS / "three_element.yaml").chain


def test_plan_replays_the_requested_states(three):
    """The plan's schedule, replayed by another integrator (Dopri5 at rtol 1e-9, not the
    plan's Tsit5), visits the requested states in order."""
    plan = cd.plan_cycle(three, (3, 1, 2), (2, 3, 1))
    assert plan.states == ["000", "001", "101", "111", "101", "100", "000"]
    other = cd.simulate(three, plan.schedule, solver=cd.Solver(name="dopri5", rtol=1e-9, atol=1e-12))
    assert other.binary_states == plan.states
    assert [s.element for s in plan.stages] == [3, 1, 2, 2, 3, 1]
    for stage in plan.stages:
        lo, hi = sorted(abs(r) for r in stage.rates)
        assert lo < abs(stage.rate) < hi  # inside the stage's interval
        assert np.sign(stage.rate) == stage.direction
    seg = plan.schedule.segments
    assert seg[0].t_start == 0.0
    assert all(a.t_end == b.t_start for a, b in zip(seg, seg[1:]))  # switched as each stage ends


def test_each_stage_starts_from_the_dynamic_handoff(three):
    """Stage 2's interval differs from the interval computed from rest in state 001:
    the chain is still moving when the rate switches."""
    plan_motor = (1.0, 100.0)  # the default, named: the rest reference uses it too
    plan = cd.plan_cycle(three, (3, 1, 2), motor=plan_motor)
    stage2 = plan.stages[1]
    t = stage2.t_start
    k = np.searchsorted(plan.replay.times, t)
    moving = np.abs(np.diff(plan.replay.elongations[k - 2 : k], axis=0)).max()
    assert moving > 1e-6
    # From rest in 001 (elements 1, 2 at e = 0, element 3 at the zero of its phase-1
    # branch) element 1 wins up to its critical rate with element 2; the plan's stage 2
    # (element 1 too) ends its interval elsewhere. Measured: 1.07e-6 relative apart;
    # asserted > 1e-9, a thousand times the root's x tolerance (1e-12 of v) and far
    # above the 1.8e-12 each edge is measured to against the reference below.
    rest = cd.critical_rates(three, "extend", initial=three.rest_state(phase1=[False, False, True]), rates=plan_motor)
    assert rest.initial_state == "001"
    (edge,) = [iv.rates[1] for iv in rest.intervals if iv.element == stage2.element]
    assert stage2.element == 1 and stage2.rates[0] == plan_motor[0]  # the upper edge is the critical rate
    assert abs(stage2.rates[1] - edge) > 1e-9 * edge
    # Both edges against a reference without chaindiff: until element 1 or 2 reaches
    # eps_max every element is on a linear branch (1, 2 on phase 0, 3 on phase 1 with
    # k1 = k0, zero force at e = 8 mm), so e - (0, 0, 8) follows e' = A e + b v from
    # the handoff (the replay's state at the switch) or from rest (zero), and the edge
    # is the rate where elements 1 and 2 tie (`linear_chain_critical_rate`).
    # Measured: 1.8e-12 (handoff) and 1.6e-12 (rest) relative; asserted 1e-10, as for
    # the N-element critical rates in test_critical.
    assert plan.replay.times[k] == t
    shift = np.array([0.0, 0.0, 8.0])
    k0 = [f / 2.0 for f in (0.30, 0.33, 0.42)]  # configs/three_element.yaml: f_max / eps_max, c = 0.015
    bracket = (edge * (1 - 1e-3), edge * (1 + 1e-3))
    for e0, want in ((np.asarray(plan.replay.elongations[k]) - shift, stage2.rates[1]), (np.zeros(3), edge)):
        np.testing.assert_allclose(want, linear_chain_critical_rate(k0, [2.0] * 3, 0.015, 0, bracket, e0), rtol=1e-10)


def test_unreachable_order_names_the_stage_and_why():
    pair = cd.load_scene(CONFIGS / "paper_two_element.yaml").chain
    with pytest.raises(
        cd.PlanError, match=r"stage 1 \(extend, element 2\): element 2 never snaps first from 00 for \|v\| in \[1, 20\]"
    ):
        cd.plan_cycle(pair, (2, 1), motor=(1.0, 20.0))
    with pytest.raises(cd.ChainDiffError, match="permutation"):
        cd.plan_cycle(pair, (1, 1))


def test_atlas_of_three_elements(three):
    """The scene is tuned by the quasi-steady rule (docs/model.md) so that every one of
    the (3!)^2 cycles is achievable in its motor range; three of them, replayed by
    another integrator (Dopri5 at rtol 1e-9), visit their states."""
    result = cd.atlas(three)
    assert result.cycles_total == factorial(3) ** 2 == len(result.cycles)
    assert len(result.achievable) == factorial(3) ** 2
    dopri = cd.Solver(name="dopri5", rtol=1e-9, atol=1e-12)
    for cycle in result.achievable[::17]:
        assert cd.simulate(three, cycle.plan.schedule, solver=dopri).binary_states == cycle.plan.states
    doc = result.to_dict()
    assert doc["cycles_achievable"] == 36 and doc["narrowest_interval"]["width"] > 1.0


def test_atlas_with_a_narrow_motor_counts_fewer_cycles(three):
    """At 1-8 mm/s some stages end, at their interval's middle rate, with another
    element still out of its phase when the winner has entered its new one (a
    cascade, `CascadeError`). Those stages are driven at another rate of the interval
    (`RATE_POINTS`) where one can be found, and each cycle counted so is proved by its
    replay (`simulate` under the schedule alone). Walked stage by stage (`StageRunner`,
    unbatched), the middle rate of such a stage cascades and `run` picks the rate the
    batched atlas holds. Measured: 9 of 36 cycles, 4 with the middle rates only."""
    from chaindiff._complete import choose_rate
    from chaindiff._plan import CascadeError, StageRunner, verify
    from chaindiff._start import Handoff

    motor = (1.0, 8.0)
    result = cd.atlas(three, motor=motor)
    doc = result.to_dict()
    assert 0 < doc["cycles_achievable"] < 36
    failed = [c for c in result.cycles if not c.verified]
    assert all("never snaps first" in c.reason or "replay" in c.reason or "changed phase" in c.reason for c in failed)

    def off_middle(stage):
        return abs(stage.rate / (stage.direction * choose_rate(sorted(abs(r) for r in stage.rates))) - 1) > 1e-9

    moved = [c for c in result.cycles if c.verified and any(off_middle(s) for s in c.plan.stages)]
    assert moved  # some cycles are counted only thanks to another rate of an interval
    stages = moved[0].plan.stages
    assert verify(three, list(stages), cd.Solver()).states == moved[0].plan.states
    runner = StageRunner(three, motor)
    handoff, t = Handoff(three.rest_state(), (0,) * three.n), 0.0
    for stage in stages:
        interval = tuple(sorted(abs(r) for r in stage.rates))
        if off_middle(stage):
            with pytest.raises(CascadeError, match="changed phase too"):
                runner.run_at(handoff, t, stage.element, stage.direction, interval, 0.5)
        handoff, again = runner.run(handoff, t, stage.element, stage.direction, interval)
        np.testing.assert_allclose(again.rate, stage.rate, rtol=1e-12)
        assert again.next_state == stage.next_state
        t = again.t_end


def node_by_node_atlas(chain, motor):
    """The atlas as it was computed before the levels were batched (the reference): a
    depth-first walk, one winning-interval search (`StageRunner.options`) and one stage
    solve (`StageRunner.run_ahead`, looking one stage ahead) per node, and every cycle found replayed on its own by
    `simulate` (`verify`). {(extend, contract): stages or the reason it fails}."""
    from chaindiff._plan import StageRunner, verify
    from chaindiff._stage import CONTRACT, EXTEND
    from chaindiff._start import Handoff

    runner, n = StageRunner(chain, motor), chain.n

    def walk(start, t, left, direction, prefix=(), stages=(), options=None):
        if not left:
            return {prefix: (list(stages), start)}
        out, options = {}, options or runner.options(start, direction)
        for element in left:
            rest = tuple(e for e in left if e != element)
            interval, reason = options[element]
            try:
                if interval is None:
                    number = len(stages) + 1 + (0 if direction == EXTEND else n)
                    raise cd.PlanError(f"stage {number} ({cd.Direction(direction)}, element {element}): {reason}")
                nxt, stage, ahead = runner.run_ahead(start, t, element, direction, interval, rest)
            except cd.PlanError as err:
                out.update({prefix + (element,) + tail: str(err) for tail in itertools.permutations(rest)})
                continue
            out.update(walk(nxt, stage.t_end, rest, direction, prefix + (element,), stages + (stage,), ahead))
        return out

    cycles = {}
    for extend, found in walk(Handoff(chain.rest_state(), [0] * n), 0.0, tuple(range(1, n + 1)), EXTEND).items():
        if isinstance(found, str):
            cycles.update({(extend, c): found for c in itertools.permutations(range(1, n + 1))})
            continue
        stages, handoff = found
        for contract, more in walk(handoff, stages[-1].t_end, tuple(range(1, n + 1)), CONTRACT).items():
            try:
                cycles[extend, contract] = (
                    more if isinstance(more, str) else verify(chain, stages + more[0], cd.Solver()).stages
                )
            except cd.PlanError as err:
                cycles[extend, contract] = str(err)
    return cycles


@pytest.mark.parametrize("motor", [(1.0, 100.0), (1.0, 8.0)])
def test_the_atlas_a_level_at_a_time_equals_the_atlas_node_by_node(three, motor):
    """The atlas's trees explored a level at a time, and its cycles replayed in batches
    (`_tree`, `_replay`), against the walk node by node with one replay per cycle: the
    same cycles achievable, each stage with the same element and, to 1e-9 relative, the
    same rates (the batches vectorise the same arithmetic differently: stage end times
    come out 1e-13 to 1e-10 s apart, within the event location's tolerance; measured
    up to 1e-12 here and 5.6e-10 on configs/four_element.yaml, against critical rates
    accurate to about 1e-8, docs/accuracy.md), and the failed cycles with the same
    reasons, word for word (their numbers are printed to 4 digits)."""
    reference = node_by_node_atlas(three, motor)
    atlas = cd.atlas(three, motor=motor)
    assert len(atlas.cycles) == len(reference) == 36
    for cycle in atlas.cycles:
        want = reference[cycle.extend, cycle.contract]
        assert cycle.verified == (not isinstance(want, str))
        if not cycle.verified:
            assert cycle.reason == want
            continue
        assert [s.element for s in cycle.plan.stages] == [s.element for s in want]
        got = np.array([[*s.rates, s.rate] for s in cycle.plan.stages])
        np.testing.assert_allclose(got, np.array([[*s.rates, s.rate] for s in want]), rtol=1e-9)
    assert 0 < len(atlas.achievable) <= 36


@pytest.mark.slow  # 80 s on 2 cores: the node-by-node walk of 576 cycles
def test_the_four_element_atlas_a_level_at_a_time_equals_the_atlas_node_by_node():
    four = cd.load_scene(CONFIGS / "four_element.yaml").chain
    reference = node_by_node_atlas(four, (1.0, 100.0))
    atlas = cd.atlas(four)
    assert sum(not isinstance(v, str) for v in reference.values()) == len(atlas.achievable) == 576
    for cycle in atlas.achievable:
        want = reference[cycle.extend, cycle.contract]
        assert [s.element for s in cycle.plan.stages] == [s.element for s in want]
        got = np.array([[*s.rates, s.rate] for s in cycle.plan.stages])
        np.testing.assert_allclose(got, np.array([[*s.rates, s.rate] for s in want]), rtol=1e-9)


def test_an_atlas_whose_stages_never_change_winner_equals_the_walk_node_by_node(quintic_pair):
    # Below the pair's critical rates (25.6 / -26.3 mm/s) element 1 wins every stage
    # from 00 and from 11: no level has a change of winner to refine.
    reference = node_by_node_atlas(quintic_pair, (5.0, 20.0))
    atlas = cd.atlas(quintic_pair, motor=(5.0, 20.0))
    assert [c.verified for c in atlas.cycles] == [
        not isinstance(reference[c.extend, c.contract], str) for c in atlas.cycles
    ]
    assert [c.extend + c.contract for c in atlas.achievable] == [(1, 2, 1, 2)]
    assert all(c.reason == reference[c.extend, c.contract] for c in atlas.cycles if not c.verified)


FIVE = Path(__file__).resolve().parent / "data" / "five_element_designed.yaml"  # demo 4's output


@pytest.mark.slow  # five-element stages and searches compile: ~30 s on 2 cores
def test_a_plan_looks_one_stage_ahead_for_a_rate_from_which_the_next_element_can_win():
    """Demo 4's chain, 3,4,5,2,1 / 1,2,3,4,5 at 5-120 mm/s: at the middle of element 5's
    interval from 00110 (70.7 mm/s) the handoff leaves element 2 no rate at which it
    snaps first from 00111 (element 1 wins over all of 5-120 mm/s: measured). The plan
    runs stage 3 at the next rate of the interval from whose handoff both remaining
    elements can win (`run_ahead`), and the schedule replays."""
    from chaindiff._complete import choose_rate
    from chaindiff._plan import StageRunner
    from chaindiff._start import Handoff

    chain, motor = cd.load_scene(FIVE).chain, (5.0, 120.0)
    plan = cd.plan_cycle(chain, (3, 4, 5, 2, 1), (1, 2, 3, 4, 5), motor=motor)
    assert plan.states[:6] == ["00000", "00100", "00110", "00111", "01111", "11111"]
    third = plan.stages[2]
    interval = tuple(abs(r) for r in third.rates)
    assert abs(third.rate / choose_rate(interval) - 1) > 1e-3  # not the middle
    assert interval[0] < third.rate < interval[1]

    runner = StageRunner(chain, motor)  # the same stages without looking ahead
    handoff, t = Handoff(chain.rest_state(), (0,) * 5), 0.0
    for stage in plan.stages[:3]:
        handoff, again = runner.run(handoff, t, stage.element, +1, tuple(abs(r) for r in stage.rates))
        t = again.t_end
    np.testing.assert_allclose(again.rate, choose_rate(interval), rtol=1e-12)
    assert runner.options(handoff, +1)[2][0] is None  # element 2 never snaps first from there
