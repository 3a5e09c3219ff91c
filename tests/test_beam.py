"""The curved-beam element (docs/beams.md): the rod model against an independent
shallow-arch solution where both hold, its convergence, the bistability threshold,
the kinks of a symmetric profile, and the law a chain uses.

References: the shallow-arch Galerkin model (tests/_shallow_arch.py, every symmetric
mode of the clamped-clamped beam, solved in numpy), exact for a shallow arch and too
stiff by about 6 (apex/span)^2 (0.24 % at apex/span = 0.02); its closed-form
bistability threshold Q = apex / t = 4 / sqrt(3); the symmetry of a clamped-guided half
beam about its middle (a profile reversed along the half beam gives the same law)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shallow_arch import ShallowArch

from chaindiff import LawError
from chaindiff._beam import BeamGeometry, beam_curve
from chaindiff._laws import CurvedBeam

PLA = 3500.0  # MPa, a modulus of the right size; the numbers below scale with it exactly


def _extrema(law):
    ext = law.extrema()
    return np.array([float(ext.eps_max), float(ext.f_max), float(ext.eps_min), float(ext.f_min)])


@pytest.fixture(scope="module")
def shallow_pair():
    """A shallow uniform arch (span 100, apex 2, t 0.25 mm: apex/span 0.02, Q = 8)."""
    g = BeamGeometry(100.0, 2.0, 0.25, 5.0, PLA, beams=2)
    return g, CurvedBeam.of(g)


def test_the_rod_model_agrees_with_the_shallow_arch_solution_where_both_hold(shallow_pair):
    """Within 0.3 % (the shallow model's own error there is 6 (apex/span)^2 = 0.24 %),
    in each extremum's force and elongation; and the rod is the softer (a shallow
    model is always too stiff)."""
    g, law = shallow_pair
    s = ShallowArch(100.0, 2.0, 0.25, 5.0, PLA)
    e1, e2 = s.snap_ends()
    ref = np.array([e1, -2 * s.snap(e1)[0], e2, -2 * s.snap(e2)[0]])  # two beams
    got = _extrema(law)
    np.testing.assert_allclose(got, ref, rtol=3e-3)
    assert got[1] < ref[1] and got[3] > ref[3]


def test_the_curve_agrees_with_the_shallow_arch_everywhere_on_its_path(shallow_pair):
    """Within 0.5 % of f_max at every point from rest to past the second stable state."""
    g, law = shallow_pair
    s = ShallowArch(100.0, 2.0, 0.25, 5.0, PLA)
    es = np.linspace(0.0, 4.2, 85)
    ref = 2 * s.curve(es)
    got = np.asarray(law.force(jnp.asarray(es)))
    assert np.max(np.abs(got - ref)) < 5e-3 * np.max(ref)


def test_a_uniform_beam_kinks_where_it_leaves_the_symmetric_path(shallow_pair):
    """Both extrema of a uniform beam are kinks (the pitchfork to the snap-through
    path): the slope is positive just below e_max and negative just above, and
    negative just below e_min and positive above."""
    _, law = shallow_pair
    ext = law.extrema()
    for e, signs in ((ext.eps_max, (1, -1)), (ext.eps_min, (-1, 1))):
        below, above = (float(law.stiffness(e + d)) for d in (-1e-9, 1e-9))
        assert np.sign(below) == signs[0] and np.sign(above) == signs[1]
        assert min(abs(below), abs(above)) > 1e-3 * float(ext.f_max) / float(ext.eps_max)


def test_a_profile_without_the_symmetry_is_smooth_and_reversing_it_changes_nothing():
    """Thickness 0.55 at the clamp to 0.45 at the midpoint: no pitchfork, the slope is
    continuous through e_max (zero there); the profile reversed along the half beam
    gives the same law (the clamped-guided half beam's symmetry) to 1e-9."""
    g = BeamGeometry(40.0, 4.0, [0.55, 0.5, 0.45], 5.0, PLA)
    curve = jax.jit(beam_curve)(g)
    assert bool(curve.ok) and not bool(curve.kinked)
    law = CurvedBeam.of(g)
    ext = law.extrema()
    assert abs(float(law.stiffness(ext.eps_max))) < 1e-6 * float(ext.f_max)
    flipped = CurvedBeam.of(BeamGeometry(40.0, 4.0, [0.45, 0.5, 0.55], 5.0, PLA))
    es = jnp.linspace(-1.5, 8.5, 41)
    np.testing.assert_allclose(np.asarray(flipped.force(es)), np.asarray(law.force(es)), atol=1e-9 * float(ext.f_max))


def test_the_segment_of_an_elongation_is_counted_as_a_search_over_the_nodes_finds_it(shallow_pair):
    """`CurvedBeam` finds the segment that holds an elongation by arithmetic on the
    path's evenly spaced grids and its kink nodes (`_counts`): the same interpolant
    as a search over the sorted nodes, on the path and both branches, at every node
    (a kink's two included), between them and past both ends; for a kinked uniform
    beam and a smooth profiled one."""
    from chaindiff._laws._curved_beam import _evaluate

    smooth = CurvedBeam.of(BeamGeometry(40.0, 4.0, [0.55, 0.5, 0.45], 5.0, PLA))
    for law in (shallow_pair[1], smooth):
        nodes = np.asarray(law.e)
        mids = 0.5 * (nodes[1:] + nodes[:-1])
        eps = jnp.asarray(np.concatenate([nodes, mids, nodes[[0, -1]] + [-1.0, 1.0], np.nextafter(nodes, np.inf)]))
        counts = law._counts(eps)
        for (e, f, df), count in zip(((law.e, law.f, law.df), law.branch0, law.branch1), counts):
            searched = jnp.searchsorted(e, eps, side="right")
            for got, want in zip(_evaluate(e, f, df, eps, count), _evaluate(e, f, df, eps, searched)):
                np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-9, atol=1e-12)


def test_bistability_needs_the_slenderness_the_shallow_theory_gives():
    """f_min = 0 at Q = 4/sqrt(3) = 2.309 in the shallow limit: Q = 2.25 is refused
    with that threshold in the message, Q = 2.40 is bistable."""
    with pytest.raises(LawError, match="2.309"):
        CurvedBeam.of(BeamGeometry(100.0, 2.0, 2.0 / 2.25, 5.0, PLA))
    law = CurvedBeam.of(BeamGeometry(100.0, 2.0, 2.0 / 2.40, 5.0, PLA))
    assert float(law.extrema().f_min) < 0


@pytest.mark.parametrize(
    "kwargs, key",
    [
        (dict(span=-40.0), "span"),
        (dict(apex=0.0), "apex"),
        (dict(thickness=[0.5, -0.1, 0.5]), r"thickness\[1\]"),
        (dict(width=float("nan")), "width"),
        (dict(modulus=0.0), "modulus"),
    ],
)
def test_bad_geometry_is_refused_with_its_key(kwargs, key):
    args = dict(span=40.0, apex=4.0, thickness=0.5, width=5.0, modulus=PLA) | kwargs
    with pytest.raises(LawError, match=key):
        BeamGeometry(**args)


def test_a_profile_a_hair_off_symmetric_is_followed_as_the_symmetric_one_is():
    """Demo 5's element 2 as a design step once moved it: thickness [0.4754, 0.4826,
    0.4755] mm, 1e-4 mm off mirror-symmetric. Its path from rest turns so sharply that
    the symmetric branch's continuation meets an unstable node (a kink) while the
    inverted branch's turns through both corners. Such a path was refused ("could not
    follow"), which stopped a design. It is now the inverted branch's nodes with its
    corners as kinks (docs/beams.md, "Imperfect pitchforks"). Reference: the exactly
    symmetric profile (a kinked path, found the usual way), whose extrema differ from
    the imperfect one's by Koiter's d^(2/3) drop: here within the law's 0.5 %; and the
    profile reversed along the half beam, which is the same beam."""
    laws = [
        CurvedBeam.of(BeamGeometry(80.0, 3.074, t, 2.202, PLA))
        for t in ([0.4754, 0.4826, 0.4755], [0.47545, 0.4826, 0.47545], [0.4755, 0.4826, 0.4754])
    ]
    off, symmetric, reversed_ = (_extrema(law) for law in laws)
    np.testing.assert_allclose(off, symmetric, rtol=5e-3)
    np.testing.assert_allclose(off, reversed_, rtol=1e-9)


def test_a_solve_stopped_at_the_end_of_a_beams_stroke_names_that_beam_and_that_end(shallow_pair):
    """A chain of a quintic and a beam whose beam reached the end of the stroke its law
    was computed over (`CurvedBeam.valid_range`, the bounds the solves' guard
    watches): the message names the beam, not the quintic (which cannot tell where a
    beam's range ends), and says which end and how to widen it."""
    import chaindiff as cd
    from chaindiff._stage import law_range_message

    g, law = shallow_pair
    spec = {"law": "curved_beam", "span": 100, "apex": 2, "thickness": 0.25, "width": 5, "modulus": PLA}
    quintic = {"law": "polynomial", "coeffs": [0, 1.2, -0.9, 0.15]}
    chain = cd.parse_scene({"name": "pair", "chain": {"damping": 0.05, "elements": [quintic, spec]}}).chain
    top = float(law.e[-1])
    said = law_range_message(chain, np.array([0.1, top]), 100.0, 0.5)
    assert said.startswith("element 2 left the range its law was computed over: e = 4.5 mm"), said
    assert "upper end of its stroke" in said and "2.25 x apex" in said and "`stroke`" in said
    said = law_range_message(chain, np.array([0.1, float(law.e[0])]), 100.0, 0.5)
    assert "element 2" in said and "lower end of its stroke" in said and "-0.25 x apex: in compression" in said


@pytest.mark.slow
def test_the_rod_model_converges_as_one_over_n_squared():
    """f_max and f_min of the uniform PLA-sized beam (span 40, apex 4, t 0.5) at 50,
    100 and 200 half-beam segments: each doubling divides the change by about 4."""
    values = []
    for n in (50, 100, 200, 400):
        values.append(_extrema(CurvedBeam.of(BeamGeometry(40.0, 4.0, 0.5, 5.0, PLA), segments=n))[[1, 3]])
    values = np.array(values)
    changes = np.abs(np.diff(values, axis=0))
    ratios = changes[:-1] / changes[1:]
    assert np.all((ratios > 3.5) & (ratios < 4.5)), ratios
    assert np.all(np.abs(values[-1] - values[-2]) < 2e-4 * np.abs(values[-1]))


def test_a_scene_names_a_beam_by_its_geometry_and_writes_it_back(shallow_pair):
    """`law: curved_beam` builds the same law as Python does, mixes with a polynomial
    law in one chain, and `scene_dict` writes the geometry back as it was given."""
    import chaindiff as cd

    g, law = shallow_pair
    spec = {"law": "curved_beam", "span": 100, "apex": 2, "thickness": 0.25, "width": 5, "modulus": PLA}
    data = {
        "name": "beam and quintic",
        "chain": {"damping": 0.05, "elements": [spec, {"law": "polynomial", "coeffs": [0, 1.2, -0.9, 0.15]}]},
    }
    scene = cd.parse_scene(data)
    got = scene.chain.law(0)
    np.testing.assert_array_equal(np.asarray(got.f), np.asarray(law.f))
    written = cd.scene_dict(scene)["chain"]["elements"][0]
    assert written == spec | {"beams": 2, "span": 100.0, "apex": 2.0, "width": 5.0, "modulus": PLA}
    with pytest.raises(cd.SceneError, match=r"chain.elements\[0\].thickness\[1\]"):
        cd.parse_scene(data | {"chain": {"damping": 0.05, "elements": [spec | {"thickness": [0.25, 0.0]}]}})


@pytest.mark.slow
@pytest.mark.parametrize(
    "span, apex, thickness",
    [(40.0, 6.0, 2.0), (40.0, 6.0, 0.5), (40.0, 6.0, [0.6, 0.45, 0.5]), (40.0, 4.0, [0.6, 0.4, 0.5])],
    ids=["apex/span 0.15, Q 3", "apex/span 0.15, Q 12", "0.15 profiled", "0.10 profiled"],
)
def test_the_law_is_within_half_a_percent_of_the_converged_rod(span, apex, thickness):
    """Extrema within 0.5 % and the curve within 1 % of f_max (over the whole stroke,
    down to -0.25 apex, where the force is 10-13 times f_max) of the same rod at four
    times the segments (800: converged to about 1e-5 of f_max, the error falling as
    1/n^2, test above), at the steepest arch and both ends of Q the law is for, and
    with profiles (measured: within 0.06 %)."""
    g = BeamGeometry(span, apex, thickness, 5.0, PLA)
    law, fine = CurvedBeam.of(g), CurvedBeam.of(g, segments=800)
    got, ref = _extrema(law), _extrema(fine)
    np.testing.assert_allclose(got, ref, rtol=5e-3)
    es = jnp.linspace(fine.e[0], fine.e[-1], 300)  # the whole stroke
    assert float(jnp.max(jnp.abs(law.force(es) - fine.force(es)))) < 1e-2 * ref[1]


def test_the_pla_sized_element_strains_as_far_as_a_separate_study_found():
    """The uniform PLA-sized element (span 40, apex 4, t 0.5, width 5, E 3500, two
    beams): f_max 15.76 N at 0.652 mm, f_min -7.69 N at 7.547 mm, its second stable
    state at 7.874 mm, and over the stroke from rest to that state a peak bending strain
    of 3.8 % and an axial strain of 0.2 % (a separate study with an extensible elastica
    checked against a continuum boundary-value solve, given to those digits; the peak
    is taken over the path's nodes, 0.14 mm apart)."""
    law = CurvedBeam.of(BeamGeometry(40.0, 4.0, 0.5, 5.0, PLA))
    np.testing.assert_allclose(_extrema(law), [0.652, 15.76, 7.547, -7.69], rtol=1e-3)
    rest = float(law.rest_phase1())
    assert abs(rest - 7.874) < 1e-3
    peak = law.peak_strain((0.0, rest))
    assert abs(peak["bending"] - 0.038) < 5e-4 and abs(peak["axial"] - 0.002) < 1e-4
    assert abs(peak["x"] - 20.0) < 1e-9  # at the midpoint, under the shuttle
