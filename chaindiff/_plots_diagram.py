"""The transition diagram (paper Fig. 1d-f, 6a): binary states and their one-flip
transitions with rate intervals."""

from __future__ import annotations

from ._plot_style import plt

LABELLED = 4  # chains up to this many elements get each arrow's interval written on it;
# with five, 160 labels overlap each other, and the intervals are in the atlas's table
BEND = -0.22  # arrows' bend (matplotlib's arc3 rad, relative to the direction of travel)


def plot_transitions(n: int, edges: dict, highlight=(), title: str = ""):
    """The transition diagram (paper Fig. 1d-f, 6a): binary states as nodes in columns
    by their number of ones, one-flip transitions as arrows labelled with their rate
    intervals (|v|, mm/s; extension above, contraction below; up to `LABELLED`
    elements), the stages of a plan (`highlight`, a list of (state, next_state)) drawn
    bold. Transitions that no cycle uses are grey."""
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
                        # the same bend relative to the direction of travel: extension
                        # arcs (left to right) above the line, contraction arcs below it
                        connectionstyle=f"arc3,rad={BEND}",
                    ),
                    zorder=2,
                )
                label = edges.get((src, dst)) if n <= LABELLED else None
                if label:
                    # on the arc's middle (a quadratic Bezier's: half its control
                    # point's offset from the chord)
                    xm = (x0 + x1) / 2 + 0.5 * BEND * (y1 - y0)
                    ym = (y0 + y1) / 2 - 0.5 * BEND * (x1 - x0)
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
    what = "transitions and their rate intervals |v| (mm/s)" if n <= LABELLED else "transitions"
    ax.set_title(title or f"{what}: blue extension, orange contraction")
    return fig


DRAWN_STATES = 8  # chains up to this many elements get the whole diagram; with more,
# its 2^N states and N 2^N arrows are unreadable (ten elements: a 120 MB image)


def plot_interval_widths(edges, title: str = ""):
    """For a chain too long for its diagram: the widths (|v|, mm/s) of the winning
    intervals of every stage on an achievable cycle (`RestAtlas.on_cycles()`), a
    histogram a direction, log-spaced, the narrowest marked."""
    import numpy as np

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    widths = {d: np.array([e.width for e in edges if e.direction == d]) for d in (1, -1)}
    every = np.concatenate(list(widths.values()))
    if every.size:
        bins = np.geomspace(every.min(), every.max() * 1.0001, 40) if every.max() > every.min() else 10
        for d, label in ((1, "extension"), (-1, "contraction")):
            if widths[d].size:
                ax.hist(widths[d], bins=bins, histtype="step", lw=1.5, label=f"{label} ({widths[d].size} stages)")
        ax.axvline(every.min(), color="k", lw=1, ls="--")
        ax.annotate(f"narrowest {every.min():.3g} mm/s", (every.min(), 0.95), xycoords=("data", "axes fraction"),
                    ha="left", va="top", fontsize=8)  # fmt: skip
        ax.set_xscale("log")
        ax.legend(fontsize=8)
    ax.set_xlabel("width of the stage's winning interval, |v| (mm/s)")
    ax.set_ylabel("stages from rest")
    ax.set_title(title or "stages on achievable cycles")
    fig.tight_layout()
    return fig
