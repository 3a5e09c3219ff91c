"""Laws stacked by class: a chain keeps the laws of each class as one PyTree with a
leading element axis (`Chain.laws`, which elements in `Chain.law_index`), so that a
per-element quantity is one vmapped call per class of law (docs/model.md, "The
chain").

Units: mm, N.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._laws import NEVER, AbstractLaw, Extrema

if TYPE_CHECKING:
    from ._chain import Chain


def stack(laws: Sequence[AbstractLaw]) -> AbstractLaw:
    """Stack laws of one class along a new leading axis (padding polynomial degrees)."""
    if hasattr(laws[0], "coeffs"):
        width = max(law.coeffs.shape[-1] for law in laws)
        laws = [
            eqx.tree_at(lambda x: x.coeffs, law, jnp.pad(law.coeffs, (0, width - law.coeffs.shape[-1]))) for law in laws
        ]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *laws)


def by_class(laws: Sequence[AbstractLaw]) -> tuple[tuple[AbstractLaw, ...], tuple[tuple[int, ...], ...]]:
    """The laws of a chain's elements grouped by class, in order of first appearance:
    one stack per class (`stack`), and which elements (0-based) each holds."""
    classes: dict[type, list[int]] = {}
    for i, law in enumerate(laws):
        classes.setdefault(type(law), []).append(i)
    return (
        tuple(stack([laws[i] for i in idx]) for idx in classes.values()),
        tuple(tuple(idx) for idx in classes.values()),
    )


def unstack(chain: Chain, i: int) -> AbstractLaw:
    """The bistable law of element `i` (0-based) of `chain`, unstacked."""
    for laws, idx in zip(chain.laws, chain.law_index):
        if i in idx:
            k = idx.index(i)
            return jax.tree.map(lambda x, k=k: x[k], laws)
    raise IndexError(i)


def gather(chain: Chain, method: str, p: Float[Array, " n"], branch=None) -> Float[Array, " n"]:
    """Law method `method` of each element at its own `p[i]` (with `branch`, the
    method `branch_<method>` on the given branches), in element order."""
    if branch is not None:
        method = f"branch_{method}"
        call = lambda law, x, b: getattr(law, method)(x, b)  # noqa: E731
    else:
        call = lambda law, x, b: getattr(law, method)(x)  # noqa: E731
        branch = p  # unused placeholder with the right shape
    if len(chain.laws) == 1:
        return jax.vmap(call)(chain.laws[0], p, branch)
    out = jnp.zeros_like(p)
    for laws, idx in zip(chain.laws, chain.law_index):
        idx = np.asarray(idx)
        out = out.at[idx].set(jax.vmap(call)(laws, p[idx], branch[idx]))
    return out


def gather_scalar(chain: Chain, method: str) -> Float[Array, " n"]:
    """Law method `method` (no argument) of each element, in element order."""
    out = jnp.zeros(chain.n)
    for laws, idx in zip(chain.laws, chain.law_index):
        out = out.at[np.asarray(idx)].set(jax.vmap(lambda law: getattr(law, method)())(laws))
    return out


def extrema(chain: Chain) -> Extrema:
    """Extrema of each element's bistable part, fields of shape `(N,)`."""
    parts = [jax.vmap(lambda law: law.extrema())(laws) for laws in chain.laws]
    if len(parts) == 1:
        return parts[0]
    fields = []
    for name in ("eps_max", "f_max", "eps_min", "f_min"):
        out = jnp.zeros(chain.n)
        for part, idx in zip(parts, chain.law_index):
            out = out.at[np.asarray(idx)].set(getattr(part, name))
        fields.append(out)
    return Extrema(*fields)


def law_range(chain: Chain, extrema: Extrema) -> tuple[Float[Array, " n"], Float[Array, " n"]]:
    """Per element, the bistable-part elongations (mm) between which its law is valid
    (`AbstractLaw.valid_range`), +-`NEVER` for laws that cannot turn over."""
    lo, hi = jnp.full(chain.n, -NEVER), jnp.full(chain.n, NEVER)
    for laws, idx in zip(chain.laws, chain.law_index):
        if laws.can_turn_over:
            idx = np.asarray(idx)
            part = jax.tree.map(lambda x, idx=idx: x[idx], extrema)
            a, b = jax.vmap(lambda law, e: law.valid_range(e))(laws, part)
            lo, hi = lo.at[idx].set(a), hi.at[idx].set(b)
    return lo, hi


def turnover_points(chain: Chain) -> np.ndarray:
    """`(N, 2)`: per element, where its law turns over in compression (below 0) and
    past eps_min (mm, concrete; -inf / inf where it does not)."""
    out = np.tile([-np.inf, np.inf], (chain.n, 1))
    for i in range(chain.n):
        law = chain.law(i)
        if hasattr(law, "turnover_points"):
            out[i] = law.turnover_points()
    return out
