"""What a user gets for a curved-beam element beside its law (docs/beams.md): its
material, the strain warning, `chaindiff laws` (numbers, shapes, a figure) and the
files a maker prints (DXF and STL, read back).

References: the tri-linear law's zeros in closed form; the beam's own equilibrium
equations (the shape at an extremum carries the law's force there, and its midpoint
sits at apex - e); the shoelace area of the outline's loops, against the DXF read back
and the STL's volume (area x width, exact for an extrusion)."""

import json
import warnings

import ezdxf
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import chaindiff as cd
from chaindiff._beam import MATERIALS, BeamGeometry
from chaindiff._beam._export import export_element, loops, outline, signed_area
from chaindiff._beam._shape import beam_shape
from chaindiff._cli import main
from chaindiff._laws import CurvedBeam, StrainWarning, law_summary

PLA_ELEMENT = {"law": "curved_beam", "span": 40, "apex": 4, "thickness": 0.5, "width": 5, "material": "PLA"}


def _scene(*elements):
    return {"name": "beams", "chain": {"damping": 0.05, "elements": list(elements)}}


@pytest.fixture(scope="module")
def pla():
    """The uniform PLA-sized element (span 40, apex 4, t 0.5, width 5, two beams)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StrainWarning)
        return cd.parse_scene(_scene(PLA_ELEMENT)).chain.law(0)


def test_a_material_gives_the_modulus_and_a_modulus_given_replaces_it(pla):
    assert float(pla.geometry.modulus) == MATERIALS["PLA"].modulus
    assert pla.material.name == "PLA"
    spec = PLA_ELEMENT | {"modulus": 3000}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StrainWarning)
        law = cd.parse_scene(_scene(spec)).chain.law(0)
    assert float(law.geometry.modulus) == 3000.0 and law.material.modulus == 3000.0
    # forces scale with E exactly (the same geometry)
    np.testing.assert_allclose(float(law.extrema().f_max), float(pla.extrema().f_max) * 3000 / 3500, rtol=1e-9)


@pytest.mark.parametrize(
    "change, key, fragment",
    [
        ({"material": "wood"}, r"elements\[0\]\.material", "unknown material 'wood'"),
        ({"material": None}, r"elements\[0\]\.material", "unknown material"),
        ({"allowable_strain": 2}, r"elements\[0\]\.allowable_strain", "is a fraction"),
        ({"strain": "ignore"}, r"elements\[0\]\.strain", "'warn' or 'error'"),
    ],
)
def test_bad_material_keys_are_refused_with_their_key(change, key, fragment):
    with pytest.raises(cd.SceneError, match=key) as err:
        cd.parse_scene(_scene(PLA_ELEMENT | change))
    assert fragment in str(err.value)


def test_a_beam_needs_a_material_or_a_modulus():
    spec = {k: v for k, v in PLA_ELEMENT.items() if k != "material"}
    with pytest.raises(cd.SceneError, match="material .* or its modulus"):
        cd.parse_scene(_scene(spec))


def test_a_strain_above_the_allowable_warns_with_its_value_or_is_an_error():
    """The PLA element strains to 4.00 % at a surface between rest and its second
    stable state (3.81 % bending and 0.20 % axial, tests/test_beam.py), above PLA's
    allowable 1.43 %: a warning with both values, or with `strain: error` a scene
    error; a larger allowable strain is quiet."""
    with pytest.warns(StrainWarning, match=r"is 4\.00 % .* above PLA's allowable 1\.43 %"):
        cd.parse_scene(_scene(PLA_ELEMENT))
    with pytest.raises(cd.SceneError, match=r"elements\[0\]\.strain.*4\.00 %"):
        cd.parse_scene(_scene(PLA_ELEMENT | {"strain": "error"}))
    with warnings.catch_warnings():
        warnings.simplefilter("error", StrainWarning)
        cd.parse_scene(_scene(PLA_ELEMENT | {"allowable_strain": 0.05}))


def test_the_mass_is_the_beams_volume_times_the_density(pla):
    """Two beams, both halves: arc length of the cosine arch (numerical quadrature,
    numpy) x t x width x density."""
    x = np.linspace(0.0, 40.0, 200001)
    slope = 4 * np.pi / 40 * np.sin(2 * np.pi * x / 40)
    arc = np.trapezoid(np.sqrt(1 + slope**2), x)
    expected = 2 * arc * 0.5 * 5 * 1.24e-3  # g
    np.testing.assert_allclose(pla.mass(), expected, rtol=1e-4)  # the rod's chords: 1/n^2


def test_a_trilinear_laws_summary_has_its_closed_form_zeros():
    law = cd.Trilinear(eps_max=1.0, f_max=2.0, eps_min=5.0, f_min=-1.0, k1=3.0)
    s = law_summary(law)
    unstable = 1.0 + 2.0 * (5.0 - 1.0) / 3.0
    np.testing.assert_allclose(s["zeros"], [0.0, unstable, 5.0 + 1.0 / 3.0], atol=1e-9)
    assert s["law"] == "trilinear" and s["max_strain"] is None
    assert [s["eps_max"], s["f_max"], s["eps_min"], s["f_min"]] == [1.0, 2.0, 5.0, -1.0]


def test_a_beams_summary_and_its_shapes_at_the_extrema(pla):
    """The shapes at rest, e_max and e_min are equilibria of the rod with the law's
    forces there (within 2e-3 of f_max: the law's kinks are located on Hermite
    interpolants of the path, whose nodes are 0.14 mm apart) and the midpoint at
    apex - e; the summary's zeros are the rest state, the unstable zero and the
    second stable state (7.874 mm, tests/test_beam.py)."""
    s = law_summary(pla)
    assert s["law"] == "curved_beam" and s["material"] == "PLA"
    np.testing.assert_allclose([s["zeros"][0], s["zeros"][-1]], [0.0, 7.874], atol=1e-3)
    assert len(s["zeros"]) == 3 and s["eps_max"] < s["zeros"][1] < s["eps_min"]
    assert s["range"] == [pytest.approx(-1.0), pytest.approx(9.0)]  # the stroke, -0.25 to 2.25 apex
    assert s["max_strain"]["total"] > s["allowable_strain"]
    for e, f in ((0.0, 0.0), (s["eps_max"], s["f_max"]), (s["eps_min"], s["f_min"])):
        x, y, force = beam_shape(pla.geometry, e)
        assert abs(force - f) < 2e-3 * s["f_max"]
        mid = np.asarray(x).size // 2
        np.testing.assert_allclose([float(x[mid]), float(y[mid])], [20.0, 4.0 - e], atol=1e-9)
        np.testing.assert_allclose(float(y[0]), 0.0, atol=1e-12)


@pytest.mark.parametrize("thickness", [0.5, [0.6, 0.4, 0.5]], ids=["uniform", "profile"])
def test_the_print_files_read_back_as_one_watertight_solid(tmp_path, thickness):
    """The DXF re-opens with closed polylines whose areas add up to the outline's; the
    STL is watertight, one body, with volume = area x width to 1e-6 (float32 vertices)."""
    g = BeamGeometry(40.0, 4.0, thickness, 5.0, 3500.0)
    files = export_element(g, tmp_path, "element1")
    area = files["area"]
    dxf = ezdxf.readfile(files["dxf"])
    polylines = list(dxf.modelspace().query("LWPOLYLINE"))
    assert polylines and all(p.closed for p in polylines)
    read = sum(signed_area(np.array([(p[0], p[1]) for p in pl.get_points()])) for pl in polylines)
    np.testing.assert_allclose(read, area, rtol=1e-12)
    # the outline holds the beams: more area than the frame alone, holes between them
    assert len(loops(outline(g))) == 1 + g.beams + 1
    mesh = trimesh.load(files["stl"])
    assert mesh.is_watertight and mesh.body_count == 1
    np.testing.assert_allclose(mesh.volume, area * 5.0, rtol=1e-6)


def test_chaindiff_laws_reports_every_kind_of_law(capsys, tmp_path):
    """One beam and one quintic: the JSON document the issue names, the figure, and
    the beam's print files with --export."""
    scene = tmp_path / "mixed.yaml"
    beam = PLA_ELEMENT | {"allowable_strain": 0.05}
    scene.write_text(json.dumps(_scene(beam, {"law": "polynomial", "coeffs": [0, 1.2, -0.9, 0.15]})))
    out, export = tmp_path / "out", tmp_path / "print"
    code = main(["laws", str(scene), "--json", "--out", str(out), "--export", str(export)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    kinds = [e["law"] for e in doc["elements"]]
    assert kinds == ["curved_beam", "polynomial"]
    for e in doc["elements"]:
        assert {"eps_max", "f_max", "eps_min", "f_min", "zeros", "range", "curve", "max_strain"} <= set(e)
        assert len(e["curve"]["e"]) == len(e["curve"]["f"])
    assert doc["elements"][1]["max_strain"] is None
    assert (out / "laws.png").stat().st_size > 10_000
    assert (export / "element1.dxf").exists() and (export / "element1.stl").exists()
    assert not (export / "element2.dxf").exists()  # a polynomial has no geometry
    law = CurvedBeam.of(BeamGeometry(40.0, 4.0, 0.5, 5.0, 3500.0))
    np.testing.assert_allclose(doc["elements"][0]["f_max"], float(law.extrema().f_max), rtol=1e-12)
    np.testing.assert_allclose(
        doc["elements"][0]["curve"]["f"][50], float(law.force(jnp.asarray(doc["elements"][0]["curve"]["e"][50])))
    )


def test_the_command_line_says_a_beams_strain_warning_in_one_line(capsys, tmp_path):
    scene = tmp_path / "pla.yaml"
    scene.write_text(json.dumps(_scene(PLA_ELEMENT)))
    assert main(["laws", str(scene), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    warned = [line for line in err if "warning" in line]
    assert len(warned) == 1 and warned[0].startswith("chaindiff: warning: chain.elements[0]: its largest strain")
    assert "4.00 %" in warned[0] and "_scene_elements.py" not in "\n".join(err)


def test_a_modulus_without_a_material_gives_no_mass_and_writes_back_what_it_was_given(pla):
    """An allowable strain with a modulus but no material: no density (no mass), the
    strain checked, and the scene written back loads again; a material with no
    allowable strain (a fit's, from a modulus) writes none (never NaN)."""
    spec = {k: v for k, v in PLA_ELEMENT.items() if k != "material"} | {"modulus": 3500, "allowable_strain": 0.05}
    scene = cd.parse_scene(_scene(spec))
    s = law_summary(scene.chain.law(0))
    assert s["mass"] is None and s["material"] is None and s["allowable_strain"] == 0.05
    json.dumps(s, allow_nan=False)
    written = cd.scene_dict(scene)["chain"]["elements"][0]
    assert "material" not in written and written["allowable_strain"] == 0.05
    cd.parse_scene(_scene(written))
    bare = CurvedBeam.of(pla.geometry, material=cd.Material("custom", 3500.0, float("nan"), float("nan"), "a fit"))
    assert "allowable_strain" not in bare.scene_spec() and bare.strain_check() is None and bare.mass() is None
