"""Batched stage solves: the first crossing of many members in one compiled call.

A member is one stage: a chain, a start state, its candidates, a speed and a
direction. `stage_batch` vmaps `first_crossing` over members; `crossings` solves a
batch of them over every device of this process, with the stiff members solved again
implicitly where the solver is "auto" (`_stiffness`); `crossings_by_speed` sorts any
number of members into batches of a few shapes. Sweeps (`_sweep`), critical-rate
searches, the design's searches and its Monte-Carlo check are all built on them.

The chain side of a batch (the chain of every member, its extrema and the range where
its laws are valid, broadcast to the batch) is the same for every batch of a sweep:
`Members` prepares it once. Preparing it per batch cost 0.6 ms of a 64-member batch's
2 ms (N = 16, rtol 1e-5; docs/development.md, "A lean loop for explicit stages").
"""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np
from jaxtyping import Array, Bool, Float

from ._chain import Chain
from ._laws import NEVER, Extrema
from ._programs import program
from ._sharding import padded_size, sharded_map
from ._solver import Solver
from ._stage import UNBOUNDED, Crossing, first_crossing
from ._stiffness import failed_as_stiff, fallback, first_choice
from ._workers import run_tasks


@program
def stage_batch(
    chains: Chain,
    extrema: Extrema,
    bounds,
    y0: Float[Array, "m state"],
    mask: Bool[Array, "m n"],
    speeds: Float[Array, " m"],
    direction,
    solver,
) -> Crossing:
    """The stage of member k, on chain `chains[k]` with its `extrema[k]` and law range
    `bounds[k]` (`Chain.law_range`, None, or `UNBOUNDED`; every array with a leading
    member axis),
    from `y0[k]` over the candidates `mask[k]` at `speeds[k]` in `direction[k]`
    (traced +1 / -1), for every k: one compilation per batch shape serves sweeps of
    either direction, the design's searches, whose members come from many stages,
    and the Monte-Carlo check, whose members are drawn chains."""

    def one(chain, extrema, bounds, y0, mask, s, direction):
        return first_crossing(chain, y0, direction * s, mask, direction, solver, extrema, bounds=bounds)

    return jax.vmap(one)(chains, extrema, bounds, y0, mask, speeds, direction)


_COMPUTED = object()  # `Members(bounds=...)` not given: computed from the chain


class Members:
    """The chain side of a batch of `size` members, as `stage_batch` takes it: the
    chain, its extrema and its law range (`Chain.law_range`), each array with a
    leading member axis (numpy). `chain` is the chain of every member, or where
    `batched` one chain per member (every array with the leading axis `size`, e.g.
    drawn by `jax.vmap`); `extrema` its extrema where already computed.

    `bounds`: the law range, where already computed (None where no law can turn over).

    Broadcast to the batch on first use in each process, and pickled without the
    broadcast arrays (a sweep sends it to its workers with every batch)."""

    def __init__(
        self, chain: Chain, size: int, extrema: Extrema | None = None, batched: bool = False, bounds=_COMPUTED
    ):
        if extrema is None:
            extrema = jax.vmap(Chain.extrema)(chain) if batched else chain.extrema()
        if bounds is _COMPUTED:
            bounds = _law_ranges(chain, extrema) if batched else chain.law_range(extrema)
        if bounds is not None and np.all(np.asarray(bounds[0]) <= -NEVER) and np.all(np.asarray(bounds[1]) >= NEVER):
            bounds = UNBOUNDED  # no law turns over where the chain can go: no guard (6-10 % of a step)
        self.own = jax.tree.map(np.asarray, (chain, extrema, bounds))
        self.size, self.batched = size, batched
        self._shared = None

    def __getstate__(self):
        return {**self.__dict__, "_shared": None}

    @property
    def shared(self):
        """`(chains, extrema, bounds)` with the leading member axis."""
        if self._shared is None:
            if self.batched:
                self._shared = self.own
            else:
                size = self.size
                self._shared = jax.tree.map(
                    lambda x: np.ascontiguousarray(np.broadcast_to(x, (size, *x.shape))), self.own
                )
        return self._shared

    def rows(self, idx: np.ndarray) -> Members:
        """The members `idx` only."""
        out = object.__new__(Members)
        out.own = jax.tree.map(lambda x: x[idx], self.shared)
        out.size, out.batched, out._shared = len(idx), True, None
        return out

    def solve(self, solver: Solver, y0, mask, speeds, direction) -> Crossing:
        """`stage_batch` of these members over every device (numpy in, numpy out)."""
        leaves, treedef = jax.tree.flatten(self.shared)
        k = len(leaves)

        def call(*a):
            chains, extrema, bounds = jax.tree.unflatten(treedef, a[:k])
            return stage_batch(chains, extrema, bounds, *a[k:], solver)

        return sharded_map(call, *leaves, y0, mask, speeds, direction)


@eqx.filter_jit
def _law_ranges(chains: Chain, extrema: Extrema):
    """`Chain.law_range` of every chain of a batch (arrays with a leading member axis),
    or None where no law of them can turn over (a property of the laws' kinds)."""
    if not any(laws.can_turn_over for laws in chains.laws):
        return None
    return jax.vmap(Chain.law_range)(chains, extrema)


def crossings(
    chain: Chain, y0, mask, speeds, direction, solver: Solver, extrema: Extrema | None = None, batched: bool = False
) -> Crossing:
    """The first crossing of every member of a batch (numpy arrays with a leading axis of
    one size: start states `(m, state)`, candidates `(m, n)`, speeds |v| `(m,)` in mm/s,
    directions `(m,)`, +1 / -1), as a `Crossing` of numpy arrays, over every device of
    this process. `m` must be a multiple of the device count (`padded_size`).

    `chain` is the chain of every member, or where `batched` one chain per member
    (every array of it with the leading axis m, e.g. drawn by `jax.vmap`); `extrema`
    are its extrema (default `chain.extrema()`), batched likewise.

    A `solver` named "auto" is Tsit5, and the members that fail with it as stiff stages
    do (`_stiffness.failed_as_stiff`: slow rates) are solved again with Kvaerno5."""
    members = Members(chain, len(speeds), extrema, batched)
    return solve_members(members, y0, mask, speeds, direction, solver)[0]


def solve_members(members: Members, y0, mask, speeds, direction, solver: Solver):
    """`crossings` of prepared `members`, and which members were solved again
    implicitly (numpy `(m,)`)."""
    m = len(speeds)
    args = [np.asarray(y0, float), np.asarray(mask, bool), np.asarray(speeds, float), np.asarray(direction, int)]
    out = members.solve(first_choice(solver), *args)
    implicit = fallback(solver)
    stuck = np.flatnonzero(failed_as_stiff(out.result)) if implicit is not None else np.zeros(0, int)
    if len(stuck):
        # the stuck members only, padded with the last of them to a few batch shapes
        # (vmapped like the first solve: a padded member runs in lock step with the rest)
        size = min(padded_size(bucket(len(stuck), least=8)), m)
        idx = np.concatenate([stuck, np.full(size - len(stuck), stuck[-1])])
        again = members.rows(idx).solve(implicit, *[x[idx] for x in args])
        out = jax.tree.map(lambda a, b: _with_rows(a, stuck, b[: len(stuck)]), out, again)
    return out, np.isin(np.arange(m), stuck)


def _with_rows(a: np.ndarray, rows: np.ndarray, values: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a[rows] = values
    return a


def crossings_by_speed(
    chain: Chain, y0, mask, speeds, direction, solver: Solver, extrema: Extrema | None = None, batched: bool = False
) -> Crossing:
    """`crossings` of any number of members (the same arguments), sorted by speed into
    batches of the sweeps' smallest shape (`bucket`, padded to the devices): a batch
    runs in lock step until its slowest member is done, and no new batch shape is
    compiled. Returned in the members' order."""
    m = len(speeds)
    if extrema is None:
        extrema = jax.vmap(Chain.extrema)(chain) if batched else chain.extrema()
    members = (np.asarray(y0), np.asarray(mask), np.asarray(speeds, float), np.asarray(direction))
    if batched:
        members += (jax.tree.map(np.asarray, chain), jax.tree.map(np.asarray, extrema))
    size = padded_size(bucket(1))
    shared = None if batched else Members(chain, size, extrema)
    order = np.argsort(members[2], kind="stable")
    out = in_batches(_solve_part, (shared, solver), jax.tree.map(lambda x: x[order], members), size)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(m)
    return jax.tree.map(lambda x: x[inverse], out)


def in_batches(fn, shared: tuple, members, size: int, first: int = 0):
    """`fn(*shared, part)` of the `members` (a PyTree of numpy arrays with one leading
    member axis) in batches of `size`, the last padded with its last member (a padded
    member runs in lock step with the rest), the batches side by side
    (`_workers.run_tasks`); `fn`'s outputs (a PyTree of arrays with the batch as their
    leading axis) joined in the members' order, without the padding (numpy).

    `first`: the first `first` members (where there are more) in a batch of that size
    of their own. Members sorted by speed put the slowest there, whose stages take the
    most steps, so that the next ones do not step in lock step with them (`_alone`)."""
    m = len(jax.tree.leaves(members)[0])
    head = first if 0 < first < m else 0
    spans = ([(0, head)] if head else []) + [(a, size) for a in range(head, m, size)]
    parts = []
    for start, shape in spans:
        idx = np.arange(start, min(start + shape, m))
        idx = np.concatenate([idx, np.full(shape - idx.size, idx[-1])])
        parts.append(jax.tree.map(lambda x, idx=idx: x[idx], members))
    done = dict(run_tasks(None, fn, shared, parts))
    return jax.tree.map(
        lambda *xs: np.concatenate([np.asarray(x) for x in xs])[:m], *[done[k] for k in range(len(parts))]
    )


def _solve_part(shared: Members | None, solver: Solver, part: tuple) -> Crossing:
    """`solve_members` of one batch of `crossings_by_speed` (its members' own chains
    where `shared` is None)."""
    group = shared if shared is not None else Members(part[4], len(part[2]), part[5], batched=True)
    return solve_members(group, *part[:4], solver)[0]


def bucket(size: int, least: int = 64) -> int:
    """The batch shape `size` rates run in: the next power of two, at least `least`.
    A sweep of 2, 9, 24 or 41 rates pays some padded members (a few milliseconds), not
    a compilation (seconds): every small sweep shares one shape."""
    return max(least, 1 << (int(size) - 1).bit_length())
