"""The three-link mechanism: joint angles at the two rests are the scene's closed and
open angles, and slow and fast cycles give the two travelling-wave orders that the
closed-form critical rates predict (CLI included)."""

import json
from pathlib import Path

import numpy as np
import pytest

import chaindiff as cd
from chaindiff._cli import main
from chaindiff._mechanism import ThreeLink, cycle

SCENE = Path(__file__).resolve().parents[1] / "configs" / "three_link.yaml"


def test_joint_angles_at_the_rests_are_the_closed_and_open_angles(trilinear_pair):
    link = ThreeLink(-20.0, 35.0)
    rest1 = np.asarray(trilinear_pair.rest_phase1())
    e = np.array([[0.0, 0.0], [rest1[0], 0.0], [rest1[0], rest1[1]], [2 * rest1[0], -1.0], [0.5 * rest1[0], 0.0]])
    np.testing.assert_allclose(
        link.angles(trilinear_pair, e), [[-20, -20], [35, -20], [35, 35], [35, -20], [7.5, -20]], atol=1e-12
    )


def test_slow_and_fast_cycles_give_the_two_travelling_waves(trilinear_pair):
    ext = cd.two_element_closed_form(trilinear_pair, +1)["transcendental"]
    con = -cd.two_element_closed_form(trilinear_pair, -1)["transcendental"]
    slow, fast = 0.75 * min(ext, con), 1.15 * max(ext, con)
    # below both critical rates the weaker element 1 snaps first both ways, above both
    # the driven-end element 2 does
    assert cycle(trilinear_pair, slow, samples=201).binary_states == ["00", "10", "11", "01", "00"]
    assert cycle(trilinear_pair, fast, samples=201).binary_states == ["00", "01", "11", "10", "00"]


def test_mechanism_command(tmp_path, capsys):
    assert main(["mechanism", str(SCENE), "--rates", "20,32", "--out", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [c["binary_states"] for c in doc["cycles"]] == [
        ["00", "10", "11", "01", "00"],
        ["00", "01", "11", "10", "00"],
    ]
    assert Path(doc["files"]["joint_angles"]).exists()
    assert main(["mechanism", str(SCENE), "--rates", "0,32"]) == 2


@pytest.mark.parametrize(
    "mechanism, where",
    [({"kind": "four_bar"}, "mechanism.kind"), ({"kind": "three_link", "angles": [10, 10]}, "mechanism.angles")],
)
def test_bad_mechanisms_are_refused(mechanism, where):
    data = {
        "chain": {
            "damping": 0.015,
            "elements": [{"law": "trilinear", "eps_max": 2, "f_max": 0.3, "eps_min": 6, "f_min": -0.3}] * 2,
        }
    }
    assert cd.parse_scene({**data, "mechanism": {"kind": "three_link"}}).mechanism == ThreeLink()
    with pytest.raises(cd.SceneError, match=where.replace(".", r"\.")):
        cd.parse_scene({**data, "mechanism": mechanism})


@pytest.mark.slow  # 15 s on 2 cores: two simulations with the three-link output, through the command line
def test_pin_latched_and_released_compare(tmp_path, capsys):
    configs = SCENE.parent
    args = ["compare", str(configs / "pin_latched.yaml"), str(configs / "pin_released.yaml"), "--rate", "10"]
    assert main(args + ["--out", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    latched, released = doc["scenes"]
    # stable intermediates with the pin latched: 2^(N-1) (N+2) = 8 states; released: 2^N = 4
    assert len(latched["stable_states"]) == 8 and len(released["stable_states"]) == 4
    assert latched["binary_states"] == released["binary_states"] == ["00", "10", "11", "01", "00"]
    chain = cd.load_scene(configs / "pin_latched.yaml").chain
    exact = cd.two_element_closed_form(chain, +1)["transcendental"]
    np.testing.assert_allclose(latched["critical_rates"]["extend"], [exact], rtol=1e-8)
    assert Path(doc["files"]["compare"]).exists()
