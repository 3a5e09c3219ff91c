"""Scene files: the minimal scene parses; every malformed scene gets a SceneError
naming the key path (table-driven, plus a property-based mutation search)."""

import copy
import math

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import chaindiff as cd

MINIMAL = """
chain:
  damping: 0.015
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 6.0, f_min: -0.05}
    - {law: polynomial, coeffs: [0.0, 0.60, -0.158, -0.00185, 0.00174]}
"""


def minimal():
    return yaml.safe_load(MINIMAL)


def test_minimal_scene_parses():
    scene = cd.parse_scene(minimal())
    assert scene.chain.n == 2
    assert scene.schedule is None and scene.rate is None
    np.testing.assert_allclose(np.asarray(scene.chain.damping), [0.015])
    assert isinstance(scene.laws[0], cd.Trilinear) and isinstance(scene.laws[1], cd.Polynomial)


def test_full_scene_parses(tmp_path):
    (tmp_path / "data.csv").write_text(
        "# eps, F\n"
        + "\n".join(f"{e},{0.6 * e - 0.158 * e**2 - 0.00185 * e**3 + 0.00174 * e**4}" for e in np.linspace(0, 9, 40))
    )
    text = """
name: full
chain:
  damping: [0.01, 0.02]
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 6.0, f_min: -0.35, k1: 0.2, series_spring: 0.8}
    - {law: polynomial, fit: {csv: data.csv, degree: 4}}
    - {law: polynomial, coeffs: [0.0, 0.60, -0.158, -0.00185, 0.00174], series_spring: 0.05, series_damping: 1.0e-4}
input:
  schedule: [[0.0, 0.3, 24.0], {t_start: 0.3, t_end: 0.6, rate: -24.0}]
  initial: [0.0, 0.0, 0.0]
solver: {name: tsit5, rtol: 1.0e-8, atol: 1.0e-10, max_steps: 5000}
critical: {rates: [1.0, 100.0]}
"""
    path = tmp_path / "full.yaml"
    path.write_text(text)
    scene = cd.load_scene(path)
    assert scene.name == "full" and scene.chain.n == 3
    assert scene.chain.spring_index == (0,) and scene.chain.fold_index == (2,)
    assert scene.solver == cd.Solver(name="tsit5", rtol=1e-8, atol=1e-10, max_steps=5000)
    assert scene.rates == (1.0, 100.0)
    assert [s.rate for s in scene.schedule.segments] == [24.0, -24.0]
    np.testing.assert_allclose(np.asarray(scene.laws[1].coeffs), [0.0, 0.60, -0.158, -0.00185, 0.00174], atol=1e-9)


def _set(path, value):
    def edit(d):
        node = d
        for key in path[:-1]:
            node = node[key]
        if value is DELETE:
            del node[path[-1]]
        else:
            node[path[-1]] = value
        return d

    return edit


DELETE = object()
E0 = ("chain", "elements", 0)
E1 = ("chain", "elements", 1)

CASES = [
    # (edit, expected key path, message fragment)
    (_set(("chain",), DELETE), "chain", "missing"),
    (_set(("chain", "damping"), DELETE), "chain.damping", "missing"),
    (_set(("chain", "elements"), DELETE), "chain.elements", "missing"),
    (_set(("chain", "elements"), []), "chain.elements", "empty"),
    (_set(("chain", "elements"), "two"), "chain.elements", "list"),
    (_set(("chain", "damping"), "lots"), "chain.damping", "must be a number"),
    (_set(("chain", "damping"), float("nan")), "chain.damping", "finite"),
    (_set(("chain", "damping"), -0.015), "chain.damping", "positive"),
    (_set(("chain", "damping"), 0), "chain.damping", "positive"),
    (_set(("chain", "damping"), [0.01, 0.02]), "chain.damping", "one value per inner node"),
    (_set(("chain", "damping"), True), "chain.damping", "must be a number"),
    (_set(("chain", "extra"), 1), "chain.extra", "unknown key"),
    (_set(("colour",), "red"), "colour", "unknown key"),
    (_set(E0 + ("f_max",), "big"), "chain.elements[0].f_max", "must be a number"),
    (_set(E0 + ("f_max",), DELETE), "chain.elements[0].f_max", "missing"),
    (_set(E0 + ("f_max",), 0.0), "chain.elements[0].f_max", "positive"),
    (_set(E0 + ("f_max",), -0.3), "chain.elements[0].f_max", "positive"),
    (_set(E0 + ("f_max",), float("inf")), "chain.elements[0].f_max", "finite"),
    (_set(E0 + ("eps_min",), 1.0), "chain.elements[0].eps_min", "greater than eps_max"),
    (_set(E0 + ("eps_min",), 2.0), "chain.elements[0].eps_min", "greater than eps_max"),
    (_set(E0 + ("eps_max",), -1.0), "chain.elements[0].eps_max", "positive"),
    (_set(E0 + ("f_min",), 0.5), "chain.elements[0].f_min", "less than f_max"),
    (_set(E0 + ("k1",), -1.0), "chain.elements[0].k1", "positive"),
    (_set(E0 + ("law",), "quadratic"), "chain.elements[0].law", "'polynomial' or 'curved_beam"),
    (_set(E0 + ("law",), DELETE), "chain.elements[0].law", "missing"),
    (_set(E0 + ("coeffs",), [1, 2, 3, 4]), "chain.elements[0].coeffs", "unknown key"),
    (_set(E0 + ("series_spring",), -2.0), "chain.elements[0].series_spring", "positive"),
    (_set(E0 + ("series_damping",), 1e-4), "chain.elements[0].series_damping", "needs series_spring"),
    (_set(("chain", "elements", 0), "trilinear"), "chain.elements[0]", "mapping"),
    (_set(E1 + ("coeffs",), [0.0, 1.0, 0.0, 0.1]), "chain.elements[1]", "not bistable"),
    (_set(E1 + ("coeffs",), [0.0, 1.0, 0.0, -0.1]), "chain.elements[1]", "no force minimum"),
    (_set(E1 + ("coeffs",), [0.0, 1.0]), "chain.elements[1].coeffs", "at least 4"),
    (_set(E1 + ("coeffs",), [0.0, 1.0, "x", 0.1]), "chain.elements[1].coeffs[2]", "must be a number"),
    (_set(E1 + ("coeffs",), DELETE), "chain.elements[1]", "exactly one of 'coeffs' or 'fit'"),
    (_set(E1 + ("fit",), {"points": [[0, 0]]}), "chain.elements[1]", "exactly one of 'coeffs' or 'fit'"),
    (_set(("input",), {"rate": 0.0}), "input.rate", "non-zero"),
    (_set(("input",), {"rate": 1.0, "schedule": [[0, 1, 1]]}), "input", "either 'rate' or 'schedule'"),
    (_set(("input",), {"schedule": [[0, 1]]}), "input.schedule[0]", "[t_start, t_end, rate]"),
    (_set(("input",), {"schedule": [[1, 0, 5]]}), "input.schedule", "t_end must be greater"),
    (_set(("input",), {"initial": [0.0]}), "input.initial", "list of 2 numbers"),
    (_set(("input",), {"duration": -1}), "input.duration", "positive"),
    (_set(("input",), {"speed": 3}), "input.speed", "unknown key"),
    (_set(("solver",), {"name": "euler"}), "solver.name", "must be one of"),
    (_set(("solver",), {"max_steps": 1.5}), "solver.max_steps", "positive integer"),
    (_set(("solver",), {"rtol": 0}), "solver.rtol", "positive"),
    (_set(("critical",), {"rates": [10, 1]}), "critical.rates", "lo < hi"),
    (_set(("name",), 3), "name", "must be a string"),
]


@pytest.mark.parametrize("edit,path,fragment", CASES)
def test_malformed_scenes_name_the_key_path(edit, path, fragment):
    data = edit(minimal())
    with pytest.raises(cd.SceneError) as info:
        cd.parse_scene(data)
    assert info.value.path == path
    assert fragment in info.value.message
    assert "\n" not in str(info.value)


def test_top_level_must_be_a_mapping():
    for data in (None, [], "chain", 3):
        with pytest.raises(cd.SceneError, match="mapping"):
            cd.parse_scene(data)


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(cd.SceneError, match="cannot read"):
        cd.load_scene(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("chain: [unclosed\n")
    with pytest.raises(cd.SceneError, match="invalid YAML at line"):
        cd.load_scene(bad)
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(cd.SceneError, match="cannot read"):
        cd.load_scene(binary)


# -- property-based: random mutations never escape as anything but SceneError ------

JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.lists(st.floats(-1, 1), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


ALL_PATHS = [p for p in _paths(minimal()) if p]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(ALL_PATHS), JUNK, st.booleans())
# found by hypothesis: a coefficient of 6e305 overflowed numpy's companion matrix (LinAlgError)
@example(path=("chain", "elements", 1, "coeffs", 2), junk=6.2559721093208594e305, delete=False)
# and, once the parsed laws' extrema were checked: F(0) = 9e15 N left f_min == f_max in floating point
@example(path=("chain", "elements", 1, "coeffs", 0), junk=9007199254740992.0, delete=False)
# and: a_3 = -1.5e8 put eps_max at 3.7e-5 and eps_min at 6.3e10 mm, inside one cell of
# the extrema's grid, where the law's own extrema gave f_max = -6e-13
@example(path=("chain", "elements", 1, "coeffs", 3), junk=-146546121.0, delete=False)
def test_mutated_scenes_either_parse_or_raise_scene_error(path, junk, delete):
    data = copy.deepcopy(minimal())
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete and isinstance(node, dict):
        del node[path[-1]]
    else:
        node[path[-1]] = junk
    try:
        scene = cd.parse_scene(data)
    except cd.SceneError as err:
        # the error names the mutated section, and the mutated element where it was one
        assert err.path.split(".")[0].split("[")[0] == path[0], (err.path, path)
        if path[:2] == ("chain", "elements") and len(path) > 2:
            assert err.path.startswith(f"chain.elements[{path[2]}]") or "[" not in err.path, (err.path, path)
        assert "\n" not in str(err)
        return
    # A mutation that still parses must still be a valid, bistable chain, and written
    # back it parses to the same chain.
    ext = scene.chain.extrema()
    for x in (ext.eps_max, ext.f_max, ext.eps_min, ext.f_min):
        assert all(math.isfinite(float(v)) for v in np.asarray(x))
    assert np.all(np.asarray(ext.eps_max) < np.asarray(ext.eps_min))
    assert np.all(np.asarray(ext.f_min) < np.asarray(ext.f_max)) and np.all(np.asarray(ext.f_max) > 0)
    damping = np.asarray(scene.chain.damping)
    assert np.all(np.isfinite(damping)) and np.all(damping > 0)
    again = cd.parse_scene(cd.scene_dict(scene)).chain.extrema()
    np.testing.assert_allclose(np.asarray(again.eps_max), np.asarray(ext.eps_max), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(again.f_max), np.asarray(ext.f_max), rtol=1e-12)
