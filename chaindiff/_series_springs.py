"""Series springs: a linear spring of stiffness k_s in series with an element's
bistable part (docs/model.md, "Series springs"). A stiff spring (k_s above the
steepest spinodal slope) keeps the element's one state variable, the elongation of its
bistable part; a folding one (snap-back inside the element) adds an internal node with
a small internal damping. Here: which springs fold, their internal damping, the
compliance they add, and the rest state at given element elongations.

Units: mm, N, s; stiffness in N/mm, damping in N s/mm.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

if TYPE_CHECKING:
    from ._chain import Chain, Element

# Default internal damping of a folding series spring, as a fraction of the smallest
# node damping: fast enough that the internal node is slaved to the quasi-static
# spring balance away from the fold, slow enough to keep the ODE moderately stiff.
FOLD_DAMPING_FRACTION = 0.01


def series_springs(elements: Sequence[Element], damping: Float[Array, " n_minus_1"]):
    """The springs of `elements`: the indices of the stiff ones and of the folding
    ones, their stiffnesses, and the folding ones' internal damping (its own
    `series_damping`, or `FOLD_DAMPING_FRACTION` times the smallest node damping)."""
    n = len(elements)
    spring_index = tuple(i for i, e in enumerate(elements) if e.series_spring is not None and not e.folds)
    fold_index = tuple(i for i, e in enumerate(elements) if e.folds)
    spring_stiffness = jnp.asarray([float(elements[i].series_spring) for i in spring_index], dtype=float)
    fold_stiffness = jnp.asarray([float(elements[i].series_spring) for i in fold_index], dtype=float)
    c_min = float(jnp.min(damping)) if n > 1 else 1.0
    fold_damping = jnp.asarray(
        [
            FOLD_DAMPING_FRACTION * c_min if elements[i].series_damping is None else float(elements[i].series_damping)
            for i in fold_index
        ],
        dtype=float,
    )
    return spring_index, fold_index, spring_stiffness, fold_stiffness, fold_damping


def compliance(chain: Chain) -> Float[Array, " n"]:
    """1/k_s of each element's series spring (mm/N), 0 without one."""
    out = jnp.zeros(chain.n)
    for idx, k in ((chain.spring_index, chain.spring_stiffness), (chain.fold_index, chain.fold_stiffness)):
        if idx:
            out = out.at[np.asarray(idx)].set(1.0 / k)
    return out


def bistable_elongations(chain: Chain, e: Float[Array, " n"]) -> Float[Array, " n"]:
    """The bistable-part elongations (mm) of a chain at rest whose whole elements are
    at elongations `e`: a Newton solve per sprung element (e elsewhere)."""
    import optimistix as optx

    ks = (
        jnp.zeros(chain.n)
        .at[np.asarray(chain.spring_index + chain.fold_index, dtype=int)]
        .set(jnp.concatenate([chain.spring_stiffness, chain.fold_stiffness]))
    )
    has = np.zeros(chain.n, bool)
    has[list(chain.spring_index + chain.fold_index)] = True

    def residual(p, _):
        return jnp.where(has, p + chain.bistable_force(p) / jnp.where(has, ks, 1.0) - e, p - e)

    # Start each sprung element on the branch its elongation selects: a folding
    # element has up to three solutions (closed, spinodal, open). Up to the whole
    # element's force-maximum elongation eps_max + f_max/k_s it is closed (phase 0,
    # slope about k0 = f_max/eps_max), beyond it open (phase 1 from eps_min).
    ext = chain.extrema()
    k0 = ext.f_max / ext.eps_max
    safe = jnp.where(has, ks, 1.0)
    closed = e * safe / (safe + k0)
    opened = ext.eps_min + (e - ext.eps_min - ext.f_min / safe) * safe / (safe + k0)
    start = jnp.where(has, jnp.where(e <= ext.eps_max + ext.f_max / safe, closed, opened), e)
    return optx.root_find(residual, optx.Newton(rtol=1e-12, atol=1e-12), start, throw=True).value
