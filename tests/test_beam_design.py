"""A chain's critical rate as a function of a beam's geometry (docs/beams.md,
"Derivatives of a chain's results"): the gradient a design in geometry follows, from
the thickness through every beam equilibrium and the law's nodes to the critical rate,
each step by the implicit function theorem, against central differences."""

import jax
import numpy as np
import pytest

import chaindiff as cd
from chaindiff._beam import BeamGeometry, beam_curve
from chaindiff._laws import CurvedBeam

PLA = 3500.0  # MPa
TIGHT = cd.Solver(rtol=1e-13, atol=1e-15)


@pytest.mark.slow  # about 3 min on 2 cores: compiles the rate through a beam law and its gradient
def test_a_critical_rate_differentiates_in_a_beams_thickness_as_central_differences_do():
    """configs/two_beams.yaml's pair (uniform PLA-sized beams 0.45 and 0.50 mm thick):
    its critical extension rate (151.89 mm/s, element 1 below, 2 above) as a function
    of element 1's thickness, rebuilt inside the function (`Chain.with_law`). jax.grad
    against central differences at h = 1e-5 mm: the rate is solved to about 1e-13
    relative, so the difference is good to about 2e-6 relative, and its truncation to
    (h / t)^2 = 5e-10; measured 3e-8 (1e-7 at h = 1e-4). rtol 1e-5."""
    geometry = lambda t: BeamGeometry(40.0, 4.0, t, 5.0, PLA)  # noqa: E731
    chain = cd.Chain([CurvedBeam.of(geometry(0.45)), CurvedBeam.of(geometry(0.50))], 0.05)

    def rate(t):
        g = geometry(t)
        beams = chain.with_law(0, CurvedBeam.from_curve(g, beam_curve(g)))
        return cd.critical_rate(beams, (100.0, 200.0), 1, 2, "extend", solver=TIGHT)

    f = jax.jit(rate)
    assert abs(float(f(0.45)) - 151.8949) < 1e-3  # docs/beams.md
    h = 1e-5
    fd = (float(f(0.45 + h)) - float(f(0.45 - h))) / (2 * h)
    assert fd < -1e3  # a thicker first beam is nearer the second's strength: the second wins from a lower rate
    np.testing.assert_allclose(float(jax.jit(jax.grad(rate))(0.45)), fd, rtol=1e-5)
