"""Force-law and equilibrium figures: force laws with extrema and tri-linear
approximation (paper Fig. 1b), the (e_1, e_2) plane with equilibrium curves, the
v = 0 field and trajectories (Fig. 4), and force against length along every
equilibrium branch."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._chain import Chain
from ._equilibria import plane_curves
from ._laws import trilinear_approximation
from ._plot_style import _color, _plot_masked, plt
from ._simulate import Simulation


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
