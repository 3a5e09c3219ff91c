"""Equilibria at rest and their stability (MODEL.md section 3).

At v = 0 every element carries the same force and the total length L is fixed.
Stability under fixed L: the Hessian diag(k_i) restricted to sum(de_i) = 0 must be
positive definite. In terms of the element compliances s_i = 1/k_i (a series spring
adds 1/k_s) this is: all s_i > 0 (binary states), or exactly one s_i < 0 and
sum(s_i) < 0 (the K_eq < 0 criterion of Puglisi & Truskinovsky for one element in
"s"); two or more negative stiffnesses are unstable.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ._chain import Chain


def compliances(chain: Chain, p: Float[Array, " n"]) -> Float[Array, " n"]:
    """1/k_i (mm/N) of each whole element at bistable-part elongations `p` (mm)."""
    s = 1.0 / chain.bistable_stiffness(p)
    for idx, k in ((chain.spring_index, chain.spring_stiffness), (chain.fold_index, chain.fold_stiffness)):
        if idx:
            s = s.at[np.asarray(idx)].add(1.0 / k)
    return s


def is_stable(chain: Chain, p: Float[Array, " n"]) -> Bool[Array, ""]:
    """Whether the equal-force state with bistable-part elongations `p` is stable."""
    s = compliances(chain, p)
    negative = jnp.sum(s < 0)
    return (negative == 0) | ((negative == 1) & (jnp.sum(s) < 0))


def plane_curves(chain: Chain, p_max: tuple[float, float], resolution: int = 400):
    """Equilibrium curves of a two-element chain in the (e_1, e_2) plane.

    Returns a list of `(e1, e2, stable)` polylines (numpy arrays; `stable` a bool per
    point): the zero set of F_1(p_1) - F_2(p_2) traced on a grid of bistable-part
    elongations up to `p_max` (mm), mapped to whole-element elongations.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if chain.n != 2:
        raise ValueError("plane_curves needs a two-element chain")
    p1 = np.linspace(-0.05 * p_max[0], p_max[0], resolution)
    p2 = np.linspace(-0.05 * p_max[1], p_max[1], resolution)
    P1, P2 = np.meshgrid(p1, p2)
    pts = jnp.stack([P1.ravel(), P2.ravel()], axis=1)
    f = np.asarray(jax.vmap(chain.bistable_force)(pts))
    diff = (f[:, 0] - f[:, 1]).reshape(P1.shape)
    fig = plt.figure()
    contour = plt.contour(P1, P2, diff, levels=[0.0])
    plt.close(fig)
    curves = []
    for seg in contour.allsegs[0]:
        if len(seg) < 2:
            continue
        seg = jnp.asarray(seg)
        e = np.asarray(jax.vmap(lambda q: chain.elongations(chain.state_from_phase_coordinates(q)))(seg))
        stable = np.asarray(jax.vmap(lambda q: is_stable(chain, q))(seg))
        curves.append((e[:, 0], e[:, 1], stable))
    return curves
