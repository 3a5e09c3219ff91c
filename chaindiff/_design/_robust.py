"""Fabrication and motor error: perturbed chains, and the Monte-Carlo probability that
a chain meets its design targets under both.

Error model (stated, so that a probability means something):

- fabrication: each element's f_max and f_min change by relative errors
  (delta_max, delta_min), independent and uniform in +-robust.f_max and +-robust.f_min;
  the elongations eps_max and eps_min of the extrema do not move. A polynomial law gets
  the quartic p added with p(0) = 0, p(eps_max) = delta_max f_max, p(eps_min) =
  delta_min f_min and p' = 0 at both, so its extrema are exactly the perturbed values
  at the same elongations; a tri-linear law has f_max and f_min scaled (k1 kept).
- fabrication in mm (a design in geometry, `robust: {thickness, apex, span, width}`):
  each curved-beam element's dimension changes by an absolute error uniform in
  +-tolerance mm, independent between elements and dimensions; a thickness profile
  moves as a whole (one offset for all its values: a printer's line width, off for
  the whole beam). The forces follow from the rod model: the Monte-Carlo check
  recomputes every drawn beam's law; the design's loss linearises every drawn print
  at its own geometry in each step (`_geometry.linearise(..., draws)`), so that its
  laws and their derivatives in u are the rod model's where the step evaluates them.
- motor: the rate the motor delivers is the commanded one plus a constant offset,
  uniform in +-robust.motor mm/s (a calibration error, one per chain drawn).

A drawn chain meets a target if the target element wins the stage at every one of
`rates_per_target` commanded rates spread over the target interval (classified by
the event-located first crossing, not by the loss). Units: mm, N, s.
"""

from __future__ import annotations

from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._batch import crossings_by_speed
from .._chain import Chain
from .._errors import ChainDiffError
from .._laws import CurvedBeam, Extrema, Polynomial, Trilinear
from .._programs import program
from .._solver import Solver
from .._start import stage_candidates, start_phases, start_state
from ._geometry import labels, law_at, parameters, with_tuned
from ._spec import MIN_SPEED, Robust, Target


def fabrication_errors(robust: Robust, n: int, count: int, seed: int) -> np.ndarray:
    """`count` draws of relative (f_max, f_min) errors for `n` elements, shape
    (count, n, 2), uniform in +-robust.f_max and +-robust.f_min."""
    u = np.random.default_rng(seed).uniform(-1.0, 1.0, (count, n, 2))
    return u * np.asarray([robust.f_max, robust.f_min])


def dimension_errors(robust: Robust, names: tuple[str, ...], p0, count: int, seed: int) -> np.ndarray:
    """`count` draws of the relative change u of the beams' dimensions `names`
    (`_geometry.labels`: "apex", "thickness[1]", ...) at p0 `(t, d)` mm: shape
    `(count, t, d)`, p0 (1 + u) = p0 + error, the error uniform in +-tolerance mm per
    element and dimension (one for a whole thickness profile); zero for a dimension
    without a tolerance."""
    p0 = np.asarray(p0, float)
    tol = dict(robust.tolerances)
    dims = list(tol)
    draw = np.random.default_rng([seed, 2]).uniform(-1.0, 1.0, (count, p0.shape[0], len(dims))) * [tol[k] for k in dims]
    out = np.zeros((count, *p0.shape))
    for k, label in enumerate(names):
        key = label.split("[")[0]
        if key in tol:
            out[:, :, k] = draw[:, :, dims.index(key)] / p0[:, k]
    return out


def motor_errors(robust: Robust, count: int, seed: int) -> np.ndarray:
    """`count` motor offsets (mm/s), uniform in +-robust.motor."""
    return np.random.default_rng([seed, 1]).uniform(-robust.motor, robust.motor, count)


def _extrema_quartic(eps_max, d_max, eps_min, d_min):
    """Coefficients c1..c4 of p(e) = c1 e + ... + c4 e^4 with p(eps_max) = d_max,
    p(eps_min) = d_min, p'(eps_max) = p'(eps_min) = 0 (forces in N)."""
    k = jnp.arange(1, 5, dtype=float)

    def value(e):
        return e**k

    def slope(e):
        return k * e ** (k - 1)

    a = jnp.stack([value(eps_max), slope(eps_max), value(eps_min), slope(eps_min)])
    return jnp.linalg.solve(a, jnp.stack([d_max, 0.0 * d_max, d_min, 0.0 * d_min]))


def perturbed(chain: Chain, delta: Float[Array, "n 2"], extrema: Extrema | None = None) -> Chain:
    """`chain` with f_max and f_min of element i changed by the relative errors
    delta[i] (the extrema elongations kept). Differentiable in the chain and delta.
    `extrema` are `chain`'s, where computed already; the perturbed chain's are
    `perturbed_extrema(extrema, delta)`."""
    ext = chain.extrema() if extrema is None else extrema
    laws = []
    for stack, idx in zip(chain.laws, chain.law_index):
        i = jnp.asarray(idx)
        d_max, d_min = delta[i, 0] * ext.f_max[i], delta[i, 1] * ext.f_min[i]
        if isinstance(stack, Polynomial):
            if stack.coeffs.shape[-1] < 5:
                raise ChainDiffError("robust design needs polynomial laws of degree >= 4 (the error quartic)")
            c = jax.vmap(_extrema_quartic)(ext.eps_max[i], d_max, ext.eps_min[i], d_min)
            stack = eqx.tree_at(lambda s: s.coeffs, stack, stack.coeffs.at[:, 1:5].add(c))
        elif isinstance(stack, Trilinear):
            stack = eqx.tree_at(lambda s: (s.f_max, s.f_min), stack, (stack.f_max + d_max, stack.f_min + d_min))
        else:
            raise ChainDiffError(f"fabrication error is not modelled for {type(stack).__name__} laws")
        laws.append(stack)
    return eqx.tree_at(lambda c: c.laws.stacks, chain, tuple(laws))


def perturbed_extrema(extrema: Extrema, delta: Float[Array, "n 2"]) -> Extrema:
    """The extrema of `perturbed(chain, delta)` from those of `chain`: exact by
    construction (the error quartic has p' = 0 at both extrema elongations and the
    values asked there; a tri-linear law keeps its elongations), so no search of the
    perturbed law is needed."""
    return Extrema(
        extrema.eps_max, extrema.f_max * (1 + delta[:, 0]), extrema.eps_min, extrema.f_min * (1 + delta[:, 1])
    )


@dataclass(frozen=True)
class MonteCarlo:
    """Outcome of a Monte-Carlo check: `probability` that a drawn chain meets every
    target, its binomial standard error, the probability of each target alone,
    `count` draws, and `failed` solves (counted as not met)."""

    probability: float
    stderr: float
    per_target: tuple[float, ...]
    count: int
    failed: int
    seed: int

    def as_dict(self) -> dict:
        return {
            "probability": self.probability,
            "stderr": self.stderr,
            "per_target": list(self.per_target),
            "count": self.count,
            "failed_solves": self.failed,
            "seed": self.seed,
        }


def beam_draws(chain: Chain, robust: Robust, count: int, seed: int):
    """`count` chains drawn with the tolerances in mm of `robust` on every curved-beam
    element, their laws recomputed by the rod model: `(chains, ok)`, every array of
    `chains` with a leading draw axis, `ok` `(count,)` where every drawn beam's path
    was followed and is bistable (else the draw counts as failed)."""
    stacks = [k for k, laws in enumerate(chain.laws) if isinstance(laws, CurvedBeam)]
    if not stacks:
        raise ChainDiffError("tolerances in mm need curved-beam elements; the chain has none")
    stack = stacks[0]
    rows = tuple(range(len(chain.law_index[stack])))
    laws = [chain.laws.law(i) for i in chain.law_index[stack]]
    names = tuple(name for name, _ in robust.tolerances)
    p0 = np.stack([parameters(law, names) for law in laws])
    p = p0 * (1 + dimension_errors(robust, tuple(labels(laws[0], names)), p0, count, seed))
    drawn, ok = _beam_laws(chain.laws[stack], jnp.asarray(p.reshape(-1, p0.shape[1])), names)
    drawn = jax.tree.map(lambda x: x.reshape((count, len(rows)) + x.shape[1:]), drawn)
    ok = np.asarray(ok).reshape(count, len(rows))
    bistable = np.asarray(jax.vmap(jax.vmap(lambda law: law.extrema().f_min))(drawn)) < 0
    chains = jax.vmap(lambda laws: with_tuned(chain, stack, rows, laws))(drawn)
    return chains, np.all(ok & bistable, axis=1)


@program
def _beam_laws(stack: CurvedBeam, p, names: tuple[str, ...]):
    """The laws of the beams of `stack` (cycled over its rows) with the dimensions
    `names` at `p` `(m, d)`: a `CurvedBeam` stack of m laws and `(m,)` oks, one beam
    after the other (`lax.map`, as `_geometry._laws_and_tangents`)."""
    t = stack.e.shape[0]
    template = jax.tree.map(lambda x: x[0], stack)
    geometries = jax.tree.map(lambda x: jnp.tile(x, (p.shape[0] // t,) + (1,) * (x.ndim - 1)), stack.geometry)

    return jax.lax.map(lambda a: law_at(template, *a, names), (geometries, p))


@program
def _starts(chains, initial, direction):
    """The drawn `chains`' extrema and stage start states (a leading draw axis)."""
    return jax.vmap(lambda c: (c, c.extrema(), start_state(c, direction, initial)))(chains)


@program
def _drawn(chain, deltas, initial, direction):
    """The drawn chains (every array with a leading draw axis), their extrema and their
    stage start states: what `monte_carlo` sweeps."""
    nominal = chain.extrema()

    def draw(delta):
        c = perturbed(chain, delta, nominal)
        return c, perturbed_extrema(nominal, delta), start_state(c, direction, initial)

    return jax.vmap(draw)(deltas)


def monte_carlo(
    chain: Chain,
    targets: tuple[Target, ...],
    robust: Robust,
    solver: Solver = Solver(),
    count: int | None = None,
    seed: int | None = None,
    rates_per_target: int = 9,
) -> MonteCarlo:
    """Probability that `chain`, drawn with fabrication and motor error, meets every
    target (see the module docstring for the error model: tolerances in mm where
    `robust` has them, `beam_draws`). The same draws for every target, so the per-draw
    verdict is a joint one."""
    count = robust.mc if count is None else count
    seed = robust.seed + 1 if seed is None else seed  # not the draws a design trained on
    if robust.in_mm:
        beams, usable = beam_draws(chain, robust, count, seed)
    else:
        deltas, usable = jnp.asarray(fabrication_errors(robust, chain.n, count, seed)), np.ones(count, bool)
    offsets = motor_errors(robust, count, seed)
    met = np.ones((len(targets), count), bool)
    failed = int(np.sum(~usable)) * len(targets)
    for k, t in enumerate(targets):
        init = None if t.initial is None else jnp.asarray(t.initial)
        mask = stage_candidates(start_phases(chain, t.direction, init), t.direction)
        if robust.in_mm:
            drawn = _starts(beams, init, jnp.asarray(t.direction))
        else:
            drawn = _drawn(chain, deltas, init, jnp.asarray(t.direction))
        drawn = jax.tree.map(np.asarray, drawn)
        # every draw at every commanded speed (plus its offset), in the sweeps' batches
        speeds = np.linspace(t.rates[0], t.rates[1], rates_per_target)
        draw = np.repeat(np.arange(count), speeds.size)
        v = np.maximum(np.tile(speeds, count) + offsets[draw], MIN_SPEED)
        chains, extrema, y0 = jax.tree.map(lambda x, rows=draw: x[rows], drawn)
        c = crossings_by_speed(
            chains, y0, np.broadcast_to(mask, (v.size, chain.n)), v, np.full(v.size, t.direction), solver, extrema,
            batched=True,
        )  # fmt: skip
        winner = np.where(c.ok, c.winner, -1)
        w = winner.reshape(count, speeds.size)
        failed += int(np.sum((w < 0) & usable[:, None]))
        met[k] = np.all(w == t.element - 1, axis=1) & usable
    joint = np.all(met, axis=0)
    p = float(np.mean(joint))
    return MonteCarlo(
        p, float(np.sqrt(max(p * (1 - p), 1e-300) / count)), tuple(float(x) for x in met.mean(1)), count, failed, seed
    )
