"""Equilibria at rest and their stability (docs/model.md, "Equilibria and stability").

At v = 0 every element carries the same force f and the total length is L. A state
assigns each element's bistable part to a branch: phase 0, "s" or phase 1. On each
branch F is monotone, so for a given state the equilibria form one curve
(L(f), f); `branches` samples every state's curve, `equilibria` intersects them with
a given L and polishes each intersection with Newton on the full system
F_i(p_i) = f, sum_i e_i(p_i) = L.

Stability under fixed L: the energy Hessian diag(k) over every series member (each
bistable part, stiffness k_i = F_i'(p_i), and each series spring, stiffness k_s),
restricted to sum(de) = 0, must be positive definite. Equivalently (Puglisi &
Truskinovsky 2000): no negative k, or exactly one and sum(1/k) < 0. For exactly one
element in "s" and no springs this is the K_eq = (sum 1/k_i)^-1 < 0 criterion.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float

from ._chain import Chain
from ._laws import PHASE_LABELS

MAX_ELEMENTS = 8  # 3^N states: beyond this, enumerating every equilibrium is not sensible


def _stiffnesses(chain: Chain, p: Float[Array, " n"]) -> Float[Array, " m"]:
    """Stiffness of every series member: the bistable parts, then the springs."""
    k = [chain.bistable_stiffness(p), chain.spring_stiffness, chain.fold_stiffness]
    return jnp.concatenate(k)


def is_stable(chain: Chain, p: Float[Array, " n"]) -> Bool[Array, ""]:
    """Whether the equal-force state with bistable-part elongations `p` (mm) is stable."""
    k = _stiffnesses(chain, p)
    negative = jnp.sum(k < 0)
    return (negative == 0) | ((negative == 1) & (jnp.sum(1.0 / k) < 0))


def hessian_eigenvalues(chain: Chain, p: Float[Array, " n"]) -> Float[Array, " m_minus_1"]:
    """Eigenvalues (N/mm) of the energy Hessian restricted to fixed total length."""
    k = _stiffnesses(chain, p)
    m = k.shape[0]
    # An orthonormal basis of {x : sum(x) = 0}: the last m - 1 columns of a QR of [1, I].
    q, _ = jnp.linalg.qr(jnp.concatenate([jnp.ones((m, 1)), jnp.eye(m)[:, : m - 1]], axis=1))
    basis = q[:, 1:]
    return jnp.linalg.eigvalsh(basis.T @ (k[:, None] * basis))


def k_eq(chain: Chain, p: Float[Array, " n"]) -> Float[Array, ""]:
    """The chain's equivalent stiffness (sum of compliances)^-1 in N/mm."""
    return 1.0 / jnp.sum(1.0 / _stiffnesses(chain, p))


@dataclass(frozen=True)
class Branch:
    """The equilibria of one state: arrays over a force grid (N), total length (mm),
    stability (bool), and the bistable-part elongations `(m, N)`."""

    state: str
    force: np.ndarray
    length: np.ndarray
    stable: np.ndarray
    p: np.ndarray


@dataclass(frozen=True)
class Equilibrium:
    """One equilibrium at a given total length."""

    state: str
    force: float
    elongations: np.ndarray
    stable: bool
    hessian_min: float
    k_eq: float

    def to_dict(self) -> dict:
        """JSON-ready: `state`, `force` (N), `elongations` (N values, mm), `stable`,
        `hessian_min_eigenvalue` (N/mm) and `k_eq` (N/mm)."""
        return {
            "state": self.state,
            "force": self.force,
            "elongations": [float(x) for x in self.elongations],
            "stable": self.stable,
            "hessian_min_eigenvalue": self.hessian_min,
            "k_eq": self.k_eq,
        }


def _branch_samples(law, eps_max, eps_min, f_lo, f_hi, m=400):
    """(p, F) samples of the three monotone branches of one bistable law, limited to
    forces in [f_lo, f_hi] and to the contiguous monotone part next to each extremum."""
    width = eps_min - eps_max

    def contiguous(p, rising):
        f = np.asarray(law.force(p))
        k = np.asarray(law.stiffness(p))
        ok = (k > 0 if rising else k < 0) & (f >= f_lo) & (f <= f_hi)
        return p, f, ok

    out = []
    p = np.linspace(eps_max - 4 * width, eps_max, 4 * m)[::-1]  # walk down from eps_max
    p, f, ok = contiguous(p, True)
    stop = np.argmin(ok[1:]) + 1 if not ok[1:].all() else p.size
    out.append((p[:stop][::-1], f[:stop][::-1]))
    p = np.linspace(eps_max, eps_min, m)
    out.append((p, np.asarray(law.force(p))))
    p = np.linspace(eps_min, eps_min + 6 * width, 6 * m)
    p, f, ok = contiguous(p, True)
    stop = np.argmin(ok[1:]) + 1 if not ok[1:].all() else p.size
    out.append((p[:stop], f[:stop]))
    return out


def branches(chain: Chain, resolution: int = 400) -> list[Branch]:
    """The equilibrium curve of every state (3^N of them), for N <= MAX_ELEMENTS.

    Forces span 1.5 times the chain's extreme f_min and f_max.
    """
    if chain.n > MAX_ELEMENTS:
        raise ValueError(f"enumerating all 3^N equilibrium branches needs N <= {MAX_ELEMENTS}, got {chain.n}")
    ext = jax.tree.map(np.asarray, chain.extrema())
    f_lo, f_hi = 1.5 * float(ext.f_min.min()), 1.5 * float(ext.f_max.max())
    if f_lo > 0:
        f_lo = -0.5 * f_hi
    samples = [_branch_samples(chain.law(i), ext.eps_max[i], ext.eps_min[i], f_lo, f_hi) for i in range(chain.n)]
    compliance = np.zeros(chain.n)
    for idx, k in ((chain.spring_index, chain.spring_stiffness), (chain.fold_index, chain.fold_stiffness)):
        compliance[list(idx)] = 1.0 / np.asarray(k)
    stable_fn = jax.jit(jax.vmap(lambda p: is_stable(chain, p)))
    out = []
    for combo in itertools.product(range(3), repeat=chain.n):
        ranges = []
        for i, b in enumerate(combo):
            _, f = samples[i][b]
            ranges.append((f.min(), f.max()))
        lo, hi = max(r[0] for r in ranges), min(r[1] for r in ranges)
        if not hi > lo:
            continue
        force = np.linspace(lo, hi, resolution)
        p = np.empty((resolution, chain.n))
        for i, b in enumerate(combo):
            pb, fb = samples[i][b]
            order = np.argsort(fb)
            p[:, i] = np.interp(force, fb[order], pb[order])
        length = (p + force[:, None] * compliance).sum(axis=1)
        stable = np.asarray(stable_fn(jnp.asarray(p)))
        out.append(Branch("".join(PHASE_LABELS[b] for b in combo), force, length, stable, p))
    return out


@eqx.filter_jit
def _polish(chain: Chain, p0, f0, length):
    def residual(x, _):
        p, f = x[:-1], x[-1]
        y = chain.state_from_phase_coordinates(p)
        return jnp.concatenate([chain.bistable_force(p) - f, jnp.sum(chain.elongations(y), keepdims=True) - length])

    x0 = jnp.concatenate([p0, jnp.reshape(f0, (1,))])
    sol = optx.root_find(residual, optx.Newton(rtol=1e-12, atol=1e-12), x0, throw=False)
    p, f = sol.value[:-1], sol.value[-1]
    y = chain.state_from_phase_coordinates(p)
    ok = sol.result == optx.RESULTS.successful
    return p, f, chain.elongations(y), is_stable(chain, p), jnp.min(hessian_eigenvalues(chain, p)), k_eq(chain, p), ok


def equilibria(chain: Chain, length: float, curves: list[Branch] | None = None) -> list[Equilibrium]:
    """Every equilibrium at total length `length` (mm), sorted by force, with its
    state, force (N), element elongations (mm) and stability."""
    curves = branches(chain) if curves is None else curves
    ext = jax.tree.map(np.asarray, chain.extrema())
    found = []
    for br in curves:
        g = br.length - length
        for k in np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) <= 0):
            if g[k] == g[k + 1]:
                continue
            w = g[k] / (g[k] - g[k + 1])
            p0 = br.p[k] + w * (br.p[k + 1] - br.p[k])
            f0 = br.force[k] + w * (br.force[k + 1] - br.force[k])
            p, f, e, stable, hmin, keq, ok = _polish(
                chain, jnp.asarray(p0), jnp.asarray(f0), jnp.asarray(float(length))
            )
            p = np.asarray(p)
            phases = np.where(p < ext.eps_max, 0, np.where(p <= ext.eps_min, 1, 2))
            if not bool(ok) or "".join(PHASE_LABELS[c] for c in phases) != br.state:
                continue
            eq = Equilibrium(br.state, float(f), np.asarray(e), bool(stable), float(hmin), float(keq))
            if not any(q.state == eq.state and abs(q.force - eq.force) < 1e-9 for q in found):
                found.append(eq)
    return sorted(found, key=lambda q: q.force)


def stable_states(chain: Chain, curves: list[Branch] | None = None) -> list[str]:
    """States that are stable somewhere along their equilibrium curve."""
    curves = branches(chain) if curves is None else curves
    return sorted({br.state for br in curves if br.stable.any()})


def plane_curves(chain: Chain, p_max: tuple[float, float], resolution: int = 400):
    """Equilibrium curves of a two-element chain in the (e_1, e_2) plane.

    Returns a list of `(e1, e2, stable)` polylines (numpy arrays; `stable` a bool per
    point), one per state, from `branches`. `p_max` is kept for the plot's extent.
    """
    if chain.n != 2:
        raise ValueError("plane_curves needs a two-element chain")
    del p_max
    out = []
    for br in branches(chain, resolution):
        y = jax.vmap(chain.state_from_phase_coordinates)(jnp.asarray(br.p))
        e = np.asarray(jax.vmap(chain.elongations)(y))
        out.append((e[:, 0], e[:, 1], br.stable))
    return out
