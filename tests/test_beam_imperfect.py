"""A nearly mirror-symmetric profile, an imperfect pitchfork (docs/beams.md,
"Imperfect pitchforks"): followed, its turning points solved as nodes, its f_max
continuous through symmetry as Koiter's law says, its gradient through a turn.
(Apart from tests/test_beam.py so that the slow tier's workers share the beam files'
compilation.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from chaindiff._beam import BeamGeometry, beam_curve
from chaindiff._laws import CurvedBeam

PLA = 3500.0  # MPa, a modulus of the right size; the numbers below scale with it exactly


@pytest.mark.slow
def test_a_nearly_symmetric_profile_turns_smoothly_where_the_symmetric_one_kinks():
    """A profile a little off mirror-symmetric (the last of five values 0.41 + d mm)
    is an imperfect pitchfork: its path from rest turns smoothly where the symmetric
    one kinks, more sharply than the grid resolves as d -> 0. The path is followed
    (retried in substeps where one step lands off it) and each turning point solved as
    a node, so that:
    - every law is followed, the symmetric one kinked and the others smooth;
    - the extrema at the law's 72 nodes are within 0.5 % of those at 288 at the
      sharpest turn (before the turns were solved: e_max 3 % off);
    - f_max falls below the symmetric one's as d^(2/3), Koiter's law for the limit
      load of an unstable-symmetric bifurcation (W. T. Koiter 1945; the local exponent
      between d = 2.5e-4 and 1e-3 within 0.1 of 2/3: measured 0.62, the next term of
      the expansion being of relative order d^(1/3));
    - d f_max / d d by jax.grad, through the turning point by the implicit function
      theorem, agrees with central differences (h = 1e-5 mm at d = 4e-3: truncation
      about (h / d)^2 = 6e-6 relative, so rtol 1e-4). Forward mode goes through the
      same expressions (and is checked on a kinked law above); its compilation here
      would add a minute to the slow tier."""

    def extrema(d, nodes=72):
        t = jnp.array([0.41, 0.45, 0.49, 0.45, 0.41]) + jnp.zeros(5).at[4].set(d)
        g = BeamGeometry(118.6, 3.558, t, 5.0, PLA)
        curve = beam_curve(g, nodes=nodes)
        ext = CurvedBeam.from_curve(g, curve).extrema()
        return jnp.stack([ext.eps_max, ext.f_max, ext.eps_min, ext.f_min]), curve.ok, curve.kinked

    f = jax.jit(extrema)
    ds = [0.0, 2.5e-4, 1e-3, 4e-3]
    out = [f(d) for d in ds]
    assert all(bool(ok) for _, ok, _ in out)
    assert [bool(k) for _, _, k in out] == [True, False, False, False]
    fine = jax.jit(lambda d: extrema(d, nodes=288))(2.5e-4)
    np.testing.assert_allclose(np.asarray(out[1][0]), np.asarray(fine[0]), rtol=5e-3)
    drops = np.array([float(out[0][0][1] - x[0][1]) for x in out[1:]])
    assert np.all(drops > 0) and np.all(np.diff(drops) > 0), drops
    exponent = np.log(drops[1] / drops[0]) / np.log(4.0)
    assert abs(exponent - 2 / 3) < 0.1, exponent

    def f_max(d):
        return extrema(d)[0][1]

    h = 1e-5
    fd = (float(f(4e-3 + h)[0][1]) - float(f(4e-3 - h)[0][1])) / (2 * h)
    np.testing.assert_allclose(float(jax.jit(jax.grad(f_max))(4e-3)), fd, rtol=1e-4)


@pytest.mark.slow
def test_a_profile_whose_two_continuations_turn_through_scales_exactly_with_its_width():
    """Demo 6's fourth beam as a design run moved it, with t_3 = t_1 + 1e-3 mm. Both
    symmetric branches' continuations turn through the imperfect pitchfork, each onto
    another side of it (docs/beams.md, "The path"). The law is the inverted branch's,
    with both corners where its tangents meet.

    The width b enters the rod only through E b t^3 / 12 and E b t, so the law must
    scale exactly with b. At widths 1, 1.0001 and 1.0005 times, the nodes agree to 1e-9
    mm and the forces over b to 1e-9 relative. Before, the first corner was put at the
    fold of the branch from rest, near e_min: at 5.7025, 5.7128 and 5.7828 mm at these
    widths, and f_min / b changed by up to 14 %
    (benchmarks/beam_width_scaling.py). Now the first corner lies below 1 mm, near
    e_max, and before the second."""
    t1, t2 = 0.45294216417441574, 0.4322990925306497
    curve = jax.jit(beam_curve)
    scales = (1.0, 1.0001, 1.0005)
    laws = [
        curve(BeamGeometry(80.0, 3.05054064466366, [t1, t2, t1 + 1e-3], 3.5615990995054645 * s, PLA)) for s in scales
    ]
    assert all(bool(c.ok) and bool(c.kinked) for c in laws)
    for s, c in zip(scales, laws):
        np.testing.assert_allclose(np.asarray(c.e), np.asarray(laws[0].e), rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.asarray(c.f) / s, np.asarray(laws[0].f), rtol=1e-9, atol=1e-12)
        kinks = np.asarray(c.kinks)
        assert kinks[0] < 1.0 < kinks[1], kinks
