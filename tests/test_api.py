"""The Python API as strict and clear as the command line: element numbers from 1 and
direction names everywhere, `InputError` with the reason for a bad argument (never a
deep traceback or a silent NaN), one warning where float64 is off, and the compilation
cache on by default."""

import os
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import paper_pair

import chaindiff as cd

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("a", "b", "bracket", "message"),
    [
        (0, 2, (24.0, 28.0), "a = 0 is not an element of this chain \\(elements count from 1 to 2\\)"),
        (1, 3, (24.0, 28.0), "b = 3 is not an element"),
        (1, 1, (24.0, 28.0), "a and b must be two different elements"),
        (1.5, 2, (24.0, 28.0), "a must be an element number 1..2"),
        (1, 2, (28.0, 24.0), "bracket must satisfy 0 <= lo < hi"),
        (1, 2, (-1.0, 24.0), "bracket must satisfy 0 <= lo < hi"),
        (1, 2, (24.0,), "bracket must be two speeds"),
    ],
)
def test_critical_rate_refuses_bad_arguments_with_the_reason(trilinear_pair, a, b, bracket, message):
    with pytest.raises(cd.InputError, match=message):
        cd.critical_rate(trilinear_pair, bracket, a, b, "extend")


def test_an_element_that_cannot_snap_from_the_start_is_refused(trilinear_pair):
    """From an explicit start with element 1 open, extending, element 1 is no candidate."""
    with pytest.raises(cd.InputError, match="element 1 is in phase 1 in the start state 10"):
        cd.critical_rate(trilinear_pair, (5.0, 50.0), 1, 2, "extend", initial=np.array([8.0, 0.0]))


def test_a_bracket_the_elements_do_not_win_says_so_instead_of_a_nan(trilinear_pair):
    """The pair's critical rate is 26.44 mm/s: in [24, 25] element 1 wins at both ends."""
    with pytest.raises(cd.InputError, match="element 2 does not win at the upper end"):
        cd.critical_rate(trilinear_pair, (24.0, 25.0), 1, 2, "extend")


def test_directions_by_name_or_sign_and_element_numbers_everywhere(trilinear_pair):
    """`pair_margin` takes element numbers and direction names as `critical_rate` does:
    the margin of element 1 over element 2 is positive below the critical rate."""
    y0 = cd.start_state(trilinear_pair, "extend")
    assert float(cd.pair_margin(trilinear_pair, y0, 20.0, 1, 2, "extend", cd.Solver())) > 0
    with pytest.raises(cd.InputError, match="3 is not an element"):
        cd.pair_margin(trilinear_pair, y0, 20.0, 1, 3, "extend", cd.Solver())
    with pytest.raises(cd.InputError, match="direction must be 'extend' or 'contract'"):
        cd.Direction.of("sideways")
    assert cd.two_element_closed_form(trilinear_pair, "contract") == cd.two_element_closed_form(trilinear_pair, -1)
    assert cd.Target("contract", 1, (1.0, 2.0)).direction == cd.Direction.CONTRACT


def test_a_zero_rate_is_refused_as_on_the_command_line():
    with pytest.raises(cd.InputError, match="a constant rate must be non-zero"):
        cd.Schedule.constant(0.0, 1.0)
    with pytest.raises(cd.InputError, match="a leg's rate must be non-zero"):
        cd.drive(paper_pair(), [cd.Leg(0.0, "11")])
    with pytest.raises(cd.InputError, match="a leg's state must be 2 phases 0 or 1"):
        cd.drive(paper_pair(), [cd.Leg(10.0, "1s")])
    with pytest.raises(cd.ChainDiffError, match="stroke must satisfy lo < hi"):
        cd.Chain(paper_pair().laws, 0.015, stroke=(5.0, -5.0))


def test_scene_errors_in_the_element_list_name_the_element_number():
    data = {
        "chain": {
            "damping": 0.015,
            "elements": [{"law": "trilinear", "eps_max": 2, "f_max": "x", "eps_min": 6, "f_min": -0.3}],
        }
    }
    with pytest.raises(cd.SceneError, match=r"chain\.elements\[0\]\.f_max \(element 1\): must be a number"):
        cd.parse_scene(data)


def _fresh(code: str, **env) -> subprocess.CompletedProcess:
    """`code` in a fresh interpreter (float64 and the cache are per process)."""
    environ = {**os.environ, "PYTHONPATH": str(REPO), "JAX_PLATFORMS": "cpu", **env}
    return subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True, text=True, timeout=120)


def test_float32_warns_once_and_the_cache_is_on_by_default(tmp_path):
    """Without float64 the first chain warns, once, however many are built; with it,
    nothing. The first chain turns the compilation cache on, at `CHAINDIFF_CACHE_DIR`,
    and `off` keeps it off."""
    build = (
        "import jax\n{x64}import chaindiff as cd\n"
        "for _ in range(3):\n    cd.Chain([cd.Trilinear(2.0, 0.3, 6.0, -0.3)] * 2, 0.015)\n"
        "print('cache', jax.config.jax_compilation_cache_dir)\n"
    )
    off = _fresh(build.format(x64=""), CHAINDIFF_CACHE_DIR=str(tmp_path / "cache"))
    assert off.returncode == 0, off.stderr
    assert off.stderr.count("PrecisionWarning: chaindiff: float64 is off") == 1
    assert f"cache {tmp_path / 'cache'}" in off.stdout
    on = _fresh(build.format(x64='jax.config.update("jax_enable_x64", True)\n'), CHAINDIFF_CACHE_DIR="off")
    assert on.returncode == 0, on.stderr
    assert "PrecisionWarning" not in on.stderr
    assert "cache None" in on.stdout


def test_traced_elements_are_taken_as_they_are(trilinear_pair):
    """A traced element number (vmapping over pairs) is not checked: it is the caller's."""
    import jax

    rate = jax.jit(lambda b: cd.critical_rate(trilinear_pair, (24.0, 28.0), 1, b, "extend"))(jnp.asarray(2))
    np.testing.assert_allclose(float(rate), 26.44, atol=1e-2)
