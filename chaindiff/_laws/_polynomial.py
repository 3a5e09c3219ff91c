"""The polynomial force law F(eps) = sum_k coeffs[k] eps^k of one bistable element
(docs/model.md, "Force laws"); the other kinds and what they share are beside it in `_laws`.

Units: elongation `eps` in mm, force in N, stiffness in N/mm; `coeffs[k]` in N/mm^k.

`Polynomial` finds its critical points on a grid polished by Newton (`_law_root`,
differentiable by the implicit function theorem), guards the range where it turns
over outside its spinodal branch (`valid_range`), and is checked for bistability with
numpy at construction (`polynomial_critical_points`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._errors import LawError
from ._base import NEVER, AbstractLaw, Extrema, _law_root

_GRID = 512  # grid points used to bracket the critical points of a polynomial
_RANGE_GRID = 256  # grid points per side used to find where a polynomial turns over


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

    def range_message(self, element, where, low, edge):
        turn = self.turnover_points()[0 if low else 1]
        trusted = np.asarray(self.trusted, dtype=float)
        if not ((trusted[0] > turn) if low else (trusted[1] < turn)):  # the law turns over first
            return super().range_message(element, where, low, turn)
        return (
            f"element {element} left the range its law is trusted on: {where}, past the "
            f"{'lower' if low else 'upper'} end of e in [{trusted[0]:.4g}, {trusted[1]:.4g}] mm (the range "
            "its measured data cover, for a fitted law, or its design checked, for a designed one); beyond it the "
            "law is an extrapolation: measure or design the element over the range the chain reaches, or keep the "
            "input within it"
        )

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
    F'' < 0 at the first and F'' > 0 at the second, eps_max beyond the first point of
    the grid `Polynomial.extrema` brackets them on (eps_min / eps_max <= 255.5), and
    f_max > 0.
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
    if eps_min > (_GRID - 1) / 2 * eps_max:  # closer to 0 than the first point of `extrema`'s grid
        raise LawError(
            f"polynomial law: eps_min / eps_max = {eps_min / eps_max:.3g} is beyond {(_GRID - 1) / 2:g}: "
            f"eps_max = {eps_max:.6g} mm lies inside the first cell of the grid the extrema are "
            f"bracketed on ({_GRID} points over [0, 2 eps_min]); use coefficients of similar scale"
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
