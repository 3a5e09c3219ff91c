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
from chaindiff._design._geometry import geometry_at, labels, linearise, parameters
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
    ],
)
def test_geometry_keys_are_refused_with_the_key_that_says_why(design, key, words):
    """On polynomial elements (no beam to build: the check is the parser's)."""
    with pytest.raises(cd.SceneError) as err:
        cd.parse_scene(_scene(design))
    assert err.value.path == key
    assert words in str(err.value)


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
    pla = MATERIALS["PLA"]
    geoms = [
        BeamGeometry(80.0, 3.291, [0.470, 0.615, 0.511], 1.839, 3500.0),
        BeamGeometry(80.0, 3.0, [0.50, 0.46, 0.50], 2.2, 3500.0),
    ]
    names = ("apex", "thickness", "width")
    laws = [CurvedBeam.of(g, material=pla) for g in geoms]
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
