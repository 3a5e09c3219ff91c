"""Steps 1 and 2 of a design step (`_loop`; docs/design.md, "How a step runs"): the
critical rate of every pair, found again near the last one or searched for.

1. `track`: the root of every pair that had one, by safeguarded Newton, warm-started
   where the last step predicted it, inside +-`WARM` of that (`WARM_STEPS`
   evaluations at most; all pairs in one vmapped call of `critical_speeds`, the
   program `critical_rates` refines its brackets with);
2. `search`: only where some pair has no root now, its margin on a log grid of its
   search range (the sweeps' program, in its batches: `crossings_by_speed`), then
   Newton from the bracket it shows (`SEARCH_STEPS` evaluations at most), or an
   anchor, or a jump.

Host side: the roots are found by the shared programs, between the step's compiled
calls. `wins_asked` lays out the margins asked of the pairs left without a root.
Units: rates |v| in mm/s.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .._batch import bucket, crossings_by_speed
from .._brackets import critical_speeds
from .._chain import Chain
from .._programs import program
from .._root import MAX_STEPS
from .._stage import winning_margin
from ._loss import member_starts
from ._problem import DesignProblem
from ._state import ANCHORED, NONE, ROOT, SQUEEZED, DesignState

WARM = 0.03  # a warm root is looked for within +-3 % of the last one
PREDICTED = 0.25  # ... around where the last step predicted it, if that moved it by less
WARM_STEPS = 6  # ... in this many margin evaluations: a warm root inside converges in 1-4
# (measured, four-element demo), one that left the bracket would take 32 halvings
# towards its edge, and the batch runs in lock step, so it is searched again instead
SEARCH_STEPS = 12  # Newton evaluations of a lost root from its grid cell: a root converges
# in 2-6 (measured, four-element demo), a margin that jumps across zero would bisect
# its cell 32 times, holding the batch, before it is taken as the jump it is
SEARCH_PAIRS = 8  # lost roots refined at a time (where there are more pairs)
SEARCH_POINTS = 33  # log-spaced speeds over a pair's search range when its root is lost


@program
def starts(problem: DesignProblem, u):
    """The chain at u and the start state of every pair's stage `(p, state)`."""
    chain = problem.chain_of(u)
    return chain, member_starts(problem, chain, problem.pairs.members)[2]


def chain_at(problem: DesignProblem, u) -> Chain:
    """`problem.chain_of(u)`, by the step's own compiled program (no eager ops)."""
    return starts(problem, jnp.asarray(u, problem.theta0.dtype))[0]


def batch_sizes(p: int) -> tuple[int, int]:
    """The Newton batches of a design with `p` pairs: every pair's warm iteration in one
    batch (padded as `critical_rates` pads its own for up to 8 pairs, so that they share
    a compilation; exactly `p` beyond, since a padded member costs as much as a real
    one), and lost roots `SEARCH_PAIRS` at a time (or in that same batch)."""
    full = bucket(p, least=4) if p <= SEARCH_PAIRS else p
    return full, min(full, SEARCH_PAIRS)


class PairSolves:
    """The pairs' members as numpy arrays, with the chain and start states of one step
    (host side: the roots are found by the shared programs `critical_speeds` and
    `crossings_by_speed`)."""

    def __init__(self, problem: DesignProblem, chain, y0):
        m = problem.pairs.members
        self.problem, self.chain, self.y0 = problem, chain, np.asarray(y0)
        self.mask, self.element, self.direction = (np.asarray(x) for x in (m.mask, m.element, m.direction))
        self.sizes = batch_sizes(len(problem.pairs))

    def newton(self, index, lo, hi, guess, max_steps=MAX_STEPS, size=None):
        """Newton for the pairs `index` in their brackets, at most `max_steps` margin
        evaluations each: roots (NaN where unconverged) and whether each converged. All
        pairs in one batch, or `SEARCH_PAIRS` at a time when few are asked for (or
        batches of `size`)."""
        full, some = self.sizes
        size = size or (full if len(index) > some else some)
        found, converged = np.full(len(index), np.nan), np.zeros(len(index), bool)
        for start in range(0, len(index), size):
            part = slice(start, start + size)
            who = index[part]
            found[part], converged[part] = critical_speeds(
                self.chain, self.y0[who], self.mask[who], self.element[who], self.direction[who],
                lo[part], hi[part], guess[part], max_steps, self.problem.solver, size,
            )  # fmt: skip
        return found, converged

    def margins(self, index, speeds):
        """The margin of pair `index[k]` at every speed of row k of `speeds` `(k, g)` (NaN
        where the solve failed), in the sweeps' batches (`crossings_by_speed`)."""
        take = np.repeat(index, speeds.shape[1])
        c = crossings_by_speed(
            self.chain, self.y0[take], self.mask[take], speeds.reshape(-1), self.direction[take], self.problem.solver
        )
        return winning_margin(c.distances, self.element[take], c.ok).reshape(speeds.shape)


def track(pairs: PairSolves, last, status):
    """Each pair's root found again near its last one (where it had one): roots (NaN
    where none) and whether each was found."""
    index = np.flatnonzero(status == ROOT)
    found, converged = np.full(len(status), np.nan), np.zeros(len(status), bool)
    if index.size:
        r = last[index]
        found[index], converged[index] = pairs.newton(index, r * (1 - WARM), r * (1 + WARM), r, max_steps=WARM_STEPS)
    return found, converged


def search(pairs: PairSolves, need):
    """For the pairs in `need`: the pair margin on `SEARCH_POINTS` log-spaced speeds of
    its search range and at the motor's edges (one sweep of them all); Newton from the
    first cell where it changes sign (a wins below, b above); where that does not
    converge the margin jumps (SQUEEZED, at the cell's middle); without such a cell, a
    whole-cycle pair is ANCHORED (its first candidate must win at the motor's low edge
    where it loses there, its second at the high edge). Returns the roots, status and
    anchors of every pair (those not in `need` as NONE)."""
    problem = pairs.problem
    p = len(problem.pairs)
    index = np.flatnonzero(need)
    k = index.size
    lo, hi = problem.spec.motor
    bounds = np.asarray(problem.pairs.search)[index]
    grid = bounds[:, :1] * (bounds[:, 1:] / bounds[:, :1]) ** np.linspace(0.0, 1.0, SEARCH_POINTS)
    m = pairs.margins(index, np.concatenate([grid, np.broadcast_to([lo, hi], (k, 2))], axis=1))
    m_grid, m_lo, m_hi = m[:, :SEARCH_POINTS], m[:, -2], m[:, -1]
    change = (m_grid[:, :-1] > 0) & (m_grid[:, 1:] < 0)
    j = np.argmax(change, axis=1)
    bracketed = np.any(change, axis=1)
    b_lo, b_hi = grid[np.arange(k), j], grid[np.arange(k), j + 1]
    found, converged = np.full(k, np.nan), np.zeros(k, bool)
    if bracketed.any():
        b = np.flatnonzero(bracketed)
        found[b], converged[b] = pairs.newton(
            index[b], b_lo[b], b_hi[b], np.full(b.size, np.nan), max_steps=SEARCH_STEPS
        )
    cycle = np.asarray(problem.pairs.stage)[index] >= 0
    squeezed = bracketed & ~converged & cycle
    anchored = ~bracketed & cycle
    roots_, status, anchor = np.full(p, np.nan), np.full(p, NONE), np.zeros((p, 2), bool)
    status[index] = np.where(converged, ROOT, np.where(squeezed, SQUEEZED, np.where(anchored, ANCHORED, NONE)))
    roots_[index] = np.where(converged, found, np.where(squeezed, np.sqrt(b_lo * b_hi), np.nan))
    anchor[index] = np.stack([anchored & (m_lo < 0), anchored & (m_hi > 0)], axis=1)
    return roots_, status, anchor


def find_roots(problem: DesignProblem, state: DesignState):
    """Steps 1 and 2 of a step (`_loop`'s module docstring): every pair's root, status
    and anchors at `state.u`, numpy `(p,)`, `(p,)`, `(p, 2)`."""
    pairs = PairSolves(problem, *starts(problem, state.u))
    found_roots, found = track(pairs, np.asarray(state.roots), np.asarray(state.status))
    status, anchor = np.where(found, ROOT, NONE), np.zeros((len(found), 2), bool)
    need = ~found
    if need.any():
        r, st, an = search(pairs, need)
        found_roots, status, anchor = np.where(need, r, found_roots), np.where(need, st, status), an
    return found_roots, status, anchor


def compile_newton(problem: DesignProblem, chain, y0) -> None:
    """Trace and compile the Newton batches of a problem with many pairs that the
    checks before the loop do not compile (`batch_sizes`), with members that take no
    step (`_loop.prepare`)."""
    full, some = batch_sizes(len(problem.pairs))
    if some < full:
        pairs = PairSolves(problem, chain, y0)
        for size in (some, full):  # batches of members that take no step
            ones = np.ones(size)
            pairs.newton(np.zeros(size, int), ones, 2 * ones, ones, max_steps=0, size=size)


def wins_asked(problem: DesignProblem, status, roots, anchor):
    """The margins asked of anchored and squeezed pairs: slot 2p the low-edge anchor
    (a must win at the motor's low edge) or the jump (b must win the whole stage
    there), slot 2p + 1 the high-edge anchor (b at the high edge)."""
    pairs = problem.pairs
    lo, hi = problem.spec.motor
    m = pairs.members
    a, b = m.element, pairs.b
    squeezed = status == SQUEEZED
    first = dataclasses.replace(
        m,
        mask=jnp.where(squeezed[:, None], pairs.stage_mask, m.mask),
        element=jnp.where(squeezed, b, a),
    )
    second = dataclasses.replace(m, element=b)
    both = jax.tree.map(lambda x, y: jnp.stack([x, y], axis=1).reshape((-1, *x.shape[1:])), first, second)
    speeds = jnp.stack([jnp.where(squeezed, roots, lo), jnp.full_like(roots, hi)], axis=1).reshape(-1)
    use = jnp.stack([squeezed | ((status == ANCHORED) & anchor[:, 0]), (status == ANCHORED) & anchor[:, 1]], 1)
    kind = jnp.stack([jnp.where(squeezed, 1.0, 0.0), jnp.zeros_like(roots)], axis=1)
    return both, speeds, use.reshape(-1), kind.reshape(-1)
