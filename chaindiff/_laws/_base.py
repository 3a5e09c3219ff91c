"""What every force law F(eps) of one bistable element shares (docs/model.md, "Force
laws"): `AbstractLaw`, its `Extrema` and phases, and the safeguarded root finder the
laws polish their critical points with. The kinds are `_trilinear`, `_polynomial` and
`_curved_beam`.

Units: elongation `eps` in mm, force in N, stiffness in N/mm.

A law is an `eqx.Module` whose array fields are ordinary differentiable parameters.
Every method is written for one element and a scalar (or any-shaped) `eps`; a chain
stacks laws of one class along a leading axis and `jax.vmap`s the methods.

Phases: 0 for eps < eps_max, "s" (spinodal) for eps_max <= eps <= eps_min, 1 for
eps > eps_min, encoded as the integers 0, 1, 2 (`PHASE_LABELS` maps them to text).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

PHASE_LABELS = ("0", "s", "1")
# The bound (mm) of a law's valid range where it never turns over: finite, so that
# distances to it and their derivatives stay finite (an infinite bound gives NaN
# gradients, 0 * inf), and far beyond anything a chain reaches.
NEVER = 1e9
_NEWTON_STEPS = 40  # safeguarded Newton steps polishing a law's critical points and rest length


def _law_root(fn, dfn, law, x0, lo, hi):
    """The root of `fn(x, law)` between `lo` (where it has the sign it has there) and
    `hi` (may be inf), from `x0`: a fixed number of Newton steps, each a bisection (or a
    doubling past `lo` while `hi` is unbounded) where it would leave the bracket, then
    one more Newton step that carries the derivative in the law's parameters: the
    implicit function theorem, dx/dtheta = -(d fn/d theta) / fn'. Cheap to trace and
    compile (a scalar loop), unlike a general root finder."""
    frozen = jax.lax.stop_gradient(law)
    lo, hi, x0 = jax.lax.stop_gradient((lo, hi, x0))
    sign_lo = jnp.sign(fn(lo, frozen))

    def body(_, c):
        x, lo, hi = c
        f = fn(x, frozen)
        same = jnp.sign(f) == sign_lo
        lo, hi = jnp.where(same, x, lo), jnp.where(same, hi, x)
        newton = x - f / dfn(x, frozen)
        inside = jnp.isfinite(newton) & (newton > lo) & (newton < hi)
        fallback = jnp.where(jnp.isfinite(hi), 0.5 * (lo + hi), x + (x - lo))
        return jnp.where(f == 0, x, jnp.where(inside, newton, fallback)), lo, hi

    x, _, _ = jax.lax.fori_loop(0, _NEWTON_STEPS, body, (x0, lo, hi))
    x = jax.lax.stop_gradient(x)
    slope = jax.lax.stop_gradient(dfn(x, frozen))
    return x - fn(x, law) / slope, slope


class Extrema(eqx.Module):
    """The two critical points of a bistable law: (eps_max, f_max) and (eps_min, f_min).

    Each field has the law's batch shape (scalar for one law, `(n,)` for a stack).
    """

    eps_max: Float[Array, "*batch"]
    f_max: Float[Array, "*batch"]
    eps_min: Float[Array, "*batch"]
    f_min: Float[Array, "*batch"]


def phase_of(eps: ArrayLike, extrema: Extrema) -> Int[Array, "*batch"]:
    """Phase code 0 ("0"), 1 ("s") or 2 ("1") of elongations `eps` under `extrema`
    (numpy where every input is, without a JAX computation; else traced)."""
    xp = np if all(isinstance(x, np.ndarray | float | int) for x in (eps, *jax.tree.leaves(extrema))) else jnp
    eps = xp.asarray(eps)
    return xp.where(eps < extrema.eps_max, 0, xp.where(eps <= extrema.eps_min, 1, 2))


class AbstractLaw(eqx.Module):
    """A bistable force law of one element."""

    @abc.abstractmethod
    def force(self, eps: ArrayLike) -> Float[Array, "..."]:
        """Force F(eps) in N at elongation `eps` in mm."""

    @abc.abstractmethod
    def stiffness(self, eps: ArrayLike) -> Float[Array, "..."]:
        """Local stiffness dF/deps in N/mm."""

    @abc.abstractmethod
    def extrema(self) -> Extrema:
        """eps_max, f_max, eps_min, f_min, differentiable in the law's parameters."""

    @abc.abstractmethod
    def rest_phase1(self) -> Float[Array, ""]:
        """Elongation (mm) of the zero of the phase-1 branch: the element at rest in
        phase 1 under zero force. NaN if the branch has no zero (f_min >= 0)."""

    @abc.abstractmethod
    def spinodal_stiffness(self) -> float:
        """max |dF/deps| on the spinodal branch, in N/mm (concrete, for validation)."""

    # Whether the law can turn over outside its spinodal branch (a polynomial can, a
    # tri-linear law cannot): only then do solves guard its valid range.
    can_turn_over = False

    def valid_range(self, extrema: Extrema) -> tuple[Float[Array, ""], Float[Array, ""]]:
        """Elongations (mm) between which the law is a bistable element's: the stiffness
        is positive from the lower bound up to eps_max and from eps_min up to the
        upper bound. (-NEVER, NEVER) for a law that never turns over."""
        del extrema
        return jnp.asarray(-NEVER), jnp.asarray(NEVER)

    def range_message(self, element: int, where: str, low: bool, edge: float) -> str:
        """Why a solve stopped where element `element` (1-based) reached the `low`
        (compression) or upper edge of `valid_range`, at e = `edge` mm (`where`: its
        elongation, time and rate, said): what that edge is, and what to do. Here: where
        the law turns over; laws whose range ends for another reason say so."""
        side = "in compression" if low else "past eps_min"
        return (
            f"element {element} left the range where its force law is valid: {where}, "
            f"where its law turns over {side} (at e = {edge:.4g} mm; beyond it the stiffness "
            "is negative outside the spinodal branch and the element would run away); the law is not a bistable "
            "element's there: redesign or refit it over the range the chain reaches, or keep the input within it"
        )

    def branch_force(self, eps: ArrayLike, branch: Int[Array, ""]) -> Float[Array, "..."]:
        """F on the smooth extension of branch `branch` (0 or 2; -1: the law itself).
        A smooth law is its own extension on every branch."""
        del branch
        return self.force(eps)

    def branch_stiffness(self, eps: ArrayLike, branch: Int[Array, ""]) -> Float[Array, "..."]:
        del branch
        return self.stiffness(eps)

    def phase(self, eps: ArrayLike) -> Int[Array, "..."]:
        """Phase code of `eps` (0, 1, 2 for "0", "s", "1")."""
        return phase_of(eps, self.extrema())
