"""What a design step reports: the `Report` of what it saw, the history record kept
of it, and the progress line a run prints (docs/design.md).
"""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np

from ._loss import CLEAN_GOAL, CLEAN_MARGIN, INTERVAL_GOAL
from ._problem import DesignProblem
from ._state import DesignState


class Report(eqx.Module):
    """What one step saw, at the state it started from (arrays)."""

    loss: jax.Array
    terms: dict
    margins: jax.Array  # target margins, per sample
    roots: jax.Array  # critical rates |v| of the pairs (NaN where none)
    found: jax.Array
    narrowest: jax.Array  # narrowest whole-cycle interval (mm/s; NaN if none known)
    missing: jax.Array  # whole-cycle critical rates not found
    clean_worst: jax.Array  # smallest used cascade margin (NaN if none)
    met: jax.Array
    finite: jax.Array  # the loss and its gradient are finite
    grad: jax.Array  # the loss's gradient in u, (t, d)


def record(state: DesignState, report: Report) -> dict:
    """The history record of the step taken from `state`."""
    margins = np.asarray(report.margins)
    out = {
        "step": state.steps_taken,
        "loss": float(report.loss),
        "worst_margin": float(np.min(margins)) if margins.size else float("nan"),
        "met": bool(report.met),
        "terms": {k: float(v) for k, v in report.terms.items()},
    }
    off = np.abs(np.asarray(state.u) - np.asarray(state.u_lin))
    if np.all(np.isfinite(off)):  # a design in geometry: how far u was from where its laws were computed
        out["laws_off"] = float(np.max(off, initial=0.0))
    return out


def target_minima(problem: DesignProblem, report: Report) -> np.ndarray:
    """Each target's smallest margin in `report` (over its sample rates and drawn
    chains; dimensionless, positive where the target element wins), shape `(targets,)`."""
    m = np.asarray(report.margins)
    owner = np.asarray(problem.sample_target)
    return np.array([m[owner == k].min() for k in range(len(problem.spec.targets))])


def progress(problem: DesignProblem, state: DesignState, report: Report, seconds: float) -> str:
    """One line of progress: step, loss, worst target margin and targets met, and for
    whole-cycle goals the narrowest interval against the one asked."""
    parts = [f"step {state.steps_taken:4d}  loss {float(report.loss):.4e}"]
    spec = problem.spec
    if spec.targets:
        minima = target_minima(problem, report)
        met = int(np.sum(minima > 0))
        parts.append(f"worst margin {float(np.min(report.margins)):+.2e}  targets met {met}/{len(spec.targets)}")
    if problem.stages:
        narrow = float(report.narrowest)
        found = "?" if not np.isfinite(narrow) else f"{narrow:+.2f}"
        parts.append(f"narrowest interval {found} mm/s (goal {INTERVAL_GOAL * spec.min_interval:.2f})")
        if int(report.missing):
            parts.append(f"{int(report.missing)} critical rates not bracketed")
        if np.isfinite(float(report.clean_worst)):
            parts.append(f"cascade margin {float(report.clean_worst):+.3f} (goal {CLEAN_GOAL * CLEAN_MARGIN:.3f})")
    return "  ".join(parts) + f"  ({seconds:.0f} s)"
