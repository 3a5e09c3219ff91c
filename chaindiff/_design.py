"""Gradient-based element design: optax steps on the tuned polynomial coefficients
until every target is met with margin, with checkpoints, resume, and an independent
verification of the result.

Each step: brackets for the critical-rate terms are found outside the traced loss
(from the previous step's roots, or a small sweep), then one jitted evaluation of
loss and gradient through the diffrax solves, then an optax update. A checkpoint
(parameters, optimiser state, history, brackets) is written atomically every
`checkpoint_every` steps and on Ctrl-C; `resume` continues from it and reproduces
the uninterrupted run exactly (the computation is deterministic).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ._chain import Chain
from ._critical import _critical_speed, critical_rates
from ._errors import ChainDiffError
from ._objective import CLEAN_MARGIN, MARGIN_SCALE, Problem
from ._solver import Solver
from ._stage import first_crossing, pair_margin
from ._start import start_state
from ._sweep import sweep
from ._targets import DesignSpec, Target

CHECKPOINT_VERSION = 1
CASCADE_STEP = 0.02  # once the cascade term is on, no step moves u further (2-norm)
# the trust region that enforces it: updates scaled down to that norm when longer
TRUST_REGION = optax.clip_by_global_norm(CASCADE_STEP)


class DesignError(ChainDiffError):
    """A design that cannot run (bad targets) or left the bistable region."""


@dataclass
class DesignResult:
    """Outcome of a design run."""

    chain: Chain
    initial_chain: Chain
    steps: int
    stop_reason: str
    met: bool
    history: list[dict]
    verification: dict
    before: dict
    u: np.ndarray = field(repr=False, default=None)


@eqx.filter_jit
def _pair_margins(chain, y0, speeds, a, b, direction, solver):
    """The pair margin of `a` and `b` at each speed (vmapped)."""
    return jax.vmap(lambda s: pair_margin(chain, y0, direction * s, a, b, direction, solver))(speeds)


@eqx.filter_jit
def _winner_margin_value_and_grad(chain, initial, speed, element, mask, direction, solver):
    """The stage margin of `element` at one speed (its rivals' smallest distance minus
    its own, over the candidates `mask`; NaN where the solve failed), and its gradient
    in the chain (plain reverse mode through the solve). With `mask` = {a, b} it is
    the pair margin of `pair_margin`, signed for `element`."""

    def margin(c):
        y0 = start_state(c, direction, initial)
        crossing = first_crossing(c, y0, direction * speed, mask, direction, solver)
        d = crossing.distances
        m = jnp.min(jnp.where(jnp.arange(c.n) == element, jnp.inf, d)) - d[element]
        return jnp.where(crossing.ok, m, jnp.nan)

    return eqx.filter_value_and_grad(margin)(chain)


@eqx.filter_jit
def _critical_value_and_grad(chain, initial, lo, hi, a, b, direction, solver):
    """A critical speed |v_c| and its gradient in the chain (implicit function theorem)."""

    def speed(c):
        return _critical_speed(c, initial, lo, hi, a, b, direction, solver)

    return eqx.filter_value_and_grad(speed)(chain)


def _by_stage(brackets, values) -> dict[int, list]:
    """Whole-cycle stage -> [(pair, value)] for the pairs of `brackets` whose value
    (aligned with `brackets`) is known."""
    out: dict[int, list] = {}
    for (pair, _), v in zip(brackets, values):
        if pair.gap is None and v is not None:
            out.setdefault(pair.stage, []).append((pair, float(v)))
    return out


def _runtime_message(err: Exception) -> str:
    """The message of an error raised inside compiled code (equinox wraps it in stack
    traces)."""
    lines = str(err).splitlines()
    for line in lines:
        if line.startswith("equinox.EquinoxRuntimeError: "):
            return line.split(": ", 1)[1]
    return lines[0] if lines else type(err).__name__


def _optimizer(spec: DesignSpec):
    lr = spec.learning_rate
    if spec.optimizer == "sgd":
        return optax.sgd(lr)
    if spec.optimizer == "adabelief":
        return optax.adabelief(lr)
    if spec.optimizer == "lbfgs":
        # without a line search (the loss is not one traceable function: its critical
        # rates are found bracket by bracket), steps scaled by the learning rate
        return optax.lbfgs(lr, linesearch=None)
    return optax.adam(lr)


class Designer:
    """Runs the optimisation of one `Problem`."""

    def __init__(self, chain: Chain, spec: DesignSpec, solver: Solver = Solver(), log=None):
        try:
            self.problem = Problem(chain, spec, solver)
        except ValueError as err:
            raise DesignError(str(err)) from None
        self.spec, self.solver = spec, solver
        self.opt = _optimizer(spec)
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self._rest = eqx.filter_jit(jax.value_and_grad(self.problem.rest_loss, has_aux=True))
        self._clean = eqx.filter_jit(jax.value_and_grad(self.problem.clean_term, has_aux=True))
        self.roots: dict[int, float] = {}
        self.clean_worst: float | None = None  # the last step's smallest cascade margin

    # -- one step ---------------------------------------------------------------------

    def _step(self, u, brackets, anchors=(), cascades=False):
        """Loss, its terms, the target margins, the critical rates of `brackets`, and
        the gradient in u. The critical rates are found one by one (each a compiled
        bisection shared by all pairs) with their gradients by the implicit function
        theorem, and chained into u with one vjp; the rest of the loss is one jitted
        value-and-gradient. `roots` is aligned with `brackets`, None where the bisection
        failed (that pair is left out of this step's loss). `anchors` are whole-cycle
        pairs without a root in their search range (see `search`). The cascade term is
        added if `cascades` (it was on at an earlier step) or the whole-cycle intervals
        are met now."""
        (value, (terms, margins)), grad = self._rest(u)
        self.clean_worst = None
        if not brackets and not anchors:
            return value, terms, margins, [], grad
        chain, chain_vjp = jax.vjp(self.problem.chain_of, u)
        all_roots, roots, root_grads, pairs, squeezed = [], [], [], [], []
        for pair, (lo, hi) in brackets:
            v, g = _critical_value_and_grad(
                chain,
                self._initial(pair),
                lo,
                hi,
                jnp.asarray(pair.a),
                jnp.asarray(pair.b),
                pair.direction,
                self.solver,
            )
            ok = bool(jnp.isfinite(v))
            all_roots.append(v if ok else None)
            if ok:
                roots.append(v)
                root_grads.append(g)
                pairs.append(pair)
            elif pair.gap is None:
                squeezed.append((pair, jnp.sqrt(lo * hi)))
        values, grads, extra = [], [], {}
        if pairs:
            crit_value, dv = jax.value_and_grad(lambda r: sum(self.problem.critical_terms(pairs, list(r)).values()))(
                jnp.stack(roots)
            )
            extra.update(self.problem.critical_terms(pairs, roots))
            values.append(crit_value)
            grads += [(d, g) for d, g in zip(dv, root_grads)]
        # Whole-cycle pairs without a usable root ask one candidate to win at one speed:
        # an anchor (no root in range) asks `a` at the motor's low edge or `b` at its
        # high edge, in the pair's own stage ({a, b}); a squeezed pair (the margin jumps:
        # a third candidate snaps first where a and b would trade) asks `b` to win the
        # whole stage at the jump.
        wins = [("cycle_anchors", pair, speed, element, [pair.a, pair.b]) for pair, speed, element in anchors]
        wins += [
            ("cycle_squeezed", pair, speed, pair.b, self.problem.cycle_stages[pair.stage].candidates)
            for pair, speed in squeezed
        ]
        for key in ("cycle_anchors", "cycle_squeezed"):
            group = [w for w in wins if w[0] == key]
            if not group:
                continue
            total = 0.0
            for _, pair, speed, element, candidates in group:
                mask = np.zeros(chain.n, bool)
                mask[list(candidates)] = True
                m, g = _winner_margin_value_and_grad(
                    chain, self._initial(pair), speed, jnp.asarray(element), jnp.asarray(mask), pair.direction,
                    self.solver,
                )  # fmt: skip
                short = jax.nn.relu(MARGIN_SCALE - m)
                total = total + short**2 / MARGIN_SCALE**2
                grads.append((-2.0 * short / MARGIN_SCALE**2, g))
            extra[key] = total
            values.append(total)
        if cascades or self.intervals_met(brackets, all_roots):
            # every winning interval is as wide as asked (at this step or an earlier
            # one): now also ask that each winner snaps alone in it
            value, grad = self._cascades(u, brackets, value, extra, grad)
        if not grads:
            return value, {**terms, **extra}, margins, all_roots, grad
        cotangent = jax.tree.map(lambda *gs: sum(d * x for (d, _), x in zip(grads, gs)), *[g for _, g in grads])
        (grad_extra,) = chain_vjp(cotangent)
        return value + sum(values), {**terms, **extra}, margins, all_roots, grad + grad_extra

    def _cascades(self, u, brackets, value, terms, grad):
        """Add the cascade term (whole-cycle goals), sampled inside the winning
        intervals that `brackets` give (their geometric middles stand for the critical
        rates: fixed sample speeds for fixed brackets). Only from the first step at
        which every winning interval of the whole-cycle stages is as wide as asked: in
        narrower ones the samples lie near critical rates, where some neighbour is
        always close to its threshold and its snap-through is no guide."""
        if not self.problem.clean:
            return value, grad
        middles = [float(np.sqrt(float(lo) * float(hi))) for _, (lo, hi) in brackets]
        speeds, use = self.problem.clean_speeds(_by_stage(brackets, middles))
        if not use.any():
            return value, grad
        (clean, m), g = self._clean(u, jnp.asarray(speeds), jnp.asarray(use))
        terms["cycle_cascades"] = clean
        self.clean_worst = float(np.min(np.asarray(m)[use]))
        return value + clean, grad + g

    @staticmethod
    def _initial(pair):
        return None if pair.initial is None else jnp.asarray(pair.initial)

    def brackets(self, u) -> list:
        """Brackets for the critical-rate terms at `u` (see `search`)."""
        return self.search(u)[0]

    def search(self, u) -> tuple[list, list]:
        """Brackets for the critical-rate terms at `u`: around the last root if the
        pair still trades places there, else from a sweep of its search range; and the
        anchors: whole-cycle pairs with no root where it belongs, as (pair, speed,
        element): `a` must win at the motor's low edge, `b` at its high edge."""
        chain = self.problem.chain_of(jnp.asarray(u))

        def margins(pair, speeds):
            y0 = start_state(chain, pair.direction, self._initial(pair))
            a, b = jnp.asarray(pair.a), jnp.asarray(pair.b)
            return np.asarray(_pair_margins(chain, y0, jnp.asarray(speeds), a, b, pair.direction, self.solver))

        out, anchors = [], []
        for k, pair in enumerate(self.problem.pairs):
            init = None if pair.initial is None else np.asarray(pair.initial)
            found = None
            if k in self.roots:
                r = self.roots[k]
                lo, hi = r * 0.97, r * 1.03
                if pair.gap is None:
                    m = margins(pair, [lo, hi])
                    if m[0] > 0 and m[1] < 0:
                        found = (lo, hi)
                else:
                    w = sweep(chain, [lo, hi], pair.direction, init, self.solver, progress=False).element
                    if list(w) == [pair.a + 1, pair.b + 1]:
                        found = (lo, hi)
            if found is None and pair.gap is None:
                # Whole-cycle pairs: the pair's own margin (only a and b compete), so
                # a pair whose middle candidate never wins in the full stage still has
                # a root, and the interval between its roots comes out negative.
                speeds = np.geomspace(*pair.search, 33)
                lo, hi = self.spec.motor
                m = margins(pair, np.concatenate([speeds, [lo, hi]]))
                m, at_lo, at_hi = m[:-2], m[-2], m[-1]
                for j in range(len(speeds) - 1):
                    if m[j] > 0 and m[j + 1] < 0:
                        found = (speeds[j], speeds[j + 1])
                        break
                if found is None:
                    # no root where it belongs (one sign throughout, or the pair trades
                    # the wrong way round): `a` must win at the motor's low edge and `b`
                    # at its high edge
                    if at_lo < 0:
                        anchors.append((pair, jnp.asarray(np.float64(lo)), pair.a))
                    if at_hi > 0:
                        anchors.append((pair, jnp.asarray(np.float64(hi)), pair.b))
            elif found is None:
                speeds = np.geomspace(*pair.search, 33)
                w = sweep(chain, speeds, pair.direction, init, self.solver, progress=False).element
                for j in range(len(speeds) - 1):
                    if w[j] == pair.a + 1 and w[j + 1] == pair.b + 1:
                        found = (speeds[j], speeds[j + 1])
                        break
            if found is not None:
                # strongly typed float64, as every step must hit the same compilation
                out.append((pair, tuple(jnp.asarray(np.float64(x)) for x in found)))
        return out, anchors

    def narrowest_cycle_interval(self, brackets, roots) -> tuple[float | None, int]:
        """The narrowest winning interval over the whole-cycle stages (from rest
        starts, mm/s; negative where a candidate is squeezed out; None if no stage has
        a critical rate yet), and how many of their critical rates are still missing."""
        stages = _by_stage(brackets, roots)
        gaps = self.problem.cycle_gaps(stages)
        found = sum(len(v) for v in stages.values())
        missing = sum(1 for p in self.problem.pairs if p.gap is None) - found
        return (min(gaps) if gaps else None), missing

    def intervals_met(self, brackets, roots) -> bool:
        """Every whole-cycle stage has all its critical rates, with every winning
        interval at least 1.1 min_interval wide (from rest starts)."""
        narrowest, missing = self.narrowest_cycle_interval(brackets, roots)
        return missing == 0 and narrowest is not None and narrowest >= 1.1 * self.spec.min_interval

    def cycles_met(self, brackets, roots) -> bool:
        """`intervals_met`, and every winner snaps alone, with half the cascade margin
        the loss asks."""
        if not self.problem.cycle_stages:
            return True
        return (
            self.intervals_met(brackets, roots)
            and self.clean_worst is not None
            and self.clean_worst >= 0.5 * CLEAN_MARGIN
        )

    def met(self, margins) -> bool:
        return all(bool(jnp.all(m >= self.spec.margin)) for m in margins)

    # -- the loop ---------------------------------------------------------------------

    def run(
        self,
        checkpoint: str | Path | None = None,
        resume: bool = False,
        progress_every: int = 1,
        steps: int | None = None,
    ) -> DesignResult:
        """Optimise from the starting laws (or from `checkpoint` if `resume`) for up to
        `steps` steps (default `spec.steps`)."""
        spec = self.spec if steps is None else dataclasses.replace(self.spec, steps=steps)
        self.roots = {}
        u = jnp.zeros_like(jnp.asarray(self.problem.theta0))
        state = self.opt.init(u)
        history: list[dict] = []
        start = 0
        if resume:
            if checkpoint is None or not Path(checkpoint).exists():
                raise DesignError(f"nothing to resume: no checkpoint at {checkpoint}")
            u, state, history, start, self.roots = self._load(checkpoint, u, state)
            self.log(f"resumed from {checkpoint} at step {start}")
        # the cascade term, once on, stays on (and a resumed run knows it from history)
        cascades = any("cycle_cascades" in h["terms"] for h in history)
        before = self.evaluate(self.problem.chain0)
        reason, met = f"step limit ({spec.steps}) reached", False
        t0 = time.perf_counter()
        step = start
        done = len(history)
        roots_before = dict(self.roots)
        try:
            while step < spec.steps:
                # What a checkpoint of "the start of this step" holds: an interrupt
                # anywhere inside the step saves exactly this, so a resume repeats it.
                done, roots_before = len(history), dict(self.roots)
                brackets, anchors = self.search(u)
                bad = (
                    f"step {step}: the loss or its gradient is not finite (a tuned law left the bistable "
                    "region, or a solve failed); the last checkpoint holds the last good design"
                )
                try:
                    value, terms, margins, roots, grad = self._step(u, brackets, anchors, cascades)
                except eqx.EquinoxRuntimeError as err:  # a NaN met inside a solve
                    raise DesignError(f"{bad}: {_runtime_message(err)}") from None
                if not bool(jnp.isfinite(value)) or not all(
                    bool(jnp.all(jnp.isfinite(g))) for g in jax.tree.leaves(grad)
                ):
                    raise DesignError(bad)
                self.roots = {
                    self.problem.pairs.index(p): float(r) for (p, _), r in zip(brackets, roots) if r is not None
                }
                worst = min(float(jnp.min(m)) for m in margins) if margins else float("nan")
                met = (
                    self.met(margins)
                    and all(float(terms[k]) == 0.0 for k in terms if k.startswith("critical"))
                    and self.cycles_met(brackets, roots)
                )
                history.append(
                    {
                        "step": step,
                        "loss": float(value),
                        "worst_margin": worst,
                        "met": met,
                        "terms": {k: float(v) for k, v in terms.items()},
                    }
                )
                if step % progress_every == 0 or met:
                    self.log(
                        f"step {step:4d}  loss {float(value):.4e}  {self._progress(margins, brackets, roots)}  "
                        f"({time.perf_counter() - t0:.0f} s)"
                    )
                if met:
                    reason = f"every target met with margin {spec.margin:g} at step {step}"
                    break
                if "cycle_cascades" in terms and not cascades:
                    # the cascade term came in: the loss changed, so the optimiser's
                    # memory of its curvature no longer holds
                    cascades = True
                    state = self.opt.init(u)
                updates, state = self.opt.update(grad, state, u)
                if cascades:
                    # a trust region: the cascade term makes the loss rougher (its
                    # samples move with the intervals), and a full step can snap
                    # the intervals shut
                    updates, _ = TRUST_REGION.update(updates, TRUST_REGION.init(u))
                u = optax.apply_updates(u, updates)
                step += 1
                if checkpoint is not None and step % spec.checkpoint_every == 0:
                    self._save(checkpoint, u, state, history, step)
        except KeyboardInterrupt:
            if checkpoint is not None:
                self.roots = roots_before
                self._save(checkpoint, u, state, history[:done], step)
                self.log(f"interrupted at step {step}: checkpoint saved to {checkpoint}; continue with --resume")
            raise
        if checkpoint is not None:
            self._save(checkpoint, u, state, history, step)
        self.log(f"stopped: {reason}")
        chain = self.problem.chain_of(u)
        verification = self.evaluate(chain)
        return DesignResult(chain, self.problem.chain0, step, reason, met, history, verification, before, np.asarray(u))

    def _progress(self, margins, brackets, roots) -> str:
        """What the progress line says about the goals: worst target margin and targets
        met, and for whole-cycle goals the narrowest interval against the one asked."""
        parts = []
        if self.spec.targets:
            worst = min(float(jnp.min(m)) for m in margins)
            parts.append(
                f"worst margin {worst:+.2e}  targets met {self._targets_met(margins)}/{len(self.spec.targets)}"
            )
        if self.problem.cycle_stages:
            narrowest, missing = self.narrowest_cycle_interval(brackets, roots)
            found = "?" if narrowest is None else f"{narrowest:+.2f}"
            parts.append(f"narrowest interval {found} mm/s (goal {1.1 * self.spec.min_interval:.2f})")
            if missing:
                parts.append(f"{missing} critical rates not bracketed")
            if self.clean_worst is not None:
                parts.append(f"cascade margin {self.clean_worst:+.3f} (goal {0.5 * CLEAN_MARGIN:.3f})")
        return "  ".join(parts)

    def _targets_met(self, margins) -> int:
        count, k = 0, 0
        for g, m in zip(self.problem.groups, margins):
            m = np.asarray(m).reshape(len(g.targets), -1)
            count += int(np.sum(np.all(m > 0, axis=1)))
            k += 1
        return count

    # -- independent verification -------------------------------------------------------

    def evaluate(self, chain: Chain, samples: int = 41) -> dict:
        """Check every target with a fresh sweep (not the loss) and list each stage's
        critical rates over the motor range."""
        out = {"targets": [], "stages": []}
        seen = set()
        for t in self.spec.targets:
            init = None if t.initial is None else np.asarray(t.initial)
            speeds = np.geomspace(t.rates[0], t.rates[1], samples)
            res = sweep(chain, speeds, t.direction, init, self.solver, progress=False)
            wins = res.element == t.element
            out["targets"].append(
                {
                    "target": t.describe(),
                    "met": bool(wins.all() and res.ok.all()),
                    "fraction_won": float(wins.mean()),
                    "element": t.element,
                    "direction": "extend" if t.direction > 0 else "contract",
                    "rates": list(t.rates),
                }
            )
            if t.stage_key in seen:
                continue
            seen.add(t.stage_key)
            lo, hi = self.spec.motor
            lo = min(lo, min(x.rates[0] for x in self.spec.targets if x.stage_key == t.stage_key))
            hi = max(hi, max(x.rates[1] for x in self.spec.targets if x.stage_key == t.stage_key))
            cr = critical_rates(chain, t.direction, init, rates=(0.5 * lo, 1.5 * hi), solver=self.solver)
            out["stages"].append(
                {
                    "direction": cr.direction,
                    "initial_state": cr.initial_state,
                    "critical_rates": cr.critical_rates,
                    "intervals": [{"rates": list(iv.rates), "element": iv.element} for iv in cr.intervals],
                }
            )
        if self.spec.cycles:
            from ._atlas import atlas

            self.log("verifying the whole-cycle goal with an atlas (every cycle replayed) ...")
            result = atlas(chain, self.spec.motor, self.solver).to_dict()
            narrow = result["narrowest_interval"]
            width = narrow["width"] if narrow else 0.0
            ok = result["cycles_achievable"] == result["cycles_total"] and width >= self.spec.min_interval
            out["atlas"] = {
                "cycles_total": result["cycles_total"],
                "cycles_achievable": result["cycles_achievable"],
                "narrowest_interval": narrow,
                "motor": list(self.spec.motor),
                "min_interval": self.spec.min_interval,
                "met": ok,
            }
        if self.spec.robust is not None:
            from ._robust import monte_carlo

            r = self.spec.robust
            self.log(f"Monte-Carlo check: {r.mc} chains with fabrication and motor error ...")
            out["monte_carlo"] = monte_carlo(chain, self.spec.targets, r, self.solver).as_dict()
            out["monte_carlo"]["model"] = {"f_max": r.f_max, "f_min": r.f_min, "motor": r.motor}
        ext = jax.tree.map(np.asarray, chain.extrema())
        out["extrema"] = {k: [float(x) for x in getattr(ext, k)] for k in ("eps_max", "f_max", "eps_min", "f_min")}
        out["met"] = all(t["met"] for t in out["targets"]) and out.get("atlas", {}).get("met", True)
        return out

    # -- checkpoints ----------------------------------------------------------------------

    def _save(self, path, u, state, history, step) -> None:
        path = Path(path)
        leaves = [np.asarray(x) for x in jax.tree.leaves(state)]
        tmp = path.with_name(f".{path.name}.tmp.npz")
        np.savez(tmp, *leaves, u=np.asarray(u))
        meta = {
            "version": CHECKPOINT_VERSION,
            "step": step,
            "history": history,
            "roots": self.roots,
            "spec": self._spec_key(),
            "theta0": np.asarray(self.problem.theta0).tolist(),
        }
        meta_tmp = path.with_name(f".{path.name}.tmp.json")
        meta_tmp.write_text(json.dumps(meta))
        os.replace(tmp, path.with_suffix(".npz"))
        os.replace(meta_tmp, path)

    def _spec_key(self) -> str:
        """What a checkpoint must match: the design section less its step limit (a
        resumed run may go on for more steps than the first one asked)."""
        return repr(dataclasses.replace(self.spec, steps=0))

    def _load(self, path, u, state):
        path = Path(path)
        meta = json.loads(path.read_text())
        if meta.get("version") != CHECKPOINT_VERSION:
            raise DesignError(f"{path}: checkpoint version {meta.get('version')} is not {CHECKPOINT_VERSION}")
        if meta["spec"] != self._spec_key() or not np.allclose(meta["theta0"], np.asarray(self.problem.theta0)):
            raise DesignError(f"{path}: the checkpoint belongs to another scene or design section")
        data = np.load(path.with_suffix(".npz"))
        leaves = [data[f"arr_{k}"] for k in range(len(jax.tree.leaves(state)))]
        state = jax.tree.unflatten(jax.tree.structure(state), [jnp.asarray(x) for x in leaves])
        roots = {int(k): v for k, v in meta["roots"].items()}
        return jnp.asarray(data["u"]), state, meta["history"], meta["step"], roots


def design(
    chain: Chain, spec: DesignSpec, solver: Solver = Solver(), checkpoint=None, resume=False, log=None
) -> DesignResult:
    """Tune the polynomial coefficients of `spec.tune` until every target holds.

    Returns a `DesignResult` with the designed chain, the loss history, the reason
    the run stopped, and an independent verification (fresh sweeps and critical-rate
    searches) before and after.
    """
    return Designer(chain, spec, solver, log).run(checkpoint, resume)


__all__ = ["DesignError", "DesignResult", "Designer", "Target", "design"]
