"""Batched replays (`_replay.replay_states`, `_plan.verify_all`) visit the states that
`simulate` visits, schedule for schedule, and judge plans as `verify` does."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import chaindiff as cd
from chaindiff._plan import PlanError, verify, verify_all
from chaindiff._replay import replay_states

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.fixture(scope="module")
def three():
    return cd.load_scene(CONFIGS / "three_element.yaml").chain


@pytest.fixture(scope="module")
def stage_lists(three):
    """Four planned cycles and the same four with their first two rates swapped: the
    first replay their states, most of the others are driven elsewhere."""
    orders = [((1, 2, 3), (1, 2, 3)), ((3, 2, 1), (2, 3, 1)), ((2, 3, 1), (3, 1, 2)), ((1, 3, 2), (2, 1, 3))]
    planned = [cd.plan_cycle(three, e, c, motor=(1.0, 100.0)).stages for e, c in orders]
    swapped = []
    for stages in planned:
        first, second = stages[0], stages[1]
        swapped.append(
            [dataclasses.replace(first, rate=second.rate), dataclasses.replace(second, rate=first.rate), *stages[2:]]
        )
    return planned + swapped


def test_batched_replays_visit_the_states_simulate_visits(three, stage_lists):
    # Every phase change, in order, as `simulate` (one compiled call per piece and
    # phase change, the diffrax path with saved times) finds it, on plans that replay
    # and on schedules driven off their plan alike.
    schedules, durations, expected = [], [], []
    for stages in stage_lists:
        schedule = cd.Schedule(tuple(cd.Segment(s.t_start, s.t_end, s.rate) for s in stages))
        duration = schedule.end + 20 * three.relaxation_time()
        schedules.append(schedule)
        durations.append(duration)
        expected.append(cd.simulate(three, schedule, initial=np.zeros(3), duration=duration).states)
    visited = replay_states(three, schedules, durations)
    assert visited == expected
    assert sum(v != e for v, e in zip(expected[:4], expected[4:])) >= 2  # the swaps drive other paths


def test_verify_all_judges_plans_as_verify_does(three, stage_lists, monkeypatch):
    # The same plans, the same errors (word for word); a plan the batched replay cannot
    # answer (here: none can) is replayed by `verify`, time response and all.
    import chaindiff._plan as plan_module

    def one_by_one(stages):
        try:
            return verify(three, stages, cd.Solver())
        except PlanError as err:
            return err

    expected = [one_by_one(stages) for stages in stage_lists]
    batched = verify_all(three, stage_lists, cd.Solver())
    assert any(isinstance(x, PlanError) for x in expected) and any(isinstance(x, cd.Plan) for x in expected)
    for got, want in zip(batched, expected):
        assert type(got) is type(want)
        if isinstance(want, PlanError):
            assert str(got) == str(want)
        else:
            assert got.states == want.states and got.schedule == want.schedule and got.replay is None
    monkeypatch.setattr(
        plan_module, "replay_states", lambda chain, schedules, durations, solver: [None] * len(schedules)
    )
    fallen_back = verify_all(three, stage_lists[:1], cd.Solver())
    assert fallen_back[0].replay is not None and fallen_back[0].states == expected[0].states
