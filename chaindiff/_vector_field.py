"""The chain's vector field dy/dt, with the effects a scene may add: series springs
(stiff or folding), material damping and cart masses (docs/model.md, "The chain" and
"Effects"; the equations and the state layout are in `chaindiff._chain`'s module
docstring). `Chain.vector_field` and `Chain.stage_vector_field` call `field`.

An effect the chain does not have adds no operation: with only plain elements the
field is exactly de/dt = W F(e) + v e_N.

Units: mm, N, s; damping in N s/mm; masses in kg; rates in mm/s.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

if TYPE_CHECKING:
    from ._chain import Chain

# A mass of 1 kg in the model's units (N s^2/mm): 1 N = 1 kg m/s^2 = 1000 kg mm/s^2.
MASS_UNIT = 1e-3


def field(chain: Chain, y, rate, branch):
    """dy/dt of `chain` at state `y` for input rate `rate` (mm/s), each element on its
    own law (`branch` None) or on the branches `branch` (`Chain.stage_vector_field`)."""
    n = chain.n
    q = y[:n]
    p = chain.phase_coordinates(y)
    f_b = chain.bistable_force(p, branch)
    f = f_b
    if chain.fold_index:
        idx = np.asarray(chain.fold_index)
        z = y[n : chain._nf]
        f = f.at[idx].set(chain.fold_stiffness * (q[idx] - z))
    v = jnp.reshape(rate, (1,)).astype(f.dtype)
    if chain.masses is not None:
        w = y[chain._nf :]
        de = element_rates(w, v)
    elif chain.material_index and n > 1:
        de = element_rates(node_velocities(chain, f, v), v)
    else:  # the bare model, exactly
        de = element_rates((f[1:] - f[:-1]) / chain.damping, v)
    if chain.masses is not None:
        g = f + material_forces(chain, de) if chain.material_index else f
        dw = (g[1:] - g[:-1] - chain.damping * w) / (chain.masses * MASS_UNIT)
    if chain.spring_index:
        idx = np.asarray(chain.spring_index)
        k_b = chain.bistable_stiffness(q, branch)[idx]
        # (a set, not .at[].divide: JAX cannot differentiate a scatter-multiply)
        de = de.at[idx].set(de[idx] / (1.0 + k_b / chain.spring_stiffness))
    parts = [de]
    if chain.fold_index:
        idx = np.asarray(chain.fold_index)
        parts.append((f[idx] - f_b[idx]) / chain.fold_damping)
    if chain.masses is not None:
        parts.append(dw)
    return jnp.concatenate(parts) if len(parts) > 1 else de


def element_rates(inner, rate):
    """de_i/dt = dx_{i+1}/dt - dx_i/dt (mm/s, `(N,)`) from the inner node velocities
    `inner` (`(N-1,)`), node 0 fixed and node N moving at `rate` (`(1,)`).

    Written as the differences themselves, not as `diff` of the node velocities padded
    with 0 and `rate` (the same numbers): XLA then fuses each element's rate into the
    Runge-Kutta stage that reads it, and a vmapped stage step of 16 elements takes
    about two thirds of the time (docs/development.md, "Element rates without a
    padded diff")."""
    if inner.shape[0] == 0:
        return rate
    return jnp.concatenate([inner[:1], inner[1:] - inner[:-1], rate - inner[-1:]])


def material_forces(chain: Chain, de):
    """eta_i de_i/dt of the elements with material damping (0 elsewhere), N."""
    idx = np.asarray(chain.material_index)
    return jnp.zeros_like(de).at[idx].set(chain.material_damping * de[idx])


def node_velocities(chain: Chain, f, rate):
    """Inner node velocities (mm/s) of the overdamped chain with material damping:
    the tridiagonal node balance of `chaindiff._chain`'s module docstring."""
    n = chain.n
    eta = jnp.zeros(n, f.dtype).at[np.asarray(chain.material_index)].set(chain.material_damping)
    diag = chain.damping + eta[:-1] + eta[1:]
    lower = jnp.concatenate([jnp.zeros(1, f.dtype), -eta[1:-1]])
    upper = jnp.concatenate([-eta[1:-1], jnp.zeros(1, f.dtype)])
    rhs = (f[1:] - f[:-1]).at[-1].add(eta[-1] * rate[0])
    return jax.lax.linalg.tridiagonal_solve(lower, diag, upper, rhs[:, None])[:, 0]
