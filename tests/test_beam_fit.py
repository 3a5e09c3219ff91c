"""Beams fitted to a law (docs/beams.md, "Beams fitted to a law"): the scene's
request, the fit's loss and its gradient, and a fit that must find a beam it was
given the law of.

References: central differences of the loss (its gradient, through the rod model by
the implicit function theorem); a beam of known geometry (its own law as the target:
the fit must return to that geometry, from a start 10-15 % off)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import chaindiff as cd
from chaindiff._beam import BeamGeometry
from chaindiff._beam._materials import MATERIALS
from chaindiff._laws import CurvedBeam
from chaindiff._laws._beam_fit import fit_beam, fit_loss, start_geometry

QUINTIC = [0.0, 0.3293631516, -0.08309484361, 0.001621200375, -0.001055658591, 0.0002167861657]


def _scene(fit):
    return {
        "name": "fit",
        "chain": {"damping": 0.015, "elements": [{"law": "polynomial", "coeffs": QUINTIC, "fit": {"beam": fit}}]},
    }


def test_a_scene_asks_for_the_beam_closest_to_an_elements_law():
    """The element keeps its law (the fit is `chaindiff fit`'s), and the request is
    read with its defaults; bad requests are refused with their key."""
    scene = cd.parse_scene(_scene({"material": "PLA", "bounds": {"span": [20, 80]}}))
    assert isinstance(scene.chain.law(0), cd.Polynomial)
    request = scene.beam_fits[0]
    assert request.vary == ("apex", "thickness", "span") and request.bounds == {"span": (20.0, 80.0)}
    assert request.material.name == "PLA" and request.start is None and request.profile == 3
    for fit, key in (
        ({"vary": ["apex"]}, r"fit\.beam \(element 1\): needs the beam's material"),
        ({"material": "PLA", "vary": ["height"]}, r"fit\.beam\.vary"),
        ({"material": "PLA", "bounds": {"span": [80, 20]}}, r"fit\.beam\.bounds\.span"),
        ({"material": "PLA", "bounds": {"beams": [1, 2]}}, r"fit\.beam\.bounds\.beams"),
        ({"material": "PLA", "steps": 0}, r"fit\.beam\.steps"),
    ):
        with pytest.raises(cd.SceneError, match=key):
            cd.parse_scene(_scene(fit))


def test_the_start_is_a_bistable_beam_of_about_the_targets_size():
    law = cd.Polynomial(QUINTIC)
    g = start_geometry(law, MATERIALS["PLA"], span=80.0)
    assert float(g.thickness[0]) >= 0.4 and g.thickness.shape == (3,)
    beam = CurvedBeam.of(g)
    ext, target = beam.extrema(), law.extrema()
    assert 0.3 < float(ext.f_max) / float(target.f_max) < 3.0  # the scaling's size, not a fit
    assert 0.7 < float(ext.eps_min) / float(target.eps_min) < 1.3


@pytest.mark.slow
def test_the_fit_loss_differentiates_as_central_differences_do():
    """d loss / d log(dimension) by `jax.grad` against central differences (h = 1e-5),
    at a profiled start against the paper pair's first quintic: within 1e-4 relative
    (the FD reference's own error at this h is about 1e-6 of the loss's scale)."""
    g = BeamGeometry(60.0, 3.2, [0.5, 0.45, 0.5], 2.0, 3500.0)
    loss, x0 = fit_loss(g, cd.Polynomial(QUINTIC), ("apex", "thickness", "span"))
    grad = jax.jit(jax.grad(lambda x: loss(x)[0]))(x0)
    value = jax.jit(lambda x: loss(x)[0])
    h = 1e-5
    fd = np.array([(float(value(x0.at[j].add(h))) - float(value(x0.at[j].add(-h)))) / (2 * h) for j in range(x0.size)])
    np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-4, atol=1e-6 * float(np.max(np.abs(fd))))


@pytest.mark.slow
def test_a_fit_finds_the_beam_whose_law_it_was_given():
    """Target: the law of a known uniform beam (apex 3.0, t 0.6 mm, span 50, width 3,
    PLA); from apex 3.3 and t 0.52 (10 and 13 % off), varying both: the fitted beam's
    apex and thickness within 0.3 % (the fit runs the rod at 100 segments against a
    target at 200, which moves the optimum by about 1e-3), its extrema within 0.3 % and
    its curve within 0.5 % of f_max."""
    known = BeamGeometry(50.0, 3.0, 0.6, 3.0, 3500.0)
    target = CurvedBeam.of(known)
    start = BeamGeometry(50.0, 3.3, 0.52, 3.0, 3500.0)
    fit = fit_beam(target, start, vary=("apex", "thickness"), steps=400)
    got = fit.law.geometry
    np.testing.assert_allclose([float(got.apex), float(got.thickness[0])], [3.0, 0.6], rtol=3e-3)
    assert max(abs(v) for v in fit.errors.values()) < 3e-3
    assert fit.residual < 5e-3
    e = jnp.linspace(0.0, float(target.rest_phase1()), 200)
    assert float(jnp.max(jnp.abs(fit.law.force(e) - target.force(e)))) < 5e-3 * float(target.extrema().f_max)
