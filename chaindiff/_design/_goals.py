"""A design's goals as batches of stage solves, laid out as arrays (docs/design.md):

- `Members`: a batch of stage solves (a stage start, the candidates, and whose margin
  is scored), as the target samples and the pairs are asked;
- `Pairs`: the critical rates a design places, each the root of the pair margin of
  two candidates of a stage;
- `CycleStage`, `Cascades`: a whole-cycle goal's stages from rest in every binary
  state, and the samples at which each winner must snap alone (see `_loss`).

`DesignProblem` (`_problem`) builds them from a spec. Units: mm, N, s; rates |v| in
mm/s.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._chain import Chain
from ._spec import DesignSpec

CLEAN_AT = (0.3, 0.5, 0.7)  # where a winner must snap alone: fractions (in log |v|) of
# its interval, around its middle, where a plan's rate is chosen


class Members(eqx.Module):
    """A batch of stage solves: each from the default start of its `direction` (+1 /
    -1) where `default`, else from rest at the elongations `initial` (mm), over the
    candidates `mask`, scored by the margin of `element` (0-based): the smallest
    distance of a rival minus its own at the first crossing. For a robust design each
    member may carry the fabrication error `delta` (relative (f_max, f_min) errors per
    element) of the drawn chain it is solved on."""

    direction: Int[Array, " m"]
    default: Bool[Array, " m"]
    initial: Float[Array, "m n"]
    mask: Bool[Array, "m n"]
    element: Int[Array, " m"]
    delta: Float[Array, "m n 2"] | Float[Array, "m t d"] | None = None

    @staticmethod
    def of(rows, n: int) -> Members:
        """From rows (direction, initial or None, mask, element)."""
        rows = list(rows)
        init = [np.zeros(n) if r[1] is None else np.asarray(r[1], float) for r in rows]
        return Members(
            jnp.asarray([r[0] for r in rows], int).reshape(-1),
            jnp.asarray([r[1] is None for r in rows], bool).reshape(-1),
            jnp.asarray(np.reshape(init, (len(rows), n)), float),
            jnp.asarray(np.reshape([r[2] for r in rows], (len(rows), n)), bool),
            jnp.asarray([r[3] for r in rows], int).reshape(-1),
        )

    def __len__(self) -> int:
        return int(self.direction.shape[0])


def concat(a: Members, b: Members) -> Members:
    """The members of `a`, then those of `b` (both with or both without `delta`)."""
    return jax.tree.map(lambda x, y: jnp.concatenate([x, y]), a, b)


class CycleStage(NamedTuple):
    """A whole-cycle goal's stage: from rest in binary `state` ("0101", element 1
    first), in `direction`, with its `candidates` (0-based, in index order). A stage
    from a moving handoff (`_handoffs`) starts at the elongations `initial` that the
    stages of `path` (the 1-based elements that snapped before, extension then
    contraction) leave; from rest its path is empty."""

    direction: int
    initial: tuple[float, ...]
    candidates: tuple[int, ...]
    state: str
    path: tuple[int, ...] = ()


class Pairs(eqx.Module):
    """The critical rates a design places: the root of the pair margin of candidates
    `members.element` (a) and `b`, over the candidates {a, b}. `gap` is the target gap
    [h, l] the root is pulled into the middle half of (NaN for whole-cycle pairs);
    `search` the speed range searched when its root is lost; `stage` the whole-cycle
    stage it belongs to (-1 for target gaps) and `stage_mask` that stage's candidates."""

    members: Members
    b: Int[Array, " p"]
    gap: Float[Array, "p 2"]
    search: Float[Array, "p 2"]
    stage: Int[Array, " p"]
    stage_mask: Bool[Array, "p n"]
    labels: tuple[str, ...] = eqx.field(static=True)

    def __len__(self) -> int:
        return len(self.labels)


class Cascades(eqx.Module):
    """Whole-cycle goals: where each winner must snap alone. Sample c sits at
    `fraction` (log |v|) of the interval of the `position`-th candidate (`element`) of
    whole-cycle stage `stage`, started from rest at `initial` in phases `phases`
    (codes 0 / 2)."""

    stage: Int[Array, " c"]
    position: Int[Array, " c"]
    fraction: Float[Array, " c"]
    element: Int[Array, " c"]
    direction: Int[Array, " c"]
    initial: Float[Array, "c n"]
    phases: Int[Array, "c n"]


def pair_mask(n: int, a: int, b: int) -> np.ndarray:
    """The candidate mask of a pair: elements `a` and `b` (0-based) of `n`."""
    mask = np.zeros(n, bool)
    mask[[a, b]] = True
    return mask


def cycle_stages(chain: Chain, spec: DesignSpec) -> list[CycleStage]:
    """Whole-cycle goal: the stages from rest in every binary state with at least two
    candidates (their candidates must win in order of their index along |v|)."""
    n = chain.n
    rest = np.asarray(chain.rest_phase1())
    stages = []
    for bits in itertools.product((0, 1), repeat=n):
        for direction, want in ((+1, 0), (-1, 1)):
            cands = tuple(i for i in range(n) if bits[i] == want)
            if len(cands) < 2:
                continue
            initial = tuple(float(rest[i]) if bits[i] else 0.0 for i in range(n))
            stages.append(CycleStage(direction, initial, cands, "".join(map(str, bits))))
    return stages


def cascades(stages: list[CycleStage], n: int) -> Cascades:
    """The cascade samples of whole-cycle `stages`: `CLEAN_AT` of every candidate's
    interval in each."""
    rows = [(s, k, f, st) for s, st in enumerate(stages) for k in range(len(st.candidates)) for f in CLEAN_AT]
    return Cascades(
        jnp.asarray([r[0] for r in rows], int).reshape(-1),
        jnp.asarray([r[1] for r in rows], int).reshape(-1),
        jnp.asarray([r[2] for r in rows], float).reshape(-1),
        jnp.asarray([r[3].candidates[r[1]] for r in rows], int).reshape(-1),
        jnp.asarray([r[3].direction for r in rows], int).reshape(-1),
        jnp.asarray(np.reshape([r[3].initial for r in rows], (-1, n)), float),
        jnp.asarray(np.reshape([[2 * int(b) for b in r[3].state] for r in rows], (-1, n)), int),
    )
