"""Rest handoffs (`_rest`) and the rest atlas's graph (`_rest_atlas`)."""

import itertools
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import chaindiff as cd
from chaindiff._plan import StageRunner
from chaindiff._rest import TOL, RestEdge, plan_rest_cycle, rest_edge, rest_length, rest_start
from chaindiff._rest_atlas import RestAtlas, binary_states, rest_atlas
from chaindiff._start import next_state

EXTEND, CONTRACT = 1, -1


def _graph(n: int, seed: int) -> RestAtlas:
    """A rest atlas on made-up edges: each stage achievable with probability 0.7, its
    interval of random width."""
    rng = np.random.default_rng(seed)
    edges = {}
    for d in (EXTEND, CONTRACT):
        want = "0" if d == EXTEND else "1"
        for state in binary_states(n):
            for j in range(n):
                if state[j] != want:
                    continue
                ok = rng.random() < 0.7
                lo = float(rng.uniform(1, 50))
                interval = (lo, lo + float(rng.uniform(0.5, 20)))
                edges[(state, d, j + 1)] = RestEdge(state, d, j + 1, interval, d * lo if ok else None, 1.0)
    return RestAtlas(n, (1.0, 100.0), edges)


def _orders(graph: RestAtlas, d: int) -> list[tuple[int, ...]]:
    """Every order whose stages are all achievable, listed one by one."""
    out = []
    for order in itertools.permutations(range(1, graph.n + 1)):
        state, ok = ("0" if d == EXTEND else "1") * graph.n, True
        for element in order:
            edge = graph.edges[(state, d, element)]
            ok = ok and edge.achievable
            state = edge.next_state
        if ok:
            out.append(order)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_count_by_dynamic_programming_is_the_count_of_listed_paths(seed):
    graph = _graph(5, seed)
    ext, con = _orders(graph, EXTEND), _orders(graph, CONTRACT)
    assert graph.extension_orders == len(ext) and graph.contraction_orders == len(con)
    assert graph.cycles_achievable == len(ext) * len(con)
    # the narrowest stage: over the stages of the listed cycles
    on = set()
    for d, orders in ((EXTEND, ext), (CONTRACT, con)):
        for order in orders if ext and con else []:
            state = ("0" if d == EXTEND else "1") * graph.n
            for element in order:
                on.add((state, d, element))
                state = next_state(state, element - 1, d)
    assert {(e.state, e.direction, e.element) for e in graph.on_cycles()} == on
    if on:
        assert graph.narrowest.width == min(graph.edges[k].width for k in on)


def test_drawn_cycles_are_achievable_and_uniform():
    graph = _graph(4, 5)
    ext = _orders(graph, EXTEND)
    assert len(ext) >= 4
    drawn = graph.draw(4000, seed=1)
    counts = Counter(e for e, _ in drawn)
    assert set(counts) <= set(ext)
    assert all(c in _orders(graph, CONTRACT) for _, c in drawn[:50])
    # uniform over the achievable extension orders: each count within 5 standard
    # deviations of 4000 / m (binomial); a draw weighted by edges, not paths, is not
    m = len(ext)
    sigma = (4000 * (1 / m) * (1 - 1 / m)) ** 0.5
    assert all(abs(counts[o] - 4000 / m) < 5 * sigma for o in ext)


@pytest.fixture(scope="module")
def three():
    return cd.load_scene("configs/three_element.yaml")


def test_a_rest_handoff_leaves_the_chain_at_rest_at_zero_force(three):
    chain = three.chain
    plan = plan_rest_cycle(chain, (2, 1, 3), (3, 1, 2), three.motor, three.solver)
    assert plan.handoff == "rest" and plan.states == ["000", "010", "110", "111", "110", "010", "000"]
    assert 0 < plan.handoff_time < plan.duration
    for stage in plan.stages[1:]:
        # the replay, run to where the stage starts: every element at the zero of its
        # branch in the stage's state. A node at speed below TOL (mm/s) relaxes by about
        # TOL times the relaxation time (0.1 s here), so 1e-3 mm is a generous bound
        run = cd.simulate(chain, plan.schedule, initial=np.zeros(3), duration=stage.t_start, solver=three.solver)
        rest = np.asarray(chain.elongations(rest_start(chain, stage.state).y))
        np.testing.assert_allclose(run.elongations[-1], rest, atol=1e-3)
        assert abs(run.elongations[-1].sum() - rest_length(chain, stage.state)) < 1e-9  # the motor's length
        assert np.abs(run.forces[-1]).max() < 1e-3 * 0.3  # N: f_max of element 1 is 0.3 N
    # a cycle ends at rest at zero length
    assert abs(plan.schedule.stroke()[0]) < 1e-9 or plan.schedule.stroke()[0] < 0
    assert abs(sum(s.rate * (s.t_end - s.t_start) for s in plan.schedule.segments)) < 1e-9


def _enumerate(scene, motor):
    """How many of the chain's cycles plan with rest handoffs and replay, each planned
    on its own: its stages searched one at a time (`rest_edge`: one critical-rate
    search and one stage solve each, none of the atlas's batches), its handoffs run
    and the whole schedule replayed (`plan_rest_cycle`)."""
    chain, n = scene.chain, scene.chain.n
    runner = StageRunner(chain, motor, scene.solver)
    own = {}
    for d in (EXTEND, CONTRACT):
        for state in binary_states(n):
            for j in range(n):
                if state[j] == ("0" if d == EXTEND else "1"):
                    own[(state, d, j + 1)] = rest_edge(runner, state, d, j + 1)
    replayed = 0
    for ext in itertools.permutations(range(1, n + 1)):
        for con in itertools.permutations(range(1, n + 1)):
            try:
                plan_rest_cycle(chain, ext, con, motor, scene.solver, TOL, own)
                replayed += 1
            except cd.PlanError:
                pass
    return replayed


def test_the_rest_atlas_counts_what_its_cycles_replay(three):
    """N = 3: the graph's count against every one of the 36 cycles planned on its own
    and replayed. At 6-100 mm/s element 1 never wins from 000 (element 2 wins below
    8.25 mm/s), so some cycles are not achievable, and those must fail to plan."""
    motor = (6.0, 100.0)
    atlas = rest_atlas(three.chain, motor, three.solver)
    assert 0 < atlas.cycles_achievable < 36
    assert atlas.cycles_achievable == _enumerate(three, motor)


@pytest.mark.slow
def test_the_rest_atlas_of_four_elements_counts_what_its_cycles_replay():
    """N = 4, all 576 cycles planned on their own and replayed (about a minute)."""
    four = cd.load_scene("configs/four_element.yaml")
    motor = (7.0, 100.0)
    atlas = rest_atlas(four.chain, motor, four.solver)
    assert 0 < atlas.cycles_achievable < 576
    assert atlas.cycles_achievable == _enumerate(four, motor)


def test_the_command_line_plans_and_counts_with_rest_handoffs(capsys, tmp_path):
    from chaindiff._cli import main

    scene = tmp_path / "three.yaml"
    text = (
        open("configs/three_element.yaml").read().replace("rates: [1.0, 100.0]", "rates: [6.0, 100.0]\n  handoff: rest")
    )
    scene.write_text(text)
    assert cd.load_scene(scene).handoff == "rest"
    code = main(["atlas", str(scene), "--cycles", "2", "--json", "--out", str(tmp_path / "a")])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0 and doc["handoff"] == "rest"
    assert doc["cycles_total"] == 36 and doc["cycles_achievable"] == doc["extension_orders"] * doc["contraction_orders"]
    assert len(doc["stages"]) == 24 and [c["verified"] for c in doc["drawn"]] == [True, True]
    assert doc["narrowest_interval"]["width"] > 0 and (tmp_path / "a" / "rest_stages.csv.gz").exists()
    ext, con = doc["drawn"][0]["extend"], doc["drawn"][0]["contract"]
    code = main([
        "plan", str(scene), "--extend-order", ",".join(map(str, ext)), "--contract-order", ",".join(map(str, con)),
        "--json", "--out", str(tmp_path / "p"),
    ])  # fmt: skip
    plan = json.loads(capsys.readouterr().out)
    assert code == 0 and plan["handoff"] == "rest" and plan["verified"]
    assert plan["duration"] == pytest.approx(doc["drawn"][0]["duration"], rel=1e-9)  # the same stages and handoffs
    # the scene written beside the plan keeps its handoff, and replays the plan's schedule
    assert cd.load_scene(Path(plan["files"]["scene"])).handoff == "rest"


def test_a_scene_refuses_an_unknown_handoff():
    law = {"law": "trilinear", "eps_max": 2.0, "f_max": 0.3, "eps_min": 6.0, "f_min": -0.3}
    data = {"chain": {"damping": 0.015, "elements": [law, law]}, "motor": {"handoff": "still"}}
    with pytest.raises(cd.SceneError, match="motor.handoff.*moving, rest"):
        cd.parse_scene(data)


SPLIT = """
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
import chaindiff as cd
cd.initialize_distributed(sys.argv[1], 2, int(sys.argv[2]))
scene = cd.load_scene("configs/four_element.yaml")
atlas = cd.distributed_rest_atlas(scene.chain, (7.0, 100.0), scene.solver, parts=sys.argv[3])
print(json.dumps(atlas.to_dict()))
"""


@pytest.mark.slow  # two processes started and compiled: about a minute on 2 cores
def test_two_processes_give_the_one_process_rest_atlas(tmp_path):
    from conftest import run_processes

    outs = run_processes(SPLIT, [tmp_path / "stages"])
    four = cd.load_scene("configs/four_element.yaml")
    one = rest_atlas(four.chain, (7.0, 100.0), four.solver).to_dict()
    assert len(list(tmp_path.glob("stages.*of2.json"))) == 2
    for stdout in outs:
        got = json.loads(stdout.strip().splitlines()[-1])  # every process holds the whole atlas
        assert got["cycles_achievable"] == one["cycles_achievable"] > 0
        assert [s["achievable"] for s in got["stages"]] == [s["achievable"] for s in one["stages"]]
        # the same stages solved in other batches: the intervals agree to the searches'
        # own tolerance (critical rates verified to 1e-6 relative)
        for a, b in zip(got["stages"], one["stages"]):
            assert (a["state"], a["element"]) == (b["state"], b["element"])
            if a["rates"] is not None:
                np.testing.assert_allclose(a["rates"], b["rates"], rtol=1e-6)


def test_an_interrupted_rest_atlas_resumes_from_its_table(three, tmp_path, monkeypatch):
    from chaindiff import _rest_atlas
    from chaindiff._rest_atlas import rest_stages

    monkeypatch.setattr(_rest_atlas, "CHUNK", 2)  # a table member every two states
    path = tmp_path / "rest_stages.csv.gz"
    whole = rest_stages(three.chain, (6.0, 100.0), three.solver, table=path)
    full = path.read_bytes()
    path.unlink()
    original, asked = _rest_atlas._stages_from, []

    def interrupted(runner, states, d):
        if len(asked) >= 4:
            raise KeyboardInterrupt  # Ctrl-C in the third chunk
        asked.extend(states)
        return original(runner, states, d)

    monkeypatch.setattr(_rest_atlas, "_stages_from", interrupted)
    with pytest.raises(KeyboardInterrupt):
        rest_stages(three.chain, (6.0, 100.0), three.solver, table=path)
    # a member cut short, as a kill in the middle of a write leaves it
    path.write_bytes(path.read_bytes() + full[:40])
    asked.clear()
    monkeypatch.setattr(
        _rest_atlas, "_stages_from", lambda runner, states, d: asked.extend(states) or original(runner, states, d)
    )
    again = rest_stages(three.chain, (6.0, 100.0), three.solver, table=path)
    assert len(asked) == 2 * 7 - 4  # 7 states with a candidate each way, 4 read back
    assert again == whole and path.read_bytes() == full  # the same stages, the same file
    # a table made for another motor range is not read back
    asked.clear()
    rest_stages(three.chain, (5.0, 100.0), three.solver, table=path)
    assert len(asked) == 14


def _quintic_cycle_scene(handoff: str, **design) -> dict:
    """Three quintics (the extrema of three_element.yaml), `cycles: all` at 5-60 mm/s."""
    laws = [cd.polynomial_with_extrema(2.0, f, 6.0, -f) for f in (0.30, 0.33, 0.42)]
    chain = {
        "damping": 0.015,
        "elements": [{"law": "polynomial", "coeffs": np.asarray(a.coeffs).tolist()} for a in laws],
    }
    section = {"cycles": "all", "motor": {"rates": [5.0, 60.0]}, "min_interval": 2.0, "steps": 2, **design}
    return {"chain": chain, "motor": {"rates": [5.0, 60.0], "handoff": handoff}, "design": section}


def test_a_rest_handoff_design_refuses_rounds_of_moving_handoffs():
    with pytest.raises(cd.SceneError) as info:
        cd.parse_scene(_quintic_cycle_scene("rest", handoffs={"rounds": 1}))
    assert info.value.path == "design.handoffs" and "motor.handoff: moving" in info.value.message
    assert cd.parse_scene(_quintic_cycle_scene("rest")).design.handoff == "rest"


@pytest.mark.slow  # compiles the whole-cycle step: 2 min on 2 cores
def test_a_rest_handoff_design_is_verified_by_the_rest_atlas():
    """A whole-cycle design under `motor.handoff: rest` is verified by the graph atlas
    of the stages from rest (its count that of `rest_atlas` on the designed chain, which
    test_the_rest_atlas_counts_what_its_cycles_replay checks against listed plans) and
    its drawn cycles, each planned and replayed; the moving atlas is not run."""
    scene = cd.parse_scene(_quintic_cycle_scene("rest"))
    result = cd.design(scene.chain, scene.design, scene.solver, log=lambda m: None)
    report = result.verification["atlas"]
    reference = rest_atlas(result.chain, (5.0, 60.0), scene.solver)
    assert report["handoff"] == "rest" and report["drawn"] == 20
    assert report["cycles_achievable"] == reference.cycles_achievable
    assert report["narrowest_interval"]["width"] == pytest.approx(reference.narrowest.width, rel=1e-9)
    assert report["replayed"] == 20 * (reference.cycles_achievable > 0)
    assert report["met"] == (reference.cycles_achievable == 36 and reference.narrowest.width >= 2.0)
    assert result.timings["handoff_atlases_s"] == 0.0
    assert result.before["atlas"]["drawn"] == 0  # the starting chain's atlas only counts


def test_auto_handoff_plans_moving_where_proved_and_rest_elsewhere(three, monkeypatch):
    """`plan_auto_cycle`: the moving plan where it is proved (the same schedule as
    `plan_cycle`), the rest plan where the moving one fails (its failure forced here,
    the rest plan then `plan_rest_cycle`'s), and both reasons where neither is proved
    (element 1 never wins from 000 at 6-100 mm/s: the test above)."""
    import chaindiff._rest as rest

    chain, motor = three.chain, three.motor
    auto = cd.plan_auto_cycle(chain, (2, 1, 3), (3, 1, 2), motor, three.solver)
    moving = cd.plan_cycle(chain, (2, 1, 3), (3, 1, 2), motor, three.solver, alone=True)
    assert auto.handoff == "moving" and auto.to_dict()["handoff_chosen"].startswith("the plan with moving")
    assert auto.schedule.to_list() == moving.schedule.to_list()

    def refuse(*args, **kw):
        raise cd.PlanError("refused for the test")

    monkeypatch.setattr(rest, "plan_cycle", refuse)
    auto = cd.plan_auto_cycle(chain, (2, 1, 3), (3, 1, 2), motor, three.solver)
    by_rest = plan_rest_cycle(chain, (2, 1, 3), (3, 1, 2), motor, three.solver)
    assert auto.handoff == "rest" and auto.chosen == "with moving handoffs: refused for the test"
    assert auto.schedule.to_list() == by_rest.schedule.to_list() and auto.states == by_rest.states
    with pytest.raises(cd.PlanError, match="with moving handoffs: refused.*; with rest handoffs: .*element 1"):
        cd.plan_auto_cycle(chain, (1, 2, 3), (3, 1, 2), (6.0, 100.0), three.solver)
    with pytest.raises(cd.PlanError, match="ideal motor"):
        cd.plan_auto_cycle(chain, (2, 1, 3), (3, 1, 2), motor, three.solver, ramp=0.01)


def test_auto_is_refused_where_cycles_are_counted_under_one_handoff(capsys):
    from chaindiff._cli import main

    with pytest.raises(cd.SceneError) as info:
        cd.parse_scene(_quintic_cycle_scene("auto"))
    assert info.value.path == "motor.handoff" and "moving or rest" in info.value.message
    assert main(["atlas", "configs/three_element.yaml", "--handoff", "auto"]) == 2
    assert "an atlas counts cycles under one handoff" in capsys.readouterr().err
