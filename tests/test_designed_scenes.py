"""Designed scenes are safe to use wherever a user drives them: the scene that design
demo 1 (`configs/paper_two_element_poly_design.yaml`) writes, committed as test data,
runs complete cycles (extension then contraction) at rates over its whole motor range
and just below and above its critical rates, and answers `critical` in both directions
with default settings. An earlier design of the same demo turned over in compression
and failed all of these (tests/test_hard_cases.py, section 6). The scene that demo 2
writes (`configs/four_element_design.yaml`) contracts to rest with default settings."""

import json
from pathlib import Path

import numpy as np
import pytest

import chaindiff as cd
from chaindiff._cli import main
from chaindiff._mechanism import cycle

DESIGNED = Path(__file__).resolve().parent / "data" / "paper_pair_designed.yaml"
TABLE1_ROW3 = (25.59, -26.30)  # the paper's integrated critical rates (mm/s), the demo's goal


@pytest.fixture(scope="module")
def scene():
    return cd.load_scene(DESIGNED)


@pytest.fixture(scope="module")
def critical(scene):
    return {d: cd.critical_rates(scene.chain, d, rates=scene.rates) for d in ("extend", "contract")}


def test_the_designed_pair_answers_critical_in_both_directions(critical):
    """Over the scene's range (0-1000 mm/s), one change of winner each way, where
    Table 1 row 3 puts it (the demo's goal: +-0.02 mm/s)."""
    for (d, result), want in zip(critical.items(), TABLE1_ROW3):
        assert len(result.critical_rates) == 1, d
        np.testing.assert_allclose(result.critical_rates[0], want, atol=0.02)


def test_the_designed_pair_runs_complete_cycles_over_its_motor_range(scene, critical):
    """At 10 log-spaced rates of the motor range and 5 % below and above each critical
    rate, a complete cycle (`cycle`, as the design's verification runs it: extend for
    the default duration, to 1.5 times the open length, contract as long, and hold):
    00 -> ... -> 11 -> ... -> 00. The extension starts from rest at
    e = 0, as the critical rate's stage does: element 1 snaps first below it, element 2
    above. (The contraction starts from the moving chain the extension left, not from
    the rest in 11 of the contraction's critical rate: its first winner is not asserted.)"""
    lo, hi = scene.motor
    v_ext, v_con = (abs(r.critical_rates[0]) for r in critical.values())
    rates = list(np.geomspace(lo, hi, 10)) + [v * f for v in (v_ext, v_con) for f in (0.95, 1.05)]
    for v in rates:
        states = cycle(scene.chain, v).binary_states
        assert states[0] == "00" and "11" in states and states[-1] == "00", (v, states)
        assert states[1] == ("10" if v < v_ext else "01"), (v, states)


def test_critical_on_the_designed_scene_from_the_command_line(capsys, critical):
    """The command answers what the API does (to 1e-8: the same solve, printed), which
    is Table 1 row 3 (the demo's goal, +-0.02 mm/s)."""
    for (direction, result), want in zip(critical.items(), TABLE1_ROW3):
        assert main(["critical", str(DESIGNED), "--direction", direction, "--json", "--no-figure", "--no-alone"]) == 0
        doc = json.loads(capsys.readouterr().out)
        np.testing.assert_allclose(doc["critical_rates"], result.critical_rates, rtol=1e-8)
        np.testing.assert_allclose(doc["critical_rates"], [want], atol=0.02)
        assert all("alone" not in iv for iv in doc["intervals"])  # --no-alone: rates only


FOUR = Path(__file__).resolve().parent / "data" / "four_element_designed.yaml"  # demo 2's output


@pytest.mark.slow  # 14 s on 2 cores: four simulations of demo 2's chain
def test_a_default_contraction_of_the_designed_four_element_chain_ends_at_rest(tmp_path, capsys):
    # Contracting to zero length and stopping there leaves element 1 mid-snap ("s000"),
    # at -20 mm/s, and at -80 mm/s with a hold of a quarter of the contraction time
    # (an element snaps on its own force in ~0.24 s here, `snap_time`). A simulation
    # given no duration contracts until the chain is in 0000, however far that is,
    # and holds for `hold_time`: it ends in 0000 at every rate, as a complete cycle does.
    chain = cd.load_scene(FOUR).chain
    open_length = float(chain.length(chain.rest_state(phase1=[True] * chain.n)))
    bare = cd.simulate(chain, cd.Schedule.constant(-20.0, open_length / 20.0))
    assert bare.states[-1] == "s000"
    t = open_length / 80.0
    short = cd.simulate(chain, cd.Schedule.from_list([(0.0, t, -80.0), (t, 1.25 * t, 0.0)]))
    assert short.states[-1] == "s000"
    # The first winner from the same start (rest in 1111 at zero force), by the
    # critical rates of contraction: element 3 in (12.56, 22.21) mm/s, element 4 above
    # (measured), so 1101 at -20 and 1110 at -80; the later states (1100, 1000: stages
    # from moving handoffs) and "s000" above are this chain's regression outputs.
    intervals = cd.critical_rates(chain, "contract").intervals
    for rate in (-20, -80):
        (first,) = [iv.next_state for iv in intervals if abs(iv.rates[0]) < abs(rate) < abs(iv.rates[1])]
        assert main(["simulate", str(FOUR), "--rate", str(rate), "--json", "--out", str(tmp_path)]) == 0
        doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert doc["binary_states"] == ["1111", first, "1100", "1000", "0000"], rate
        assert doc["states"][-1] == "0000", rate
