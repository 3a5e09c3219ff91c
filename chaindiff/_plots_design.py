"""Design and fit figures: force laws before and after a design, the design loss
history, and a fitted law against its measured points."""

from __future__ import annotations

import jax
import numpy as np

from ._chain import Chain
from ._plot_style import _color, plt


def plot_design_laws(before: Chain, after: Chain, title: str = ""):
    """Force laws before (dashed) and after (solid) a design, with their extrema."""
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    rest = np.asarray(before.rest_phase1())
    ext = jax.tree.map(np.asarray, before.extrema())
    top = float(np.nanmax(np.where(np.isfinite(rest), rest, 1.3 * ext.eps_min))) * 1.15
    p = np.linspace(0, top, 500)
    for chain, ls, tag in ((before, "--", "before"), (after, "-", "after")):
        e = jax.tree.map(np.asarray, chain.extrema())
        for i in range(chain.n):
            ax.plot(
                p,
                np.asarray(chain.law(i).force(p)),
                color=_color(i),
                ls=ls,
                lw=1.0 if ls == "--" else 1.6,
                label=f"element {i + 1}, {tag}",
            )
            ax.plot(
                [e.eps_max[i], e.eps_min[i]], [e.f_max[i], e.f_min[i]], "o" if ls == "-" else "x", color=_color(i), ms=5
            )
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_xlabel("elongation $\\varepsilon$ (mm)")
    ax.set_ylabel("force $F$ (N)")
    ax.set_title(title or "force laws before (dashed) and after (solid) design")
    ax.legend(fontsize=8, ncol=2)
    return fig


def plot_loss(history: list[dict]):
    """The design loss and its terms against the step (log scale)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    steps = [h["step"] for h in history]
    ax.semilogy(steps, [max(h["loss"], 1e-16) for h in history], "k", lw=2, label="loss")
    names = sorted({k for h in history for k in h["terms"]})
    for k, name in enumerate(names):
        vals = [max(h["terms"].get(name, 0.0), 1e-16) for h in history]
        if max(vals) > 1e-12:
            ax.semilogy(steps, vals, lw=1, color=_color(k), label=name)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_ylim(bottom=1e-8)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("design loss history")
    return fig


def plot_fit(report, title: str = ""):
    """A fitted law against its measured points (`FitReport`): the points, the fit over
    and beyond the data (shaded where there are none, dotted lines at the edges of the
    trusted range), and the residual F_j - F(e_j) underneath with +-RMS."""
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]})
    (a, b), (lo, hi) = report.eps_range, report.trusted
    pad = 0.15 * (b - a)
    e = np.linspace(min(a, lo) - pad, max(b, hi) + pad, 600)
    ax.plot(report.eps, report.force, ".", color="0.45", ms=3, label=f"data: {report.points} points")
    ax.plot(e, np.polynomial.polynomial.polyval(e, report.coefficients), color=_color(0), label="fit")
    for axis in (ax, axr):
        for x0, x1 in ((e[0], a), (b, e[-1])):
            axis.axvspan(x0, x1, color="0.9", zorder=0, lw=0)
        for x in (lo, hi):
            axis.axvline(x, color="0.5", ls=":", lw=0.9)
    f_lo, f_hi = report.force_range
    ax.set_ylim(f_lo - 0.25 * (f_hi - f_lo), f_hi + 0.25 * (f_hi - f_lo))  # the data's, the fit runs off it
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_ylabel("force $F$ (N)")
    cycles = f"{report.cycles} loading cycle{'s' if report.cycles != 1 else ''}"
    what = f"degree-{report.degree} fit, {cycles} (shaded: no data; dotted: trusted range)"
    ax.set_title(f"{title}\n{what}" if title else what)
    ax.legend(loc="best")
    axr.plot(report.eps, report.residuals, ".", color=_color(1), ms=3)
    for y in (-report.rms_residual, 0.0, report.rms_residual):
        axr.axhline(y, color="0.5", ls="-" if y == 0 else "--", lw=0.8)
    axr.set_ylabel("residual (N)")
    axr.set_xlabel("elongation $\\varepsilon$ (mm)")
    axr.set_title(
        f"RMS {report.rms_residual:.3g} N ({100 * report.relative_rms:.2g} % of the force range), "
        f"max {report.max_residual:.3g} N",
        fontsize=9,
        loc="left",
    )
    return fig
