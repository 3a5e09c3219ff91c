"""Laws from data and from other laws: least-squares polynomial fits (with a report of
their residual and of the range the data cover), the tri-linear approximation from
extrema, and polynomials with prescribed extrema.

These are set-up utilities on concrete numbers (numpy), not traced code.
Units: mm and N.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import ArrayLike

from .._errors import LawError
from ._base import AbstractLaw
from ._measured import loading_cycles
from ._polynomial import Polynomial
from ._trilinear import Trilinear

_P = np.polynomial.polynomial

# The trusted range of a fitted law reaches this fraction of the data's elongation span
# past each end of the data: enough that a chain stopped within a solver tolerance of
# the last point, or resting on the first, has not left it; little enough that the law
# is not taken far into extrapolation, where a polynomial fit's error grows fastest.
TRUST_MARGIN = 0.02


@dataclasses.dataclass(frozen=True)
class FitReport:
    """What a least-squares fit of measured points found (docs/scenes.md, "The fit
    report"). Units: mm and N.

    - `coefficients`: the fitted law's, ascending (F(e) = sum_k a_k e^k).
    - `degree`, `through_origin`: as fitted.
    - `points`: how many (e, F) points were fitted, every loading cycle together.
    - `cycles`: how many loading cycles they hold (`loading_cycles`).
    - `eps_range`, `force_range`: `(min, max)` of the data.
    - `trusted`: `(lo, hi)`, the range where the fitted law is trusted: the data's,
      with the origin where the fit goes through it, widened by `TRUST_MARGIN` of the
      data's span on each side (`Polynomial.trusted`).
    - `rms_residual`, `max_residual`: root-mean-square and largest |F_j - F(e_j)|, N.
    - `relative_rms`: `rms_residual` over the span of the measured forces.
    - `source`: where the points came from (a file, or "points"), where known.
    - `eps`, `force`: the points themselves, shape `(points,)` (not in `to_dict`).
    """

    coefficients: tuple[float, ...]
    degree: int
    through_origin: bool
    points: int
    cycles: int
    eps_range: tuple[float, float]
    force_range: tuple[float, float]
    trusted: tuple[float, float]
    rms_residual: float
    max_residual: float
    relative_rms: float
    source: str | None = None
    eps: np.ndarray = dataclasses.field(default=None, repr=False, compare=False)
    force: np.ndarray = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def residuals(self) -> np.ndarray:
        """F_j - F(e_j) at every point (N), shape `(points,)`."""
        return self.force - _P.polyval(self.eps, np.asarray(self.coefficients))

    def law(self) -> Polynomial:
        """The fitted law, trusted on `trusted`."""
        return Polynomial(self.coefficients, trusted=self.trusted)

    def to_dict(self) -> dict:
        """The report as JSON-ready data: every field but the points."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("eps", "force")}
        return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}

    def summary(self) -> str:
        """One line for a person: the fit, its residual and where the data end."""
        return (
            f"degree-{self.degree} fit of {self.points} points in {self.cycles} loading cycle"
            f"{'s' if self.cycles != 1 else ''}, data e = {self.eps_range[0]:.4g} to {self.eps_range[1]:.4g} mm: "
            f"residual RMS {self.rms_residual:.3g} N ({100 * self.relative_rms:.2g} % of the force range), "
            f"max {self.max_residual:.3g} N; trusted for e in [{self.trusted[0]:.4g}, {self.trusted[1]:.4g}] mm"
        )


def fit_force_curve(
    eps: ArrayLike,
    force: ArrayLike,
    degree: int = 5,
    through_origin: bool = True,
    source: str | None = None,
) -> tuple[Polynomial, FitReport]:
    """Least-squares polynomial fit of measured points (e_j, F_j), as the paper does,
    and its report: every point counts alike, so several loading cycles in one file are
    fitted together (the paper fitted four).

    **Arguments:**
    - `eps`, `force`: shape `(m,)`, elongations in mm and forces in N, in the order
      measured (the order tells the loading cycles apart).
    - `degree`: polynomial degree, >= 3 (the paper uses 5).
    - `through_origin`: fix F(0) = 0 (the element is unloaded at zero elongation).
    - `source`: where the points came from, for the report.

    **Returns:** the law, trusted only on the range the data cover (`FitReport.trusted`:
    solves stop with `RESULTS.law_range_left` where an element leaves it), and the
    `FitReport`.

    Raises `LawError` if the data are too few or the fitted law is not bistable.
    """
    eps = np.asarray(eps, dtype=float).ravel()
    force = np.asarray(force, dtype=float).ravel()
    coeffs = _least_squares(eps, force, degree, through_origin)
    residual = force - _P.polyval(eps, coeffs)
    rms = float(np.sqrt(np.mean(residual**2)))
    f_span = float(np.ptp(force))
    report = FitReport(
        coefficients=tuple(float(c) for c in coeffs),
        degree=degree,
        through_origin=through_origin,
        points=int(eps.size),
        cycles=loading_cycles(eps),
        eps_range=(float(eps.min()), float(eps.max())),
        force_range=(float(force.min()), float(force.max())),
        trusted=trusted_range(eps, through_origin),
        rms_residual=rms,
        max_residual=float(np.max(np.abs(residual))),
        relative_rms=rms / f_span if f_span > 0 else float("nan"),
        source=source,
        eps=eps,
        force=force,
    )
    return report.law(), report


def fit_polynomial(eps: ArrayLike, force: ArrayLike, degree: int = 5, through_origin: bool = True) -> Polynomial:
    """The law of `fit_force_curve` without its report: a least-squares polynomial fit
    of measured points (eps_j, F_j), trusted on the range they cover.

    **Arguments:**
    - `eps`, `force`: shape `(m,)`, elongations in mm and forces in N.
    - `degree`: polynomial degree, >= 3 (the paper uses 5).
    - `through_origin`: fix F(0) = 0 (the element is unloaded at zero elongation).

    Raises `LawError` if the data are too few or the fitted law is not bistable.
    """
    return fit_force_curve(eps, force, degree, through_origin)[0]


def trusted_range(eps: ArrayLike, through_origin: bool = True, margin: float = TRUST_MARGIN) -> tuple[float, float]:
    """`(lo, hi)` in mm where a law fitted to the elongations `eps` (mm) is trusted: the
    range of `eps`, with e = 0 where the fit goes through the origin (F(0) = 0 is then
    imposed, not extrapolated), widened by `margin` times its span on each side."""
    eps = np.asarray(eps, dtype=float)
    lo, hi = float(eps.min()), float(eps.max())
    if through_origin:
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    pad = margin * (hi - lo)
    return lo - pad, hi + pad


def _least_squares(eps: np.ndarray, force: np.ndarray, degree: int, through_origin: bool) -> np.ndarray:
    """Ascending coefficients of the least-squares fit over every point."""
    if eps.shape != force.shape:
        raise LawError("fit: eps and force must have the same length")
    if degree < 3:
        raise LawError("fit: degree must be at least 3")
    n_unknown = degree if through_origin else degree + 1
    if eps.size < n_unknown:
        raise LawError(f"fit: {eps.size} points cannot determine a degree-{degree} polynomial")
    if not (np.all(np.isfinite(eps)) and np.all(np.isfinite(force))):
        raise LawError("fit: data must be finite")
    if np.ptp(eps) == 0:
        raise LawError("fit: every point is at the same elongation")
    first = 1 if through_origin else 0
    vander = eps[:, None] ** np.arange(first, degree + 1)[None, :]
    sol, *_ = np.linalg.lstsq(vander, force, rcond=None)
    return np.concatenate([np.zeros(first), sol])


def trilinear_approximation(law: AbstractLaw, k1: float | None = None) -> Trilinear:
    """The tri-linear law through the extrema of `law` (paper Fig. 1b and Methods).

    `k1` is the phase-1 slope; default f_max/eps_max, as in the paper's analysis.
    """
    ext = law.extrema()
    return Trilinear(ext.eps_max, ext.f_max, ext.eps_min, ext.f_min, k1)


def polynomial_with_extrema(
    eps_max: float,
    f_max: float,
    eps_min: float,
    f_min: float,
    k_initial: float | None = None,
) -> Polynomial:
    """The quintic with F(0) = 0, slope `k_initial` at the origin and exactly these
    extrema: six linear conditions on six coefficients.

    A curved beam is stiffest at the start and softens towards f_max, so `k_initial`
    (N/mm) defaults to the first of 2, 2.5, 3, 4, 6 times f_max/eps_max for which the
    phase-1 branch keeps rising (leading coefficient > 0 and no third positive critical
    point). A given `k_initial` that makes the branch turn over raises `LawError`.
    """
    k0 = f_max / eps_max
    tries = [float(k_initial)] if k_initial is not None else [m * k0 for m in (2.0, 2.5, 3.0, 4.0, 6.0)]
    for k in tries:
        coeffs = _quintic(eps_max, f_max, eps_min, f_min, k)
        critical = _P.polyroots(_P.polyder(coeffs))
        extra = [
            r.real
            for r in critical
            if abs(r.imag) < 1e-9 and r.real > 0 and min(abs(r.real - eps_max), abs(r.real - eps_min)) > 1e-6
        ]
        if coeffs[-1] > 0 and not extra:
            return Polynomial(coeffs)
    raise LawError(
        f"polynomial_with_extrema: with k_initial = {tries[-1]:.6g} N/mm the quintic's phase-1 "
        "branch turns over (leading coefficient <= 0 or a third critical point); raise k_initial"
    )


def _quintic(eps_max, f_max, eps_min, f_min, k_initial):
    powers = np.arange(6)
    rows = [
        (powers == 0).astype(float),  # F(0) = 0
        (powers == 1).astype(float),  # F'(0) = k_initial
        eps_max**powers,
        powers * eps_max ** np.maximum(powers - 1, 0),
        eps_min**powers,
        powers * eps_min ** np.maximum(powers - 1, 0),
    ]
    rhs = np.array([0.0, k_initial, f_max, 0.0, f_min, 0.0])
    return np.linalg.solve(np.stack(rows), rhs)
