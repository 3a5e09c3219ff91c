"""The figure of `chaindiff laws`: every element's force law, and for each curved
beam its shape at rest, at e_max and at e_min (`_beam._shape.beam_shape`)."""

from __future__ import annotations

import numpy as np

from ._plot_style import _color, plt


def plot_law_summaries(summaries: list[dict], shapes: dict, title: str = ""):
    """`summaries` (`_laws.law_summary` of each element, in order) as force
    laws in one panel, extrema marked (the force axis is cut at 2.5 times the largest
    extremum: a beam stiffens fast in tension and past its second stable state);
    `shapes`: element index (0-based) -> `[(label, x, y), ...]` (mm, one beam's
    centreline) for a panel of each beam's shapes beside it (y exaggerated)."""
    beams = sorted(shapes)
    rows = max(1, len(beams))
    fig = plt.figure(figsize=(12 if beams else 7, max(4.5, 2.4 * rows)))
    grid = fig.add_gridspec(rows, 2 if beams else 1, width_ratios=[1.3, 1] if beams else [1])
    ax = fig.add_subplot(grid[:, 0])
    for i, s in enumerate(summaries):
        ax.plot(s["curve"]["e"], s["curve"]["f"], color=_color(i), label=f"element {i + 1} ({s['law']})")
        ax.plot([s["eps_max"], s["eps_min"]], [s["f_max"], s["f_min"]], "o", color=_color(i), ms=5)
    scale = max(max(abs(s["f_max"]), abs(s["f_min"])) for s in summaries)
    ax.set_ylim(-2.5 * scale, 2.5 * scale)
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_xlabel("elongation $e$ (mm)")
    ax.set_ylabel("force $F$ (N)")
    ax.set_title(title or "force laws (dots: extrema)")
    ax.legend(loc="lower right")
    styles = {"rest": dict(color="0.2", lw=1.4), "e_max": dict(ls="--"), "e_min": dict(ls=":")}
    for row, i in enumerate(beams):
        axs = fig.add_subplot(grid[row, 1])
        for label, x, y in shapes[i]:
            axs.plot(np.asarray(x), np.asarray(y), label=label, **styles.get(label.split(" ")[0], {}))
        axs.set_ylabel("y (mm)")
        axs.set_title(f"element {i + 1}: one beam's centreline (y exaggerated)", fontsize=10)
        axs.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
        if row == len(beams) - 1:
            axs.set_xlabel("x (mm)")
    fig.tight_layout()
    return fig


def plot_beam_fit(target, fit, title: str = ""):
    """A fitted beam's law (`_laws.BeamFit`) against its target: a law (its
    curve and extrema) or measured points `(e, f)`."""
    from ._laws import AbstractLaw

    fig, ax = plt.subplots(figsize=(7, 4.5))
    law = fit.law
    if isinstance(target, AbstractLaw):
        ext = target.extrema()
        top = float(target.rest_phase1())
        top = 1.1 * (top if np.isfinite(top) else 1.5 * float(ext.eps_min))
        e = np.linspace(0.0, top, 400)
        ax.plot(e, np.asarray(target.force(e)), color="0.3", label="target law")
        ax.plot([float(ext.eps_max), float(ext.eps_min)], [float(ext.f_max), float(ext.f_min)], "o", color="0.3", ms=5)
    else:
        e_data, f_data = (np.asarray(x) for x in target)
        ax.plot(e_data, f_data, ".", color="0.45", ms=3, label="measured points")
        e = np.linspace(0.0, 1.1 * float(np.max(e_data)), 400)
    ax.plot(e, np.asarray(law.force(e)), color=_color(0), label="fitted beam")
    b = law.extrema()
    ax.plot([float(b.eps_max), float(b.eps_min)], [float(b.f_max), float(b.f_min)], "o", color=_color(0), ms=5)
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_xlabel("elongation $e$ (mm)")
    ax.set_ylabel("force $F$ (N)")
    what = f"residual {100 * fit.residual:.2g} % of f_max"
    ax.set_title(f"{title}\n{what}" if title else what)
    ax.legend()
    return fig
