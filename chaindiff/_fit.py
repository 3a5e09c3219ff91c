"""Laws from data and from other laws: least-squares polynomial fits, the tri-linear
approximation from extrema, and polynomials with prescribed extrema.

These are set-up utilities on concrete numbers (numpy), not traced code.
Units: mm and N.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import ArrayLike

from ._errors import LawError
from ._laws import AbstractLaw, Polynomial, Trilinear

_P = np.polynomial.polynomial


def fit_polynomial(eps: ArrayLike, force: ArrayLike, degree: int = 5, through_origin: bool = True) -> Polynomial:
    """Least-squares polynomial fit of measured points (eps_j, F_j), as the paper does.

    **Arguments:**
    - `eps`, `force`: shape `(m,)`, elongations in mm and forces in N.
    - `degree`: polynomial degree, >= 3 (the paper uses 5).
    - `through_origin`: fix F(0) = 0 (the element is unloaded at zero elongation).

    Raises `LawError` if the data are too few or the fitted law is not bistable.
    """
    eps = np.asarray(eps, dtype=float).ravel()
    force = np.asarray(force, dtype=float).ravel()
    if eps.shape != force.shape:
        raise LawError("fit: eps and force must have the same length")
    if degree < 3:
        raise LawError("fit: degree must be at least 3")
    n_unknown = degree if through_origin else degree + 1
    if eps.size < n_unknown:
        raise LawError(f"fit: {eps.size} points cannot determine a degree-{degree} polynomial")
    if not (np.all(np.isfinite(eps)) and np.all(np.isfinite(force))):
        raise LawError("fit: data must be finite")
    first = 1 if through_origin else 0
    vander = eps[:, None] ** np.arange(first, degree + 1)[None, :]
    sol, *_ = np.linalg.lstsq(vander, force, rcond=None)
    coeffs = np.concatenate([np.zeros(first), sol])
    return Polynomial(coeffs)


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
