"""Figure style shared by the plot modules: Matplotlib on the Agg backend, the
colour cycle, and `save` (PNG by default, written atomically)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ._files import write_atomically  # noqa: E402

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


def _plot_masked(ax, x, y, mask, style):
    xs = np.where(mask, x, np.nan)
    ys = np.where(mask, y, np.nan)
    ax.plot(xs, ys, **style)
