"""Where a stage's winner snaps alone (`snaps_alone`), against simulations.

The reference is `simulate`: an independent integration that stops at every phase
change of every element (its own events, not `complete_stage`'s single one). A winner
snapped alone where, at the transition that takes it into its new phase, every other
element is still in the phase it started in."""

from pathlib import Path

import numpy as np
import pytest

import chaindiff as cd

ROOT = Path(__file__).resolve().parents[1]


def entries(chain, rate: float):
    """The start state, and (element, state after) of every transition of the stage
    from the default start at `rate` into an element's new phase (simulate)."""
    duration = cd.default_duration(chain, rate)
    sim = cd.simulate(chain, cd.Schedule.constant(rate, duration), None, duration)
    target = "1" if rate > 0 else "0"
    return sim.states[0], [(tr.element, tr.state) for tr in sim.transitions if tr.after == target]


def alone_in_simulation(chain, rate: float, element: int) -> bool:
    """Whether `element` (1-based) enters its new phase from the default start at
    `rate` with every other element still in its starting phase (simulate)."""
    start, entered = entries(chain, rate)
    for j, state in entered:
        if j == element:
            return all(state[i] == start[i] for i in range(chain.n) if i != element - 1)
    return False


def probes(result, alone):
    """(rate, element, expected) at the middle (in log |v|) of every range where a
    winner snaps alone, of every gap between them inside its interval, and just (0.2 %)
    either side of every edge of a range that is not a critical rate or the range's end."""
    out = []
    ends = {abs(r) for r in result.critical_rates} | {float(x) for x in result.rate_range}
    for iv, a in zip(result.intervals, alone):
        lo = max(abs(iv.rates[0]), 1.0)
        bounds = [lo] + [abs(x) for r in a.rates for x in r] + [abs(iv.rates[1])]
        bounds[1] = max(bounds[1], lo)
        for i in range(len(bounds) - 1):
            if bounds[i + 1] / bounds[i] > 1.01:
                out.append((np.sqrt(bounds[i] * bounds[i + 1]), iv.element, i % 2 == 1))
        for x, y in a.rates:
            for edge, inside in ((abs(x), 1.002), (abs(y), 0.998)):
                if min(abs(edge - e) for e in ends) > 1e-6 * edge:
                    out += [(edge * inside, iv.element, True), (edge / inside, iv.element, False)]
    sign = 1 if result.direction == "extend" else -1
    return [(sign * v, e, want) for v, e, want in out]


def check(chain, direction, rates):
    result = cd.critical_rates(chain, direction, rates=rates)
    alone = cd.snaps_alone(chain, result)
    assert [a.element for a in alone] == [iv.element for iv in result.intervals]
    # on the chains tested, every winner has a band where it does not snap alone, and
    # its note is told at a rate there: inside its interval, outside every range
    assert all(a.note and a.note_at for a in alone)
    for a, iv in zip(alone, result.intervals):
        v = abs(a.note_at)
        assert min(map(abs, iv.rates)) < v < max(map(abs, iv.rates))
        assert not any(abs(x) <= v <= abs(y) for x, y in a.rates)
    got = [(v, e, want, alone_in_simulation(chain, v, e)) for v, e, want in probes(result, alone)]
    wrong = [(v, e, want) for v, e, want, seen in got if seen != want]
    assert not wrong, f"snaps_alone disagrees with simulate at (rate, element, alone): {wrong}"
    return result, alone


def test_three_link_pair_alone_ranges_match_simulations():
    """The paper's three-link pair, extending (its experiments ran at 20 and 28 mm/s):
    below the critical rate 26.44 mm/s element 1 wins, but from about 26.0 mm/s element
    2 is inside its spinodal region too when element 1 has snapped. Above 40 mm/s
    element 2 snaps alone throughout: no gap, no note."""
    chain = cd.load_scene(ROOT / "configs" / "three_link.yaml").chain
    result, alone = check(chain, "extend", (0.0, 200.0))
    (a1, a2) = alone
    assert a1.rates[0][0] == 0.0 and 0.95 * 26.44 < a1.rates[0][1] < 26.44
    assert a2.rates[-1][1] == 200.0 and 26.44 < a2.rates[0][0] < 1.05 * 26.44
    # the note's story, against the simulation at its rate: element 2 still in "s"
    assert "element 2 is still in its spinodal region" in a1.note
    start, entered = entries(chain, a1.note_at)
    assert entered[0] == (1, "1s")
    fast = cd.critical_rates(chain, "extend", rates=(40.0, 200.0))
    assert cd.snaps_alone(chain, fast) == [cd.Alone(2, [(40.0, 200.0)], "", None)]


def test_going_on_from_the_searchs_crossings_gives_the_same_ranges():
    """`snaps_alone` samples an interval at the search's swept rates where it holds
    enough of them, and goes on from their crossings (`CriticalRates.crossings`);
    without them it samples log-spaced rates and solves each stage whole. The same
    ranges either way, to the narrowing's precision (`RESOLUTION` of |v|, 1e-6: two
    edges each narrowed to it may differ by twice that), and the same notes."""
    import dataclasses

    chain = cd.load_scene(ROOT / "configs" / "four_element.yaml").chain
    result = cd.critical_rates(chain, "extend", rates=(0.0, 1000.0))
    assert result.crossings is not None and np.all(result.crossings[3])
    went_on = cd.snaps_alone(chain, result)
    fresh = cd.snaps_alone(chain, dataclasses.replace(result, crossings=None))
    assert [a.element for a in went_on] == [a.element for a in fresh]
    for a, b in zip(went_on, fresh):
        assert len(a.rates) == len(b.rates)
        np.testing.assert_allclose(np.array(a.rates, float), np.array(b.rates, float), rtol=2e-6)
        assert (a.note == "") == (b.note == "")


@pytest.mark.slow
def test_five_element_contraction_alone_ranges_match_simulations():
    """The designed five-element chain, contracting: at -8 mm/s element 1 crosses its
    threshold first, but element 2 snaps and element 1 turns back (simulate:
    s1111, ss111, 1s111, 10111), which `critical` used to report as element 1 snapping."""
    chain = cd.load_scene(ROOT / "tests" / "data" / "five_element_designed.yaml").chain
    result, alone = check(chain, "contract", (0.0, 200.0))
    first = result.intervals[0]
    assert first.element == 1 and abs(first.rates[1]) > 8.0
    assert all(not (abs(x) <= 8.0 <= abs(y)) for x, y in alone[0].rates)
    assert not alone_in_simulation(chain, -8.0, 1)
    # the note's story, against the simulation at its rate: element 2 gets there first
    assert "element 2 overtakes element 1, which turns back" in alone[0].note
    start, entered = entries(chain, alone[0].note_at)
    assert entered[0] == (2, "10111")
    # the critical figure's run below 9.06 mm/s moves from 8.61 (5 % off, not alone)
    # to 1 % inside element 1's range, where it snaps alone; the run above stays
    from chaindiff._critical import straddle

    below, above = straddle(chain, result, alone=alone)
    assert below.rates[0] == pytest.approx(alone[0].rates[0][1] / 1.01, rel=1e-12)
    assert above.rates[0] == pytest.approx(1.05 * result.critical_rates[0], rel=1e-12)
    assert alone_in_simulation(chain, float(below.rates[0]), 1)


@pytest.mark.slow  # 17 s: the plan's stage solves compile beside the search's
def test_a_plans_stage_ranges_match_the_critical_search_and_simulations():
    """`plan_cycle(..., alone=True)` on the three-link pair: the first stage starts
    from rest, so its range around the plan's rate is the `snaps_alone` range that
    holds that rate (another grid, the same edge to the narrowing's precision, 1e-8),
    and simulate agrees 0.2 % inside and outside each edge that is not a motor end."""
    chain = cd.load_scene(ROOT / "configs" / "three_link.yaml").chain
    motor = (1.0, 100.0)
    plan = cd.plan_cycle(chain, (1, 2), (1, 2), motor=motor, alone=True)
    first = plan.stages[0]
    lo, hi = first.alone
    assert lo <= first.rate <= hi and first.rates[0] <= lo < hi <= first.rates[1]
    result = cd.critical_rates(chain, "extend", rates=motor)
    (held,) = [r for a in cd.snaps_alone(chain, result) for r in a.rates if r[0] <= first.rate <= r[1]]
    np.testing.assert_allclose(first.alone, held, rtol=1e-6)
    for edge in (lo, hi):
        if min(abs(edge - m) for m in motor) > 1e-9:
            inside = edge * (1.002 if edge == lo else 0.998)
            assert alone_in_simulation(chain, inside, 1) and not alone_in_simulation(chain, edge**2 / inside, 1)
    assert all(s.alone[0] <= s.rate <= s.alone[1] or s.alone[1] <= s.rate <= s.alone[0] for s in plan.stages)
    assert plan.to_dict()["stages"][0]["alone"] == [lo, hi]


def test_a_sweep_checks_each_winner_against_simulations(capsys, tmp_path):
    """`chaindiff sweep --alone` on the paper's pair across its critical rate 26.44
    mm/s: each rate's verdict is the simulation's (alone below 26.0 and above 26.9)."""
    import json

    from chaindiff._cli import main

    scene = ROOT / "configs" / "paper_two_element.yaml"
    args = ["sweep", str(scene), "--rates", "25.9:27.1:5", "--alone", "--json", "--out", str(tmp_path)]
    assert main(args) == 0
    doc = json.loads(capsys.readouterr().out)
    chain = cd.load_scene(scene).chain
    want = [alone_in_simulation(chain, v, e) for v, e in zip(doc["rates"], doc["element"])]
    assert doc["alone"] == want == [True, False, False, False, True]
    header = (tmp_path / "sweep_extend.csv").read_text().splitlines()[1]
    assert header.endswith(",alone")


def _stage_start(chain, direction):
    from chaindiff._start import start_phases, start_state

    y0 = start_state(chain, direction, None)
    return y0, np.asarray(start_phases(chain, direction, None, y0))


def _alone_margins(chain, direction, speeds, elements, solver):
    """`alone_margin` (the plans' and the design loss's test: one solve until the
    element has entered its new phase) of the default start's stages, numpy."""
    import jax
    import jax.numpy as jnp

    from chaindiff._alone import alone_margin
    from chaindiff._results import codes

    y0, phases = _stage_start(chain, direction)
    ext = chain.extrema()

    def one(v, e):
        return alone_margin(chain, y0, jnp.asarray(phases), v, e, direction, solver, ext)[:2]

    margin, code = jax.jit(jax.vmap(one))(jnp.asarray(speeds, float), jnp.asarray(elements))
    return np.asarray(margin), codes(code)


def test_a_stage_solved_in_two_parts_gives_alone_margins():
    """`snaps_alone` solves each stage in two parts that meet at its first crossing
    (the approach as the critical-rate search solves it, then the snap) and stops at
    the first candidate to enter its new phase: where that is the element, its margin
    is `alone_margin`'s (one solve until the element has entered) to solver accuracy,
    on both sides of the three-link pair's critical rate 26.44 mm/s and in the band
    where element 2 overtakes (below 26.9 mm/s), and the verdicts agree everywhere."""
    from chaindiff._alone import _Stages
    from chaindiff._start import stage_candidates

    chain = cd.load_scene(ROOT / "configs" / "three_link.yaml").chain
    speeds = np.array([5.0, 20.0, 26.0, 26.3, 26.6, 27.5, 100.0])
    y0, phases = _stage_start(chain, 1)
    entry = _Stages(chain, cd.Solver()).entries(y0, phases, speeds, stage_candidates(np.tile(phases, (7, 1)), 1), 1)
    assert entry.element.tolist() == [0, 0, 0, 0, 1, 1, 1]  # the first to enter its new phase (0-based)
    margin, code = _alone_margins(chain, 1, speeds, entry.element, cd.Solver())
    assert np.all(code == cd._results.code("event_occurred"))
    np.testing.assert_allclose(entry.margin, margin, atol=1e-6)
    # the winner's own test, whoever enters first: the same verdicts
    winner = np.where(speeds < 26.44, 0, 1)
    margin, _ = _alone_margins(chain, 1, speeds, winner, cd.Solver())
    alone = cd.alone_at(chain, speeds, winner + 1)
    assert alone.tolist() == (margin > 0).tolist() == [True, True, True, False, False, True, True]


@pytest.mark.slow  # 40-70 s: Kvaerno5's compilations (the reference's and the approach's)
def test_slow_stages_take_the_implicit_approach_of_the_search():
    """At 0.5-2 um/s the paper's pair is stiff: Tsit5 fails as a stiff stage does
    (its step budget), and `snaps_alone`'s stages take the approach with Kvaerno5 (as
    the critical-rate search's sweep does) and the snap after it with Tsit5 again;
    their margins are those of one Kvaerno5 solve until the element has entered."""
    from chaindiff._alone import _Stages
    from chaindiff._start import stage_candidates
    from chaindiff._stiffness import failed_as_stiff

    chain = cd.load_scene(ROOT / "configs" / "paper_two_element.yaml").chain
    speeds = np.array([0.0005, 0.002, 2.0])
    _, code = _alone_margins(chain, 1, speeds, [0, 0, 0], cd.Solver(name="tsit5"))
    assert failed_as_stiff(code).tolist() == [True, True, False]
    y0, phases = _stage_start(chain, 1)
    entry = _Stages(chain, cd.Solver()).entries(y0, phases, speeds, stage_candidates(np.tile(phases, (3, 1)), 1), 1)
    assert entry.element.tolist() == [0, 0, 0]
    margin, code = _alone_margins(chain, 1, speeds, [0, 0, 0], cd.Solver(name="kvaerno5"))
    np.testing.assert_allclose(entry.margin, margin, atol=1e-6)
    assert np.all(entry.margin > 0.7)  # alone, nearly quasi-statically


def _long_chain(n: int):
    """The n-element quintic chain of benchmarks/_long_chain.py (f_max growing about
    as i^2, every element winning somewhere from rest)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_long_chain", ROOT / "benchmarks" / "_long_chain.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.long_chain(n)


@pytest.mark.slow  # 1-2 min: the 16-element chain's search, alone check and simulations
def test_a_long_chain_alone_ranges_and_notes_match_simulations():
    """The 16-element quintic chain over 0.04-400 mm/s: every element wins somewhere,
    and the winners of the middle intervals are overtaken or joined throughout (alone
    nowhere). Simulate agrees at the middle of every range where a winner snaps
    alone, 0.2 % inside and outside each of its edges that is not a critical rate or
    the range's end, and with the story of the first, a middle and the last note."""
    chain = _long_chain(16)
    result = cd.critical_rates(chain, "extend", rates=(0.04, 400.0))
    assert [iv.element for iv in result.intervals] == list(range(1, 17)) and not result.unreachable
    alone = cd.snaps_alone(chain, result)
    assert [a.element for a in alone] == list(range(1, 17))
    assert all(a.note and a.note_at for a in alone)
    assert any(a.rates for a in alone) and any(not a.rates for a in alone)
    ends = {abs(r) for r in result.critical_rates} | {float(x) for x in result.rate_range}
    got = []
    for a in alone:
        for x, y in a.rates:
            got.append((np.sqrt(x * y), a.element, True))
            for edge, inside in ((x, 1.002), (y, 0.998)):
                if min(abs(edge - e) for e in ends) > 1e-6 * edge:
                    got += [(edge * inside, a.element, True), (edge / inside, a.element, False)]
    wrong = [(v, e, want) for v, e, want in got if alone_in_simulation(chain, v, e) != want]
    assert not wrong, f"snaps_alone disagrees with simulate at (rate, element, alone): {wrong}"
    for a in (alone[0], alone[7], alone[-1]):
        start, entered = entries(chain, a.note_at)
        first, state = entered[0]
        if "overtakes" in a.note:
            assert f"element {first} overtakes element {a.element}" in a.note and f"-> {state})" in a.note
        else:
            assert first == a.element and a.note.endswith(f"({state})")


def test_a_note_is_told_from_the_stage_tried_nearest_the_middle_of_its_gap():
    """`_Seen.nearest`: of the stages tried where the winner did not snap alone, the
    one of that interval strictly inside the gap and nearest its middle in log |v|;
    None where none was tried there (the note's stage is then solved at the middle)."""
    from chaindiff._alone import Entry, _Seen

    def entry(m):
        return Entry(
            np.arange(m) * 1.0, np.zeros(m, int), np.zeros((m, 2), int), np.zeros((m, 3)), np.zeros(m), np.arange(m)
        )

    seen = _Seen()
    seen.add(np.array([0, 0, 0, 1]), np.array([1.0, 3.0, 8.0, 2.0]), entry(4), np.array([False, False, False, True]))
    seen.add(np.array([0]), np.array([5.0]), entry(1), np.array([False]))
    speed, got = seen.nearest(0, 1.0, 16.0)  # middle 4.0: 5.0 is nearer in log (0.22) than 3.0 (0.29)
    assert speed == 5.0 and got.margin == 0.0
    assert seen.nearest(0, 2.0, 4.0)[0] == 3.0
    assert seen.nearest(0, 1.0, 3.0) is None  # its ends only (strictly inside)
    assert seen.nearest(1, 1.0, 4.0) is None  # row 1's stage at 2.0 snapped alone


def test_narrowing_fills_each_round_with_what_runs_at_once():
    """`_narrow` against a known edge (alone below it): every bracket ends around its
    edge, `RESOLUTION` wide in log |v|; the stiff brackets share one implicit batch a
    round (here 32 points: 4 brackets of 9 parts), the explicit ones the side-by-side
    batches, so the stiff brackets take more, smaller rounds."""
    from chaindiff._alone import BATCH, RESOLUTION, _narrow
    from chaindiff._workers import in_process_threads

    edge = np.array([1.3, 2.7, 5.1, 7.9, 11.0, 19.0])
    a, b = edge * 0.9, edge * 1.2
    stiff = np.array([True, True, True, True, False, False])
    rounds = []

    def alone(rows, speeds):
        rounds.append((np.bincount(rows[stiff[rows]], minlength=4)[:4].sum(), int(np.sum(~stiff[rows]))))
        return speeds < edge[rows]

    lo, hi = _narrow(a, b, np.ones(6, bool), alone, stiff, 32)
    assert np.all((lo < edge) & (edge <= hi))
    np.testing.assert_array_less(np.log(hi / lo), RESOLUTION * (1 + 1e-6))
    assert all(s <= 32 for s, _ in rounds) and all(e <= BATCH * in_process_threads() for _, e in rounds)
    # 9 parts a round: 9^5 < log(1.2 / 0.9) / RESOLUTION = 2.9e5 < 9^6
    assert sum(1 for s, _ in rounds if s) == 6


def test_narrowing_toward_a_critical_rate_finds_an_edge_there_in_one_round():
    """A bracket whose end is a critical rate (`toward`), where the winner snaps alone
    right up to it: one round ends it within `RESOLUTION` of that end; an edge inside
    the bracket is still found there, each side."""
    from chaindiff._alone import RESOLUTION, _narrow

    edge = np.array([4.0, 3.5, 9.0, 9.8])  # where alone stops (at the critical rate for the 1st and 3rd)
    a = np.array([3.0, 3.0, 9.0, 9.0])
    b = np.array([4.0, 4.0, 12.0, 12.0])
    a_ok = np.array([True, True, False, False])
    toward = np.array([1, 1, -1, -1])
    calls = []

    def alone_up_to_edge(rows, speeds):  # a > crit: not alone from crit up to the edge
        calls.append(np.unique(rows))
        return np.where(a_ok[rows], speeds < edge[rows], speeds > edge[rows])

    lo, hi = _narrow(a, b, a_ok, alone_up_to_edge, toward=toward)
    assert np.all((lo <= edge) & (edge <= hi)) and np.all(np.log(hi / lo) <= RESOLUTION * (1 + 1e-6))
    assert hi[0] == 4.0 and lo[2] == 9.0  # at the critical rates themselves
    assert 0 not in np.concatenate(calls[1:]) and 2 not in np.concatenate(calls[1:])  # done after one round


def test_narrowing_a_bracket_with_several_changes_claims_no_rate_that_is_not_alone():
    """A bracket can hold more than one change (the designed five-element chain,
    contracting: element 4 alone at 21.636-21.656 mm/s, not again until 21.966): the
    edge kept bounds the run of alone rates that reaches the bracket's alone end, so
    every rate between it and that end is alone; a thin alone band may be missed."""
    from chaindiff._alone import RESOLUTION, _narrow

    def alone(rows, speeds):  # alone in a thin band near a, and from 2.0 up
        return ((speeds > 1.05) & (speeds < 1.09)) | (speeds > 2.0)

    for toward in (0, -1):  # the thin band is found first where the points crowd toward a
        lo, hi = _narrow(np.array([1.0]), np.array([3.0]), np.array([False]), alone, toward=np.array([toward]))
        assert lo[0] <= 2.0 <= hi[0] and np.log(hi[0] / lo[0]) <= RESOLUTION * (1 + 1e-6)
    # a bracket may run down (`alone_around`'s side below a stage's rate), toward a
    # critical rate or not
    for toward in (0, 1):
        lo, hi = _narrow(
            np.array([2.0]), np.array([1.0]), np.array([True]), lambda r, v: v > 1.5, toward=np.array([toward])
        )
        assert hi[0] <= 1.5 <= lo[0] and np.log(lo[0] / hi[0]) <= RESOLUTION * (1 + 1e-6)
    # from an alone end, the run from it ends at its first change
    lo, hi = _narrow(np.array([2.5]), np.array([4.0]), np.array([True]), lambda r, v: (v < 3.0) | (v > 3.5))
    assert lo[0] <= 3.0 <= hi[0]
