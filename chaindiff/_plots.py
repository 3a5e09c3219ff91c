"""Figures a researcher would put in a paper: time responses with phase thresholds
(paper Fig. 3a-c), force laws with extrema and tri-linear approximation (Fig. 1b),
the (e_1, e_2) plane with equilibrium curves, the v = 0 field and trajectories
(Fig. 4), and fitted laws against their measured points. Matplotlib on the Agg backend; PNG by default.

One module per figure family, gathered here: `_plots_time` (time responses, critical
rates, joint angles, comparisons), `_plots_plane` (force laws, the plane, equilibrium
branches), `_plots_design` (design laws, loss, fits), `_plots_diagram` (transitions).
"""

from ._plot_style import COLORS, save
from ._plots_design import plot_design_laws, plot_fit, plot_loss
from ._plots_diagram import DRAWN_STATES, plot_interval_widths, plot_transitions
from ._plots_plane import plot_equilibria, plot_laws, plot_plane
from ._plots_time import plot_compare, plot_critical, plot_joint_angles, plot_response

__all__ = [
    "COLORS",
    "plot_compare",
    "plot_critical",
    "plot_design_laws",
    "plot_equilibria",
    "plot_fit",
    "plot_joint_angles",
    "plot_laws",
    "plot_loss",
    "plot_plane",
    "plot_response",
    "plot_transitions",
    "plot_interval_widths",
    "DRAWN_STATES",
    "save",
]
