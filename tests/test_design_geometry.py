"""A design in geometry (`vary: geometry`, docs/design.md, "Designing in geometry"):
its scene keys, and the derivatives its steps follow, from the beams' dimensions
through every rod equilibrium to the laws the chain solves with, against central
differences of laws recomputed from scratch."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import chaindiff as cd
from chaindiff._beam import BeamGeometry
from chaindiff._beam._materials import MATERIALS
from chaindiff._design._geometry import geometry_at, labels, linearise, parameter_array, parameters
from chaindiff._laws import CurvedBeam
from chaindiff._laws._stack import stack

POLY = {
    "law": "polynomial",
    "coeffs": [0.0, 0.3293631516, -0.08309484361, 0.001621200375, -0.001055658591, 0.0002167861657],
}
TARGETS = [{"direction": "extend", "element": 1, "rates": [5.0, 20.0]}]


def _scene(design, elements=(POLY, POLY)):
    return {"chain": {"damping": 0.015, "elements": list(elements)}, "design": design}


@pytest.mark.parametrize(
    "design, key, words",
    [
        ({"vary": "shape", "targets": TARGETS}, "design.vary", "'laws'"),
        ({"vary": "geometry", "targets": TARGETS}, "design.tune", "no curved_beam element"),
        ({"geometry": ["apex"], "targets": TARGETS}, "design.geometry", "needs vary: geometry"),
        ({"printer": {"min_thickness": 0.4}, "targets": TARGETS}, "design.printer", "needs vary: geometry"),
        ({"relinearise": 0.02, "targets": TARGETS}, "design.relinearise", "needs vary: geometry"),
    ],
)
def test_geometry_keys_are_refused_with_the_key_that_says_why(design, key, words):
    """On polynomial elements (no beam to build: the check is the parser's)."""
    with pytest.raises(cd.SceneError) as err:
        cd.parse_scene(_scene(design))
    assert err.value.path == key
    assert words in str(err.value)


def test_a_state_moves_where_its_beams_are_linearised_only_once_u_has_moved_far():
    """`DesignState.relinearised(radius)`: u_lin follows u where it is unset (NaN) or
    any entry of u has moved by more than `radius` from it, and stays otherwise (so
    that a step from it keeps the laws it has); radius 0 follows every move."""
    from chaindiff._design._state import DesignState

    def state(u, u_lin):
        z = jnp.zeros(1)
        return DesignState(
            jnp.asarray(u), (), jnp.asarray(0), z, z.astype(int), jnp.zeros((1, 2), bool), False, jnp.asarray(u_lin)
        )

    u = np.array([[0.01, -0.015], [0.0, 0.0]])
    np.testing.assert_array_equal(state(u, np.full_like(u, np.nan)).relinearised(0.02).u_lin, u)
    np.testing.assert_array_equal(state(u, np.zeros_like(u)).relinearised(0.02).u_lin, 0.0)
    far = u + np.array([[0.0, -0.01], [0.0, 0.0]])  # 0.025 from zero in one entry
    np.testing.assert_array_equal(state(far, np.zeros_like(u)).relinearised(0.02).u_lin, far)
    np.testing.assert_array_equal(state(u, np.zeros_like(u)).relinearised(0.0).u_lin, u)
    np.testing.assert_array_equal(state(u, u).relinearised(0.0).u_lin, u)


def test_relinearise_is_a_fraction_of_u_from_zero_to_a_half():
    beam = {"law": "curved_beam", "span": 80, "apex": 3.0, "thickness": 0.5, "width": 2.0, "material": "PLA"}
    design = {"vary": "geometry", "targets": TARGETS}
    for bad in (-0.01, 0.6, "often"):
        with pytest.raises(cd.SceneError) as err:
            cd.parse_scene(_scene(design | {"relinearise": bad}, (beam, beam)))
        assert err.value.path == "design.relinearise"
    spec = cd.parse_scene(_scene(design | {"relinearise": 0.0}, (beam, beam))).design
    assert spec.relinearise == 0.0


def test_a_parameter_layout_names_every_dimension_in_order():
    g = BeamGeometry(80.0, 3.0, [0.45, 0.42, 0.45], 1.7, 3500.0)
    law = _unbuilt(g)
    names = ("apex", "thickness", "width")
    assert labels(law, names) == ["apex", "thickness[0]", "thickness[1]", "thickness[2]", "width"]
    p = parameters(law, names)
    np.testing.assert_array_equal(p, [3.0, 0.45, 0.42, 0.45, 1.7])
    back = geometry_at(g, jnp.asarray(p) * 2, names)
    assert float(back.apex) == 6.0 and float(back.width) == 3.4 and float(back.span) == 80.0
    np.testing.assert_array_equal(np.asarray(back.thickness), [0.9, 0.84, 0.9])


def _unbuilt(g):
    """A law object carrying only `g` (the layout functions read its geometry alone)."""

    class Law:
        geometry = g

    return Law()


def _two_pla_beams():
    """configs/paper_pair_beams_design.yaml's element 2 as demo 5 designed it and at its
    start: PLA, the dimensions a design moves, and their laws."""
    pla = MATERIALS["PLA"]
    geoms = [
        BeamGeometry(80.0, 3.291, [0.470, 0.615, 0.511], 1.839, 3500.0),
        BeamGeometry(80.0, 3.0, [0.50, 0.46, 0.50], 2.2, 3500.0),
    ]
    return pla, geoms, ("apex", "thickness", "width"), [CurvedBeam.of(g, material=pla) for g in geoms]


@pytest.mark.slow  # about 3 min on 2 cores: compiles a beam law's forward-mode derivatives
def test_linearised_beam_laws_move_as_laws_recomputed_from_scratch():
    """Two profiled PLA beams (configs/paper_pair_beams_design.yaml's element 2, at its
    start and as demo 5 designed it): the laws a step
    sees, L(u) + dL/du du (`BeamLinearisation`), with dL/du by forward mode through
    every rod equilibrium (implicit function theorem), against central differences
    of the laws rebuilt from their geometry (`CurvedBeam.of`) at u +- h e_k, for every
    parameter: the force at five elongations on both stable branches and inside the
    spinodal region, and the four extrema.

    h = 1e-5 (relative): the laws are solved to about 1e-10 of f_max, so the
    differences are good to about 1e-5 of each quantity's scale, their truncation (h^2)
    far below; rtol 1e-4, atol 1e-5 of the scale (measured: at most 9e-5 relative, on
    f_max in the clamp's thickness). Not element 1's start: there its path changes
    kind: a law recomputed at thickness[0] (1 - 1e-5) follows another snap path, its
    force at e = 1.5 mm 3e-6 N off the line through the other two (central difference
    0.206 N, one-sided on the + side and the tangent 0.057 N, per unit of u): the law
    jumps in the geometry there, and the tangent is that of the side the path is on
    (docs/design.md, "Designing in geometry")."""
    pla, geoms, names, laws = _two_pla_beams()
    p0 = jnp.asarray(np.stack([parameters(law, names) for law in laws]))
    u = jnp.zeros_like(p0)
    lin, ok = linearise(stack(laws), (0, 1), p0, u, names)
    assert bool(np.all(ok))
    es = jnp.asarray([0.2, 1.5, 3.0, 4.8, 5.6])

    def observed(laws):
        ext = jax.vmap(lambda law: law.extrema())(laws)
        f = jax.vmap(lambda law: law.force(es))(laws)
        return jnp.concatenate([f, jnp.stack([ext.eps_max, ext.f_max, ext.eps_min, ext.f_min], axis=1)], axis=1)

    at0 = observed(lin.at(u))
    np.testing.assert_allclose(at0, observed(stack(laws)), rtol=0, atol=1e-12)  # exact at u_ref
    scale = np.abs(np.asarray(at0)).max(axis=1, keepdims=True)
    h = 1e-5
    for k in range(p0.shape[1]):
        du = jnp.zeros_like(u).at[:, k].set(1.0)
        _, tangent = jax.jvp(lambda v: observed(lin.at(v)), (u,), (du,))

        def rebuilt(sign, du=du):
            return observed(
                stack(
                    [
                        CurvedBeam.of(geometry_at(g, p0[i] * (1 + sign * h * du[i]), names), material=pla)
                        for i, g in enumerate(geoms)
                    ]
                )
            )

        fd = (rebuilt(+1) - rebuilt(-1)) / (2 * h)
        tangent, fd = np.asarray(tangent), np.asarray(fd)
        error = np.abs(tangent - fd)
        assert np.all(error <= 1e-4 * np.abs(fd) + 1e-5 * scale), (names[0] if k == 0 else k, error.max())


def test_the_box_keeps_the_printers_bounds_two_percent_inside():
    """`_box`: u bounds from p = p0 (1 + u), by hand: thickness 0.5 with min 0.4 gives
    u >= 1.02 * 0.4 / 0.5 - 1 = -0.184; span 80 with max 90 gives u <= 90 / (1.02 * 80)
    - 1; a dimension without a bound only keeps a tenth of its start (u >= -0.9)."""
    from chaindiff._design._problem import _box
    from chaindiff._design._spec import DesignSpec, Printer

    spec = DesignSpec((1,), (), vary="geometry", printer=Printer(min_thickness=0.4, max_span=90.0))
    theta0 = np.asarray([[3.0, 0.5, 80.0, 2.0]])
    lower, upper = _box(theta0, ("apex", "thickness", "span", "width"), spec)
    np.testing.assert_allclose(lower[0], [-0.9, 1.02 * 0.4 / 0.5 - 1, -0.9, -0.9])
    np.testing.assert_allclose(upper[0], [np.inf, np.inf, 90.0 / (1.02 * 80.0) - 1, np.inf])
    laws = _box(theta0, (), DesignSpec((1,), ()))
    assert np.all(np.isneginf(laws[0])) and np.all(np.isposinf(laws[1]))


def test_export_is_refused_for_a_design_of_polynomial_laws(tmp_path, capsys):
    """`design --export` writes designed beams: on demo 1 (polynomial laws) it is a
    usage error, exit 2, before any solve."""
    from chaindiff._cli import main

    code = main(
        [
            "design",
            str(Path(__file__).resolve().parents[1] / "configs" / "paper_two_element_poly_design.yaml"),
            "--out",
            str(tmp_path / "d.yaml"),
            "--export",
            str(tmp_path / "print"),
        ]
    )
    assert code == 2
    assert "needs design.vary: geometry" in capsys.readouterr().err
    assert not (tmp_path / "print").exists()


def test_a_designed_beam_names_the_bounds_it_breaks_and_sits_at():
    """`printable` and `at_bounds` on a hand-made row: thickness 0.41 keeps 0.4 but sits
    within 5 % of it; span 81 breaks 80; width 9.6 sits within 5 % of 10; strain 1.5 %
    breaks PLA's 1.43 %, and with `strain: false` is not checked."""
    from chaindiff._design._geometry import at_bounds, printable
    from chaindiff._design._spec import DesignSpec, Printer

    row = {"thickness": [0.5, 0.41], "span": 81.0, "width": 9.6, "strain": 0.015, "allowable_strain": 50 / 3500}
    spec = DesignSpec((1,), (), vary="geometry", printer=Printer(max_span=80.0, max_width=10.0))
    broken = printable(row, spec)
    assert [x.split()[0] for x in broken] == ["span", "largest"]
    assert "81 mm is above max_span 80 mm" in broken[0] and "1.5 % is above the allowable 1.43 %" in broken[1]
    assert [x.split()[0] for x in at_bounds(row, spec)] == ["thickness", "span", "width", "largest"]
    quiet = DesignSpec((1,), (), vary="geometry", printer=Printer(max_span=80.0, max_width=10.0, strain=False))
    assert [x.split()[0] for x in printable(row, quiet)] == ["span"]


GEOMETRY_TARGETS = [{"direction": "extend", "element": 1, "rates": [5.0, 20.0]}]


def _parse_in_geometry(design, tune_all=True):
    """`parse_design` of a design in geometry over two curved-beam elements, without
    building their laws (the primitives are the scene parser's)."""
    from chaindiff._design._spec import parse_design
    from chaindiff._scene_values import _keys, _mapping, _number

    d = {"vary": "geometry", "targets": GEOMETRY_TARGETS, **design}
    if not tune_all:
        d["tune"] = [1]
    return parse_design(d, 2, [], (5.0, 60.0), _number, _keys, _mapping, [1, 2])


@pytest.mark.parametrize(
    "robust, tune_all, key, words",
    [
        ({"thickness": 0.03, "f_max": 0.05}, True, "design.robust.f_max", "tolerances in mm"),
        ({"motor": 1.0}, True, "design.robust", "needs a tolerance in mm"),
        ({"span": 0.2}, True, "design.robust.span", "does not move span"),
        ({"thickness": 0.03}, False, "design.tune", "tune element 2 too"),
        ({"thickness": -0.03}, True, "design.robust.thickness", ">= 0"),
    ],
)
def test_a_robust_design_in_geometry_refuses_what_it_cannot_draw(robust, tune_all, key, words):
    with pytest.raises(cd.SceneError) as err:
        _parse_in_geometry({"robust": robust}, tune_all)
    assert err.value.path == key
    assert words in str(err.value)


def test_tolerances_in_mm_belong_to_a_design_in_geometry():
    with pytest.raises(cd.SceneError) as err:
        cd.parse_scene(_scene({"targets": TARGETS, "robust": {"thickness": 0.03}}))
    assert err.value.path == "design.robust.thickness"
    spec = _parse_in_geometry({"robust": {"apex": 0.1, "thickness": 0.03, "motor": 0.0, "mc": 50}})
    assert spec.robust.tolerances == (("apex", 0.1), ("thickness", 0.03)) and spec.robust.in_mm
    assert spec.robust.mc == 50 and spec.robust.motor == 0.0


def test_dimension_errors_move_a_thickness_profile_as_a_whole():
    """`dimension_errors`: in mm, p0 u is uniform in +-tolerance (checked: inside the
    bounds, and 4000 draws of a uniform reach within 1 % of both ends); the three
    profile values of one element share one error; width, without a tolerance, none;
    the elements and the dimensions draw independently (correlation below 0.1, against
    0.016 for 4000 independent draws' standard error)."""
    from chaindiff._design._robust import dimension_errors
    from chaindiff._design._spec import Robust

    robust = Robust(tolerances=(("apex", 0.1), ("thickness", 0.03)))
    names = ("apex", "thickness[0]", "thickness[1]", "thickness[2]", "width")
    p0 = np.asarray([[3.6, 0.576, 0.41, 0.419, 2.3], [3.3, 0.47, 0.615, 0.511, 1.8]])
    u = dimension_errors(robust, names, p0, 4000, seed=0)
    assert u.shape == (4000, 2, 5)
    mm = u * p0
    for k, tol in ((0, 0.1), (1, 0.03)):
        assert np.all(np.abs(mm[:, :, k]) <= tol) and np.all(np.abs(mm[:, :, k]).max(axis=0) > 0.99 * tol)
    np.testing.assert_allclose(mm[:, :, 2], mm[:, :, 1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(mm[:, :, 3], mm[:, :, 1], rtol=0, atol=1e-15)
    assert np.all(mm[:, :, 4] == 0)
    assert abs(np.corrcoef(mm[:, 0, 1], mm[:, 1, 1])[0, 1]) < 0.1
    assert abs(np.corrcoef(mm[:, 0, 0], mm[:, 0, 1])[0, 1]) < 0.1
    again = dimension_errors(robust, names, p0, 4000, seed=0)
    np.testing.assert_array_equal(u, again)  # the loss's draws are constants of the run


@pytest.mark.slow  # about 2 min on 2 cores: a beam law's forward-mode derivatives and the drawn beams' laws
def test_drawn_prints_as_the_loss_sees_them_and_as_the_monte_carlo_recomputes_them():
    """A robust design in geometry draws prints twice (docs/design.md, "Robust design
    in geometry"): the loss linearises every drawn print at its own geometry
    (`linearise(..., draws)`, `BeamLinearisation.drawn_at`), the Monte-Carlo check
    recomputes every drawn beam (`beam_draws`). On the two PLA beams of the test above,
    three draws of thickness +-0.03 mm and apex +-0.1 mm:

    - each drawn geometry is the nominal one moved by its error (one offset for the
      whole profile, within the tolerances);
    - both the loss's drawn laws (at u_ref, where a step evaluates them) and the Monte
      Carlo's are the rod model's laws of the drawn geometry (`CurvedBeam.of`), at
      five elongations and the four extrema, to 1e-9 N or mm (the same equilibria,
      solved to about 1e-10 of f_max);
    - laws linearised in u carry their dimensions linearised, exactly: at u = 0.01
      (every entry) `parameter_array` of them is p0 (1 + u) to 1e-12 mm, nominal and
      drawn (what `DesignProblem.u_of` reads u back from, inside a step)."""
    from chaindiff._design._robust import beam_draws, dimension_errors
    from chaindiff._design._spec import Robust

    pla, geoms, names, laws = _two_pla_beams()
    chain = cd.Chain(laws, 0.015)
    robust = Robust(tolerances=(("apex", 0.1), ("thickness", 0.03)))
    count, seed = 3, 3
    chains, ok = beam_draws(chain, robust, count, seed)
    assert bool(np.all(ok))
    p0 = jnp.asarray(np.stack([parameters(law, names) for law in laws]))
    du = dimension_errors(robust, tuple(labels(laws[0], names)), p0, count, seed)
    u = jnp.zeros_like(p0)
    lin, lin_ok = linearise(stack(laws), (0, 1), p0, u, names, jnp.asarray(du))
    assert lin_ok.shape == (1 + count, 2) and bool(np.all(lin_ok))
    es = jnp.asarray([0.2, 1.5, 3.0, 4.8, 5.6])

    def observed(laws):
        ext = jax.vmap(lambda law: law.extrema())(laws)
        f = jax.vmap(lambda law: law.force(es))(laws)
        return np.asarray(jnp.concatenate([f, jnp.stack([ext.eps_max, ext.f_max, ext.eps_min, ext.f_min], 1)], 1))

    for k in range(count):
        drawn = jax.tree.map(lambda x, k=k: x[k], chains.laws[0])
        offset = np.asarray(drawn.geometry.thickness) - np.stack([np.asarray(g.thickness) for g in geoms])
        assert np.all(np.abs(offset) <= 0.03) and np.allclose(offset, offset[:, :1], rtol=0, atol=1e-12)
        assert np.all(np.abs(np.asarray(drawn.geometry.apex) - [g.apex for g in geoms]) <= 0.1)
        rebuilt = stack(
            [CurvedBeam.of(jax.tree.map(lambda x, i=i: x[i], drawn.geometry), material=pla) for i in range(2)]
        )
        exact = observed(rebuilt)
        np.testing.assert_allclose(observed(drawn), exact, rtol=0, atol=1e-9)
        np.testing.assert_allclose(observed(lin.drawn_at(k, u)), exact, rtol=0, atol=1e-9)
        moved = parameter_array(lin.drawn_at(k, u + 0.01).geometry, names)
        np.testing.assert_allclose(np.asarray(moved), np.asarray(p0 * (1 + 0.01 + du[k])), rtol=0, atol=1e-12)
    moved = parameter_array(lin.at(u + 0.01).geometry, names)
    np.testing.assert_allclose(np.asarray(moved), np.asarray(p0 * 1.01), rtol=0, atol=1e-12)


def test_a_design_in_geometry_starts_a_law_from_its_beam_fit_or_says_how():
    """A tuned polynomial element in a design in geometry: with `fit: {beam: ...}` it is
    tunable (the design starts it from its closest beam); without, the refusal names
    the key that makes it so."""
    from chaindiff._design._spec import parse_design
    from chaindiff._scene_values import _keys, _mapping, _number

    d = {"vary": "geometry", "targets": GEOMETRY_TARGETS}
    spec = parse_design(d, 2, [1, 2], (5.0, 60.0), _number, _keys, _mapping, [], [1, 2])
    assert spec.tune == (1, 2) and spec.in_geometry
    with pytest.raises(cd.SceneError) as err:
        parse_design({**d, "tune": [1, 2]}, 2, [1, 2], (5.0, 60.0), _number, _keys, _mapping, [], [2])
    assert err.value.path == "design.tune"
    assert "element 1 is not curved_beam" in str(err.value) and "fit: {beam: {material: PLA}}" in str(err.value)


def test_two_beams_within_the_distinct_bound_in_every_dimension_are_named():
    """`indistinct` on hand rows: beams 1 and 2 differ by at most 0.0625 mm (apex 3.5 /
    3.5625, exact in binary; thicknesses within 0.02), under `distinct` 0.1, so they
    are a pair with gap 0.0625; beam 3 differs from both by 0.5 mm in width; a profile
    of another length is told apart by it; with distinct 0.0625 no pair is (strict)."""
    from chaindiff._design._geometry import indistinct

    def row(element, apex, thickness, width):
        return {"element": element, "apex": apex, "thickness": thickness, "span": 80.0, "width": width, "beams": 2}

    rows = [
        row(1, 3.5, [0.50, 0.42, 0.45], 2.0),
        row(2, 3.5625, [0.52, 0.42, 0.44], 2.0),
        row(3, 3.5, [0.50, 0.42, 0.45], 2.5),
        row(4, 3.5, [0.50, 0.45], 2.0),
    ]
    pairs = indistinct(rows, 0.1)
    assert [(a["element"], b["element"]) for a, b, _ in pairs] == [(1, 2)]
    assert pairs[0][2] == 0.0625
    assert indistinct(rows, 0.0625) == []


@pytest.mark.slow  # about 1 min on 2 cores: two beam fits of a few steps
def test_a_design_in_geometry_of_laws_starts_from_the_beams_their_fits_ask_for():
    """tests/data/paper_pair_poly_beams_design.yaml (the quintic pair, each with
    `fit: {beam: {span: 80, profile: 3, ...}}`), its fits cut to 3 steps: the design
    starts from a chain whose two elements are those fitted beams, made as each
    element's request says (span 80, not the fit's default 60; three thickness
    values; inside the request's bounds), and reports each fit's residual and extrema
    errors against the quintic it replaces."""
    import dataclasses

    from chaindiff._cli_design import _start_beams

    scene = cd.load_scene(Path(__file__).resolve().parent / "data" / "paper_pair_poly_beams_design.yaml")
    fits = {i: dataclasses.replace(r, steps=3) for i, r in scene.beam_fits.items()}
    scene = dataclasses.replace(scene, beam_fits=fits)
    chain, fitted = _start_beams(scene, scene.design)
    assert sorted(fitted) == [0, 1]
    for i, fit in fitted.items():
        law = chain.law(i)
        assert isinstance(law, CurvedBeam) and law.material.name == "PLA"
        g = law.geometry
        assert float(g.span) == 80.0 and np.asarray(g.thickness).shape == (3,)
        assert np.all(np.asarray(g.thickness) >= 0.4) and 1.0 <= float(g.width) <= 10.0
        np.testing.assert_allclose(np.asarray(law.f), np.asarray(fit.law.f), rtol=0, atol=1e-12)
        assert set(fit.errors) == {"eps_max", "f_max", "eps_min", "f_min"} and np.isfinite(fit.residual)
    assert isinstance(scene.chain.law(0), cd.Polynomial)  # the scene itself is left as it was
