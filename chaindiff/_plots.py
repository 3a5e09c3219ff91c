"""Figures a researcher would put in a paper: time responses with phase thresholds
(paper Fig. 3a-c), force laws with extrema and tri-linear approximation (Fig. 1b),
the (e_1, e_2) plane with equilibrium curves, the v = 0 field and trajectories
(Fig. 4), and fitted laws against their measured points. Matplotlib on the Agg backend; PNG by default.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ._chain import Chain  # noqa: E402
from ._equilibria import plane_curves  # noqa: E402
from ._files import write_atomically  # noqa: E402
from ._fit import trilinear_approximation  # noqa: E402
from ._simulate import Simulation  # noqa: E402

plt.rcParams.update({"font.size": 11, "axes.titlesize": 12, "axes.labelsize": 11, "legend.fontsize": 9})
COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def _color(i: int) -> str:
    return COLORS[i % len(COLORS)]


def save(fig, path: str | Path) -> Path:
    """Write `fig` atomically (a temporary file renamed into place) and close it."""
    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    write_atomically(path, lambda tmp: fig.savefig(tmp, dpi=130, bbox_inches="tight", format=fmt))
    plt.close(fig)
    return path


def plot_response(sim: Simulation, title: str = "", ax=None, linestyle="-", label_suffix=""):
    """e_i(t) with each element's thresholds (dotted: force maximum, dashed: force
    minimum), transitions marked, and v(t) underneath. Returns the figure."""
    if ax is None:
        fig, (ax, axv) = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    else:
        fig, axv = ax.figure, None
    n = sim.elongations.shape[1]
    for i in range(n):
        ax.plot(sim.times, sim.elongations[:, i], color=_color(i), ls=linestyle, label=f"element {i + 1}{label_suffix}")
        ax.axhline(sim.thresholds[i, 0], color=_color(i), ls=":", lw=0.9)
        ax.axhline(sim.thresholds[i, 1], color=_color(i), ls="--", lw=0.9)
    for tr in sim.transitions:
        if tr.after != "s":
            ax.axvline(tr.time, color="0.8", lw=0.6, zorder=0)
    ax.set_ylabel("elongation $\\varepsilon_i$ (mm)")
    ax.legend(loc="upper left", ncol=min(n, 4))
    if title:
        ax.set_title(title)
    if axv is not None:
        axv.step(sim.times, sim.rates, where="post", color="k")
        axv.set_ylabel("$v$ (mm/s)")
        axv.set_xlabel("time $t$ (s)")
        axv.axhline(0, color="0.7", lw=0.6)
        states = " → ".join(sim.binary_states)
        axv.set_title(f"binary states: {states}", fontsize=9, loc="left")
    else:
        ax.set_xlabel("time $t$ (s)")
    return fig


def plot_laws(chain: Chain, title: str = ""):
    """Each element's force law (whole element, and bistable part where a series
    spring is present), its extrema, and its tri-linear approximation."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ext = jax.tree.map(np.asarray, chain.extrema())
    rest = np.asarray(chain.rest_phase1())
    top = float(np.nanmax(np.where(np.isfinite(rest), rest, 1.3 * ext.eps_min))) * 1.15
    p = np.linspace(0, top, 600)
    springs = dict(zip(chain.spring_index, np.asarray(chain.spring_stiffness)))
    springs.update(dict(zip(chain.fold_index, np.asarray(chain.fold_stiffness))))
    for i in range(chain.n):
        law = chain.law(i)
        f = np.asarray(law.force(p))
        if i in springs:
            ax.plot(p + f / springs[i], f, color=_color(i), label=f"element {i + 1} (with series spring)")
            ax.plot(p, f, color=_color(i), lw=0.8, alpha=0.5)
        else:
            ax.plot(p, f, color=_color(i), label=f"element {i + 1}")
        tri = trilinear_approximation(law)
        ax.plot(p, np.asarray(tri.force(p)), color=_color(i), ls="--", lw=0.9)
        ax.plot([ext.eps_max[i], ext.eps_min[i]], [ext.f_max[i], ext.f_min[i]], "o", color=_color(i), ms=5)
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_xlabel("elongation $\\varepsilon$ (mm)")
    ax.set_ylabel("force $F$ (N)")
    ax.set_title(title or "force laws (dashed: tri-linear approximation; dots: extrema)")
    ax.legend()
    return fig


def plot_plane(chain: Chain, trajectories: list[tuple[str, Simulation]] = (), title: str = "", ax=None):
    """The (e_1, e_2) plane of a two-element chain: equilibrium curves (solid stable,
    dashed unstable), the v = 0 vector field, and simulated trajectories."""
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.2, 6))
    else:
        fig = ax.figure
    ext = jax.tree.map(np.asarray, chain.extrema())
    rest = np.asarray(chain.rest_phase1())
    p_max = tuple(float(x) for x in np.where(np.isfinite(rest), 1.15 * rest, 1.4 * ext.eps_min))
    for e1, e2, stable in plane_curves(chain, p_max):
        _plot_masked(ax, e1, e2, stable, dict(color="k", lw=1.6))
        _plot_masked(ax, e1, e2, ~stable, dict(color="k", lw=1.0, ls="--"))
    lim = [ax.get_xlim(), ax.get_ylim()]
    if not chain.fold_index:
        g1, g2 = np.meshgrid(np.linspace(*lim[0], 21), np.linspace(*lim[1], 21))
        e = jnp.stack([g1.ravel(), g2.ravel()], axis=1)

        def field(e):
            y = chain.state_from_elongations(e)
            _, de = jax.jvp(chain.elongations, (y,), (chain.vector_field(0.0, y, 0.0),))
            return de

        de = np.asarray(jax.jit(jax.vmap(field))(e))
        norm = np.hypot(de[:, 0], de[:, 1]) + 1e-30
        ax.quiver(g1.ravel(), g2.ravel(), de[:, 0] / norm, de[:, 1] / norm, color="0.65", scale=32, width=0.003)
    for k, (label, sim) in enumerate(trajectories):
        ax.plot(sim.elongations[:, 0], sim.elongations[:, 1], color=_color(k + 2), lw=2, label=label)
        mid = len(sim.times) // 3
        ax.annotate(
            "",
            xy=sim.elongations[mid + 1],
            xytext=sim.elongations[mid],
            arrowprops=dict(arrowstyle="->", color=_color(k + 2)),
        )
    ax.set_xlim(*lim[0])
    ax.set_ylim(*lim[1])
    ax.set_xlabel("$\\varepsilon_1$ (mm)")
    ax.set_ylabel("$\\varepsilon_2$ (mm)")
    ax.set_aspect("equal")
    ax.set_title(title or "equilibria (solid stable, dashed unstable) and $v=0$ field")
    if trajectories:
        ax.legend(loc="upper left")
    return fig


def _plot_masked(ax, x, y, mask, style):
    xs = np.where(mask, x, np.nan)
    ys = np.where(mask, y, np.nan)
    ax.plot(xs, ys, **style)


def plot_critical(chain: Chain, result, below: Simulation, above: Simulation, title: str = ""):
    """Critical-rate figure: the two stage trajectories just below and above the
    first critical rate, in the plane (N = 2) and as time responses."""
    v_lo, v_hi = float(below.rates[0]), float(above.rates[0])
    if chain.n == 2:
        fig = plt.figure(figsize=(13, 5.6))
        ax_plane = fig.add_subplot(1, 2, 1)
        ax_time = fig.add_subplot(1, 2, 2)
        plot_plane(chain, [(f"$v$ = {v_lo:.2f} mm/s", below), (f"$v$ = {v_hi:.2f} mm/s", above)], ax=ax_plane)
    else:
        fig, ax_time = plt.subplots(figsize=(7.5, 5))
    plot_response(below, ax=ax_time, linestyle="-", label_suffix=f", {v_lo:.2f} mm/s")
    for i in range(chain.n):
        ax_time.plot(
            above.times, above.elongations[:, i], color=_color(i), ls="-.", label=f"element {i + 1}, {v_hi:.2f} mm/s"
        )
    ax_time.legend(loc="upper left", fontsize=8)
    rates = ", ".join(f"{r:.3f}" for r in result.critical_rates) or "none"
    ax_time.set_title(f"{result.direction} from {result.initial_state}: critical rates {rates} mm/s")
    if title:
        fig.suptitle(title)
    return fig


def plot_equilibria(curves, length: float | None = None, points=(), title: str = ""):
    """Force against total length along every equilibrium branch (solid stable,
    dashed unstable), coloured by how many elements are in "s"; the equilibria at
    `length` marked."""
    fig, ax = plt.subplots(figsize=(8, 5.5))
    styles = {0: dict(color="k", lw=1.5), 1: dict(color=_color(0), lw=1.2), 2: dict(color="0.6", lw=0.8)}
    for br in curves:
        style = styles[min(br.state.count("s"), 2)]
        _plot_masked(ax, br.length, br.force, br.stable, style)
        _plot_masked(ax, br.length, br.force, ~br.stable, dict(style, ls="--"))
    if length is not None:
        ax.axvline(length, color="0.5", lw=0.8)
        for eq in points:
            ax.plot(length, eq.force, "o" if eq.stable else "s", color="k" if eq.stable else "w", mec="k", ms=6)
            ax.annotate(eq.state, (length, eq.force), xytext=(5, 2), textcoords="offset points", fontsize=8)
    ax.plot([], [], color="k", label="binary states")
    ax.plot([], [], color=_color(0), label='one element in "s"')
    ax.plot([], [], color="0.6", label='two or more in "s"')
    ax.plot([], [], color="k", ls="--", label="unstable")
    ax.set_xlabel("total length $L$ (mm)")
    ax.set_ylabel("chain force $f$ (N)")
    ax.set_title(title or "equilibrium branches at rest (solid stable, dashed unstable)")
    ax.legend(loc="best", fontsize=8)
    return fig


def plot_transitions(n: int, edges: dict, highlight=(), title: str = ""):
    """The transition diagram (paper Fig. 1d-f, 6a): binary states as nodes in columns
    by their number of ones, one-flip transitions as arrows labelled with their rate
    intervals (|v|, mm/s; extension above, contraction below), the stages of a plan
    (`highlight`, a list of (state, next_state)) drawn bold."""
    from itertools import combinations

    cols = {}
    for k in range(n + 1):
        states = ["".join("1" if i in ones else "0" for i in range(n)) for ones in combinations(range(n), k)]
        cols[k] = sorted(states, reverse=True)
    pos = {}
    height = max(len(v) for v in cols.values())
    for k, states in cols.items():
        for j, s in enumerate(states):
            pos[s] = (2.2 * k, (j - (len(states) - 1) / 2) * (height / max(len(states), 1)) * 0.9)
    fig, ax = plt.subplots(figsize=(3 + 2.8 * n, 1.5 + 1.0 * height))
    for s, (x, y) in pos.items():
        ax.text(
            x,
            y,
            s,
            ha="center",
            va="center",
            fontsize=10,
            family="monospace",
            bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="0.3"),
            zorder=3,
        )
    bold = set(map(tuple, highlight))
    for a in pos:
        for i in range(n):
            if a[i] != "0":
                continue
            b = a[:i] + "1" + a[i + 1 :]
            for src, dst, sign in ((a, b, 1), (b, a, -1)):
                (x0, y0), (x1, y1) = pos[src], pos[dst]
                on = (src, dst) in bold
                seen = (src, dst) in edges
                color = ("C3" if on else ("C0" if sign > 0 else "C1")) if seen else "0.85"
                ax.annotate(
                    "",
                    xy=(x1, y1),
                    xytext=(x0, y0),
                    arrowprops=dict(
                        arrowstyle="-|>",
                        color=color,
                        lw=2.2 if on else 0.8,
                        shrinkA=14,
                        shrinkB=14,
                        connectionstyle=f"arc3,rad={0.22 * sign}",
                    ),
                    zorder=2,
                )
                label = edges.get((src, dst))
                if label:
                    xm, ym = (x0 + x1) / 2, (y0 + y1) / 2 + 0.2 * sign
                    ax.text(
                        xm,
                        ym,
                        f"{label[0]:.3g}-{label[1]:.3g}",
                        fontsize=6.5,
                        color=color,
                        ha="center",
                        va="bottom" if sign > 0 else "top",
                        zorder=4,
                    )
    ax.set_xlim(-1, 2.2 * n + 1)
    ys = [y for _, y in pos.values()]
    ax.set_ylim(min(ys) - 1, max(ys) + 1)
    ax.axis("off")
    ax.set_title(title or "transitions and their rate intervals |v| (mm/s): blue extension, orange contraction")
    return fig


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


def plot_joint_angles(runs, title: str = ""):
    """Joint angles of the three-link mechanism versus time, one column per run
    (`runs`: (label, Simulation, angles (T, N) in degrees)), with v(t) underneath
    (the paper's Fig. 5b-c)."""
    fig, axes = plt.subplots(
        2, len(runs), figsize=(4.2 * len(runs), 4.8), squeeze=False, sharey="row", gridspec_kw={"height_ratios": [3, 1]}
    )
    for k, (label, sim, angles) in enumerate(runs):
        ax, axv = axes[0, k], axes[1, k]
        for i in range(angles.shape[1]):
            ax.plot(sim.times, angles[:, i], color=_color(i), label=f"$\\theta_{i + 1}$ (element {i + 1})")
        ax.set_title(f"{label}\n{' → '.join(sim.binary_states)}", fontsize=9)
        ax.axhline(0, color="0.85", lw=0.6, zorder=0)
        axv.step(sim.times, sim.rates, where="post", color="k")
        axv.set_xlabel("time $t$ (s)")
        if k == 0:
            ax.set_ylabel("joint angle (deg)")
            axv.set_ylabel("$v$ (mm/s)")
            ax.legend(loc="lower center", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_compare(runs, title: str = ""):
    """Time responses of several scenes under the same input, one panel each
    (`runs`: (label, Simulation)), with v(t) underneath (the paper's Fig. 3d-h)."""
    k = len(runs)
    fig, axes = plt.subplots(
        k + 1, 1, figsize=(7.5, 2.6 * k + 1.6), sharex=True, gridspec_kw={"height_ratios": [3] * k + [1]}
    )
    for ax, (label, sim) in zip(axes, runs):
        plot_response(sim, ax=ax)
        ax.set_xlabel("")
        ax.set_title(f"{label}: {' → '.join(sim.states)}", fontsize=9, loc="left")
    sim = runs[0][1]
    axes[-1].plot(sim.times, sim.rates, color="k")
    axes[-1].set_ylabel("$v$ (mm/s)")
    axes[-1].set_xlabel("time $t$ (s)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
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
