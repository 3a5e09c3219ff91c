"""Whole-cycle stages from moving handoffs, for a design's loss (docs/design.md,
"Stages from moving handoffs").

The loss's whole-cycle stages start from rest in every binary state, every element at
zero force (`_goals.cycle_stages`). An atlas's stages start where the stage before
left the chain: under load, and still relaxing. Their winning intervals differ (demo
4: 1.63 mm/s from such a handoff where the narrowest from rest is 1.82), and a stage
can cascade from one and not from rest. `handoff_stages` finds, in an atlas, the
handoffs that matter: where a stage fails (no cycle goes on from there through that
element), then the narrowest stages. Each is a path of elements from rest; the stages
of an achievable cycle along that path are replayed at its plan's rates
(`complete_stage`, the atlas's own stage solve) to the handoff, and the stage from its
elongations is a `CycleStage`, which the loss asks as it asks the stages from rest.
Each round (`design.handoffs`) replays the paths of the rounds before on the new
atlas too, so that their handoffs follow the design.

Units: mm, s, mm/s.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from .._chain import Chain
from .._complete import complete_stage
from .._plan import Stage
from .._results import codes, message
from .._solver import Solver
from .._stiffness import solve_stiff_again
from ._goals import CycleStage
from ._problem import DesignError

if TYPE_CHECKING:
    from .._atlas import Atlas

SAME = 0.01  # mm: handoffs closer than this in every elongation are one stage of the loss (by hand)
SCANNED = 4  # at most this many times the new stages asked are replayed to find them (by hand)


def _paths(atlas: Atlas) -> dict[tuple[int, ...], list[Stage]]:
    """Every path of elements (1-based, extension then contraction) that an
    achievable cycle of `atlas` begins with, up to one element short of the whole
    cycle, with the stages of one such cycle."""
    out: dict[tuple[int, ...], list[Stage]] = {}
    for cycle in atlas.achievable:
        elements = tuple(s.element for s in cycle.plan.stages)
        for k in range(1, len(elements)):
            out.setdefault(elements[:k], cycle.plan.stages)
    return out


def failing_handoffs(atlas: Atlas) -> list[tuple[int, ...]]:
    """The paths (1-based elements from rest) to the moving handoffs from which a
    stage of a cycle of `atlas` fails: the longest beginning of the failed cycle that
    some achievable cycle shares, where it is at least one stage long. Ordered by how
    many cycles fail there, most first."""
    paths = _paths(atlas)
    counts: dict[tuple[int, ...], int] = {}
    for cycle in atlas.cycles:
        if cycle.verified:
            continue
        elements = tuple(cycle.extend) + tuple(cycle.contract)
        k = next((k for k in range(1, len(elements)) if elements[:k] not in paths), len(elements)) - 1
        if k >= 1:
            counts[elements[:k]] = counts.get(elements[:k], 0) + 1
    return sorted(counts, key=lambda p: -counts[p])


def narrowest_handoffs(atlas: Atlas, count: int | None = None) -> list[tuple[float, list[Stage], Stage]]:
    """The `count` (default all) narrowest stages of `atlas`'s achievable cycles that
    start from a moving handoff (every stage but a cycle's first), one per handoff:
    (the width of its winning interval in mm/s, the stages before it, the stage),
    narrowest first. A handoff is the path of elements and rates that leads to it; the
    cycles through it share it, and the narrowest of their stages from it is kept."""
    best: dict[tuple, tuple[float, list[Stage], Stage]] = {}
    for cycle in atlas.achievable:
        stages = cycle.plan.stages
        for k in range(1, len(stages)):
            stage = stages[k]
            width = abs(stage.rates[1] - stage.rates[0])
            key = tuple((s.element, s.rate) for s in stages[:k])
            if key not in best or width < best[key][0]:
                best[key] = (width, stages[:k], stage)
    return sorted(best.values(), key=lambda x: x[0])[:count]


def _left(path: tuple[int, ...], n: int) -> tuple[int, ...]:
    """The candidates (1-based) of the stage after `path`: the elements that have not
    snapped yet in its direction."""
    done = path[:n] if len(path) < n else path[n:]
    return tuple(e for e in range(1, n + 1) if e not in done)


def replayed_handoff(chain: Chain, before: list[Stage], solver: Solver = Solver()) -> np.ndarray:
    """The elongations (mm, shape `(n,)`) in which the stages `before` leave `chain`,
    each run from the handoff of the one before it at its plan's rate until its element
    has entered its new phase, as the atlas runs them (from rest at e = 0)."""
    y = chain.rest_state()
    for s in before:
        _, y, ok, result = solve_stiff_again(
            lambda chosen, y=y, s=s: complete_stage(
                chain, y, jnp.asarray(s.rate), jnp.asarray(s.element - 1), s.direction, chosen
            ),
            solver,
        )
        if not bool(ok):  # the element did not enter its new phase: a failed solve, or a range left
            why = message(int(codes(result)))
            raise DesignError(f"replaying a handoff: the stage of element {s.element} at {s.rate:g} mm/s failed: {why}")
    return np.asarray(chain.elongations(y))


def handoff_stages(
    chain: Chain, atlas: Atlas, count: int, before: tuple[CycleStage, ...] = (), solver: Solver = Solver()
) -> list[CycleStage]:
    """Stages from moving handoffs for the loss, from `atlas` (an atlas of `chain`):
    the stages of `before` (an earlier round's) replayed on this atlas where it still
    has their path (else as they were), then up to `count` new ones: the handoffs
    where a stage fails (`failing_handoffs`), then the narrowest
    (`narrowest_handoffs`). A new handoff within `SAME` (every elongation) of one
    already taken is not taken again: the contractions after different extension
    orders reach nearly the same states (demo 4's ten narrowest contraction handoffs
    were one state to 0.001 mm); at most `SCANNED` times `count` new handoffs are
    replayed to find them. Each stage has every candidate (at least two) of its binary state.
    For a chain whose state is its elongations (no masses, no series springs), else
    none."""
    if chain.state_size != chain.n:
        return []
    n = chain.n
    paths = _paths(atlas)

    def stage_at(path: tuple[int, ...], prefix: list[Stage]) -> CycleStage:
        direction = 1 if len(path) < n else -1
        state = prefix[len(path) - 1].next_state
        want = "0" if direction > 0 else "1"
        candidates = tuple(i for i, bit in enumerate(state) if bit == want)
        e = replayed_handoff(chain, prefix[: len(path)], solver)
        return CycleStage(direction, tuple(float(x) for x in e), candidates, state, path)

    def replayed(path: tuple[int, ...]) -> CycleStage | None:
        try:
            return stage_at(path, paths[path])
        except DesignError:  # the replay differs from the atlas's run (it should not): not this handoff
            return None

    out = [(replayed(st.path) if st.path in paths else None) or st for st in before]
    new = [p for p in failing_handoffs(atlas) if p not in {st.path for st in out}]
    new += [tuple(s.element for s in prefix) for _, prefix, _ in narrowest_handoffs(atlas)]
    taken = tries = 0
    for path in new:
        if taken == count or tries == SCANNED * count:
            break
        if path in {st.path for st in out} or path not in paths or len(_left(path, n)) < 2:
            continue  # (a stage with one candidate has no interval to ask; from rest too, `cycle_stages`)
        stage, tries = replayed(path), tries + 1
        if stage is None:
            continue
        if any(
            st.direction == stage.direction and np.max(np.abs(np.subtract(stage.initial, st.initial))) < SAME
            for st in out
        ):
            continue
        out.append(stage)
        taken += 1
    return out
