"""Gradient-based element design: tune the polynomial force laws until chosen elements
win chosen stages over chosen rate intervals, or until every cycle of the chain is
achievable, with laws that stay physical wherever the chain goes.

One concept per module:

- `_spec`: what a design asks for (`DesignSpec`, `Target`, `Constraints`, `Robust`)
  and how a scene's `design` section is parsed;
- `_problem`: the problem as arrays: how the laws move, and every stage solve the
  loss asks for (`DesignProblem`);
- `_goals`: those stage solves as batches (`Members`, `Pairs`, whole-cycle stages
  and cascades);
- `_loss`: the loss terms, and the batched solves with their tangents;
- `_state`: the state of a run (`DesignState`) and its checkpoints;
- `_roots`: the pairs' critical rates, found again or searched for (the first part of
  a step);
- `_loop`: the step (`step`, state -> state, a few compiled calls) and the loop around it (`run`);
- `_report`: what a step reports (`Report`), its history record and progress line;
- `_verify`: the independent verification of the result (`evaluate`);
- `_robust`: fabrication and motor error, and the Monte-Carlo check;
- `_geometry`: a design in geometry (`vary: geometry`): the beams' dimensions as
  parameters, their laws linearised near where each step starts, and the designed beams'
  table.

    problem = DesignProblem(chain, spec, solver)
    state, reason, met = run(problem, callback=lambda state, report: print(float(report.loss)))
    chain = problem.linearised(state.u).chain_of(state.u)

or all of it, with the verification before and after, in `design(chain, spec)`.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

from .._atlas import atlas as atlas_of
from .._chain import Chain
from .._solver import Solver
from . import _loop, _verify
from ._handoffs import handoff_stages
from ._loop import run, step
from ._loss import checked_range, trusted_where_checked
from ._problem import DesignError, DesignProblem
from ._report import Report, progress, target_minima
from ._robust import MonteCarlo, monte_carlo, perturbed
from ._spec import Constraints, DesignSpec, Handoffs, Robust, Target
from ._state import DesignState, load, save, saved_handoffs
from ._verify import evaluate


@dataclass
class DesignResult:
    """Outcome of `design`: the designed chain, the starting one (its laws raised to
    the design's degree), the steps taken, why the run stopped, whether the loss met
    every goal, the history, and the independent verification after and before."""

    chain: Chain
    initial_chain: Chain
    steps: int
    stop_reason: str
    met: bool
    history: list[dict]
    verification: dict
    before: dict
    problem: DesignProblem = field(repr=False, default=None)
    state: DesignState = field(repr=False, default=None)
    timings: dict = field(default_factory=dict)  # seconds: see `design`

    @property
    def u(self) -> np.ndarray:
        return np.asarray(self.state.u)

    def target_margins(self) -> list[float]:
        """Each target's smallest margin in the loss at the designed parameters, one
        float per target of `problem.spec.targets` (in their order; empty for a
        whole-cycle goal): the minimum over the target's sample rates and, for a robust
        design, the drawn chains. A margin is min over rivals of d_rival - d_target
        (normalised distances to threshold, dimensionless; docs/design.md), positive
        where the target element wins. Evaluates one `step`'s report at `state` (the
        result itself is not changed)."""
        _, report = step(self.problem, self.state)
        return [float(x) for x in target_minima(self.problem, report)]

    def to_dict(self, seconds: float | None = None) -> dict:
        """JSON-ready report (what `chaindiff design --json` prints, less the scene,
        the files and the provenance): `steps`, `stop_reason`, `met_in_loss` (the
        loss's own check), `verified` (the independent verification's), `seconds`
        (the run's wall time in s; default `timings["total_s"]`), `timings` (s),
        `targets` (the verification's targets, each with its `margin` from
        `target_margins`), `before` and `after` (the verification of the starting and
        the designed chain, as `evaluate` returns it) and `final_loss` (the last
        step's loss, None before any step), `handoffs` (the rounds of stages from moving
        handoffs and those stages: binary state, direction, elongations in mm)."""
        last = self.history[-1] if self.history else {}
        targets = self.verification["targets"]
        margins = self.target_margins()
        return {
            "steps": self.steps,
            "stop_reason": self.stop_reason,
            "met_in_loss": self.met,
            "verified": self.verification["met"],
            "seconds": self.timings.get("total_s") if seconds is None else seconds,
            "timings": self.timings,
            "targets": [{**t, "margin": m, "met": t["met"]} for t, m in zip(targets, margins)],
            "before": self.before,
            "after": self.verification,
            "final_loss": last.get("loss"),
            "handoffs": {
                "rounds": self.problem.rounds,
                "stages": [
                    {"state": st.state, "direction": st.direction, "elongations": list(st.initial)}
                    for st in self.problem.handoffs
                ],
            },
        }


def design(
    chain: Chain,
    spec: DesignSpec,
    solver: Solver = Solver(),
    checkpoint: str | Path | None = None,
    resume: bool = False,
    log=None,
    callback=None,
    rates: tuple[float, float] = _verify.CRITICAL_RATES,
    workers=None,
) -> DesignResult:
    """Tune the polynomial coefficients of `spec.tune` until every goal holds.

    `solver` is the scene's: the loop runs at `spec.rtol` (`loop_solver`), the
    verification at `solver`. `checkpoint` (a path) is written as the run goes;
    `resume` continues from it. `log` takes progress lines (default: stderr);
    `callback(state, report)` is called after every step and may return True to stop
    (see `run`). `rates` is the scene's |v| range of `critical`, which the verification
    checks in both directions. `workers` (a `Workers` pool) runs the verification's
    atlases, the slow part of a whole-cycle goal, in worker processes.

    Returns a `DesignResult` with the designed chain, the loss history, the reason the
    run stopped, and an independent verification (fresh sweeps, critical-rate
    searches, complete cycles) before and after.
    """
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    t_start = time.perf_counter()
    handoffs, rounds = saved_handoffs(checkpoint) if resume and checkpoint is not None else ((), 0)
    try:
        problem = DesignProblem(chain, spec, solver, handoffs, rounds)
    except ValueError as err:
        raise DesignError(str(err)) from None
    state = load(checkpoint, problem) if resume else DesignState.init(problem)
    if resume:
        log(f"resumed from {checkpoint} at step {state.steps_taken}")
    for line in rest_state_notes(problem):
        log(line)
    t0 = time.perf_counter()
    # The step's own programs compile in a thread while the checks before the loop run
    # (they compile the programs the step shares with them), and the verification's
    # cycle simulations compile in one while the loop runs: XLA's compilation and the
    # solves leave the GIL, and a single compilation uses one core of the two.
    ahead = _background(_loop.prepare, problem, state)
    # (the starting chain's count only: its rest atlas draws and replays no cycles)
    before = evaluate(problem.chain0, spec, solver, log, rates=rates, safety=False, workers=workers, drawn=0)
    ahead.join()
    ahead = _background(_verify.prepare, problem.chain0, spec.motor, solver)
    t1 = time.perf_counter()
    stamps = []

    def each(state, report):
        stamps.append(time.perf_counter())
        log(progress(problem, state, report, stamps[-1] - t1))
        return callback(state, report) if callback is not None else None

    state, reason, met = run(problem, state, step_limit(problem), callback=each, checkpoint=checkpoint)
    problem = problem.linearised(state.u)  # a design in geometry: its beams' laws where the run ended
    log(f"stopped: {reason}")
    ahead.join()
    designed, atlas, atlas_s, best = (
        trusted_where_checked(problem, _loop.chain_at(problem, state.u)),
        None,
        0.0,
        None,
    )
    while spec.handoffs is not None:
        log("atlas of the designed chain (stages from moving handoffs) ...")
        t_atlas = time.perf_counter()
        atlas = atlas_of(designed, spec.motor, solver, workers=workers)
        atlas_s += time.perf_counter() - t_atlas
        report = _verify.atlas_report(atlas, spec)
        score = (report["met"], report["cycles_achievable"], (report["narrowest_interval"] or {}).get("width", 0.0))
        if best is None or score > best[0]:
            best = (score, problem, state, designed, atlas)
        if report["met"] or problem.rounds >= spec.handoffs.rounds:
            break
        found = handoff_stages(designed, atlas, spec.handoffs.stages, problem.handoffs, solver)
        if not found:
            break
        added = len(found) - len(problem.handoffs)
        problem = DesignProblem(chain, spec, solver, tuple(found), problem.rounds + 1)
        # the loss is another function now: the optimizer starts afresh (L-BFGS's memory
        # of the old one's curvature would mislead it), from the same parameters
        state = eqx.tree_at(lambda s: s.opt_state, state.for_problem(problem), problem.optimizer.init(state.u))
        narrow = report["narrowest_interval"]
        log(
            f"round {problem.rounds} of {spec.handoffs.rounds}: {added} stages from moving handoffs join the loss, "
            f"{len(found)} in all (the atlas: {len(atlas.achievable)} of {atlas.cycles_total} cycles, narrowest "
            f"interval {narrow['width'] if narrow else 0:.2f} mm/s), up to step {step_limit(problem)} ..."
        )
        state, reason, met = run(problem, state, step_limit(problem), callback=each, checkpoint=checkpoint)
        problem = problem.linearised(state.u)
        log(f"stopped: {reason}")
        designed, atlas = trusted_where_checked(problem, _loop.chain_at(problem, state.u)), None
    if best is not None and best[2] is not state:
        _, problem, state, designed, atlas = best  # a round that left the atlas worse is not kept
        log(f"the atlas was best after round {problem.rounds}: its design is the result")
    t3 = time.perf_counter()
    verification = evaluate(designed, spec, solver, log, rates=rates, workers=workers, atlas=atlas)
    verification["checked_range"] = _checked_report(problem, designed, verification.get("safety"))
    t4 = time.perf_counter()
    gaps = np.diff(stamps) if len(stamps) > 1 else np.asarray([np.nan])
    timings = {
        "problem_s": t0 - t_start,
        "verification_before_s": t1 - t0,
        "first_step_s": stamps[0] - t1 if stamps else 0.0,  # with its tracing and compilation
        "loop_s": t3 - t1,
        "step_median_s": float(np.median(gaps)),
        "handoff_atlases_s": atlas_s,  # of loop_s: the atlases of the rounds of stages from moving handoffs
        "verification_after_s": t4 - t3,
        "total_s": t4 - t_start,
    }
    return DesignResult(
        designed,
        problem.chain0,
        state.steps_taken,
        reason,
        met,
        list(state.history),
        verification,
        before,
        problem,
        state,
        timings,
    )


def _checked_report(problem: DesignProblem, chain: Chain, safety: dict | None) -> list[dict]:
    """Each tuned element's checked range (mm: where the constraints checked its law,
    and where its designed law is trusted) and, where the safety check ran, the
    elongations its cycles took it through (mm), which lie inside (a cycle that left
    it stopped there, and the safety check names it)."""
    lo, hi = (np.asarray(x) for x in checked_range(problem, chain))
    seen = (safety or {}).get("elongations")
    return [
        {"element": i + 1, "range": [float(lo[i]), float(hi[i])], **({"visited": seen[i]} if seen else {})}
        for i in problem.tuned
    ]


def rest_state_notes(problem: DesignProblem) -> list[str]:
    """What the rest-state constraint (`Constraints.rest_states`) says of the starting
    laws: each tuned element without a rest state in both phases at zero force with
    the margin delta, which the loop then moves there. Raises `DesignError` for an
    element that lacks one and is not tuned (the loop cannot give it one)."""
    if not problem.spec.constraints.rest_states:
        return []
    ext = jax.tree.map(np.asarray, problem.chain0.extrema())
    delta = float(problem.rest_margin)
    notes, fixed = [], []
    for i in range(problem.chain0.n):
        short = [f"f_max = {ext.f_max[i]:.4g} N < {delta:.4g} N"] if ext.f_max[i] < delta else []
        short += [f"f_min = {ext.f_min[i]:.4g} N > -{delta:.4g} N"] if ext.f_min[i] > -delta else []
        if not short:
            continue
        if i not in problem.tuned:
            fixed.append(f"element {i + 1} ({', '.join(short)})")
            continue
        notes.append(
            f"note: element {i + 1} starts without a rest state in both phases at zero force with the margin "
            f"delta = {delta:.4g} N ({', '.join(short)}): the loop moves it there (constraints.rest_states)"
        )
    if fixed:
        raise DesignError(
            f"{'; '.join(fixed)} without a rest state in both phases at zero force (delta = {delta:.4g} N), and not "
            "tuned: tune it (design.tune), or set design.constraints.rest_states: false"
        )
    return notes


def step_limit(problem: DesignProblem) -> int:
    """The step limit of a run of `problem`: `design.steps`, and `design.handoffs.steps`
    more for each round of stages from moving handoffs in it."""
    spec = problem.spec
    return spec.steps + (problem.rounds * spec.handoffs.steps if spec.handoffs is not None else 0)


def _background(fn, *args) -> threading.Thread:
    """`fn(*args)` in a daemon thread (an interrupt of the main thread is not held up
    by it); its exceptions are dropped (it only prepares what the main thread will
    compute itself)."""

    def target():
        try:
            fn(*args)
        except Exception:  # noqa: BLE001
            pass

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread


__all__ = [
    "Constraints",
    "DesignError",
    "DesignProblem",
    "DesignResult",
    "DesignSpec",
    "DesignState",
    "Handoffs",
    "MonteCarlo",
    "Report",
    "Robust",
    "Target",
    "design",
    "evaluate",
    "monte_carlo",
    "perturbed",
    "rest_state_notes",
    "run",
    "save",
    "step",
]
