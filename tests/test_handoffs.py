"""Stages from moving handoffs for a design's loss (`chaindiff._design._handoffs`): the
narrowest stages of an atlas, replayed to the state they start from, and how a design
problem, its state and its checkpoints take them."""

import dataclasses
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import three_quintic_cycles

import chaindiff as cd
from chaindiff._design import DesignProblem, DesignState
from chaindiff._design._goals import CycleStage
from chaindiff._design._handoffs import (
    SAME,
    _paths,
    failing_handoffs,
    handoff_stages,
    narrowest_handoffs,
    replayed_handoff,
)
from chaindiff._design._state import NONE, load, save, saved_handoffs
from chaindiff._start import state_string

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.fixture(scope="module")
def three():
    return cd.load_scene(CONFIGS / "three_element.yaml").chain


@pytest.fixture(scope="module")
def three_atlas(three):
    return cd.atlas(three)


def test_a_replayed_handoff_is_where_the_atlas_stage_starts(three, three_atlas):
    """Replaying a cycle's stages before one of its stages at the plan's rates leads to
    the handoff that stage starts from: the chain is in the stage's binary state there,
    and an independent search from those elongations (`critical_rates`: its own sweep
    and root refinement, not the atlas's batched tree) finds the same winning interval
    for the stage's element, to 1e-6 relative (both refine their roots to about 1e-9)."""
    narrow = narrowest_handoffs(three_atlas, 4)
    assert len(narrow) == 4
    widths = [w for w, _, _ in narrow]
    assert widths == sorted(widths)
    every = [abs(s.rates[1] - s.rates[0]) for c in three_atlas.achievable for s in c.plan.stages[1:]]
    assert widths[0] == min(every)  # the narrowest stage from a moving handoff comes first
    for _, before, stage in narrow:
        e = replayed_handoff(three, before)
        assert state_string(np.asarray(three.phases(three.state_from_elongations(jnp.asarray(e))))) == stage.state
        found = cd.critical_rates(three, stage.direction, e, rates=three_atlas.motor)
        (rates,) = [iv.rates for iv in found.intervals if iv.element == stage.element]
        np.testing.assert_allclose(rates, stage.rates, rtol=1e-6)
    stages = handoff_stages(three, three_atlas, 4)
    assert len(stages) == 4 and stages[0].path == tuple(s.element for s in narrow[0][1])  # no stage fails here
    for s in stages:
        e = np.asarray(s.initial)
        assert state_string(np.asarray(three.phases(three.state_from_elongations(jnp.asarray(e))))) == s.state
        want = "0" if s.direction > 0 else "1"
        assert s.candidates == tuple(i for i, b in enumerate(s.state) if b == want) and len(s.candidates) >= 2
        assert s.direction == (1 if len(s.path) < 3 else -1)
    # the stages of a round before are replayed on this atlas: the same chain, the same handoffs
    again = handoff_stages(three, three_atlas, 4, before=tuple(stages))
    assert [s.path for s in again[:4]] == [s.path for s in stages] and 4 < len(again) <= 8
    np.testing.assert_allclose([s.initial for s in again[:4]], [s.initial for s in stages], rtol=0, atol=1e-12)


def test_the_handoffs_where_stages_fail_are_found(three):
    """At 1-8 mm/s most cycles of three_element.yaml fail (9 of 36 achievable,
    tests/test_plan.py): each failing handoff's path begins some achievable cycle, and
    some failed cycle goes on from it with an element that no achievable cycle takes
    there."""
    narrow = cd.atlas(three, motor=(1.0, 8.0))
    failing = failing_handoffs(narrow)
    assert failing
    begins = {tuple(c.extend + c.contract)[:k] for c in narrow.achievable for k in range(1, 6)}
    for path in failing:
        assert path in begins
        nexts = {
            tuple(c.extend + c.contract)[len(path)]
            for c in narrow.cycles
            if tuple(c.extend + c.contract)[: len(path)] == path
        }
        taken = {
            tuple(c.extend + c.contract)[len(path)]
            for c in narrow.achievable
            if tuple(c.extend + c.contract)[: len(path)] == path
        }
        assert nexts - taken
    # every failing handoff is a stage, or within SAME of one (the full extensions in
    # different orders end in nearly the same 111)
    stages = handoff_stages(three, narrow, len(failing))
    taken = [s.path for s in stages if s.path in failing]  # first, in failing's order; then the narrowest
    assert taken and [s.path for s in stages[: len(taken)]] == taken == [p for p in failing if p in taken]
    paths = _paths(narrow)
    for path in failing:
        e = replayed_handoff(three, paths[path][: len(path)])
        assert min(np.max(np.abs(e - np.asarray(s.initial))) for s in stages) < SAME


def test_a_problem_takes_handoff_stages_after_the_rest_stages_and_a_state_grows_into_it(tmp_path):
    scene = three_quintic_cycles()
    base = DesignProblem(scene.chain, scene.design, scene.solver)
    extra = (CycleStage(+1, (0.8, 7.1, 0.5), (0, 2), "010"), CycleStage(-1, (6.9, 7.2, 0.9), (0, 1), "110"))
    grown = DesignProblem(scene.chain, scene.design, scene.solver, extra, rounds=1)
    assert grown.stages == base.stages + extra and grown.handoffs == extra
    assert len(grown.pairs) == len(base.pairs) + 2  # one pair for each two-candidate stage
    assert grown.pairs.labels[: len(base.pairs)] == base.pairs.labels
    np.testing.assert_array_equal(grown.pairs.members.initial[-2:], [extra[0].initial, extra[1].initial])

    state = DesignState.init(base)
    state = dataclasses.replace(state, roots=jnp.arange(len(base.pairs), dtype=float))
    bigger = state.for_problem(grown)
    np.testing.assert_array_equal(bigger.roots[: len(base.pairs)], state.roots)
    assert np.all(np.isnan(bigger.roots[-2:])) and np.all(bigger.status[-2:] == NONE)
    assert bigger.anchor.shape == (len(grown.pairs), 2)
    with pytest.raises(cd.ChainDiffError, match="more pairs"):
        bigger.for_problem(base)

    # a checkpoint names its stages from moving handoffs, and resumes only the problem with them
    path = tmp_path / "run.checkpoint.json"
    save(path, grown, bigger)
    assert saved_handoffs(path) == (extra, 1)
    np.testing.assert_array_equal(load(path, grown).roots, bigger.roots)
    with pytest.raises(cd.ChainDiffError, match="moving handoffs"):
        load(path, base)
    with pytest.raises(cd.ChainDiffError, match="whole-cycle"):
        DesignProblem(scene.chain, dataclasses.replace(scene.design, cycles=False, targets=()), scene.solver, extra)


@pytest.mark.slow  # about 3 min on 2 cores: compiles the whole-cycle step twice (without and with the handoff stages)
def test_a_design_round_adds_the_atlas_stages_from_moving_handoffs_and_resumes(tmp_path):
    """`design.handoffs`: after the loop's steps, the atlas of the designed chain falls
    short of an interval asked wider than the motor range allows (8 mm/s), so its
    narrowest stages from moving handoffs join the loss and the loop goes on; the
    verification's atlas is the last round's. Resumed from the finished checkpoint,
    the run rebuilds the same problem (its stages from the checkpoint) and ends where
    it ended."""
    from chaindiff._design import design

    scene = three_quintic_cycles(
        min_interval=8.0,
        optimizer="lbfgs",
        learning_rate=0.1,
        handoffs={"rounds": 1, "stages": 2, "steps": 2},
    )
    checkpoint = tmp_path / "run.checkpoint.json"
    result = design(scene.chain, scene.design, scene.solver, checkpoint)
    stages, rounds = saved_handoffs(checkpoint)  # the last round's problem
    assert rounds == 1 and 1 <= len(stages) <= 2
    last = load(checkpoint, DesignProblem(scene.chain, scene.design, scene.solver, stages, rounds))
    assert last.steps_taken == 4 and len(last.history) == 4
    # the result is the round whose atlas was best (the last, unless it made it worse)
    assert result.problem.rounds in (0, 1) and result.steps == (4 if result.problem.rounds else 2)
    assert result.verification["atlas"]["met"] is False  # 8 mm/s is not reachable here
    doc = result.to_dict()
    assert doc["handoffs"]["rounds"] == result.problem.rounds
    assert len(doc["handoffs"]["stages"]) == len(result.problem.handoffs)
    again = design(scene.chain, scene.design, scene.solver, checkpoint, resume=True)
    assert again.problem.handoffs == stages and again.steps == 4  # the rounds are done: no step, no round
    np.testing.assert_array_equal(np.asarray(again.state.u), np.asarray(last.u))
