"""Constraints the safety check agrees with: every designed element keeps a rest state
in both phases at zero force (f_max >= delta, f_min <= -delta), and its law is checked,
and trusted, over the compression its cycles reach (docs/design.md, "Constraints")."""

import json

import jax
import numpy as np
import pytest

import chaindiff as cd
from chaindiff._cli import main
from chaindiff._design import DesignProblem, rest_state_notes
from chaindiff._design._loss import (
    COMPRESSION_MARGIN,
    LEAST_COMPRESSION,
    STIFFENING,
    checked_range,
    constraint_terms,
    trusted_where_checked,
)

F_MAX = (0.30, 0.33, 0.42)


def three(f_min_first=0.0, rest_states=True, f_max=F_MAX):
    """Three quintics with the extrema (2, f_max, 6, -f_max), element 1's f_min replaced
    by `f_min_first`, and extension targets only that need the laws to move (the start's
    critical rates are 4.29 and 8.89 mm/s, measured)."""
    laws = [cd.polynomial_with_extrema(2.0, f_max[0], 6.0, f_min_first)]
    laws += [cd.polynomial_with_extrema(2.0, f, 6.0, -f) for f in f_max[1:]]
    design = {
        "targets": [
            {"direction": "extend", "element": 1, "rates": [1.0, 6.0]},
            {"direction": "extend", "element": 2, "rates": [7.0, 10.0]},
            {"direction": "extend", "element": 3, "rates": [12.0, 40.0]},
        ],
        "motor": {"rates": [1.0, 40.0]},
        "steps": 200,
        "constraints": {"rest_states": rest_states},
    }
    elements = [{"law": "polynomial", "coeffs": np.asarray(law.coeffs).tolist()} for law in laws]
    return {"name": "three_f_min_zero", "chain": {"damping": 0.015, "elements": elements}, "design": design}


def test_a_start_without_a_rest_state_is_said_and_made_a_goal():
    """delta is 5 % of the smallest f_max (0.015 N). Element 1 starts at f_min = 0: the
    design says so before the loop, and the rest-state term is positive there (a goal
    the loop meets); with every f_min at -f_max it is zero. An untuned element without a
    rest state is refused (the loop could not give it one), unless the constraint is off."""
    scene = cd.parse_scene(three())
    problem = DesignProblem(scene.chain, scene.design)
    assert float(problem.rest_margin) == pytest.approx(0.05 * 0.30)
    notes = rest_state_notes(problem)
    assert len(notes) == 1 and "element 1 starts without a rest state" in notes[0] and "f_min = " in notes[0]
    u = np.zeros(problem.shape)
    assert float(constraint_terms(problem, scene.chain, u)["rest_states"]) > 0
    good = cd.parse_scene(three(f_min_first=-0.30))
    good_problem = DesignProblem(good.chain, good.design)
    assert rest_state_notes(good_problem) == []
    assert float(constraint_terms(good_problem, good.chain, np.zeros(good_problem.shape))["rest_states"]) == 0.0
    data = three()
    data["design"]["tune"] = [2, 3]
    untuned = cd.parse_scene(data)
    with pytest.raises(cd.DesignError, match="element 1 .* not tuned"):
        rest_state_notes(DesignProblem(untuned.chain, untuned.design))
    data["design"]["constraints"] = {"rest_states": False}
    off = cd.parse_scene(data)
    assert rest_state_notes(DesignProblem(off.chain, off.design)) == []
    assert "rest_states" not in constraint_terms(DesignProblem(off.chain, off.design), off.chain, np.zeros((2, 5)))


def test_phase_zero_is_checked_down_to_where_the_largest_needed_force_compresses_it():
    """The checked range's lower end: 1.5 times the smallest f_min of the chain over 0.8
    of the element's stiffness at zero, and at least 2 eps_max below zero, by hand from
    the laws (f_max 0.3, 0.5, 1.2 N: element 3's f_min reaches element 1 past 2 eps_max);
    the designed chain is trusted there, so that a solve beyond it stops."""
    scene = cd.parse_scene(three(f_min_first=-0.30, f_max=(0.30, 0.50, 1.20)))
    problem = DesignProblem(scene.chain, scene.design)
    lo, hi = (np.asarray(x) for x in checked_range(problem, scene.chain))
    ext = jax.tree.map(np.asarray, scene.chain.extrema())
    k0 = np.array([float(scene.chain.law(i).stiffness(0.0)) for i in range(3)])
    want = np.minimum(-LEAST_COMPRESSION * ext.eps_max, COMPRESSION_MARGIN * ext.f_min.min() / (STIFFENING * k0))
    np.testing.assert_allclose(lo, want, rtol=1e-12)
    assert lo[0] < -LEAST_COMPRESSION * ext.eps_max[0]  # the force rule reaches further than 2 eps_max
    trusted = trusted_where_checked(problem, scene.chain)
    for i in range(3):
        np.testing.assert_allclose(np.asarray(trusted.law(i).trusted), [lo[i], hi[i]], rtol=1e-12)


@pytest.mark.slow  # 50-60 s on 2 cores: a design of about 80 steps and its verification
def test_a_design_whose_start_has_f_min_zero_keeps_rest_states_and_passes_its_own_check(tmp_path, capsys):
    """Extension targets only, element 1 at f_min = 0: the design meets its goals and its
    own safety check (exit 0: complete cycles, critical rates both ways), and its output
    answers `critical --direction contract` (no rest state in phase 1 made it exit 2)
    and `simulate`, with the stroke printed."""
    path = tmp_path / "scene.yaml"
    path.write_text(json.dumps(three()))
    out = tmp_path / "designed.yaml"
    assert main(["design", str(path), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["verified"] and doc["after"]["safety"]["met"]
    assert doc["after"]["extrema"]["f_min"][0] <= -0.05 * 0.30
    assert doc["after"]["safety"]["stroke"][1] > 0
    for checked in doc["after"]["checked_range"]:
        lo, hi = checked["range"]
        assert lo <= checked["visited"][0] and checked["visited"][1] <= hi
    assert main(["critical", str(out), "--direction", "contract", "--json", "--no-figure", "--no-alone"]) == 0
    assert json.loads(capsys.readouterr().out)["critical_rates"]
    assert main(["simulate", str(out), "--rate", "-5", "--json", "--out", str(tmp_path / "sim")]) == 0
    sim = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert sim["end_state"] == "000" and sim["note"] is None and len(sim["stroke"]) == 2
