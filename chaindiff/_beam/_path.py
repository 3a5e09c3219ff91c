"""The force law of a curved beam element: its equilibrium path under displacement
control over a stroke (docs/beams.md, "The path").

Continuation in the push e from the stress-free state (e = 0) over a grid of nodes,
each step Newton's method from the previous equilibrium moved along its tangent
(`_rod.equilibrium`). The path a displacement-controlled beam follows is the stable
one, found on up to four branches:
- in tension (e < 0), from e = 0 down: the arch stretches and stiffens;
- the symmetric branch from e = 0 up: the half beam's shape keeps its point symmetry
  about the quarter span (for a thickness profile mirror-symmetric along the half
  beam, and so a uniform one), stable up to the first kink;
- the inverted branch, from the mirrored arch at the top of the stroke down: stable
  down to the second kink;
- between the kinks the symmetric branch is unstable in one mode (the full beam's
  third: `_rod.unstable_modes`), and the beam follows the snap-through branch, which
  leaves it in a pitchfork. That branch is found at the grid node after the first
  kink by Newton's method deflated away from the symmetric equilibrium there
  (`_rod.deflated`), from it moved a little along the unstable mode, and continued up
  and down.
A profile without that symmetry has no pitchfork: its symmetric-from-rest branch is
stable over the whole stroke, and is the path. Close to symmetric (an imperfect
pitchfork) it turns sharply: a node one step cannot reach on it is retried in
substeps (`_advance`), and its turning points are solved as nodes (`_turn`).

Each kink is where the softest eigenvalue of the symmetric branch crosses zero
(`_rod.softest`), located on the cubic Hermite interpolant of that eigenvalue between
the grid nodes on either side (its values and derivatives in e), so that nothing is
solved at the singular point itself; the force there and its slope on the symmetric
side come from that branch's Hermite interpolant, its slope on the snap-through side
from the quadratic through the kink and the nearest snap-through node. Every number is
a differentiable function of the geometry (through the equilibria, by the implicit
function theorem).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from .._laws._base import _law_root
from ._geometry import BeamGeometry, Rod, discretise
from ._rod import (
    apply,
    bands,
    converged,
    deflated,
    equilibrium,
    factor,
    implicit,
    newton,
    softest,
    strain,
    unstable_modes,
)

SEGMENTS = 200  # half-beam segments (error about 1e-4 of f_max: docs/beams.md)
NODES = 72  # nodes of the path over the stroke
SUBSTEPS = 8  # continuation steps a node is retried in where one lands off the stable path (`_advance`)
FALSI = 12  # regula falsi steps on a turning point's slope (`_turn`)
STROKE = (-0.25, 2.25)  # the stroke, in units of the apex (tension to about 10 f_max: docs/beams.md)


class BeamCurve(eqx.Module):
    """A beam's force law on nodes (`e` `(K,)`, mm, increasing; a kink is two nodes at
    one e): the force `f` (N, the element's: every beam) and its slope `df` (N/mm) on
    either side. `ok`: every node an equilibrium, stable under displacement control.
    `kinked`: whether the path has the two kinks of a pitchfork, at `kinks` (mm).
    `turn_nodes`: the e of the four nodes inserted in the grid's (mm): each kink
    twice, or on a smooth path each turning point (`_turn`) twice; the lowest node
    where there is none.
    `phase0`, `phase1`: the symmetric branches from rest (with the tension nodes
    below it) and from the inverted arch (over the grid above e = 0), `(e, f, df)`:
    the smooth extensions of the law's two stable branches (`AbstractLaw.branch_force`). `strain`: `(e, total, bending,
    axial, x)` at the path's grid nodes: the largest surface strain (bending plus
    axial) in the beam, the largest bending and axial strains, and x (mm from the
    clamp) where the first is (`_rod.strain`)."""

    e: Float[Array, " K"]
    f: Float[Array, " K"]
    df: Float[Array, " K"]
    ok: Bool[Array, ""]
    kinked: Bool[Array, ""]
    kinks: Float[Array, " 2"]
    turn_nodes: Float[Array, " 4"]
    phase0: tuple
    phase1: tuple
    strain: tuple


def _force(z, beams: int):
    """The element's force (N): the midpoint's transverse reaction V of a half beam,
    pushing back, from both halves of every beam."""
    return -2 * beams * z[-1]


# One jitted function: `beam_curve` runs five branches of three kinds, and each kind's
# continuation is then traced once, not once per branch (under `jax.jvp` and `vmap`
# too: its transformed programs are reused as well).
@functools.partial(jax.jit, static_argnames=("beams", "while_stable"))
def _branch(rod: Rod, z_start, es, beams: int, probe, window=None, while_stable: bool = False):
    """Continuation from the equilibrium near `z_start` over the pushes `es` (mm):
    per node the equilibrium, force (N), slope (N/mm), whether converged, the unstable
    modes, the softest eigenvalue and its derivative in e.

    Only the nodes the path can use are solved (`jax.lax.cond`, differentiable): those
    in `window` (bool, default all), and with `while_stable` none after the first that
    is unstable or not converged. A node not solved repeats the last solved one's state
    and continues its force along its tangent (so that a branch's nodes stay a smooth
    extension of it), marked not converged and unstable."""
    window = jnp.ones(es.shape, bool) if window is None else window

    def tangent(z, e):
        return _tangent(rod, z, e)

    def solve(carry, e, live):
        z, e_prev, dz, _, _ = carry
        if while_stable:  # a node it cannot take in one step, in SUBSTEPS (`_advance`), counted there
            z, ok, modes = _advance(rod, z, e_prev, dz, e, live)
            z = implicit(rod, e, z)
        else:
            z = equilibrium(rod, e, jax.lax.stop_gradient(z + dz * (e - e_prev)), live)
        t, parts = tangent(z, e)
        if not while_stable:
            ok, modes = converged(z, rod, e), unstable_modes(parts)
        lam, x = softest(jax.lax.stop_gradient(parts), probe)
        x = jax.lax.stop_gradient(x)
        lam, dlam = jax.jvp(lambda z, e: _rayleigh(z, rod, e, x), (z, e), (t, jnp.ones_like(e)))
        node = (z, _force(z, beams), _force(t, beams), ok, modes, lam, dlam)
        return (z, e, jax.lax.stop_gradient(t), node[1], node[2]), node

    def skip(carry, e, live):
        del live
        z, e_prev, dz, f, df = carry
        node = (z, f + df * (e - e_prev), df, jnp.asarray(False), jnp.asarray(1), jnp.zeros_like(f), jnp.zeros_like(f))
        return carry, node

    def step(state, item):
        carry, alive = state
        e, inside = item
        live = alive & inside  # under vmap both sides run: `live` keeps a dead node from substeps
        carry, node = jax.lax.cond(live, solve, skip, carry, e, live)
        if while_stable:
            alive = alive & ~(inside & ~(node[3] & (node[4] == 0)))
        return (carry, alive), node

    z0 = equilibrium(rod, es[0], z_start)
    t0, _ = tangent(z0, es[0])
    zero = jnp.zeros((), z0.dtype)
    carry = (z0, es[0], jax.lax.stop_gradient(t0), zero, zero)
    _, out = jax.lax.scan(step, (carry, jnp.asarray(True)), (es, window))
    return out


def _tangent(rod: Rod, z, e):
    """dz/de (mm^-1) along the path at the equilibrium `z` at `e` (mm), and the
    Jacobian's parts (`_rod.bands`)."""
    n = rod.n
    _, parts = bands(z, rod, e)
    return apply(factor(parts), jnp.zeros(n + 2, z.dtype).at[n + 1].set(1.0)), parts


def _turn(rod: Rod, z, e_a, e_b, beams: int):
    """The turning point of a smooth path (its slope df/de = 0) between the nodes at
    `e_a` and `e_b` (mm), where the slope changes sign, continued from the
    equilibrium `z` at `e_a`: (e, f), mm and N, differentiable in the geometry.

    An imperfect pitchfork (a profile close to mirror-symmetric) turns more sharply
    than the grid resolves, so the nodes' cubic interpolant would cut the corner (e_max
    3 % and f_max 1 % off at 72 nodes for a profile 0.2 um off symmetric). The turn is
    found as a node, in one loop of trial solves without derivatives (`_rod.newton`):
    `SUBSTEPS` continuation steps from `z` to find the sub-interval where the slope
    changes sign, then regula falsi (Illinois) in it. Then one Newton step in e whose
    derivative is the implicit function theorem's (the slope's sensitivity over its
    derivative in e, the latter held constant), from the equilibrium kept there
    (`_rod.implicit`); the force's derivative there is its partial one, since df/de =
    0. (`beam_curve` maps it over a path's two turns: one loop compiled.)"""
    fixed, z, e_a, e_b = jax.lax.stop_gradient((rod, z, e_a, e_b))  # the search has no derivatives

    def slope(z, e):
        return _force(_tangent(fixed, z, e)[0], beams)

    t_a = _tangent(fixed, z, e_a)[0]
    g_a = _force(t_a, beams)

    def trial(k, c):
        # k < SUBSTEPS: the march, from the last node along its tangent; then regula
        # falsi in [lo, hi] (ends' slopes g_lo, g_hi; equilibria z_lo, z_hi), from z_lo
        z, e0, t, found, lo, hi, g_lo, g_hi, z_lo, z_hi, t_lo, kept_lo = c
        march = k < SUBSTEPS
        e_falsi = jnp.clip((lo * g_hi - hi * g_lo) / jnp.where(g_hi != g_lo, g_hi - g_lo, 1.0), lo, hi)
        e1 = jnp.where(march, e_a + (e_b - e_a) * (k + 1) / SUBSTEPS, e_falsi)
        z1 = newton(fixed, e1, jnp.where(march, z + t * (e1 - e0), z_lo + t_lo * (e1 - lo)))
        t1 = _tangent(fixed, z1, e1)[0]
        g = _force(t1, beams)
        # marching: the first sign change sets the bracket (its low end the last node)
        first = march & ~found & (g * g_lo <= 0)
        bracket = (e1, g, z1)
        hi, g_hi, z_hi = (jnp.where(first, a, b) for a, b in zip(bracket, (hi, g_hi, z_hi)))
        on = march & ~found & ~first  # still before the sign change: the low end moves on
        lo, g_lo, z_lo, t_lo = (jnp.where(on, a, b) for a, b in zip((e1, g, z1, t1), (lo, g_lo, z_lo, t_lo)))
        found = found | first
        # regula falsi: e1 replaces the end of its sign; an end kept twice is halved
        to_hi = g * g_hi > 0
        falsi = ~march
        lo2, g_lo2, z_lo2, t_lo2 = (jnp.where(to_hi, a, b) for a, b in zip((lo, g_lo, z_lo, t_lo), (e1, g, z1, t1)))
        hi2, g_hi2, z_hi2 = (jnp.where(to_hi, a, b) for a, b in zip((e1, g, z1), (hi, g_hi, z_hi)))
        g_lo2 = jnp.where(to_hi & kept_lo, g_lo2 / 2, g_lo2)
        g_hi2 = jnp.where(~to_hi & ~kept_lo, g_hi2 / 2, g_hi2)
        pick = lambda a, b: jnp.where(falsi, a, b)  # noqa: E731
        lo, g_lo, z_lo, t_lo = pick(lo2, lo), pick(g_lo2, g_lo), pick(z_lo2, z_lo), pick(t_lo2, t_lo)
        hi, g_hi, z_hi = pick(hi2, hi), pick(g_hi2, g_hi), pick(z_hi2, z_hi)
        kept_lo = jnp.where(falsi, to_hi, kept_lo)
        return z1, e1, t1, found, lo, hi, g_lo, g_hi, z_lo, z_hi, t_lo, kept_lo

    start = (z, e_a, t_a, jnp.asarray(False), e_a, e_b, g_a, g_a, z, z, t_a, jnp.asarray(False))
    c = jax.lax.fori_loop(0, SUBSTEPS + FALSI, trial, start)
    lo, hi, g_lo, g_hi, z_lo, z_hi = c[4:10]
    nearer = jnp.abs(g_lo) < jnp.abs(g_hi)
    e_sg = jnp.where(nearer, lo, hi)
    z_sg = jnp.where(nearer, z_lo, z_hi)
    _, curvature = jax.jvp(lambda e: slope(implicit(fixed, e, z_sg), e), (e_sg,), (jnp.ones_like(e_sg),))
    z_turn = implicit(rod, e_sg, z_sg)
    g = _force(_tangent(rod, z_turn, e_sg)[0], beams)
    return e_sg - g / curvature, _force(z_turn, beams)


def _advance(rod: Rod, z, e_prev, dz, e, live):
    """The next node at `e` (mm) of a branch followed while it is stable, without
    derivatives (`_rod.newton`; `implicit` gives them): one continuation step from the
    equilibrium `z` at `e_prev` along its tangent `dz`, or, where that lands on no
    stable equilibrium at a `live` node, the end of `SUBSTEPS` smaller steps from `z`;
    with whether it converged and its unstable modes (`_rod.unstable_modes`).
    A sharp turn of the path (an imperfect pitchfork's) is so followed where one step
    lands on the unstable branch beyond it; at a real kink the node stays unstable.
    One while loop: under `vmap` the substeps cost only at nodes where some member
    needs them (a `cond` would run them at every node), and one trial solve is
    compiled."""
    fixed, z, dz, e_prev, e = jax.lax.stop_gradient((rod, z, dz, e_prev, e))

    def more(c):
        k, steps, _, _, _, ok, modes = c
        return (k < steps) | ((steps == 1) & live & ~(ok & (modes == 0)))  # a failed single step: again in SUBSTEPS

    def step(c):
        k, steps, z, e0, dz, _, _ = c
        retry = k >= steps  # the single step landed off the stable path: start again from the node
        k, steps = jnp.where(retry, 0, k), jnp.where(retry, SUBSTEPS, steps)
        z0, e0, dz0 = (jnp.where(retry, a, b) for a, b in zip((z_prev, e_prev, dz_prev), (z, e0, dz)))
        e1 = e_prev + (e - e_prev) * (k + 1) / steps
        z1 = newton(fixed, e1, z0 + dz0 * (e1 - e0), live)
        dz1, parts = _tangent(fixed, z1, e1)
        return k + 1, steps, z1, e1, dz1, converged(z1, fixed, e1), unstable_modes(parts)

    z_prev, dz_prev = z, dz
    start = (jnp.where(live, 0, 1), 1, z, e_prev, dz, jnp.asarray(True), jnp.asarray(0))  # a dead node: no step
    _, _, z, _, _, ok, modes = jax.lax.while_loop(more, step, start)
    return z, ok, modes


def _rayleigh(z, rod: Rod, e, x):
    """x^T (A - B D^-1 B^T) x at the equilibrium `z` (x a unit vector)."""
    _, (diag, lower, upper, B, D) = bands(z, rod, e)
    ax = diag * x
    ax = ax.at[1:].add(lower * x[:-1]).at[:-1].add(upper * x[1:])
    return jnp.dot(x, ax - B @ jnp.linalg.solve(D, B.T @ x))


def hermite(a, b, fa, fb, da, db, u):
    """The cubic Hermite interpolant on [a, b] through (a, fa, da), (b, fb, db) at the
    fraction u of the way, and its derivative in e."""
    h = b - a
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    value = h00 * fa + h10 * h * da + h01 * fb + h11 * h * db
    d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
    return value, (d00 * fa + d01 * fb) / h + d10 * da + d11 * db


def hermite_root(a, b, fa, fb, da, db):
    """The fraction u in [0, 1] where the cubic Hermite interpolant is zero (fa, fb of
    opposite signs), by the laws' safeguarded Newton (`_laws._base._law_root`: its last step
    carries the derivative in the node data)."""

    def value(u, data):
        return hermite(*data, u)[0]

    def slope(u, data):  # d/du
        return hermite(*data, u)[1] * (data[1] - data[0])

    return _law_root(value, slope, (a, b, fa, fb, da, db), jnp.asarray(0.5), jnp.asarray(0.0), jnp.asarray(1.0))[0]


def beam_curve(geometry: BeamGeometry, segments: int = SEGMENTS, nodes: int = NODES, stroke=STROKE) -> BeamCurve:
    """The force law of `geometry` (`BeamCurve`) over the stroke `stroke` (multiples of
    the apex, e from stroke[0] apex < 0 to stroke[1] apex), on `nodes` nodes, with the
    half beam in `segments` segments. Traceable and differentiable (jit, vmap, grad,
    jvp)."""
    rod = discretise(geometry, segments)
    beams = geometry.beams
    n = rod.n
    lo, hi = stroke
    m_lo = max(2, round(nodes * -lo / (hi - lo)))
    m_hi = nodes - m_lo
    grid = jnp.linspace(0.0, hi, m_hi + 1) * geometry.apex
    down = jnp.linspace(0.0, lo, m_lo + 1) * geometry.apex
    probe = jnp.cos(jnp.pi * (jnp.arange(n) + 0.5) / n)  # antisymmetric about the quarter span
    rest = jnp.concatenate([rod.angle0, jnp.zeros(2)])
    tension = _branch(rod, rest, down, beams, probe)
    up = _branch(rod, rest, grid, beams, probe, while_stable=True)
    top = jax.tree.map(
        lambda a: a[::-1], _branch(rod, rest.at[:n].set(-rod.angle0), grid[::-1], beams, probe, while_stable=True)
    )
    idx = jnp.arange(m_hi + 1)
    stable_up = up[3] & (up[4] == 0)
    stable_top = top[3] & (top[4] == 0)
    k1 = jnp.min(jnp.where(stable_up, m_hi + 1, idx))  # the first node the symmetric branch is unstable at
    j = jnp.max(jnp.where(stable_top, -1, idx)) + 1  # the inverted branch is stable from here up
    # a profile just off the mirror symmetry: an imperfect pitchfork so sharp that one
    # branch's continuation turns through it and the other's does not. Where the
    # inverted branch's was stable all the way down, the path is that branch, smooth
    smooth_top = (k1 <= m_hi) & (j == 0)
    kinked = (k1 <= m_hi) & ~smooth_top
    smooth = jax.tree.map(lambda a, b: jnp.where(smooth_top, a, b), top, up)  # the whole path, where smooth
    # the snap-through branch, from the node after the first kink
    s = jnp.clip(jnp.minimum(k1 + 1, j - 1), 1, m_hi)
    z_s = jax.lax.stop_gradient(up[0][s])
    _, parts = bands(z_s, rod, grid[s])
    _, mode = softest(parts, probe, 8)
    nudge = 0.01 * jnp.max(jnp.abs(rod.angle0)) / jnp.max(jnp.abs(mode))
    seed = deflated(rod, grid[s], z_s.at[:n].add(nudge * mode), z_s)
    # each way only over the nodes between the kinks (those the path takes from it)
    snap_up = _branch(rod, seed, grid[jnp.clip(s + idx, 0, m_hi)], beams, probe, window=kinked & (s + idx < j))
    snap_down = _branch(rod, seed, grid[jnp.clip(s - idx, 0, m_hi)], beams, probe, window=kinked & (s - idx >= k1))
    snap = jax.tree.map(
        lambda a, b: jnp.where(
            (idx >= s).reshape((-1,) + (1,) * (a.ndim - 1)),
            a[jnp.clip(idx - s, 0, m_hi)],
            b[jnp.clip(s - idx, 0, m_hi)],
        ),
        snap_up,
        snap_down,
    )
    between = kinked & (idx >= k1) & (idx < j)
    below = ~kinked | (idx < k1)

    def path(i):
        return jnp.where(below, smooth[i], jnp.where(between, snap[i], top[i]))

    f, df = path(1), path(2)
    z_path = jnp.where((below)[:, None], smooth[0], jnp.where(between[:, None], snap[0], top[0]))
    strains = jax.vmap(lambda z: strain(z, rod))(jnp.concatenate([tension[0][:0:-1], z_path]))
    good = jnp.where(
        below, jnp.where(smooth_top, stable_top, stable_up), jnp.where(between, snap[3] & (snap[4] == 0), stable_top)
    )
    ok = jnp.all(good) & jnp.all(tension[3] & (tension[4] == 0))
    # the kinks, on the symmetric branches' Hermite interpolants
    a1, b1 = jnp.clip(k1 - 1, 0, m_hi - 1), jnp.clip(k1, 1, m_hi)
    a2, b2 = jnp.clip(j - 1, 0, m_hi - 1), jnp.clip(j, 1, m_hi)

    def kink(branch, a, b):
        u = hermite_root(grid[a], grid[b], branch[5][a], branch[5][b], branch[6][a], branch[6][b])
        value, slope = hermite(grid[a], grid[b], branch[1][a], branch[1][b], branch[2][a], branch[2][b], u)
        return grid[a] + u * (grid[b] - grid[a]), value, slope

    e1, f1, s1 = kink(up, a1, b1)
    e2, f2, s2 = kink(top, a2, b2)

    def snap_slope(e0, f0, i):  # the quadratic through the kink and the snap-through node i
        return 2 * (snap[1][i] - f0) / (grid[i] - e0) - snap[2][i]

    t1, t2 = snap_slope(e1, f1, b1), snap_slope(e2, f2, a2)
    # a path the inverted branch's continuation turned through (`smooth_top`), with the
    # turns too sharp for the symmetric branch's: its corners as kinks, the first where
    # the symmetric branch turns unstable (as a kink is found), the second where the
    # tangents of the nodes either side of the turn back onto the inverted branch meet
    # Both continuations can turn through (a profile about 1e-3 mm off symmetry), onto
    # different sides of the pitchfork: the branch from rest then turns unstable only
    # at its fold near the second turn, and the first corner is the inverted branch's
    # own, where its tangents either side of its first maximum meet, as the second's
    # do (docs/beams.md, "The path")
    jr = jnp.min(jnp.where((idx > 0) & (top[2] <= 0), idx, m_hi + 1))  # the node after the first maximum
    through = smooth_top & (k1 > jr)

    def corner(i):  # where the tangents of the inverted branch's nodes i - 1 and i meet
        a, b = jnp.clip(i - 1, 0, m_hi - 1), jnp.clip(i, 1, m_hi)
        fa, da, fb, db = top[1][a], top[2][a], top[1][b], top[2][b]
        meet = (fb - fa + da * grid[a] - db * grid[b]) / jnp.where(da != db, da - db, 1.0)
        e = jnp.clip(meet, grid[a], grid[b])
        return e, fa + da * (e - grid[a]), da, b

    ec, fc, dc, bc = (jnp.where(through, x, y) for x, y in zip(corner(jr), (e1, f1, s1, b1)))  # the first corner
    j2 = jnp.min(jnp.where((idx > jnp.where(through, jr, k1)) & (top[2] > 0), idx, m_hi + 1))
    e5, f5, d5, b5 = corner(j2)  # the second

    def top_slope(e0, f0, i):  # the quadratic through a corner and the path's node i
        return 2 * (top[1][i] - f0) / (grid[i] - e0) - top[2][i]

    corners = jnp.stack([ec, ec, e5, e5]), jnp.stack([fc, fc, f5, f5])
    corner_d = jnp.stack([dc, top_slope(ec, fc, bc), d5, top_slope(e5, f5, b5)])
    # a smooth path's turning points (its first maximum, then minimum), solved (`_turn`)
    first = (down[-1], tension[1][-1], tension[2][-1])
    rise = (smooth[2][:-1] > 0) & (smooth[2][1:] <= 0)
    ia = jnp.argmax(rise)
    fall = (jnp.arange(m_hi) > ia) & (smooth[2][:-1] < 0) & (smooth[2][1:] >= 0)
    ib = jnp.argmax(fall)
    has = ~kinked & jnp.stack([jnp.any(rise), jnp.any(rise) & jnp.any(fall)])

    def turns():  # both in one mapped loop
        i = jnp.stack([ia, ib])
        return jax.vmap(lambda z, a, b: _turn(rod, z, a, b, beams))(smooth[0][i], grid[i], grid[i + 1])

    (e3, e4), (f3, f4) = jax.lax.cond(kinked, lambda: (jnp.full(2, first[0]), jnp.full(2, first[1])), turns)
    has = jnp.repeat(has, 2)
    # nodes: tension (below 0), the grid, and each kink twice (left side, right side),
    # or a smooth path's turning points twice (slope 0); unused, the lowest node
    kink_e = jnp.where(kinked, jnp.stack([e1, e1, e2, e2]), jnp.where(has, jnp.stack([e3, e3, e4, e4]), first[0]))
    kink_f = jnp.where(kinked, jnp.stack([f1, f1, f2, f2]), jnp.where(has, jnp.stack([f3, f3, f4, f4]), first[1]))
    kink_d = jnp.where(kinked, jnp.stack([s1, t1, t2, s2]), jnp.where(has, 0.0, first[2]))
    kink_e, kink_f, kink_d = (
        jnp.where(smooth_top, a, b) for a, b in zip((*corners, corner_d), (kink_e, kink_f, kink_d))
    )
    e_all = jnp.concatenate([down[:0:-1], grid, kink_e])
    f_all = jnp.concatenate([tension[1][:0:-1], f, kink_f])
    d_all = jnp.concatenate([tension[2][:0:-1], df, kink_d])
    order = jnp.argsort(e_all, stable=True)
    return BeamCurve(
        e=e_all[order],
        f=f_all[order],
        df=d_all[order],
        ok=ok & (~kinked | ((k1 >= 1) & (j > k1) & (j <= m_hi))) & (~smooth_top | ((k1 >= 1) & (j2 <= m_hi))),
        kinked=kinked | smooth_top,
        kinks=jnp.where(smooth_top, jnp.stack([ec, e5]), jnp.stack([e1, e2])),
        turn_nodes=kink_e,
        phase0=tuple(
            jnp.concatenate([t[:0:-1], u]) for t, u in zip((down, tension[1], tension[2]), (grid, smooth[1], smooth[2]))
        ),
        phase1=(grid, top[1], top[2]),
        strain=(jnp.concatenate([down[:0:-1], grid]), *strains),
    )
