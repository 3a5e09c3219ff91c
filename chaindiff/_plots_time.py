"""Time-response figures: e_i(t) with phase thresholds and v(t) (paper Fig. 3a-c),
the critical-rate pair, joint angles of the three-link mechanism (Fig. 5b-c) and
several scenes under one input (Fig. 3d-h)."""

from __future__ import annotations

import numpy as np

from ._chain import Chain
from ._plot_style import _color, plt
from ._plots_plane import plot_plane
from ._simulate import Simulation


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


def plot_critical(chain: Chain, result, below: Simulation, above: Simulation, title: str = "", alone=None):
    """Critical-rate figure: the two stage trajectories just below and above the
    first critical rate, in the plane (N = 2) and as time responses; with `alone`
    (`snaps_alone`'s list), a strip of the winner by |v| underneath."""
    v_lo, v_hi = float(below.rates[0]), float(above.rates[0])
    rows = {"height_ratios": [4, 1], "hspace": 0.35} if alone is not None else {}
    if chain.n == 2:
        fig = plt.figure(figsize=(13, 5.6 + (1.4 if alone is not None else 0)))
        grid = fig.add_gridspec(2 if alone is not None else 1, 2, **rows)
        ax_plane = fig.add_subplot(grid[0, 0])
        ax_time = fig.add_subplot(grid[0, 1])
        plot_plane(chain, [(f"$v$ = {v_lo:.2f} mm/s", below), (f"$v$ = {v_hi:.2f} mm/s", above)], ax=ax_plane)
    else:
        fig = plt.figure(figsize=(7.5, 5 + (1.4 if alone is not None else 0)))
        grid = fig.add_gridspec(2 if alone is not None else 1, 1, **rows)
        ax_time = fig.add_subplot(grid[0, 0])
    plot_response(below, ax=ax_time, linestyle="-", label_suffix=f", {v_lo:.2f} mm/s")
    for i in range(chain.n):
        ax_time.plot(
            above.times, above.elongations[:, i], color=_color(i), ls="-.", label=f"element {i + 1}, {v_hi:.2f} mm/s"
        )
    ax_time.legend(loc="upper left", fontsize=8)
    rates = ", ".join(f"{r:.3f}" for r in result.critical_rates) or "none"
    ax_time.set_title(f"{result.direction} from {result.initial_state}: critical rates {rates} mm/s")
    if alone is not None:
        plot_winners(result, alone, fig.add_subplot(grid[1, :]))
    if title:
        fig.suptitle(title)
    return fig


def plot_winners(result, alone, ax):
    """The winner of a stage by |v| (log axis) on `ax`: each winning interval in its
    element's colour, solid where the element snaps alone, hatched where another
    element snaps too or instead (`snaps_alone`); critical rates as vertical lines."""
    lo, hi = result.rate_range
    left = lo if lo > 0 else min(abs(r) for r in result.critical_rates) / 30
    for iv, a in zip(result.intervals, alone):
        x0, x1 = max(abs(iv.rates[0]), left), abs(iv.rates[1])
        color = _color(iv.element - 1)
        ax.broken_barh([(x0, x1 - x0)], (0, 1), facecolor="none", edgecolor=color, hatch="///", lw=0)
        spans = [(max(abs(x), left), abs(y) - max(abs(x), left)) for x, y in a.rates if abs(y) > left]
        ax.broken_barh(spans, (0, 1), facecolor=color, lw=0, zorder=2)
        ax.text(np.sqrt(x0 * x1), 0.5, str(iv.element), ha="center", va="center", fontsize=9, color="k", zorder=3)
    for r in result.critical_rates:
        ax.axvline(abs(r), color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlim(left, hi)
    ax.set_yticks([])
    ax.set_xlabel("$|v|$ (mm/s)")
    ax.set_title(
        "element snapping first: solid where it snaps alone, hatched where another snaps too or instead", fontsize=9
    )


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
