"""Force laws F(eps) of one bistable element (docs/model.md, "Force laws").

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

from ._errors import LawError

PHASE_LABELS = ("0", "s", "1")
_GRID = 512  # grid points used to bracket the critical points of a polynomial
_RANGE_GRID = 256  # grid points per side used to find where a polynomial turns over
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


def horner(coeffs: Float[Array, " d"], x: Float[Array, "*shape"]) -> Float[Array, "*shape"]:
    """sum_k coeffs[k] x^k (coefficients ascending) by Horner's rule, written out: the
    same arithmetic as `jnp.polyval` for finite x, without its scan, which costs a
    vmapped sweep 20 ns of a 63 ns evaluation of 16 cubic laws (docs/development.md,
    "Horner's rule written out")."""
    acc = coeffs[-1] * jnp.ones_like(x)
    for k in range(coeffs.shape[-1] - 2, -1, -1):
        acc = acc * x + coeffs[k]
    return acc


class Polynomial(AbstractLaw):
    """F(eps) = sum_k coeffs[k] eps^k, coefficients ascending (numpy.polynomial order).

    Degree >= 3. `span` (mm) bounds the range searched for the critical points; by
    default twice the eps_min found at construction.

    `trusted` (mm): `(lo, hi)`, the elongations between which the law is trusted, e.g.
    the range its measured data cover (`fit_force_curve`); every solve stops where an
    element leaves it (`valid_range`, docs/scenes.md, "The trusted range"). Default
    unbounded, `(-NEVER, NEVER)`. An array field like the others, so that laws with and
    without a range stack into one chain and compile alike.
    """

    coeffs: Float[Array, " degree_plus_1"]
    span: Float[Array, ""]
    trusted: Float[Array, " 2"]
    can_turn_over = True

    def __init__(self, coeffs, span=None, trusted=None):
        coeffs = jnp.asarray(coeffs, dtype=float)
        if coeffs.ndim != 1 or coeffs.shape[0] < 4:
            raise LawError("polynomial law: coeffs must be a list of at least 4 numbers (degree >= 3)")
        self.coeffs = coeffs
        if span is None:
            eps_max, eps_min = polynomial_critical_points(np.asarray(coeffs))
            span = 2.0 * eps_min
        self.span = jnp.asarray(span, dtype=float)
        self.trusted = _trusted_range(trusted)

    @property
    def degree(self) -> int:
        return self.coeffs.shape[-1] - 1

    def force(self, eps):
        return horner(self.coeffs, jnp.asarray(eps))

    def stiffness(self, eps):
        k = jnp.arange(1, self.coeffs.shape[-1], dtype=self.coeffs.dtype)
        return horner(k * self.coeffs[1:], jnp.asarray(eps))

    def curvature(self, eps):
        k = jnp.arange(2, self.coeffs.shape[-1], dtype=self.coeffs.dtype)
        return horner(k * (k - 1) * self.coeffs[2:], jnp.asarray(eps))

    @eqx.filter_jit
    def extrema(self):
        # Bracket the first fall and the next rise of F' on a grid, then polish each
        # with Newton (`_law_root`: differentiable by the implicit function theorem).
        x = self.span * jnp.linspace(0.0, 1.0, _GRID)
        d = self.stiffness(x)
        cell = jnp.arange(_GRID - 1)
        falls = (d[:-1] > 0) & (d[1:] <= 0)
        i_max = jnp.argmax(falls)
        rises = (d[:-1] < 0) & (d[1:] >= 0) & (cell > i_max)
        i_min = jnp.argmax(rises)
        ok = jnp.any(falls) & jnp.any(rises)
        eps_max = self._critical_point(x[i_max], x[i_max + 1])
        eps_min = self._critical_point(x[i_min], x[i_min + 1])
        eps_max = jnp.where(ok, eps_max, jnp.nan)
        eps_min = jnp.where(ok, eps_min, jnp.nan)
        return Extrema(eps_max, self.force(eps_max), eps_min, self.force(eps_min))

    def _critical_point(self, lo, hi):
        x, _ = _law_root(
            lambda x, law: law.stiffness(x), lambda x, law: law.curvature(x), self, 0.5 * (lo + hi), lo, hi
        )
        return x

    @eqx.filter_jit
    def rest_phase1(self):
        ext = self.extrema()
        # Start Newton past the flat minimum, where F' != 0: eps_min + sqrt(2|f_min|/F'').
        start = ext.eps_min + jnp.sqrt(2 * jnp.abs(ext.f_min) / self.curvature(ext.eps_min))
        x, slope = _law_root(
            lambda x, law: law.force(x), lambda x, law: law.stiffness(x), self, start, ext.eps_min, jnp.inf
        )
        # converged: an upward zero, where the last Newton step is at rounding level
        tol = 1e3 * jnp.finfo(x.dtype).eps * jnp.maximum(1.0, jnp.abs(x))
        good = (ext.f_min < 0) & (slope > 0) & (jnp.abs(self.force(x) / slope) <= tol) & (x > ext.eps_min)
        return jnp.where(good, x, jnp.nan)

    def valid_range(self, extrema: Extrema) -> tuple[Float[Array, ""], Float[Array, ""]]:
        """Where the law turns over outside its spinodal branch: the last grid point
        before F' first falls to zero going down from 0 (compression) and going up from
        eps_min, searched over [-span, 0] and [eps_min, eps_min + 2 span] (`span` is
        twice the eps_min found at construction), to within one grid cell (inside).
        -NEVER / NEVER where it does not turn over in that window. Intersected with the
        `trusted` range (the range measured data cover, for a fitted law). Not
        differentiated: it bounds where solves may go, it is not a design quantity."""
        extrema = jax.lax.stop_gradient(extrema)
        law = jax.lax.stop_gradient(self)
        steps = jnp.linspace(0.0, 1.0, _RANGE_GRID + 1)[1:]
        below = -law.span * steps
        above = extrema.eps_min + 2 * law.span * steps
        lo = _first_good(below, law.stiffness(below), 0.0)
        hi = _first_good(above, law.stiffness(above), extrema.eps_min)
        # intersected with the trusted range (unbounded by default: max(lo, -NEVER) is lo)
        return jnp.maximum(lo, law.trusted[0]), jnp.minimum(hi, law.trusted[1])

    def turnover_points(self) -> tuple[float, float]:
        """Where the law turns over (mm, concrete, from the roots of F'): the last
        critical point below 0 (in compression) and the first past eps_min; -inf / inf
        where there is none."""
        coeffs = np.trim_zeros(np.asarray(self.coeffs), "b")
        _, eps_min = polynomial_critical_points(coeffs)
        P = np.polynomial.polynomial
        roots = P.polyroots(P.polyder(coeffs))
        real = np.sort(roots[np.abs(roots.imag) <= 1e-9 * max(1.0, float(np.max(np.abs(roots))))].real)
        below, beyond = real[real < 0], real[real > eps_min * (1 + 1e-9)]
        return (float(below[-1]) if below.size else -np.inf), (float(beyond[0]) if beyond.size else np.inf)

    def spinodal_stiffness(self):
        eps_max, eps_min = polynomial_critical_points(np.asarray(self.coeffs))
        x = np.linspace(eps_max, eps_min, 257)
        return float(
            np.max(
                np.abs(np.polynomial.polynomial.polyval(x, np.polynomial.polynomial.polyder(np.asarray(self.coeffs))))
            )
        )


def _trusted_range(trusted) -> Float[Array, " 2"]:
    """`trusted` as a `(2,)` array `[lo, hi]` (mm), `[-NEVER, NEVER]` for None; refused
    unless lo < hi (a traced range is taken as it is)."""
    if trusted is None:
        return jnp.asarray([-NEVER, NEVER], dtype=float)
    out = jnp.asarray(trusted, dtype=float)
    if out.shape != (2,):
        raise LawError("polynomial law: trusted must be a range (lo, hi) in mm")
    if not isinstance(out, jax.core.Tracer) and not bool(out[0] < out[1]):
        raise LawError(f"polynomial law: trusted range needs lo < hi, got [{float(out[0]):g}, {float(out[1]):g}] mm")
    return out


def _first_good(x, stiffness, start):
    """The last point of the walk `x` (away from `start`) before the stiffness first
    falls to zero or below, or +-NEVER where it never does."""
    bad = stiffness <= 0
    k = jnp.argmax(bad)
    last = jnp.where(k > 0, x[jnp.maximum(k - 1, 0)], start)
    return jnp.where(jnp.any(bad), last, jnp.sign(x[-1] - start) * NEVER)


def polynomial_critical_points(coeffs: np.ndarray) -> tuple[float, float]:
    """(eps_max, eps_min) of an ascending-coefficient polynomial, with numpy.

    Raises `LawError` saying which critical point is missing if the law is not
    bistable: eps_max and eps_min must be the first two positive roots of F', with
    F'' < 0 at the first and F'' > 0 at the second, and f_max > 0.
    """
    coeffs = np.asarray(coeffs, dtype=float)
    if not np.all(np.isfinite(coeffs)):
        raise LawError("polynomial law: coefficients must be finite")
    P = np.polynomial.polynomial
    d1, d2 = P.polyder(coeffs), P.polyder(coeffs, 2)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        try:  # the companion matrix holds ratios of coefficients, which can overflow
            roots = P.polyroots(d1) if np.any(d1 != 0) else np.array([])
        except np.linalg.LinAlgError:
            roots = np.array([np.nan])
    if not np.all(np.isfinite(roots)):
        raise LawError(
            "polynomial law: the roots of F' cannot be computed in floating point "
            "(the coefficients' ratios overflow); use coefficients of similar scale"
        )
    scale = max(1.0, float(np.max(np.abs(roots)))) if roots.size else 1.0
    real = np.sort(roots[np.abs(roots.imag) <= 1e-9 * scale].real)
    positive = real[real > 0]
    if positive.size == 0:
        raise LawError(
            "polynomial law is not bistable: F'(eps) has no positive root, so there is "
            "no force maximum (eps_max) and no force minimum (eps_min)"
        )
    eps_max = positive[0]
    if P.polyval(eps_max, d2) >= 0:
        raise LawError(
            f"polynomial law is not bistable: its first positive critical point "
            f"(eps = {eps_max:.6g}) is not a force maximum (F'' >= 0 there), so eps_max is missing"
        )
    if positive.size == 1:
        raise LawError(
            f"polynomial law is not bistable: F' has a maximum at eps_max = {eps_max:.6g} "
            "but no later root, so there is no force minimum (eps_min)"
        )
    eps_min = positive[1]
    if P.polyval(eps_min, d2) <= 0:
        raise LawError(
            f"polynomial law is not bistable: the critical point after eps_max is at "
            f"eps = {eps_min:.6g} but is not a force minimum (F'' <= 0 there), so eps_min is missing"
        )
    f_max, f_min = P.polyval(eps_max, coeffs), P.polyval(eps_min, coeffs)
    if f_max <= 0:
        raise LawError(f"polynomial law: f_max = F(eps_max) = {f_max:.6g} N must be positive")
    if not f_min < f_max:  # only in floating point: a huge offset F(0) hides the law's shape
        raise LawError(
            f"polynomial law: f_min = {f_min:.6g} N is not below f_max = {f_max:.6g} N in floating point "
            "(the coefficients' scale hides the law's shape; is F(0) meant to be that large?)"
        )
    return float(eps_max), float(eps_min)
