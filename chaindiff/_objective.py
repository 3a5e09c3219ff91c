"""The design loss: how far a chain is from its targets, differentiable in the tuned
polynomial coefficients through the diffrax solves.

Parameters u, one row of d numbers per tuned element (a_0 = F(0) stays):

- basis "monomial": the relative change of each coefficient a_1 ... a_d,
  theta = theta_0 + scale * u with scale = |theta_0| (or a floor);
- basis "bernstein": the change of the law's Bernstein coefficients b_1 ... b_d on
  [0, X], X = working_range x eps_min, in units of its f_max:
  F(x) = F_0(x) + f_max sum_k u_k C(d, k) (x/X)^k (1 - x/X)^(d-k). A unit of u moves the
  force by at most f_max anywhere on [0, X], whatever the degree.

Either way Adam sees well-scaled variables.

Terms (each a sum of squared hinges, zero when satisfied):

- target margins: at sample rates covering each target interval, the stage is solved
  to its first crossing and m = min over rivals of d_rival - d_target (normalised
  distances to threshold) must reach the margin `delta`; m > 0 iff the target wins.
  A robust design (`design.robust`) asks it of `robust.samples` chains drawn with
  fabrication error (fixed draws, so the loss is deterministic), over each interval
  widened by the motor error (see `_robust`).
- critical rates "where they help": between two targets of one stage whose intervals
  leave a gap [h, l], the critical rate of the pair (differentiable, implicit
  function theorem) is pulled into the middle half of the gap.
- cascades (whole-cycle goals): a stage only counts if its winner snaps alone. The
  stage is solved on, at a few rates inside each winner's interval, until the winner
  has entered its new phase (as a plan's stage runs), and every other element must
  then still be `CLEAN_MARGIN` inside its own phase: the snap of one element can drag
  a neighbour across its threshold, which the first crossing alone does not see.
- constraints: bistability (positive stiffness on phase 0 and phase 1 over the
  working range), ordered variability, extrema drift, printable bounds, intermediate
  (in)stability by the K_eq criterion of each law's tri-linear approximation, and a
  small L2 regulariser on u.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from math import comb
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._chain import Chain
from ._laws import Polynomial
from ._plan import complete_stage
from ._robust import fabrication_errors, perturbed
from ._simulate import region_distances
from ._solver import Solver
from ._stage import first_crossing
from ._start import stage_candidates, start_phases, start_state
from ._targets import DesignSpec, sample_rates

GRID = 48  # points per branch for the stiffness constraints
MARGIN_SCALE = 0.01  # a margin shortfall of 1 % of a spinodal width costs 1
RATE_SCALE = 0.01  # a critical rate 1 % off the middle of its gap costs 1
CYCLE_SAFETY = 1.5  # whole-cycle goals ask rest-start intervals for 1.5 min_interval:
# the atlas's stages start from moving handoffs, whose intervals differ
CLEAN_MARGIN = 0.02  # whole-cycle stages: once the winner has entered its new phase,
# every other element must still be 2 % of its spinodal width inside its own phase
CLEAN_AT = (0.3, 0.5, 0.7)  # where that is asked: fractions (in log |v|) of each
# winner's interval, around its middle, where a plan's rate is chosen
CLEAN_CAP = 0.1  # shortfalls count up to this: beyond it the neighbour has snapped
# through, and its end position says little about how to stop it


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
        raise ValueError(f"design.degree {degree} is below the laws' degree {have}")
    if degree == have:
        return chain
    padded = jnp.concatenate([coeffs, jnp.zeros(coeffs.shape[:-1] + (degree - have,), coeffs.dtype)], axis=-1)
    return eqx.tree_at(lambda c: c.laws[stack].coeffs, chain, padded)


@dataclass(frozen=True)
class Group:
    """Targets sharing one stage (direction and start)."""

    direction: int
    initial: tuple[float, ...] | None
    targets: tuple[int, ...]  # indices into spec.targets
    mask: tuple[bool, ...]  # the stage's candidates


class CycleStage(NamedTuple):
    """A whole-cycle goal's stage: from rest in binary `state` ("0101", element 1
    first), in `direction`, with its `candidates` (0-based, in index order)."""

    direction: int
    initial: tuple[float, ...]
    candidates: tuple[int, ...]
    state: str


@dataclass(frozen=True)
class Pair:
    """A critical rate to place, between candidates `a` and `b` (0-based) of the stage
    of `direction` from `initial`: in the gap between two targets' intervals (`gap`),
    or, for a whole-cycle goal, as the k-th of the stage `stage` (`gap` None).
    `search` is the speed range where its bracket is looked for."""

    direction: int
    initial: tuple[float, ...] | None
    a: int
    b: int
    gap: tuple[float, float] | None
    search: tuple[float, float]
    stage: int = -1
    label: str = ""


class Problem:
    """A design problem: the starting chain, the spec, and the loss built from them."""

    def __init__(self, chain: Chain, spec: DesignSpec, solver: Solver):
        poly = [k for k, laws in enumerate(chain.laws) if isinstance(laws, Polynomial)]
        if len(poly) != 1:
            raise ValueError("design tunes polynomial elements: the chain has none")
        self.stack = poly[0]
        if spec.degree is not None:
            chain = raise_degree(chain, self.stack, spec.degree)
        self.chain0, self.spec, self.solver = chain, spec, solver
        index = chain.law_index[self.stack]
        self.tuned = tuple(i - 1 for i in spec.tune)
        self.rows = np.asarray([index.index(i) for i in self.tuned])
        coeffs = np.asarray(chain.laws[self.stack].coeffs)
        self.theta0 = coeffs[self.rows, 1:]
        ext0 = jax.tree.map(np.asarray, chain.extrema())
        self.extrema0 = np.stack([ext0.eps_max, ext0.f_max, ext0.eps_min, ext0.f_min])[:, list(self.tuned)]
        # theta = theta0 + u @ basis, one (d, d) basis per tuned element
        if spec.basis == "bernstein":
            d = self.theta0.shape[1]
            span = spec.constraints.working_range * self.extrema0[2]
            self.basis = np.stack([f * bernstein_to_monomial(d, x) for f, x in zip(self.extrema0[1], span)])
        else:
            # Scale of each coefficient: its own size, or for a zero (padded)
            # coefficient the size of the one below divided by eps_min, so that every
            # term of F changes by a comparable force for a unit change of u.
            scale = np.abs(self.theta0).copy()
            for k in range(1, scale.shape[1]):
                scale[:, k] = np.where(scale[:, k] > 0, scale[:, k], scale[:, k - 1] / self.extrema0[2])
            self.basis = np.stack([np.diag(s) for s in np.maximum(scale, 1e-12)])
        self.groups, self.pairs = self._stages()
        self.delta = spec.margin
        robust = spec.robust
        widen = 0.0 if robust is None else robust.motor
        self.fabrication = None
        if robust is not None:
            # fixed draws (a constant of the compiled loss), vmapped on one device
            self.fabrication = jnp.asarray(fabrication_errors(robust, chain.n, robust.samples, robust.seed))
        self.rates = [
            np.concatenate([sample_rates(spec.targets[t], spec.samples, widen) for t in g.targets]) for g in self.groups
        ]
        self.owner = [
            np.concatenate([[spec.targets[t].element - 1] * spec.samples for t in g.targets]) for g in self.groups
        ]

    # -- structure ------------------------------------------------------------------

    def _stages(self):
        keyed: dict = {}
        for k, t in enumerate(self.spec.targets):
            keyed.setdefault(t.stage_key, []).append(k)
        groups, pairs = [], []
        for (direction, initial), ids in keyed.items():
            init = None if initial is None else np.asarray(initial)
            phases = start_phases(self.chain0, direction, init)
            mask = stage_candidates(phases, direction)
            for k in ids:
                if not mask[self.spec.targets[k].element - 1]:
                    t = self.spec.targets[k]
                    raise ValueError(f"target {t.describe()}: element {t.element} cannot snap from that start")
            groups.append(Group(direction, initial, tuple(ids), tuple(bool(x) for x in mask)))
            order = sorted(ids, key=lambda k: self.spec.targets[k].rates[0])
            lo_all = min(self.spec.targets[k].rates[0] for k in ids)
            hi_all = max(self.spec.targets[k].rates[1] for k in ids)
            for k1, k2 in zip(order, order[1:]):
                t1, t2 = self.spec.targets[k1], self.spec.targets[k2]
                if t1.element != t2.element and t1.rates[1] < t2.rates[0]:
                    label = f"critical_{'ext' if direction > 0 else 'con'}_{t1.element}_{t2.element}"
                    pairs.append(
                        Pair(
                            direction,
                            initial,
                            t1.element - 1,
                            t2.element - 1,
                            (t1.rates[1], t2.rates[0]),
                            (0.5 * lo_all, 2.0 * hi_all),
                            label=label,
                        )
                    )
        self.cycle_stages = []
        if self.spec.cycles:
            pairs += self._cycle_pairs()
        # cascade samples (stage, position of the winner among its candidates, where)
        self.clean = [
            (s, k, f)
            for s, stage in enumerate(self.cycle_stages)
            for k in range(len(stage.candidates))
            for f in CLEAN_AT
        ]
        # one loss term per pair: a label shared by two pairs (the same elements in two
        # stages, or twice in one) gets the pair's number
        seen: dict[str, int] = {}
        for p in pairs:
            seen[p.label] = seen.get(p.label, 0) + 1
        pairs = [
            dataclasses.replace(p, label=f"{p.label}_{k}") if seen[p.label] > 1 else p for k, p in enumerate(pairs)
        ]
        return groups, pairs

    def _cycle_pairs(self):
        """Whole-cycle goal: from rest in every binary state, the candidates must win in
        order of their index along |v|, each over at least `min_interval` of the motor
        range. One pair per consecutive candidates of each such stage."""
        import itertools

        n = self.chain0.n
        rest = np.asarray(self.chain0.rest_phase1())
        lo, hi = self.spec.motor
        pairs = []
        for bits in itertools.product((0, 1), repeat=n):
            for direction, want in ((+1, 0), (-1, 1)):
                cands = [i for i in range(n) if bits[i] == want]
                if len(cands) < 2:
                    continue
                initial = tuple(float(rest[i]) if bits[i] else 0.0 for i in range(n))
                stage = len(self.cycle_stages)
                self.cycle_stages.append(CycleStage(direction, initial, tuple(cands), "".join(map(str, bits))))
                for a, b in zip(cands, cands[1:]):
                    label = f"cycle_{''.join(map(str, bits))}_{'ext' if direction > 0 else 'con'}_{a + 1}_{b + 1}"
                    pairs.append(Pair(direction, initial, a, b, None, (0.5 * lo, 2.0 * hi), stage, label))
        return pairs

    def chain_of(self, u: Float[Array, "t d"]) -> Chain:
        theta = self.theta0 + jnp.einsum("tk,tkm->tm", u, self.basis)
        laws = self.chain0.laws[self.stack]
        coeffs = laws.coeffs.at[self.rows, 1:].set(theta)
        return eqx.tree_at(lambda c: c.laws[self.stack].coeffs, self.chain0, coeffs)

    def start(self, chain: Chain, group: Group):
        init = None if group.initial is None else jnp.asarray(group.initial)
        return start_state(chain, group.direction, init)

    # -- loss -----------------------------------------------------------------------

    def margins(self, chain: Chain) -> list[Float[Array, "m ..."]]:
        """Target margins at every sample rate, per group: shape (m,), or (m, samples)
        for a robust design (one column per drawn chain)."""
        if self.fabrication is None:
            return self._margins(chain)
        drawn = jax.vmap(lambda delta: self._margins(perturbed(chain, delta)))(self.fabrication)
        return [m.T for m in drawn]

    def _margins(self, chain: Chain) -> list[Float[Array, " m"]]:
        out = []
        extrema = chain.extrema()
        for g, rates, owner in zip(self.groups, self.rates, self.owner):
            y0 = self.start(chain, g)
            mask = jnp.asarray(g.mask)

            def one(speed, j, y0=y0, mask=mask, g=g):
                c = first_crossing(chain, y0, g.direction * speed, mask, g.direction, self.solver, extrema)
                d = c.distances
                rival = jnp.min(jnp.where(jnp.arange(chain.n) == j, jnp.inf, d))
                return jnp.where(c.ok, rival - d[j], -1.0)

            out.append(jax.vmap(one)(jnp.asarray(rates), jnp.asarray(owner)))
        return out

    def constraint_terms(self, chain: Chain, u) -> dict[str, Float[Array, ""]]:
        c = self.spec.constraints
        ext = chain.extrema()
        terms = {"regularization": c.regularization * jnp.sum(u**2)}
        tuned = jnp.asarray(self.tuned)
        if c.bistable:
            laws = chain.laws[self.stack]
            pen = 0.0
            for r, i in zip(self.rows, self.tuned):
                law = jax.tree.map(lambda x, r=r: x[r], laws)
                x0 = jnp.linspace(0.0, 0.9, GRID) * ext.eps_max[i]
                x1 = ext.eps_min[i] * jnp.linspace(1.1, c.working_range, GRID)
                k = jnp.concatenate([law.stiffness(x0), law.stiffness(x1)])
                pen = pen + jnp.sum(jax.nn.relu(c.stiffness_floor - k) ** 2) / c.stiffness_floor**2
                # keep both extrema well defined: F'' < 0 at eps_max, > 0 at eps_min
                pen = pen + jax.nn.relu(law.curvature(ext.eps_max[i]) + 1e-3) ** 2 * 1e4
                pen = pen + jax.nn.relu(1e-3 - law.curvature(ext.eps_min[i])) ** 2 * 1e4
            terms["bistable"] = pen
        if c.ordered and chain.n > 1:
            gap = 0.005 * jnp.mean(ext.f_max)
            terms["ordered"] = (
                jnp.sum(jax.nn.relu(ext.f_max[:-1] - ext.f_max[1:] + gap) ** 2)
                + jnp.sum(jax.nn.relu(ext.f_min[1:] - ext.f_min[:-1] + gap) ** 2)
            ) / gap**2
        if c.extrema_tolerance is not None:
            now = jnp.stack([ext.eps_max, ext.f_max, ext.eps_min, ext.f_min])[:, tuned]
            drift = jnp.abs(now / self.extrema0 - 1)
            tol = 0.9 * c.extrema_tolerance  # a little inside, so that the verified drift is within
            terms["extrema"] = 100.0 * jnp.sum(jax.nn.relu(drift - tol) ** 2) / tol**2
        if c.f_max_bounds is not None:
            lo, hi = c.f_max_bounds
            terms["f_max_bounds"] = (
                jnp.sum(jax.nn.relu(ext.f_max[tuned] - hi) ** 2 + jax.nn.relu(lo - ext.f_max[tuned]) ** 2) * 1e2
            )
        if c.eps_min_max is not None:
            terms["eps_min_bound"] = jnp.sum(jax.nn.relu(ext.eps_min[tuned] - c.eps_min_max) ** 2) * 1e2
        if c.intermediates is not None:
            terms["intermediates"] = self._intermediates(ext, c.intermediates)
        return terms

    def _intermediates(self, ext, kind: str):
        """K_eq criterion on the tri-linear approximation: element j in "s" (slope
        k_s,j) with the others on phase 0 or 1 (slope f_max/eps_max): stable iff
        sum_{i != j} 1/k_i < 1/|k_s,j|."""
        k = ext.f_max / ext.eps_max
        ks = jnp.abs((ext.f_min - ext.f_max) / (ext.eps_min - ext.eps_max))
        others = jnp.sum(1.0 / k) - 1.0 / k
        x = others * ks  # < 1: stable intermediate
        if kind == "stable":
            return 10.0 * jnp.sum(jax.nn.relu(x - 0.9) ** 2)
        return 10.0 * jnp.sum(jax.nn.relu(1.1 - x) ** 2)

    def rest_terms(self, u):
        """Every term but the critical rates: target margins and constraints."""
        chain = self.chain_of(u)
        terms = {}
        margins = self.margins(chain)
        if margins:
            m = jnp.concatenate(margins)
            terms["targets"] = jnp.mean(jax.nn.relu(self.delta - m) ** 2) / MARGIN_SCALE**2
        terms.update(self.constraint_terms(chain, u))
        return terms, margins

    def rest_loss(self, u):
        terms, margins = self.rest_terms(u)
        return sum(terms.values()), (terms, margins)

    def critical_terms(self, pairs, roots) -> dict:
        """The critical-rate terms, as functions of the roots (|v|, mm/s) of `pairs`."""
        terms = {}
        stages: dict[int, list] = {}
        for pair, v in zip(pairs, roots):
            if pair.gap is None:
                stages.setdefault(pair.stage, []).append((pair, v))
                continue
            lower, upper = pair.gap
            center, quarter = 0.5 * (lower + upper), 0.25 * (upper - lower)
            terms[pair.label] = jax.nn.relu(jnp.abs(v - center) - quarter) ** 2 / (RATE_SCALE * center) ** 2
        if self.cycle_stages:
            terms["cycles"] = self._cycle_gaps(stages)
        return terms

    def clean_speeds(self, stages) -> tuple[np.ndarray, np.ndarray]:
        """Speeds |v| (mm/s) of the cascade samples (`self.clean`) and which are used:
        the `CLEAN_AT` fractions (log |v|) of each winner's interval (`stage_edges` of
        `stages`). Stages without all their critical rates, and empty intervals, are
        not sampled."""
        lo, hi = self.spec.motor
        edges = self.stage_edges(stages)
        speeds = np.full(len(self.clean), np.sqrt(lo * hi))
        use = np.zeros(len(self.clean), bool)
        for i, (s, k, f) in enumerate(self.clean):
            e = edges.get(s, [])
            if len(e) != len(self.cycle_stages[s].candidates) + 1:
                continue
            a, b = e[k], e[k + 1]
            if b > a:
                speeds[i], use[i] = a * (b / a) ** f, True
        return speeds, use

    def clean_margins(self, chain: Chain, speeds) -> Float[Array, " samples"]:
        """At each cascade sample: the stage from rest, at |v| = `speeds[i]`, run until
        its winner has entered its new phase; the smallest normalised distance of any
        other element to the edge of its own phase then (-1 where the solve failed)."""
        extrema = chain.extrema()
        out = jnp.zeros(len(self.clean))
        for direction in (+1, -1):
            idx = [i for i, (s, _, _) in enumerate(self.clean) if self.cycle_stages[s].direction == direction]
            if not idx:
                continue
            samples = [(self.cycle_stages[self.clean[i][0]], self.clean[i][1]) for i in idx]
            starts = {st: start_state(chain, direction, jnp.asarray(st.initial)) for st, _ in samples}
            y0 = jnp.stack([starts[st] for st, _ in samples])
            winner = jnp.asarray([st.candidates[k] for st, k in samples])
            phase = jnp.asarray([[2 * int(b) for b in st.state] for st, _ in samples])  # codes 0 / 2

            def one(y, speed, w, ph, direction=direction):
                _, y_end, ok, _ = complete_stage(chain, y, direction * speed, w, direction, self.solver)
                d = region_distances(chain.phase_coordinates(y_end), ph, extrema)
                return jnp.where(ok, jnp.min(jnp.where(jnp.arange(chain.n) == w, jnp.inf, d)), -1.0)

            out = out.at[jnp.asarray(idx)].set(jax.vmap(one)(y0, jnp.asarray(speeds)[jnp.asarray(idx)], winner, phase))
        return out

    def clean_term(self, u, speeds, use):
        """The cascade term: squared shortfalls of the used samples' margins below
        `CLEAN_MARGIN` (at most `CLEAN_CAP`), in units of `MARGIN_SCALE`, averaged over
        the samples of each interval and summed over intervals; and the margins."""
        m = self.clean_margins(self.chain_of(u), speeds)
        short = jnp.where(jnp.asarray(use), jnp.clip(CLEAN_MARGIN - m, 0.0, CLEAN_CAP), 0.0)
        return jnp.sum(short**2) / MARGIN_SCALE**2 / len(CLEAN_AT), m

    def stage_edges(self, stages) -> dict[int, list]:
        """Edges (mm/s) of the winning intervals of each whole-cycle stage in `stages`
        (stage -> [(pair, critical rate |v|)]): the motor's low edge, the critical
        rates in candidate order, the motor's high edge; only the critical rates where
        some are missing."""
        lo, hi = self.spec.motor
        out = {}
        for s, found in stages.items():
            v = [r for _, r in sorted(found, key=lambda pr: pr[0].a)]
            out[s] = [lo] + v + [hi] if len(found) == len(self.cycle_stages[s].candidates) - 1 else v
        return out

    def cycle_gaps(self, stages) -> list:
        """Winning-interval widths (mm/s) of every whole-cycle stage in `stages`
        (between consecutive `stage_edges`)."""
        return [e[k + 1] - e[k] for e in self.stage_edges(stages).values() for k in range(len(e) - 1)]

    def _cycle_gaps(self, stages):
        w = max(self.spec.min_interval, 1e-3)
        gaps = self.cycle_gaps(stages)
        if not gaps:
            return jnp.asarray(0.0)
        return sum(jax.nn.relu(CYCLE_SAFETY * w - g) ** 2 for g in gaps) / w**2
