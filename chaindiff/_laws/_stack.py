"""The laws of a chain's elements as one batch (docs/model.md, "The chain"): the laws
of each class stacked as one PyTree with a leading element axis, so that a
per-element quantity is one vmapped call per class of law. `Chain` holds one
`LawStack` and asks it for forces, stiffnesses, extrema and ranges; the stack knows
nothing of the chain.

Units: mm, N.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._base import NEVER, AbstractLaw, Extrema


def stack(laws: Sequence[AbstractLaw]) -> AbstractLaw:
    """Stack laws of one class along a new leading axis (padding polynomial degrees)."""
    if hasattr(laws[0], "coeffs"):
        width = max(law.coeffs.shape[-1] for law in laws)
        laws = [_padded(law, width) for law in laws]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *laws)


def _padded(law: AbstractLaw, width: int) -> AbstractLaw:
    """A polynomial law with its coefficients padded with zeros to `width`."""
    return eqx.tree_at(lambda x: x.coeffs, law, jnp.pad(law.coeffs, (0, width - law.coeffs.shape[-1])))


class LawStack(eqx.Module):
    """The bistable laws of `n` elements, grouped by class in order of first
    appearance: `stacks[k]` holds the laws of one class stacked (`stack`), for the
    elements `index[k]` (0-based). Indexing, `len` and iteration go over the stacks
    (`chain.laws[0].f_max` is the first class's f_max of every element it holds), so
    that `eqx.tree_at` reaches a stack's parameters."""

    stacks: tuple[AbstractLaw, ...]
    index: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    n: int = eqx.field(static=True)

    def __init__(self, laws: Sequence[AbstractLaw]):
        classes: dict[type, list[int]] = {}
        for i, law in enumerate(laws):
            classes.setdefault(type(law), []).append(i)
        self.stacks = tuple(stack([laws[i] for i in idx]) for idx in classes.values())
        self.index = tuple(tuple(idx) for idx in classes.values())
        self.n = len(laws)

    def __getitem__(self, k: int) -> AbstractLaw:
        return self.stacks[k]

    def __len__(self) -> int:
        return len(self.stacks)

    def __iter__(self) -> Iterator[AbstractLaw]:
        return iter(self.stacks)

    @property
    def can_turn_over(self) -> bool:
        """Whether any law can turn over outside its spinodal branch (a polynomial or
        a beam can, a tri-linear law cannot): only then do solves guard the range."""
        return any(laws.can_turn_over for laws in self.stacks)

    def law(self, i: int) -> AbstractLaw:
        """The law of element `i` (0-based), unstacked."""
        for laws, idx in zip(self.stacks, self.index):
            if i in idx:
                k = idx.index(i)
                return jax.tree.map(lambda x, k=k: x[k], laws)
        raise IndexError(i)

    def with_law(self, i: int, law: AbstractLaw) -> LawStack:
        """This stack with element `i`'s law (0-based) replaced by `law`, of the same
        class and shapes (a polynomial of no higher degree is padded). Traceable: the
        law may be traced, and derivatives flow through it (a design in geometry
        rebuilds a beam's law each step)."""
        for k, (laws, idx) in enumerate(zip(self.stacks, self.index)):
            if i in idx:
                if type(law) is not type(laws):
                    raise TypeError(
                        f"element {i} (0-based) has a {type(laws).__name__} law, not a {type(law).__name__}"
                    )
                if hasattr(law, "coeffs"):
                    law = _padded(law, laws.coeffs.shape[-1])
                j = idx.index(i)
                new = jax.tree.map(lambda x, y, j=j: x.at[j].set(y), laws, law)
                return eqx.tree_at(lambda s, k=k: s.stacks[k], self, new)
        raise IndexError(i)

    def _gather(self, method: str, p: Float[Array, " n"], branch=None) -> Float[Array, " n"]:
        """Law method `method` of each element at its own `p[i]` (with `branch`, the
        method `branch_<method>` on the given branches), in element order."""
        if branch is not None:
            method = f"branch_{method}"
            call = lambda law, x, b: getattr(law, method)(x, b)  # noqa: E731
        else:
            call = lambda law, x, b: getattr(law, method)(x)  # noqa: E731
            branch = p  # unused placeholder with the right shape
        if len(self.stacks) == 1:
            return jax.vmap(call)(self.stacks[0], p, branch)
        out = jnp.zeros_like(p)
        for laws, idx in zip(self.stacks, self.index):
            idx = np.asarray(idx)
            out = out.at[idx].set(jax.vmap(call)(laws, p[idx], branch[idx]))
        return out

    def force(self, p: Float[Array, " n"], branch=None) -> Float[Array, " n"]:
        """Each element's force (N) at its elongation `p` (mm); with `branch` (`(n,)`,
        0 or 2, -1: the law itself), on the smooth extensions of those branches."""
        return self._gather("force", p, branch)

    def stiffness(self, p: Float[Array, " n"], branch=None) -> Float[Array, " n"]:
        """dF/dp (N/mm) of each element at `p` (mm), as `force` takes them."""
        return self._gather("stiffness", p, branch)

    def rest_phase1(self) -> Float[Array, " n"]:
        """Each law's `rest_phase1` (mm), in element order."""
        out = jnp.zeros(self.n)
        for laws, idx in zip(self.stacks, self.index):
            out = out.at[np.asarray(idx)].set(jax.vmap(lambda law: law.rest_phase1())(laws))
        return out

    def extrema(self) -> Extrema:
        """Extrema of each element's law, fields of shape `(n,)`."""
        parts = [jax.vmap(lambda law: law.extrema())(laws) for laws in self.stacks]
        if len(parts) == 1:
            return parts[0]
        fields = []
        for name in ("eps_max", "f_max", "eps_min", "f_min"):
            out = jnp.zeros(self.n)
            for part, idx in zip(parts, self.index):
                out = out.at[np.asarray(idx)].set(getattr(part, name))
            fields.append(out)
        return Extrema(*fields)

    def law_range(self, extrema: Extrema) -> tuple[Float[Array, " n"], Float[Array, " n"]]:
        """Per element, the elongations (mm) between which its law is valid
        (`AbstractLaw.valid_range`, given the stack's `extrema`), +-`NEVER` for laws
        that cannot turn over."""
        lo, hi = jnp.full(self.n, -NEVER), jnp.full(self.n, NEVER)
        for laws, idx in zip(self.stacks, self.index):
            if laws.can_turn_over:
                idx = np.asarray(idx)
                part = jax.tree.map(lambda x, idx=idx: x[idx], extrema)
                a, b = jax.vmap(lambda law, e: law.valid_range(e))(laws, part)
                lo, hi = lo.at[idx].set(a), hi.at[idx].set(b)
        return lo, hi

    def turnover_points(self) -> np.ndarray:
        """`(n, 2)`: per element, where its law turns over in compression (below 0) and
        past eps_min (mm, concrete; -inf / inf where it does not)."""
        out = np.tile([-np.inf, np.inf], (self.n, 1))
        for laws, idx in zip(self.stacks, self.index):
            if hasattr(type(laws), "turnover_points"):  # a law that can say (numpy: no dispatch per leaf)
                host = jax.device_get(laws)
                for k, i in enumerate(idx):
                    out[i] = jax.tree.map(lambda x, k=k: x[k], host).turnover_points()
        return out
