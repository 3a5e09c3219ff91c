"""The transition diagram (paper Fig. 1d-f, 6a): binary states and their one-flip
transitions with rate intervals."""

from __future__ import annotations

from ._plot_style import plt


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
