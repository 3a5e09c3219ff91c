"""Closed forms for two tri-linear elements (docs/model.md, "The closed forms"; the paper's typo fixed).

While both elements stay on their linear branch (slopes k_1, k_2) the EOM is linear.
From rest at a zero-force state, element i reaches its threshold after a displacement
a_i = f*_i / k_i, where f*_i is its threshold force magnitude (f_max,i in extension,
|f_min,i| in contraction). At the critical rate both arrive at once, at
t_c = (a_1 + a_2)/|v|; eliminating t_c from the paper's Eq. (EOM2) gives

    |v| [1 - exp(-A/|v|)] = v_asym,     A = (k_1 + k_2)(a_1 + a_2) / c,
    v_asym = (f*_2 - f*_1)(k_1 + k_2) / (c k_2).

In extension with equal eps_max and k_i = f_max,i/eps_max this is exactly the paper's
Eq. (vc), ṽ[1 - exp(-4/ṽ)] = 2(1 - β) with ṽ = c v / F̄, and v_asym is its Eq.
(asym_vc), ṽ = 2(1 - β).

Contraction convention (the paper leaves the normalisation open): chaindiff keeps
ṽ = c|v|/F̄ with F̄ = (f_max,1 + f_max,2)/2, the stiffness scale of both branches when
k1 = k0, and the paper's modified β = 1 - (f_min,1 - f_min,2)/f_max,2. Then the
asymptotic form is ṽ = 2(1 - β) as printed, and the exact transcendental form is
ṽ[1 - exp(-2(r_1 + r_2)/ṽ)] = 2(1 - β) with r_i = |f_min,i|/f_max,i: the exponent
4/ṽ of extension (r_i = 1) generalised. Both are what the formulas above give.
"""

from __future__ import annotations

import jax.numpy as jnp
import optimistix as optx

from ._chain import Chain
from ._direction import Direction
from ._laws import Trilinear


def two_element_linear(k1: float, k2: float, a1: float, a2: float, damping: float) -> dict[str, float] | None:
    """Asymptotic and transcendental critical speed |v_c| (mm/s) of a linear pair.

    **Arguments:** phase stiffnesses `k1`, `k2` (N/mm), threshold displacements `a1`,
    `a2` (mm) from the zero-force start, node damping `damping` (N s/mm).

    Returns `None` when element 1 is not the weaker one (f*_1 >= f*_2): then element 2
    wins at every rate and there is no critical rate.
    """
    f1, f2 = k1 * a1, k2 * a2
    if not f2 > f1:
        return None
    v_asym = (f2 - f1) * (k1 + k2) / (damping * k2)
    big_a = (k1 + k2) * (a1 + a2) / damping

    # In u = v / v_asym the residual u (1 - exp(-b / u)) - 1, b = A / v_asym, is of
    # order one whatever the units and the damping, so a fixed tolerance converges
    # (a dimensional residual of size |v| cannot reach atol = 1e-14 once |v| >> 1).
    b = big_a / v_asym

    def residual(u, _):
        return u * (1.0 - jnp.exp(-b / u)) - 1.0

    # The residual is increasing in u and u = 1 is a lower bound of the root.
    sol = optx.root_find(residual, optx.Newton(rtol=1e-14, atol=1e-14), jnp.asarray(1.0, float), max_steps=64)
    return {"asymptotic": float(v_asym), "transcendental": float(sol.value * v_asym)}


def two_element_closed_form(chain: Chain, direction: str | int) -> dict[str, float] | None:
    """Signed closed-form critical rates of a two-element tri-linear chain from its
    default start (rest at e = 0 extending, rest at zero force in "11" contracting),
    or `None` where the closed form does not apply (other laws, series springs, N != 2).
    `direction`: "extend" / "contract" (or +1 / -1).
    """
    direction = Direction.of(direction)
    if chain.n != 2 or len(chain.laws) != 1 or not isinstance(chain.laws[0], Trilinear):
        return None
    if chain.spring_index or chain.fold_index:
        return None
    law = chain.laws[0]
    c = float(chain.damping[0])
    if direction > 0:
        k = [float(x) for x in law.f_max / law.eps_max]
        a = [float(x) for x in law.eps_max]
    else:
        if not bool(jnp.all(law.f_min < 0)):
            return None
        k = [float(x) for x in law.k1]
        a = [float(x) for x in -law.f_min / law.k1]
    out = two_element_linear(k[0], k[1], a[0], a[1], c)
    if out is None:
        return None
    return {key: direction * value for key, value in out.items()}
