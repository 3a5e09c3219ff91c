"""A design problem: how the tuned laws move, and every stage solve the loss asks for,
laid out as arrays, so that one compiled update serves every step of a run and every
run of the same shape.

Parameters u, one row of d numbers per tuned element. A design in geometry
(`vary: geometry`) moves the tuned curved beams' dimensions, p = p_0 (1 + u)
(`_geometry`); a design of laws moves polynomial coefficients (a_0 = F(0) stays):

- basis "monomial": the relative change of each coefficient a_1 ... a_d,
  theta = theta_0 + scale * u with scale = |theta_0| (or a floor);
- basis "bernstein": the change of the law's Bernstein coefficients b_1 ... b_d on
  [0, X], X = working_range x eps_min, in units of its f_max:
  F(x) = F_0(x) + f_max sum_k u_k C(d, k) (x/X)^k (1 - x/X)^(d-k). A unit of u moves the
  force by at most f_max anywhere on [0, X], whatever the degree.

What the loss solves, as batches of `Members` (`_goals`: a stage start, the
candidates, and whose margin is scored):

- `samples`: the target margins, at fixed sample speeds over each target interval
  (for a robust design, on each of the drawn chains);
- `pairs`: the critical rates to place, each between candidates a and b of a stage
  (the root of their pair margin): in the gap between two targets, or, for a
  whole-cycle goal, every consecutive pair of candidates from rest in every binary
  state (`CycleStage`);
- `cascades`: whole-cycle goals only, the samples at which each winner must snap
  alone (see `_loss`).

Units: mm, N, s; rates |v| in mm/s.
"""

from __future__ import annotations

import functools
from math import comb

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float, Int

from .._chain import Chain
from .._direction import Direction
from .._errors import ChainDiffError
from .._laws import CurvedBeam, Polynomial
from .._solver import Solver
from .._start import stage_candidates, start_phases
from ._geometry import BeamLinearisation, labels, linearise, parameter_array, parameters, with_tuned
from ._goals import CLEAN_AT, Cascades, CycleStage, Members, Pairs, cascades, concat, cycle_stages, pair_mask
from ._robust import dimension_errors, fabrication_errors
from ._spec import DesignSpec, sample_rates

ATOL_PER_RTOL = 1e-2  # the loop's atol (mm) per unit of its rtol: the default solver's ratio, 1e-13 / 1e-11
SCALE_FLOOR = 1e-12  # smallest scale of a monomial coefficient, for one that is zero all the way down (by hand)
SEARCH_BELOW = 0.5  # a lost root is searched from half the lowest rate its goal names (targets, motor; by hand)
SEARCH_ABOVE = 2.0  # ... to twice the highest (by hand)
CYCLE_EXTENT = 1.5  # the default complete cycle stretches the chain to 1.5 x its open length (docs/design.md)
OPEN_WITHOUT_ZERO = 1.5  # an element whose phase-1 branch has no zero adds 1.5 eps_min to that length (by hand)

# re-exported for the importers of the goals from here (tests/test_design.py)
__all__ = ["CLEAN_AT", "DesignError", "DesignProblem", "concat"]


class DesignError(ChainDiffError):
    """A design that cannot run (bad targets) or left the bistable region."""


def loop_solver(solver: Solver, rtol: float) -> Solver:
    """The solver of the design loop: the scene's, with its relative tolerance raised
    to `rtol` (and atol to 1e-2 rtol mm) where it is tighter. Tolerances are traced,
    so the loop's solves and the verification's share their compilations."""
    r = max(float(solver.rtol), rtol)
    return Solver(solver.name, rtol=r, atol=max(float(solver.atol), ATOL_PER_RTOL * r), max_steps=solver.max_steps)


@functools.cache
def optimizer(name: str, learning_rate: float) -> optax.GradientTransformation:
    """The optax optimizer of a design (one object per setting)."""
    if name == "sgd":
        return optax.sgd(learning_rate)
    if name == "adabelief":
        return optax.adabelief(learning_rate)
    if name == "lbfgs":
        # without a line search (the loss assembles roots found by iteration), steps
        # scaled by the learning rate
        return optax.lbfgs(learning_rate, linesearch=None)
    return optax.adam(learning_rate)


def bernstein_to_monomial(d: int, span: float) -> np.ndarray:
    """`(d, d)` matrix M with M[k-1, m-1] the coefficient of x^m in the Bernstein
    polynomial C(d, k) (x/span)^k (1 - x/span)^(d-k), k, m = 1 .. d (each is 0 at x = 0)."""
    m = np.zeros((d, d))
    for k in range(1, d + 1):
        for p in range(k, d + 1):
            m[k - 1, p - 1] = comb(d, k) * comb(d - k, p - k) * (-1) ** (p - k) / span**p
    return m


def raise_degree(chain: Chain, stack: int, degree: int) -> Chain:
    """The chain with its polynomial laws (stack `stack`) written to `degree` with zero
    leading coefficients: the same laws."""
    coeffs = chain.laws[stack].coeffs
    have = coeffs.shape[-1] - 1
    if degree < have:
        raise DesignError(f"design.degree {degree} is below the laws' degree {have}")
    if degree == have:
        return chain
    padded = jnp.concatenate([coeffs, jnp.zeros(coeffs.shape[:-1] + (degree - have,), coeffs.dtype)], axis=-1)
    return eqx.tree_at(lambda c: c.laws[stack].coeffs, chain, padded)


class DesignProblem(eqx.Module):
    """A design: the starting chain, how its tuned laws move, and the goals of `spec`
    as batches of stage solves (module docstring). Build it with
    `DesignProblem(chain, spec, solver)`; every step and the verification take it.

    Arrays are the problem's data; the structure (which elements, how many solves of
    each kind, the spec) is static, so problems of one shape share one compiled update.

    `handoffs` are whole-cycle stages from moving handoffs (`_handoffs.handoff_stages`),
    asked as the stages from rest are, after them; `rounds` counts the rounds of
    `design.handoffs` that found them (it sets the run's step limit).
    """

    chain0: Chain
    theta0: Float[Array, "t d"]
    basis: Float[Array, "t d d"]
    extrema0: Float[Array, "4 t"]
    samples: Members
    sample_speeds: Float[Array, " s"]
    pairs: Pairs
    slots: Int[Array, "stages k"]  # pair index of each stage's k-th critical rate (-1: none)
    cascades: Cascades
    reach: Float[Array, " n"]  # where the bistability check of phase 1 ends (mm)
    rest_margin: Float[Array, ""]  # delta of the rest-state constraint (N)
    spec: DesignSpec = eqx.field(static=True)
    solver: Solver
    scene_solver: Solver
    stack: int = eqx.field(static=True)
    rows: tuple[int, ...] = eqx.field(static=True)
    tuned: tuple[int, ...] = eqx.field(static=True)
    sample_target: tuple[int, ...] = eqx.field(static=True)  # the target of each sample
    stages: tuple[CycleStage, ...] = eqx.field(static=True)
    handoffs: tuple[CycleStage, ...] = eqx.field(static=True)  # the stages from moving handoffs (the last stages)
    rounds: int = eqx.field(static=True)  # the rounds of `design.handoffs` that added them
    contraction_rest: bool = eqx.field(static=True)  # some member starts at the default contraction start
    beams: BeamLinearisation | None  # a design in geometry: the tuned beams' laws, linearised (`_geometry`)
    draws: Float[Array, "K t d"] | None  # a robust design in geometry: each drawn print's error in u (fixed)
    box: Float[Array, "2 t d"]  # the box u is kept in after every step (a design in geometry: the printer's bounds)
    parameter_names: tuple[str, ...] = eqx.field(static=True)  # what each column of u moves

    def __init__(
        self,
        chain: Chain,
        spec: DesignSpec,
        solver: Solver = Solver(),
        handoffs: tuple[CycleStage, ...] = (),
        rounds: int = 0,
    ):
        kind = CurvedBeam if spec.in_geometry else Polynomial
        found = [k for k, laws in enumerate(chain.laws) if isinstance(laws, kind)]
        if len(found) != 1:
            what = "curved-beam" if spec.in_geometry else "polynomial"
            raise DesignError(f"design tunes {what} elements: the chain has none")
        stack = found[0]
        if spec.degree is not None and not spec.in_geometry:
            chain = raise_degree(chain, stack, spec.degree)
        self.chain0, self.spec, self.stack = chain, spec, stack
        self.scene_solver, self.solver = solver, loop_solver(solver, spec.rtol)
        n = chain.n
        index = chain.law_index[stack]
        self.tuned = tuple(i - 1 for i in spec.tune)
        self.rows = tuple(index.index(i) for i in self.tuned)
        ext0 = jax.tree.map(np.asarray, chain.extrema())
        extrema0 = np.stack([ext0.eps_max, ext0.f_max, ext0.eps_min, ext0.f_min])[:, list(self.tuned)]
        self.beams, self.parameter_names, self.draws = None, (), None
        if spec.in_geometry:
            laws = [chain.laws.law(i) for i in self.tuned]
            names = {tuple(labels(law, spec.geometry)) for law in laws}
            if len(names) != 1:
                raise DesignError(
                    "vary: geometry moves elements of one layout: give every tuned beam a thickness profile "
                    "of the same length"
                )
            self.parameter_names = names.pop()
            theta0 = np.stack([parameters(law, spec.geometry) for law in laws])
            basis = np.stack([np.diag(x) for x in theta0])
        elif spec.basis == "bernstein":
            theta0 = np.asarray(chain.laws[stack].coeffs)[list(self.rows), 1:]
            d = theta0.shape[1]
            span = spec.constraints.working_range * extrema0[2]
            basis = np.stack([f * bernstein_to_monomial(d, x) for f, x in zip(extrema0[1], span)])
        else:
            theta0 = np.asarray(chain.laws[stack].coeffs)[list(self.rows), 1:]
            # Scale of each coefficient: its own size, or for a zero (padded)
            # coefficient the size of the one below divided by eps_min, so that every
            # term of F changes by a comparable force for a unit change of u.
            scale = np.abs(theta0).copy()
            for k in range(1, scale.shape[1]):
                scale[:, k] = np.where(scale[:, k] > 0, scale[:, k], scale[:, k - 1] / extrema0[2])
            basis = np.stack([np.diag(s) for s in np.maximum(scale, SCALE_FLOOR)])
        self.theta0, self.basis, self.extrema0 = (jnp.asarray(x) for x in (theta0, basis, extrema0))
        self.box = jnp.asarray(_box(theta0, self.parameter_names, spec))
        if spec.in_geometry:
            robust = spec.robust
            if robust is not None:  # the drawn prints' errors, constants of the run
                errors = dimension_errors(robust, self.parameter_names, theta0, robust.samples, robust.seed)
                self.draws = jnp.asarray(errors)
            self.beams = self._linearisation(jnp.zeros_like(self.theta0))
        self.samples, self.sample_speeds, self.sample_target = self._samples(chain, spec)
        if handoffs and not spec.cycles:
            raise DesignError("stages from moving handoffs belong to a whole-cycle goal (cycles: all)")
        stages = cycle_stages(chain, spec) + list(handoffs) if spec.cycles else []
        self.stages, self.handoffs, self.rounds = tuple(stages), tuple(handoffs), int(rounds)
        self.pairs, self.slots = self._pairs(chain, spec, stages)
        self.cascades = cascades(stages, n)
        defaults = np.concatenate([np.asarray(self.samples.default), np.asarray(self.pairs.members.default)])
        directions = np.concatenate([np.asarray(self.samples.direction), np.asarray(self.pairs.members.direction)])
        self.contraction_rest = bool(np.any(defaults & (directions < 0)))
        self.reach = jnp.asarray(_reach(chain, spec))
        self.rest_margin = jnp.asarray(rest_margin(chain, spec))

    # -- structure ----------------------------------------------------------------

    def _samples(self, chain: Chain, spec: DesignSpec):
        """Target margins: `spec.samples` speeds over each target interval (widened by
        the motor error of a robust design), on each drawn chain of a robust design."""
        robust = spec.robust
        widen = 0.0 if robust is None else robust.motor
        rows, speeds, owner = [], [], []
        for k, t in enumerate(spec.targets):
            init = None if t.initial is None else np.asarray(t.initial)
            mask = stage_candidates(start_phases(chain, t.direction, init), t.direction)
            if not mask[t.element - 1]:
                raise DesignError(f"target {t.describe()}: element {t.element} cannot snap from that start")
            for s in sample_rates(t, spec.samples, widen):
                rows.append((t.direction, t.initial, mask, t.element - 1))
                speeds.append(s)
                owner.append(k)
        members = Members.of(rows, chain.n)
        speeds = jnp.asarray(np.asarray(speeds, float).reshape(-1))
        if robust is not None and rows:
            # fixed draws (constants of the loss): every sample on every drawn chain
            if robust.in_mm:  # the index of each drawn print (`draws`, `BeamLinearisation.drawn_at`)
                draws = jnp.arange(robust.samples)
            else:
                draws = jnp.asarray(fabrication_errors(robust, chain.n, robust.samples, robust.seed))
            m, d = len(rows), draws.shape[0]
            members = jax.tree.map(lambda x: jnp.repeat(x, d, axis=0), members)
            tiled = jnp.tile(draws, (m,) + (1,) * (draws.ndim - 1))
            members = eqx.tree_at(lambda m: m.delta, members, tiled, is_leaf=lambda x: x is None)
            speeds, owner = jnp.repeat(speeds, d), list(np.repeat(owner, d))
        return members, speeds, tuple(int(k) for k in owner)

    def _pairs(self, chain: Chain, spec: DesignSpec, stages: list[CycleStage]):
        n = chain.n
        rows, b, gap, search, stage, stage_mask, labels = [], [], [], [], [], [], []
        keyed: dict = {}
        for k, t in enumerate(spec.targets):
            keyed.setdefault(t.stage_key, []).append(k)
        for (direction, initial), ids in keyed.items():
            targets = sorted((spec.targets[k] for k in ids), key=lambda t: t.rates[0])
            lo_all = min(t.rates[0] for t in targets)
            hi_all = max(t.rates[1] for t in targets)
            init = None if initial is None else np.asarray(initial)
            mask = stage_candidates(start_phases(chain, direction, init), direction)
            for t1, t2 in zip(targets, targets[1:]):
                if t1.element != t2.element and t1.rates[1] < t2.rates[0]:
                    a, bb = t1.element - 1, t2.element - 1
                    rows.append((direction, initial, pair_mask(n, a, bb), a))
                    b.append(bb)
                    gap.append((t1.rates[1], t2.rates[0]))
                    search.append((SEARCH_BELOW * lo_all, SEARCH_ABOVE * hi_all))
                    stage.append(-1)
                    stage_mask.append(mask)
                    labels.append(f"critical_{Direction(direction).short}_{t1.element}_{t2.element}")
        lo, hi = spec.motor
        width = max(len(s.candidates) - 1 for s in stages) if stages else 1
        slots = np.full((len(stages), width), -1, int)
        for s, st in enumerate(stages):
            mask = np.zeros(n, bool)
            mask[list(st.candidates)] = True
            for k, (a, bb) in enumerate(zip(st.candidates, st.candidates[1:])):
                slots[s, k] = len(rows)
                rows.append((st.direction, st.initial, pair_mask(n, a, bb), a))
                b.append(bb)
                gap.append((np.nan, np.nan))
                search.append((SEARCH_BELOW * lo, SEARCH_ABOVE * hi))
                stage.append(s)
                stage_mask.append(mask)
                kind = "cycle" if s < len(stages) - len(self.handoffs) else "handoff"  # from rest / a moving handoff
                labels.append(f"{kind}_{st.state}_{Direction(st.direction).short}_{a + 1}_{bb + 1}")
        # one label per pair: a label shared by two pairs gets the pair's number
        count: dict[str, int] = {}
        for x in labels:
            count[x] = count.get(x, 0) + 1
        labels = [f"{x}_{k}" if count[x] > 1 else x for k, x in enumerate(labels)]
        pairs = Pairs(
            Members.of(rows, n),
            jnp.asarray(b, int).reshape(-1),
            jnp.asarray(np.reshape(gap, (-1, 2)), float),
            jnp.asarray(np.reshape(search, (-1, 2)), float),
            jnp.asarray(stage, int).reshape(-1),
            jnp.asarray(np.reshape(stage_mask, (-1, n)), bool),
            tuple(labels),
        )
        return pairs, jnp.asarray(slots)

    # -- parametrisation ----------------------------------------------------------

    @property
    def optimizer(self) -> optax.GradientTransformation:
        """The optax optimizer of `spec` (the same object for the same settings)."""
        return optimizer(self.spec.optimizer, self.spec.learning_rate)

    def _linearisation(self, u) -> BeamLinearisation:
        stack = self.chain0.laws[self.stack]
        lin, ok = linearise(stack, self.rows, self.theta0, u, self.spec.geometry, self.draws)
        ok = np.asarray(ok).reshape(-1, len(self.rows))
        shifts = np.zeros((1, *self.theta0.shape)) if self.draws is None else np.concatenate([0 * u[None], self.draws])
        for draw, k in zip(*np.nonzero(~ok)):
            p = np.asarray(self.theta0[k] * (1 + u[k] + shifts[draw, k]))
            dims = ", ".join(f"{name} {x:.4g}" for name, x in zip(self.parameter_names, p))
            what = f"its drawn print {draw} (design.robust)" if draw else "its beam"
            raise DesignError(
                f"element {self.tuned[k] + 1}: the rod model could not follow {what} over the stroke at {dims} mm "
                "(the design moved it out of the geometries it can follow; bound it, or start elsewhere)"
            )
        return lin

    def u_of(self, chain: Chain) -> Float[Array, "t d"]:
        """The parameters u of `chain`'s tuned beams, read off their dimensions
        (p = p0 (1 + u); traceable: a law linearised in u carries its dimensions
        linearised, exactly)."""
        r = jnp.asarray(self.rows)
        geometry = jax.tree.map(lambda x: x[r], chain.laws[self.stack].geometry)
        return parameter_array(geometry, self.spec.geometry) / self.theta0 - 1

    def linearised(self, u) -> DesignProblem:
        """The problem with its tuned beams' laws linearised at `u` (`_geometry`): the
        step taken from u sees the beams' own laws and derivatives there. The problem
        itself for a design of polynomial laws, whose laws are linear in u."""
        if self.beams is None:
            return self
        return eqx.tree_at(lambda p: p.beams, self, self._linearisation(jnp.asarray(u, self.theta0.dtype)))

    def chain_of(self, u: Float[Array, "t d"]) -> Chain:
        """The chain at parameters `u` (differentiable; in geometry, the beams'
        laws linearised where `linearised` last put them: exact there)."""
        if self.beams is not None:
            return with_tuned(self.chain0, self.stack, self.rows, self.beams.at(u))
        theta = self.theta0 + jnp.einsum("tk,tkm->tm", u, self.basis)
        coeffs = self.chain0.laws[self.stack].coeffs.at[jnp.asarray(self.rows), 1:].set(theta)
        return eqx.tree_at(lambda c: c.laws[self.stack].coeffs, self.chain0, coeffs)

    @property
    def shape(self) -> tuple[int, int]:
        """The shape of the parameters u: (tuned elements, coefficients each)."""
        return tuple(self.theta0.shape)


PRINT_INSIDE = 1.02  # a design in geometry keeps its dimensions 2 % inside the printer's bounds (by hand)


def _box(theta0: np.ndarray, names: tuple[str, ...], spec: DesignSpec) -> np.ndarray:
    """`(2, t, d)`: the lower and upper bounds of u, which every step projects u onto.
    Unbounded for a design of laws; in geometry, p = p0 (1 + u) kept `PRINT_INSIDE`
    inside the printer's bounds (`Printer`): thickness values above min_thickness, span
    and width below max_span and max_width, and every dimension positive."""
    lower, upper = np.full_like(theta0, -np.inf), np.full_like(theta0, np.inf)
    if spec.in_geometry:
        pr = spec.printer
        lower[:] = -0.9  # no dimension below a tenth of where it started
        for k, name in enumerate(names):
            key = name.split("[")[0]
            if key == "thickness":
                lower[:, k] = np.maximum(lower[:, k], PRINT_INSIDE * pr.min_thickness / theta0[:, k] - 1)
            bound = {"span": pr.max_span, "width": pr.max_width}.get(key, np.inf)
            upper[:, k] = bound / (PRINT_INSIDE * theta0[:, k]) - 1
    return np.stack([lower, upper])


REST_FRACTION = 0.05  # delta of the rest-state constraint: 5 % of the starting chain's smallest f_max (by hand)


def rest_margin(chain: Chain, spec: DesignSpec) -> float:
    """delta (N) of the rest-state constraint (`Constraints.rest_states`):
    `constraints.rest_margin`, or `REST_FRACTION` of the smallest f_max of `chain`."""
    given = spec.constraints.rest_margin
    return float(given) if given is not None else REST_FRACTION * float(np.min(np.asarray(chain.extrema().f_max)))


def _reach(chain: Chain, spec: DesignSpec) -> np.ndarray:
    """Where the phase-1 bistability check ends, per element (mm): `constraints.reach`,
    or the length of the whole chain at the end of the default complete cycle (1.5 times
    its zero-force open length) plus every other element's compression margin, and at
    least `working_range` eps_min."""
    c = spec.constraints
    ext = jax.tree.map(np.asarray, chain.extrema())
    if c.reach is not None:
        return np.full(chain.n, c.reach)
    rest = np.asarray(chain.rest_phase1())
    open_length = float(np.sum(np.where(np.isfinite(rest), rest, OPEN_WITHOUT_ZERO * ext.eps_min)))
    squeeze = (2.0 if c.compression is None else c.compression) * ext.eps_max
    total = CYCLE_EXTENT * open_length + (np.sum(squeeze) - squeeze)
    return np.maximum(total, c.working_range * ext.eps_min)
