"""What a force law is, in numbers (`chaindiff laws`, docs/beams.md "chaindiff
laws"): its extrema, zeros and valid range and its curve, for any law kind, and for
a curved beam its geometry, material, mass and largest strain."""

from __future__ import annotations

import numpy as np

from ._base import NEVER, AbstractLaw
from ._trilinear import Trilinear

CURVE_POINTS = 201  # points of the curve a summary carries
_ZERO_GRID = 2001  # points the zeros are bracketed on (then bisected to rounding)


def law_kind(law: AbstractLaw) -> str:
    """The scene's name of the law's kind: trilinear, polynomial or curved_beam."""
    from ._curved_beam import CurvedBeam

    if isinstance(law, CurvedBeam):
        return "curved_beam"
    return "trilinear" if isinstance(law, Trilinear) else "polynomial"


def law_window(law: AbstractLaw) -> tuple[float, float]:
    """The elongations (mm) a summary's curve covers: the law's valid range where it is
    bounded, else from -eps_min / 2 to past its second stable state."""
    ext = law.extrema()
    lo, hi = (float(x) for x in law.valid_range(ext))
    e_min, rest = float(ext.eps_min), float(law.rest_phase1())
    top = max(1.5 * e_min, 1.2 * rest) if np.isfinite(rest) else 1.5 * e_min
    return (lo if lo > -NEVER else -0.5 * e_min), (hi if hi < NEVER else top)


def law_zeros(law: AbstractLaw, window: tuple[float, float]) -> list[float]:
    """The elongations (mm) in `window` where the law's force is zero, increasing: a
    bistable law's rest state, its unstable zero and its second stable state (and any
    other a law has). Bracketed on a grid, then bisected."""
    e = np.linspace(*window, _ZERO_GRID)
    f = np.asarray(law.force(e), float)
    tiny = 1e-12 * float(np.max(np.abs(f)))
    s = np.where(np.abs(f) <= tiny, 0, np.sign(f))
    zeros = [float(x) for x, k in zip(e, s) if k == 0]
    a, b = e[:-1][s[:-1] * s[1:] < 0], e[1:][s[:-1] * s[1:] < 0]
    fa = np.asarray(law.force(a), float)
    for _ in range(60):
        m = 0.5 * (a + b)
        fm = np.asarray(law.force(m), float)
        left = np.sign(fm) == np.sign(fa)
        a, fa, b = np.where(left, m, a), np.where(left, fm, fa), np.where(left, b, m)
    zeros += [float(x) for x in 0.5 * (a + b)]
    zeros = [0.0 if abs(z) < 1e-12 else z for z in zeros]  # the rest state, to rounding
    out = []
    for z in sorted(zeros):  # a zero on a grid point next to a bracket is one zero
        if not out or z - out[-1] > 1e-9 * max(1.0, abs(z)):
            out.append(z)
    return out


def law_summary(law: AbstractLaw, points: int = CURVE_POINTS) -> dict:
    """The law as numbers (mm, N): `law` (its kind), `eps_max`, `f_max`, `eps_min`,
    `f_min`, `zeros` (mm), `range` (its valid range `[lo, hi]`, None where unbounded),
    `curve` (`{"e": [...], "f": [...]}` over `law_window`) and `max_strain` (a
    curved beam's largest strain between rest and its second stable state, the part
    of its path every cycle visits: `total` (a fraction), the `e` and `x` (mm from
    the clamp) where it is, and the largest `bending` and `axial` strains; None for
    other laws). A curved beam also gives `geometry`, `material`, `mass` (g),
    `max_strain_stroke` (the same over its whole computed stroke) and
    `allowable_strain`."""
    from ._curved_beam import CurvedBeam

    ext = law.extrema()
    lo, hi = (float(x) for x in law.valid_range(ext))
    window = law_window(law)
    e = np.linspace(*window, points)
    out = {
        "law": law_kind(law),
        "eps_max": float(ext.eps_max),
        "f_max": float(ext.f_max),
        "eps_min": float(ext.eps_min),
        "f_min": float(ext.f_min),
        "zeros": law_zeros(law, window),
        "range": [lo if lo > -NEVER else None, hi if hi < NEVER else None],
        "curve": {"e": [float(x) for x in e], "f": [float(x) for x in np.asarray(law.force(e))]},
        "max_strain": None,
    }
    if isinstance(law, CurvedBeam):
        spec = law.scene_spec()
        rest = float(law.rest_phase1())
        out["geometry"] = {k: spec[k] for k in ("span", "apex", "thickness", "width", "modulus", "beams")}
        out["material"] = law.material.name if law.material is not None and law.material.name != "custom" else None
        out["mass"] = law.mass()
        out["max_strain"] = {**law.peak_strain((0.0, rest)), "over": [0.0, rest]}
        out["max_strain_stroke"] = law.peak_strain()
        allowed = None if law.material is None else law.material.allowable_strain
        out["allowable_strain"] = allowed if allowed is not None and np.isfinite(allowed) else None
    return out
