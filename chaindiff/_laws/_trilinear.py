"""The tri-linear law of the paper's Fig. 1b (docs/model.md, "Force laws").

Units: elongation in mm, force in N, stiffness in N/mm.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._errors import LawError
from ._base import AbstractLaw, Extrema


class Trilinear(AbstractLaw):
    """The tri-linear law of the paper's Fig. 1b.

    Slope k0 = f_max/eps_max from the origin to (eps_max, f_max), a straight spinodal
    branch to (eps_min, f_min), then slope `k1` (default k0, as in the paper).
    """

    eps_max: Float[Array, ""]
    f_max: Float[Array, ""]
    eps_min: Float[Array, ""]
    f_min: Float[Array, ""]
    k1: Float[Array, ""]

    def __init__(self, eps_max, f_max, eps_min, f_min, k1=None):
        self.eps_max = jnp.asarray(eps_max, dtype=float)
        self.f_max = jnp.asarray(f_max, dtype=float)
        self.eps_min = jnp.asarray(eps_min, dtype=float)
        self.f_min = jnp.asarray(f_min, dtype=float)
        self.k1 = self.f_max / self.eps_max if k1 is None else jnp.asarray(k1, dtype=float)
        _check_trilinear(self)

    @property
    def k0(self) -> Float[Array, ""]:
        """Phase-0 slope f_max/eps_max in N/mm."""
        return self.f_max / self.eps_max

    def force(self, eps):
        eps = jnp.asarray(eps)
        slope_s = (self.f_min - self.f_max) / (self.eps_min - self.eps_max)
        spinodal = self.f_max + slope_s * (eps - self.eps_max)
        phase1 = self.f_min + self.k1 * (eps - self.eps_min)
        return jnp.where(eps < self.eps_max, self.k0 * eps, jnp.where(eps <= self.eps_min, spinodal, phase1))

    def stiffness(self, eps):
        eps = jnp.asarray(eps)
        slope_s = (self.f_min - self.f_max) / (self.eps_min - self.eps_max)
        return jnp.where(
            eps < self.eps_max,
            self.k0 + 0 * eps,
            jnp.where(eps <= self.eps_min, slope_s + 0 * eps, self.k1 + 0 * eps),
        )

    def branch_force(self, eps, branch):
        eps = jnp.asarray(eps)
        phase0 = self.k0 * eps
        phase1 = self.f_min + self.k1 * (eps - self.eps_min)
        return jnp.where(branch == 0, phase0, jnp.where(branch == 2, phase1, self.force(eps)))

    def branch_stiffness(self, eps, branch):
        eps = jnp.asarray(eps)
        return jnp.where(branch == 0, self.k0 + 0 * eps, jnp.where(branch == 2, self.k1 + 0 * eps, self.stiffness(eps)))

    def extrema(self):
        return Extrema(self.eps_max, self.f_max, self.eps_min, self.f_min)

    def rest_phase1(self):
        return jnp.where(self.f_min < 0, self.eps_min - self.f_min / self.k1, jnp.nan)

    def spinodal_stiffness(self):
        return float(abs((self.f_min - self.f_max) / (self.eps_min - self.eps_max)))


def _check_trilinear(law: Trilinear) -> None:
    fields = ("eps_max", "f_max", "eps_min", "f_min", "k1")
    if any(isinstance(getattr(law, k), jax.core.Tracer) for k in fields):
        return  # traced: checked where the values were concrete
    values = {k: float(getattr(law, k)) for k in fields}
    if not all(np.isfinite([values[k] for k in fields[:4]])):
        raise LawError("trilinear law: every parameter must be finite")
    if values["eps_max"] <= 0:
        raise LawError("trilinear law: eps_max must be positive")
    if values["f_max"] <= 0:
        raise LawError("trilinear law: f_max must be positive")
    if values["eps_min"] <= values["eps_max"]:
        raise LawError("trilinear law: eps_min must be greater than eps_max")
    if values["f_min"] >= values["f_max"]:
        raise LawError("trilinear law: f_min must be less than f_max (no spinodal branch)")
    if not values["k1"] > 0 or not np.isfinite(values["k1"]):
        raise LawError("trilinear law: k1 must be positive")
