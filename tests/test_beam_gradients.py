"""The curved-beam law's derivatives in the geometry (docs/beams.md, "The law a chain
uses"): through every equilibrium by the implicit function theorem, in both modes,
against central differences. (Apart from tests/test_beam.py so that the slow tier's
workers share the beam files' compilation.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from chaindiff._beam import BeamGeometry, beam_curve
from chaindiff._laws import CurvedBeam

PLA = 3500.0  # MPa, a modulus of the right size; the numbers below scale with it exactly


@pytest.mark.slow
def test_the_laws_extrema_differentiate_in_both_modes_as_central_differences_do():
    """d f_max / d t and d f_min / d apex of the uniform beam (span 40, apex 4, t 0.5)
    by jax.grad (reverse) and jax.jvp (forward), through every equilibrium by the
    implicit function theorem, against central differences (h = 1e-5 mm: truncation
    and rounding both below 1e-6 relative)."""

    def extrema(t, apex):
        g = BeamGeometry(40.0, apex, t, 5.0, PLA)
        ext = CurvedBeam.from_curve(g, beam_curve(g)).extrema()
        return jnp.stack([ext.f_max, ext.f_min])

    f = jax.jit(extrema)
    h = 1e-5
    fd_t = (np.asarray(f(0.5 + h, 4.0)) - np.asarray(f(0.5 - h, 4.0))) / (2 * h)
    fd_a = (np.asarray(f(0.5, 4.0 + h)) - np.asarray(f(0.5, 4.0 - h))) / (2 * h)
    reverse = jax.jit(jax.grad(lambda t, a: extrema(t, a)[0] + 1e3 * extrema(t, a)[1], argnums=(0, 1)))(0.5, 4.0)
    np.testing.assert_allclose(float(reverse[0]), fd_t[0] + 1e3 * fd_t[1], rtol=1e-5)
    np.testing.assert_allclose(float(reverse[1]), fd_a[0] + 1e3 * fd_a[1], rtol=1e-5)
    _, forward = jax.jit(lambda t, a: jax.jvp(extrema, (t, a), (1.0, 0.0)))(0.5, 4.0)
    np.testing.assert_allclose(np.asarray(forward), fd_t, rtol=1e-5)
