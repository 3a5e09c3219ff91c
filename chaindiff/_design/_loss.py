"""The design loss: how far a chain is from its goals.

Every term is a sum of squared hinges, zero when satisfied:

- `targets`: at sample rates covering each target interval, the stage is solved to
  its first crossing and the margin m = min over rivals of d_rival - d_target
  (normalised distances to threshold; m > 0 iff the target wins) must reach the
  margin asked (`design.margin`); a failed solve counts as m = -1. A robust design
  asks it of every drawn chain.
- critical rates: between two targets of a stage that leave a gap [h, l], the
  critical rate of the pair is pulled into the middle half of the gap (one term per
  pair, named by the pair); for a whole-cycle goal (`cycles`), from rest in every
  binary state the candidates must win in order of their index along |v|, each over
  at least 1.5 `min_interval` of the motor range (the atlas's stages start from moving
  handoffs, whose intervals differ).
- `cycle_anchors`, `cycle_squeezed`: a whole-cycle pair without a root in range asks
  its first candidate to win at the motor's low edge and its second at the high edge;
  a pair whose margin jumps across zero (a third candidate snaps first where the two
  would trade) asks the second to win the whole stage at the jump.
- `cycle_cascades`: each winner must snap alone. At `CLEAN_AT` fractions of each
  winner's interval the stage is solved on until the winner has entered its new
  phase, as a plan's stage runs, and every other element must then still be
  `CLEAN_MARGIN` inside its own phase. Shortfalls count up to `CLEAN_CAP`: beyond
  that the neighbour has snapped through, and its end position is no guide. Only from
  the first step at which the whole-cycle intervals are as wide as asked.
- constraints: bistability wherever a chain takes the element (`Constraints`),
  ordered variability, extrema drift, printable bounds, intermediate (in)stability
  by the K_eq criterion of each law's tri-linear approximation, and a small L2
  regulariser on u.

The solves are the expensive part, and they are differentiated in forward mode: one
batched solve carries a tangent for every parameter (`margins_and_tangents`). The
rest of the loss is cheap arithmetic of what the solves observe (`Observed`) and of u,
differentiated in reverse mode and chained with those tangents by the step.
"""

from __future__ import annotations

from typing import NamedTuple

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from .._alone import FAILED_MARGIN, alone_margin  # a failed solve's margin: a constant, no gradient
from .._chain import Chain
from .._stage import stage_margin
from ._geometry import with_tuned
from ._goals import CLEAN_AT, Members
from ._problem import DesignProblem
from ._robust import perturbed, perturbed_extrema

GRID = 48  # points per branch for the stiffness constraints
MARGIN_SCALE = 0.01  # a margin shortfall of 1 % of a spinodal width costs 1
RATE_SCALE = 0.01  # a critical rate 1 % off the middle of its gap costs 1
CYCLE_SAFETY = 1.5  # whole-cycle goals ask rest-start intervals for 1.5 min_interval
CLEAN_MARGIN = 0.02  # whole-cycle stages: once the winner has entered its new phase,
# every other element must still be 2 % of its spinodal width inside its own phase
CLEAN_CAP = 0.1  # cascade shortfalls count up to this
MIDDLE_HALF = 0.25  # a critical rate is pulled into the middle half of its gap: a quarter of its width each side
INTERVAL_FLOOR = 1e-3  # mm/s: the cycles term's scale where min_interval is 0, not to divide by 0 (by hand)
INTERVAL_GOAL = 1.1  # whole-cycle intervals count as met (stop rule; cascade term on) at 1.1 min_interval (by hand)
CLEAN_GOAL = 0.5  # the stop rule asks the worst used cascade margin for half of CLEAN_MARGIN (by hand)
PHASE0_END = 0.9  # phase 0 checked up to 0.9 eps_max, short of it, where F' = 0 (docs/design.md; by hand)
PHASE1_START = 1.1  # phase 1 checked from 1.1 eps_min, past it, where F' = 0 (docs/design.md; by hand)
CURVATURE_MARGIN = 1e-3  # N/mm^2: F'' at least this far from 0 at each extremum, so that it stays one (by hand)
CURVATURE_WEIGHT = 1e4  # weight of the curvature hinges (by hand)
ORDER_GAP = 0.005  # ordered extrema: consecutive f_max, f_min at least 0.5 % of the mean f_max apart (by hand)
EXTREMA_INSIDE = 0.9  # drift asked within 0.9 extrema_tolerance, so that the verified drift is within (by hand)
EXTREMA_WEIGHT = 100.0  # weight of the extrema drift term (by hand)
BOUNDS_WEIGHT = 1e2  # weight of the printable bounds terms, per N^2 or mm^2 (by hand)
STABLE_BELOW = 0.9  # a stable intermediate asks the K_eq ratio (< 1: stable) 10 % below 1 (by hand)
UNSTABLE_ABOVE = 1.1  # an unstable one asks it 10 % above 1 (by hand)
INTERMEDIATE_WEIGHT = 10.0  # weight of the intermediates term (by hand)
COMPRESSION_MARGIN = 1.5  # phase 0 is checked down to where 1.5 times the smallest f_min compresses it (by hand)
LEAST_COMPRESSION = 2.0  # ... and at least 2 eps_max below zero (the range checked before the force rule)
STIFFENING = 0.8  # in compression the stiffness stays at least 0.8 of its value at zero (by hand)
REST_INSIDE = 1.5  # the rest-state hinge asks f_max >= 1.5 delta and f_min <= -1.5 delta; the goal is delta
REST_WEIGHT = 10.0  # weight of the rest-state term, per delta^2 (by hand)
STRAIN_INSIDE = 0.95  # the largest strain asked 5 % under the allowable strain (by hand)


class Observed(NamedTuple):
    """What the solves of one step observe, as the loss sees it. `found` marks the
    pairs with a root (their `roots` are finite); `wins` are the margins asked of the
    anchored and squeezed pairs (`win_use` marks the live ones, `win_kind` 0 anchor,
    1 squeezed); `clean` the cascade margins (`clean_use` the live ones)."""

    margins: Float[Array, " s"]
    roots: Float[Array, " p"]
    found: Bool[Array, " p"]
    wins: Float[Array, " w"]
    win_use: Bool[Array, " w"]
    win_kind: Float[Array, " w"]
    clean: Float[Array, " c"]
    clean_use: Bool[Array, " c"]


# -- the solves -------------------------------------------------------------------


def member_starts(problem: DesignProblem, chain: Chain, members: Members):
    """Per member: the chain it is solved on (perturbed by its `delta` where it has
    one), that chain's extrema, and the stage's start state."""
    n = chain.n
    nominal = chain.extrema()

    def defaults(c):
        y_ext = c.rest_state()
        y_con = c.rest_state(phase1=[True] * n) if problem.contraction_rest else y_ext
        return y_ext, y_con

    y_nominal = defaults(chain)
    u = problem.u_of(chain) if problem.draws is not None else None

    def one(direction, default, initial, delta):
        c, extrema, (y_ext, y_con) = chain, nominal, y_nominal
        if delta is not None and problem.draws is not None:
            # drawn print `delta` (an index; -1: none) at the chain's u, linearised at its own geometry
            drawn = with_tuned(chain, problem.stack, problem.rows, problem.beams.drawn_at(delta, u))
            c = jax.tree.map(lambda a, b: jnp.where(delta >= 0, a, b), drawn, chain)
            extrema, (y_ext, y_con) = c.extrema(), defaults(c)
        elif delta is not None:
            c = perturbed(chain, delta, nominal)
            extrema, (y_ext, y_con) = perturbed_extrema(nominal, delta), defaults(c)
        y0 = jnp.where(default, jnp.where(direction > 0, y_ext, y_con), c.state_from_elongations(initial))
        return (c if delta is not None else None), extrema, y0

    m = members
    return jax.vmap(one)(m.direction, m.default, m.initial, m.delta)


def member_margins(problem: DesignProblem, chain: Chain, members: Members, speeds, adjoint=None):
    """The margin of every member at its speed |v| (mm/s), NaN where its solve failed."""
    chains, extrema, y0 = member_starts(problem, chain, members)

    def one(c, extrema, y0, direction, mask, element, speed):
        c = chain if c is None else c
        return stage_margin(c, y0, direction * speed, mask, element, direction, problem.solver, extrema, adjoint)

    m = members
    return jax.vmap(one)(chains, extrema, y0, m.direction, m.mask, m.element, speeds)


def clean_margins(problem: DesignProblem, chain: Chain, speeds, adjoint=None, rows=None):
    """At each cascade sample (or at the samples `rows`, `speeds` being theirs): the
    stage from rest, at |v| = `speeds[i]`, run until its winner has entered its new
    phase; the smallest normalised distance of any other element to the edge of its
    own phase then (`alone_margin`; -1 where the solve failed)."""
    extrema = chain.extrema()
    c = problem.cascades if rows is None else jax.tree.map(lambda x: x[rows], problem.cascades)

    def one(direction, initial, element, phases, speed):
        y0 = chain.state_from_elongations(initial)
        margin, *_ = alone_margin(chain, y0, phases, speed, element, direction, problem.solver, extrema, adjoint)
        return margin

    return jax.vmap(one)(c.direction, c.initial, c.element, c.phases, speeds)


def live_targets(margins, margin):
    """The target samples where the loss has a gradient: a finite margin short of the
    one asked (`loss_terms`: relu(margin - m)^2; a failed solve counts as a constant)."""
    return jnp.isfinite(margins) & (margins < margin)


def live_cascades(clean, use):
    """The cascade samples where the loss has a gradient: used, and with a shortfall
    below the cap (`loss_terms`: lack = clip(CLEAN_MARGIN - clean, 0, CLEAN_CAP))."""
    return use & (clean < CLEAN_MARGIN) & (clean >= CLEAN_MARGIN - CLEAN_CAP)


def margins_and_tangents(problem: DesignProblem, u, fn, speeds, speed_tangent: bool = False):
    """`fn(chain, speeds, adjoint)` (margins of a batch of solves) at u, with its
    derivatives: `(m, dm_du, dm_dv)`, m `(B,)`, dm_du `(B, t, d)`, and where
    `speed_tangent` dm_dv `(B,)` (each margin's derivative in its own speed). One
    batched solve in forward mode, a tangent per parameter (and one for the speeds)."""
    size = u.size
    tu = jnp.eye(size, dtype=u.dtype).reshape((size, *u.shape))
    tv = jnp.zeros((size, *speeds.shape), speeds.dtype)
    if speed_tangent:
        tu = jnp.concatenate([tu, jnp.zeros((1, *u.shape), u.dtype)])
        tv = jnp.concatenate([tv, jnp.ones((1, *speeds.shape), speeds.dtype)])

    def f(u, speeds):
        return fn(problem.chain_of(u), speeds, dfx.ForwardMode())

    m, dm = jax.vmap(lambda a, b: jax.jvp(f, (u, speeds), (a, b)), out_axes=(None, 0))(tu, tv)
    dm_du = jnp.moveaxis(dm[:size], 0, -1).reshape((*m.shape, *u.shape))
    return m, dm_du, (dm[size] if speed_tangent else None)


def live_tangents(problem: DesignProblem, u, fn, speeds, live, size: int, speed_tangent: bool = False):
    """The derivatives of the margins `fn(chain, speeds[rows], adjoint, rows)` in u
    `(n, t, d)` (and, where `speed_tangent`, in each one's own speed `(n,)`), only for
    the rows `live`: zero elsewhere, where the loss has no gradient. In forward mode
    (`margins_and_tangents`), `size` rows at a time, the live rows first, in as many
    batches as there are live rows (a `fori_loop`): exact, with no cap, and a
    tangent's cost is per row, so a solve of the few live rows costs as much as their
    share of one of all rows."""
    n = live.shape[0]
    size = min(size, n)
    order = jnp.argsort(~live, stable=True)  # the live rows first
    order = jnp.concatenate([order, order[: (-n) % size]])
    count = jnp.sum(live)

    def batch(k, acc):
        du, dv = acc
        at = k * size + jnp.arange(size)
        rows = jax.lax.dynamic_slice(order, (k * size,), (size,))
        _, dm_du, dm_dv = margins_and_tangents(
            problem, u, lambda c, v, adj: fn(c, v, adj, rows), speeds[rows], speed_tangent=speed_tangent
        )
        keep = at < count  # the padding and the rows past the live ones
        du = du.at[rows].add(jnp.where(keep[:, None, None], dm_du, 0.0))
        if speed_tangent:
            dv = dv.at[rows].add(jnp.where(keep, dm_dv, 0.0))
        return du, dv

    batches = (count + size - 1) // size
    zeros = (jnp.zeros((n, *u.shape), u.dtype), jnp.zeros(n, u.dtype))
    du, dv = jax.lax.fori_loop(0, batches, batch, zeros)
    return du, (dv if speed_tangent else None)


# -- the terms ----------------------------------------------------------------------


def loss_terms(problem: DesignProblem, u, obs: Observed) -> dict[str, Float[Array, ""]]:
    """Every term of the loss at parameters u and what the solves observed there."""
    spec = problem.spec
    terms = {}
    if len(problem.samples):
        m = jnp.where(jnp.isnan(obs.margins), FAILED_MARGIN, obs.margins)
        terms["targets"] = jnp.mean(jax.nn.relu(spec.margin - m) ** 2) / MARGIN_SCALE**2
    pairs = problem.pairs
    for p, label in enumerate(pairs.labels):
        if label.startswith("critical"):
            lower, upper = pairs.gap[p, 0], pairs.gap[p, 1]
            center, quarter = 0.5 * (lower + upper), MIDDLE_HALF * (upper - lower)
            v = jnp.where(obs.found[p], obs.roots[p], center)
            terms[label] = jax.nn.relu(jnp.abs(v - center) - quarter) ** 2 / (RATE_SCALE * center) ** 2
    if problem.stages:
        gaps, valid = stage_gaps(problem, obs.roots, obs.found)
        w = max(spec.min_interval, INTERVAL_FLOOR)
        terms["cycles"] = jnp.sum(jnp.where(valid, jax.nn.relu(CYCLE_SAFETY * w - gaps) ** 2, 0.0)) / w**2
        short = jnp.where(obs.win_use, jax.nn.relu(MARGIN_SCALE - jnp.nan_to_num(obs.wins, nan=FAILED_MARGIN)), 0.0)
        terms["cycle_anchors"] = jnp.sum(jnp.where(obs.win_kind == 0, short**2, 0.0)) / MARGIN_SCALE**2
        terms["cycle_squeezed"] = jnp.sum(jnp.where(obs.win_kind == 1, short**2, 0.0)) / MARGIN_SCALE**2
        lack = jnp.where(obs.clean_use, jnp.clip(CLEAN_MARGIN - obs.clean, 0.0, CLEAN_CAP), 0.0)
        terms["cycle_cascades"] = jnp.sum(lack**2) / MARGIN_SCALE**2 / len(CLEAN_AT)
    terms.update(constraint_terms(problem, problem.chain_of(u), u))
    return terms


def stage_gaps(problem: DesignProblem, roots, found):
    """Widths (mm/s) of the winning intervals of every whole-cycle stage, `(stages,
    k + 1)`, and which are known: between the motor's edges and the critical rates in
    candidate order where the stage has all its critical rates, else only between the
    consecutive critical rates found."""
    lo, hi = problem.spec.motor
    slots = problem.slots
    present = slots >= 0
    r = jnp.where(present, roots[jnp.maximum(slots, 0)], jnp.nan)
    f = present & found[jnp.maximum(slots, 0)]
    complete = jnp.all(f | ~present, axis=1)
    prev = jnp.full(r.shape[0], lo, r.dtype)
    have = complete
    gaps, valid = [], []
    for j in range(r.shape[1]):
        gaps.append(r[:, j] - prev)
        valid.append(f[:, j] & have)
        prev = jnp.where(f[:, j], r[:, j], prev)
        have = have | f[:, j]
    gaps.append(hi - prev)
    valid.append(complete)
    gaps, valid = jnp.stack(gaps, axis=1), jnp.stack(valid, axis=1)
    return jnp.where(valid, gaps, 0.0), valid


def cascade_speeds(problem: DesignProblem, roots, found):
    """Speeds |v| (mm/s) of the cascade samples, and which are used: the `CLEAN_AT`
    fractions (log |v|) of each winner's interval. Stages without all their critical
    rates, and empty intervals, are not sampled."""
    lo, hi = problem.spec.motor
    c, slots = problem.cascades, problem.slots
    present = slots >= 0
    r = jnp.where(present, roots[jnp.maximum(slots, 0)], jnp.nan)
    complete = jnp.all(present & found[jnp.maximum(slots, 0)] | ~present, axis=1)
    count = jnp.sum(present, axis=1)
    s, k = c.stage, c.position
    lower = jnp.where(k == 0, lo, r[s, jnp.maximum(k - 1, 0)])
    upper = jnp.where(k == count[s], hi, r[s, jnp.minimum(k, r.shape[1] - 1)])
    use = complete[s] & (upper > lower)
    safe_lower, safe_upper = jnp.where(use, lower, lo), jnp.where(use, upper, hi)
    return safe_lower * (safe_upper / safe_lower) ** c.fraction, use


def checked_range(problem: DesignProblem, chain: Chain, ext=None) -> tuple[Float[Array, " n"], Float[Array, " n"]]:
    """Per element, the elongations (mm) over which the bistability constraint checks
    its law (`Constraints`): from the compression a cycle takes it to, to the reach.

    The most negative force a cycle needs is the smallest f_min of the chain (the last
    element to snap back needs it, and the closed elements carry it then); an element
    that keeps `STIFFENING` of its stiffness at zero, k_0, sits at f / (STIFFENING k_0)
    or above under force f. So phase 0 is checked from `COMPRESSION_MARGIN` times that,
    and at least `LEAST_COMPRESSION` eps_max below zero (or `compression` eps_max where
    the constraints say). Not differentiated: it says where to look."""
    c = problem.spec.constraints
    ext = chain.extrema() if ext is None else ext
    if c.compression is not None:
        lo = -c.compression * ext.eps_max
    else:
        k0 = jnp.maximum(chain.bistable_stiffness(jnp.zeros(chain.n)), c.stiffness_floor)
        force = COMPRESSION_MARGIN * jnp.minimum(jnp.min(ext.f_min), 0.0)
        lo = jnp.minimum(-LEAST_COMPRESSION * ext.eps_max, force / (STIFFENING * k0))
    return jax.lax.stop_gradient(lo), problem.reach


def trusted_where_checked(problem: DesignProblem, chain: Chain) -> Chain:
    """`chain` with every tuned law trusted on the range the design checked it on
    (`checked_range`, `Polynomial.trusted`): a solve that takes a designed element
    outside it stops and names the element and its elongation, as for a law fitted to
    data that end there."""
    if not problem.spec.constraints.bistable or problem.spec.in_geometry:
        return chain
    lo, hi = (np.asarray(x) for x in checked_range(problem, chain))
    trusted = np.array(chain.laws[problem.stack].trusted)
    for r, i in zip(problem.rows, problem.tuned):
        trusted[r] = [lo[i], hi[i]]
    return eqx.tree_at(lambda c: c.laws[problem.stack].trusted, chain, jnp.asarray(trusted))


def constraint_terms(problem: DesignProblem, chain: Chain, u) -> dict[str, Float[Array, ""]]:
    c = problem.spec.constraints
    ext = chain.extrema()
    terms = {"regularization": c.regularization * jnp.sum(u**2)}
    tuned = jnp.asarray(problem.tuned)
    if problem.spec.in_geometry:
        terms.update(strain_terms(problem, chain, u))
    elif c.bistable:
        laws = chain.laws[problem.stack]
        lo, _ = checked_range(problem, chain, ext)
        pen = 0.0
        steps = jnp.linspace(0.0, 1.0, GRID)
        for r, i in zip(problem.rows, problem.tuned):
            law = jax.tree.map(lambda x, r=r: x[r], laws)
            # phase 0 from where the cycles compress it to 0.9 eps_max; phase 1 from
            # 1.1 eps_min to the reach (points crowded near eps_min, where the law bends most)
            x0 = lo[i] + (PHASE0_END * ext.eps_max[i] - lo[i]) * steps
            x1 = PHASE1_START * ext.eps_min[i] + (problem.reach[i] - PHASE1_START * ext.eps_min[i]) * steps**2
            k = jnp.concatenate([law.stiffness(x0), law.stiffness(x1)])
            pen = pen + jnp.sum(jax.nn.relu(c.stiffness_floor - k) ** 2) / c.stiffness_floor**2
            if c.stiffening:  # no softer in compression than STIFFENING of its stiffness at zero
                least = STIFFENING * law.stiffness(0.0)
                soft = jnp.where(x0 < 0, jax.nn.relu(least - law.stiffness(x0)), 0.0)
                pen = pen + jnp.sum(soft**2) / least**2
            # keep both extrema well defined: F'' < 0 at eps_max, > 0 at eps_min
            pen = pen + jax.nn.relu(law.curvature(ext.eps_max[i]) + CURVATURE_MARGIN) ** 2 * CURVATURE_WEIGHT
            pen = pen + jax.nn.relu(CURVATURE_MARGIN - law.curvature(ext.eps_min[i])) ** 2 * CURVATURE_WEIGHT
        terms["bistable"] = pen
    if c.ordered and chain.n > 1:
        gap = ORDER_GAP * jnp.mean(ext.f_max)
        terms["ordered"] = (
            jnp.sum(jax.nn.relu(ext.f_max[:-1] - ext.f_max[1:] + gap) ** 2)
            + jnp.sum(jax.nn.relu(ext.f_min[1:] - ext.f_min[:-1] + gap) ** 2)
        ) / gap**2
    if c.extrema_tolerance is not None:
        now = jnp.stack([ext.eps_max, ext.f_max, ext.eps_min, ext.f_min])[:, tuned]
        drift = jnp.abs(now / problem.extrema0 - 1)
        tol = EXTREMA_INSIDE * c.extrema_tolerance
        terms["extrema"] = EXTREMA_WEIGHT * jnp.sum(jax.nn.relu(drift - tol) ** 2) / tol**2
    if c.f_max_bounds is not None:
        lo, hi = c.f_max_bounds
        f = ext.f_max[tuned]
        terms["f_max_bounds"] = jnp.sum(jax.nn.relu(f - hi) ** 2 + jax.nn.relu(lo - f) ** 2) * BOUNDS_WEIGHT
    if c.eps_min_max is not None:
        terms["eps_min_bound"] = jnp.sum(jax.nn.relu(ext.eps_min[tuned] - c.eps_min_max) ** 2) * BOUNDS_WEIGHT
    if c.intermediates is not None:
        terms["intermediates"] = _intermediates(ext, c.intermediates)
    if c.rest_states:
        delta = REST_INSIDE * problem.rest_margin
        short = jax.nn.relu(delta - ext.f_max[tuned]) ** 2 + jax.nn.relu(ext.f_min[tuned] + delta) ** 2
        terms["rest_states"] = REST_WEIGHT * jnp.sum(short) / problem.rest_margin**2
    return terms


def strain_terms(problem: DesignProblem, chain: Chain, u) -> dict[str, Float[Array, ""]]:
    """A design in geometry: the largest strain of every tuned beam from rest to its
    second stable state, asked `STRAIN_INSIDE` under its material's allowable strain
    (the squared relative excess, `BOUNDS_WEIGHT` each). The printer's bounds on the
    dimensions are no term: every step projects u onto them (`DesignProblem.box`)."""
    pr = problem.spec.printer
    terms = {}
    laws = chain.laws[problem.stack]
    allowed = None if laws.material is None else laws.material.allowable_strain
    if pr.strain and allowed is not None and np.isfinite(allowed):
        strain = jnp.asarray(0.0, u.dtype)
        for r in problem.rows:
            law = jax.tree.map(lambda x, r=r: x[r], laws)
            e, total = law.strains[0], law.strains[1]
            rest = jax.lax.stop_gradient(law.rest_phase1())
            peak = jnp.max(jnp.where((e >= 0) & (e <= rest), total, 0.0))
            strain = strain + jax.nn.relu(peak - STRAIN_INSIDE * allowed) ** 2 / allowed**2
        terms["strain"] = BOUNDS_WEIGHT * strain
    return terms


def rest_states_kept(problem: DesignProblem, ext) -> Bool[Array, ""]:
    """Whether every tuned element has a rest state in both phases at zero force with
    the constraint's margin: f_max >= delta and f_min <= -delta (True where the
    constraint is off)."""
    if not problem.spec.constraints.rest_states:
        return jnp.asarray(True)
    tuned = jnp.asarray(problem.tuned)
    delta = problem.rest_margin
    return jnp.all(ext.f_max[tuned] >= delta) & jnp.all(ext.f_min[tuned] <= -delta)


def _intermediates(ext, kind: str):
    """K_eq criterion on the tri-linear approximation: element j in "s" (slope k_s,j)
    with the others on phase 0 or 1 (slope f_max/eps_max): stable iff
    sum_{i != j} 1/k_i < 1/|k_s,j|."""
    k = ext.f_max / ext.eps_max
    ks = jnp.abs((ext.f_min - ext.f_max) / (ext.eps_min - ext.eps_max))
    x = (jnp.sum(1.0 / k) - 1.0 / k) * ks  # < 1: stable intermediate
    if kind == "stable":
        return INTERMEDIATE_WEIGHT * jnp.sum(jax.nn.relu(x - STABLE_BELOW) ** 2)
    return INTERMEDIATE_WEIGHT * jnp.sum(jax.nn.relu(UNSTABLE_ABOVE - x) ** 2)
