"""The state of a design run, one PyTree: the parameters, the optimizer's state, the
step count, where each critical rate was last found, and the history of the steps
taken. Checkpoints are equinox's serialisation of its arrays, beside a JSON file with
what identifies the run and the history.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, PyTree

from .._files import write_atomically, write_text_atomically
from ._goals import CycleStage
from ._problem import DesignError, DesignProblem

CHECKPOINT_VERSION = 4  # 3: the stages from moving handoffs; 4: where the beams were linearised

# What a pair's critical rate is, as far as the last step found.
NONE, ROOT, SQUEEZED, ANCHORED = 0, 1, 2, 3


class DesignState(eqx.Module):
    """Where a design run stands before its next step.

    - `u`: the parameters `(t, d)` (`DesignProblem.chain_of`).
    - `opt_state`: the optax state.
    - `step`: steps taken.
    - `roots`: each pair's critical rate |v| (mm/s) where `status` is ROOT, as the last
      step predicted it at `u` (the warm start of the next step), the speed of its
      jump where SQUEEZED, NaN else.
    - `status`: per pair, NONE, ROOT, SQUEEZED or ANCHORED (no root in its search
      range: `anchor` says which motor edge asks which candidate to win).
    - `cascades`: whether the cascade term is on (it stays on once it is).
    - `u_lin`: a design in geometry: the u its beams' laws were last linearised at
      (`DesignProblem.linearised`; NaN before the first step and in a design of laws).
    - `history`: one record (a dict) per step taken: loss, worst margin, met, terms.
    """

    u: Float[Array, "t d"]
    opt_state: PyTree
    step: Int[Array, ""]
    roots: Float[Array, " p"]
    status: Int[Array, " p"]
    anchor: Bool[Array, "p 2"]
    cascades: Bool[Array, ""]
    u_lin: Float[Array, "t d"]
    history: tuple = eqx.field(static=True, default=())

    @staticmethod
    def init(problem: DesignProblem) -> DesignState:
        """The state of a run that has not started: u = 0, nothing found yet."""
        u = jnp.zeros(problem.shape, problem.theta0.dtype)
        p = len(problem.pairs)
        state = DesignState(
            u,
            problem.optimizer.init(u),
            jnp.asarray(0),
            jnp.full(p, jnp.nan, u.dtype),
            jnp.full(p, NONE),
            jnp.zeros((p, 2), bool),
            jnp.asarray(False),
            jnp.full(problem.shape, jnp.nan, u.dtype),
        )
        # every array strongly typed, as the step returns them: a state with a weakly
        # typed leaf (a Python scalar made an array) would be another compilation
        return jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype), state)

    @property
    def steps_taken(self) -> int:
        return int(self.step)

    def arrays(self) -> DesignState:
        """The state without its history: what the compiled step takes."""
        return self.with_history(())

    def for_problem(self, problem: DesignProblem) -> DesignState:
        """This state for `problem`, which asks for the pairs of this state's problem
        and more after them (stages from moving handoffs added): the new pairs start
        as not found, everything else goes on (the cascade term stays as it is)."""
        k = len(problem.pairs) - int(self.roots.shape[0])
        if k < 0:
            raise DesignError("a state can only go on in a problem with more pairs than its own")
        arrays = self.arrays()
        grown = eqx.tree_at(
            lambda s: (s.roots, s.status, s.anchor),
            arrays,
            (
                jnp.concatenate([arrays.roots, jnp.full(k, jnp.nan, arrays.roots.dtype)]),
                jnp.concatenate([arrays.status, jnp.full(k, NONE, arrays.status.dtype)]),
                jnp.concatenate([arrays.anchor, jnp.zeros((k, 2), bool)]),
            ),
        )
        return grown.with_history(self.history)

    def relinearised(self, radius: float) -> DesignState:
        """This state with `u_lin` moved to `u` where u has moved from it by more than
        `radius` in any entry (a relative change of a dimension), or it is not set: a
        step from the state then recomputes the beams' laws (`_loop.run`)."""
        near = np.all(np.abs(np.asarray(self.u) - np.asarray(self.u_lin)) <= radius)
        return self if near else self.at_own_laws()

    def at_own_laws(self) -> DesignState:
        """This state with its beams' laws to be linearised at its own u."""
        new = copy.copy(self)
        object.__setattr__(new, "u_lin", self.u)
        return new

    def with_history(self, history: tuple) -> DesignState:
        """This state with another history. Not `dataclasses.replace`: equinox's
        `__init__` walks every static field (checking for arrays), which for a history
        of a few hundred records costs about 5 ms, twice a step."""
        new = copy.copy(self)
        object.__setattr__(new, "history", tuple(history))
        return new


# -- checkpoints ----------------------------------------------------------------------


def identity(problem: DesignProblem) -> str:
    """What a checkpoint must match: the design section less its step limit (a resumed
    run may go on for more steps than the first one asked), and the starting laws."""
    spec = dataclasses.replace(problem.spec, steps=0)
    laws = np.asarray(problem.theta0).tobytes() + np.asarray(problem.chain0.damping).tobytes()
    return hashlib.sha256(repr(spec).encode() + laws).hexdigest()


def save(path: str | Path, problem: DesignProblem, state: DesignState) -> None:
    """Write `state` atomically: its arrays to `<path>` with the suffix `.eqx`
    (`eqx.tree_serialise_leaves`), and `path` itself (JSON) with the version, the
    run's identity, the step and the history. The JSON is replaced last, so an
    interrupted write leaves the previous checkpoint whole."""
    path = Path(path)
    write_atomically(path.with_suffix(".eqx"), lambda tmp: eqx.tree_serialise_leaves(tmp, state.arrays()))
    meta = {
        "version": CHECKPOINT_VERSION,
        "identity": identity(problem),
        "step": state.steps_taken,
        "handoffs": {"rounds": problem.rounds, "stages": [list(st) for st in problem.handoffs]},
        "history": list(state.history),
    }
    write_text_atomically(path, json.dumps(meta))


def load(path: str | Path, problem: DesignProblem) -> DesignState:
    """The state saved by `save` at `path`, for `problem` (refused, with a
    `DesignError`, if it belongs to another problem)."""
    path = Path(path)
    if not path.exists():
        raise DesignError(f"nothing to resume: no checkpoint at {path}")
    meta = json.loads(path.read_text())
    if meta.get("version") != CHECKPOINT_VERSION:
        raise DesignError(f"{path}: checkpoint version {meta.get('version')} is not {CHECKPOINT_VERSION}")
    if meta.get("identity") != identity(problem):
        raise DesignError(f"{path}: the checkpoint belongs to another scene or design section")
    if saved_handoffs(path) != (problem.handoffs, problem.rounds):
        raise DesignError(f"{path}: the checkpoint asks for other stages from moving handoffs than this problem")
    like = DesignState.init(problem)
    state = eqx.tree_deserialise_leaves(path.with_suffix(".eqx"), like)
    if int(state.step) != meta["step"]:
        raise DesignError(f"{path}: its arrays and its record disagree (step {int(state.step)} against {meta['step']})")
    return state.with_history(meta["history"])


def saved_handoffs(path: str | Path) -> tuple[tuple[CycleStage, ...], int]:
    """The stages from moving handoffs of the problem a checkpoint at `path` belongs
    to, and the rounds that found them (none for a checkpoint without)."""
    meta = json.loads(Path(path).read_text()).get("handoffs") or {"rounds": 0, "stages": []}
    stages = tuple(
        CycleStage(int(d), tuple(float(x) for x in e), tuple(int(c) for c in cands), str(state), tuple(map(int, path)))
        for d, e, cands, state, path in meta["stages"]
    )
    return stages, int(meta["rounds"])
