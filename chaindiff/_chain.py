"""The chain: N bistable elements in series with viscous dampers at the inner nodes
(docs/model.md, "The chain"), and the effects a scene may add to it.

Units: mm, N, s; damping in N s/mm; rates in mm/s.

The ODE state `y` holds one coordinate `q_i` per element, followed by one internal
coordinate per element whose series spring folds back:

- a plain element: q_i = e_i, its elongation;
- an element with a stiff series spring (k_s > max |k_b| on the spinodal branch):
  q_i = e_b,i, the elongation of its bistable part. Then e_i = q_i + F_b(q_i)/k_s is
  explicit and dq_i/dt = (de_i/dt) / (1 + k_b(q_i)/k_s) is well defined, so the
  combined law needs neither an extra state nor an inner solve;
- an element whose series spring folds (snap-back, k_s < max |k_b|): q_i = e_i and
  an internal coordinate z = e_b,i with a small internal damping eta,
  eta dz/dt = k_s (e_i - z) - F_b(z). This keeps the snap-back well posed.

Two more effects, each only where the scene asks for it:

- material damping: a damper eta_i (N s/mm) in parallel with element i, so the
  element carries F_i + eta_i de_i/dt. The inner node velocities then solve a
  tridiagonal system (c_j + eta_j-1 + eta_j) u_j - eta_j-1 u_j-1 - eta_j u_j+1 =
  F_j - F_j-1 (0-based elements, element j between nodes j and j+1; u_N = v);
- cart masses m_j (kg) at the inner nodes (inertia): the state gains the node
  velocities w_j, m_j dw_j/dt + c_j w_j = F_j + eta_j de_j/dt - F_j-1 - eta_j-1
  de_j-1/dt, de_i/dt = w_i+1 - w_i (w_0 = 0, w_N = v). m -> 0 is the overdamped chain.

State layout: [q (N), z (one per folding spring), w (N-1, with masses)].

An effect the chain does not have adds no state and no operation to the vector
field: with only plain elements the field is exactly de/dt = W F(e) + v e_N.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._errors import LawError
from ._laws import AbstractLaw, Extrema, LawStack, phase_of
from ._series_springs import FOLD_DAMPING_FRACTION, bistable_elongations, compliance, series_springs
from ._session import start
from ._vector_field import MASS_UNIT, field

__all__ = ["FOLD_DAMPING_FRACTION", "MASS_UNIT", "Chain", "Element"]


class Element(eqx.Module):
    """One element: a bistable law, optionally with a linear spring in series.

    **Arguments:**
    - `law`: the bistable part's force law.
    - `series_spring`: stiffness k_s of the series spring in N/mm (the paper's safety
      pin released), or `None`.
    - `series_damping`: internal damping (N s/mm) used only if the spring folds;
      default `FOLD_DAMPING_FRACTION` times the chain's smallest node damping.
    - `material_damping`: a damper (N s/mm) in parallel with the element, or `None`.
    """

    law: AbstractLaw
    series_spring: Float[Array, ""] | None = None
    series_damping: Float[Array, ""] | None = None
    material_damping: Float[Array, ""] | None = None

    def __check_init__(self):
        if self.series_spring is not None and not float(self.series_spring) > 0:
            raise LawError("series_spring must be a positive stiffness (N/mm)")
        if self.material_damping is not None:
            if not float(self.material_damping) > 0:
                raise LawError("material_damping must be a positive damping (N s/mm)")
            if self.series_spring is not None:
                raise LawError("material damping together with a series spring is not modelled")

    @property
    def folds(self) -> bool:
        """Whether the series spring is softer than the steepest spinodal slope."""
        if self.series_spring is None:
            return False
        return float(self.series_spring) < self.law.spinodal_stiffness()


def _node_damping(damping: ArrayLike, n: int) -> Float[Array, " n_minus_1"]:
    """The damping (N s/mm) of the n - 1 inner nodes, from one value or n - 1, checked."""
    damping = jnp.asarray(damping, dtype=float)
    if damping.ndim == 0:
        damping = jnp.full((n - 1,), damping)
    if damping.shape != (n - 1,):
        raise LawError(
            f"damping must be one number or a list of {n - 1} (one per inner node), got shape {damping.shape}"
        )
    if not isinstance(damping, jax.core.Tracer) and not bool(jnp.all(damping > 0)):
        raise LawError("damping must be positive")
    return damping


def _node_masses(masses: ArrayLike, n: int) -> Float[Array, " n_minus_1"] | None:
    """The cart masses (kg) of the n - 1 inner nodes, from one value or n - 1, checked
    (None for a single element, which has no inner node)."""
    masses = jnp.asarray(masses, dtype=float)
    if masses.ndim == 0:
        masses = jnp.full((n - 1,), masses)
    if masses.shape != (n - 1,):
        raise LawError(f"masses must be one number or a list of {n - 1} (one per inner node, kg)")
    if not isinstance(masses, jax.core.Tracer) and not bool(jnp.all(masses > 0)):
        raise LawError("masses must be positive (kg)")
    return None if n < 2 else masses


def _stroke(stroke: ArrayLike) -> Float[Array, " 2"]:
    """The driven end's travel `(lo, hi)` (mm), checked."""
    stroke = jnp.asarray(stroke, dtype=float)
    if stroke.shape != (2,):
        raise LawError(f"stroke must be a range (lo, hi) of the chain's length in mm, got shape {stroke.shape}")
    if not isinstance(stroke, jax.core.Tracer) and not (bool(jnp.all(jnp.isfinite(stroke))) and stroke[0] < stroke[1]):
        raise LawError(f"stroke must satisfy lo < hi (mm), got [{float(stroke[0]):g}, {float(stroke[1]):g}]")
    return stroke


class Chain(eqx.Module):
    """N elements in series, element 1 at the fixed wall, element N at the driven end.

    Build it with `Chain(elements, damping, masses=None, stroke=None)`: `elements` a
    sequence of `Element` or of laws; `damping` one value for every inner node or
    `(N-1,)` values, in N s/mm; `masses` (kg) the same way, or `None` for the
    overdamped chain; `stroke` `(lo, hi)` (mm), the travel of the driven end: the motor
    cannot take the chain's length L = sum e_i outside it (a solve that would stops
    with `RESULTS.stroke_ended`), or `None` for a motor that goes as far as the chain
    needs.

    The fields are PyTrees of differentiable parameters: the laws as one batch
    (`LawStack`, stacked by class: `chain.laws[k]` is the k-th class's stack), the
    node damping, the series springs. Which element is what is static.
    """

    laws: LawStack
    damping: Float[Array, " n_minus_1"]
    spring_stiffness: Float[Array, " n_spring"]
    fold_stiffness: Float[Array, " n_fold"]
    fold_damping: Float[Array, " n_fold"]
    material_damping: Float[Array, " n_material"]
    masses: Float[Array, " n_minus_1"] | None
    stroke: Float[Array, " 2"] | None
    spring_index: tuple[int, ...] = eqx.field(static=True)
    fold_index: tuple[int, ...] = eqx.field(static=True)
    material_index: tuple[int, ...] = eqx.field(static=True)
    n: int = eqx.field(static=True)

    def __init__(
        self,
        elements: Sequence[Element | AbstractLaw],
        damping: ArrayLike,
        masses: ArrayLike | None = None,
        stroke: ArrayLike | None = None,
    ):
        start()  # the compilation cache and the float64 check, once per process (`_session`)
        elements = [e if isinstance(e, Element) else Element(e) for e in elements]
        if len(elements) == 0:
            raise LawError("a chain needs at least one element")
        n = len(elements)
        damping = _node_damping(damping, n)
        self.laws = LawStack([e.law for e in elements])
        self.damping = damping
        self.n = n
        springs = series_springs(elements, damping)
        self.spring_index, self.fold_index, self.spring_stiffness, self.fold_stiffness, self.fold_damping = springs
        self.material_index = tuple(i for i, e in enumerate(elements) if e.material_damping is not None)
        self.material_damping = jnp.asarray(
            [float(elements[i].material_damping) for i in self.material_index], dtype=float
        )
        self.masses = None if masses is None else _node_masses(masses, n)
        self.stroke = None if stroke is None else _stroke(stroke)

    # -- structure -----------------------------------------------------------------

    @property
    def state_size(self) -> int:
        """Length of the ODE state: N, plus one per folding series spring, plus N - 1
        node velocities with cart masses."""
        return self.n + len(self.fold_index) + (self.n - 1 if self.masses is not None else 0)

    @property
    def tridiagonal(self) -> bool:
        """Whether the vector field's Jacobian is tridiagonal in the state: the bare
        model, where element i's rate depends on the forces of elements i - 1, i and
        i + 1 only (series springs that do not fold keep it so; folding springs, cart
        masses and material damping add states or couple every node). Implicit solves
        then factor three diagonals (`_tridiagonal`)."""
        return not self.fold_index and self.masses is None and not self.material_index

    @property
    def _nf(self) -> int:
        return self.n + len(self.fold_index)

    def _with_velocities(self, y: Float[Array, " k"]) -> Float[Array, " state"]:
        """A state at rest: zero node velocities appended where the chain has masses."""
        if self.masses is None:
            return y
        return jnp.concatenate([y, jnp.zeros(self.n - 1, y.dtype)])

    @property
    def law_index(self) -> tuple[tuple[int, ...], ...]:
        """Which elements (0-based) each stack of `laws` holds."""
        return self.laws.index

    def law(self, i: int) -> AbstractLaw:
        """The bistable law of element `i` (0-based), unstacked."""
        return self.laws.law(i)

    def with_law(self, i: int, law: AbstractLaw) -> Chain:
        """This chain with element `i`'s bistable law (0-based, as `law`) replaced by
        `law`, of the same class and shapes (for a curved beam: the same segments and
        nodes). Traceable and differentiable in `law`: `Chain(...)` itself is not
        (it checks its laws with concrete values), so a function of a law's
        parameters builds the chain once and replaces the law inside, as in
        `chain.with_law(0, CurvedBeam.from_curve(g, beam_curve(g)))` (docs/beams.md,
        "Derivatives of a chain's results")."""
        return eqx.tree_at(lambda c: c.laws, self, self.laws.with_law(i, law))

    # -- per-element quantities -------------------------------------------------------

    def bistable_force(self, p: Float[Array, " n"], branch=None) -> Float[Array, " n"]:
        """Force (N) of each element's bistable part at its elongation `p` (mm); with
        `branch` (see `stage_vector_field`), on the given branches."""
        return self.laws.force(p, branch)

    def bistable_stiffness(self, p: Float[Array, " n"], branch=None) -> Float[Array, " n"]:
        """dF_b/dp (N/mm) of each element's bistable part."""
        return self.laws.stiffness(p, branch)

    @eqx.filter_jit
    def extrema(self) -> Extrema:
        """Extrema of each element's bistable part, fields of shape `(N,)`."""
        return self.laws.extrema()

    @eqx.filter_jit
    def law_range(self, extrema: Extrema | None = None) -> tuple[Float[Array, " n"], Float[Array, " n"]] | None:
        """Per element, the bistable-part elongations (mm) between which its law is
        valid (`AbstractLaw.valid_range`: it turns over beyond them), or None where no
        law of the chain can turn over (tri-linear laws), so that solves of such a
        chain carry no guard at all. `extrema` may be passed in when computed."""
        if not self.laws.can_turn_over:
            return None
        return self.laws.law_range(self.extrema() if extrema is None else extrema)

    @eqx.filter_jit
    def rest_phase1(self) -> Float[Array, " n"]:
        """Bistable-part elongation (mm) of each element at rest in phase 1 under zero
        force (NaN where the phase-1 branch has no zero)."""
        return self.laws.rest_phase1()

    # -- state <-> physical quantities ------------------------------------------------

    def phase_coordinates(self, y: Float[Array, " state"]) -> Float[Array, " n"]:
        """Elongation (mm) of each element's bistable part: what its phase depends on."""
        q = y[: self.n]
        if self.fold_index:
            q = q.at[np.asarray(self.fold_index)].set(y[self.n : self._nf])
        return q

    def elongations(self, y: Float[Array, " state"]) -> Float[Array, " n"]:
        """Elongation e_i (mm) of each whole element."""
        q = y[: self.n]
        if self.spring_index:
            idx = np.asarray(self.spring_index)
            q = q.at[idx].add(self.bistable_force(q)[idx] / self.spring_stiffness)
        return q

    def length(self, y: Float[Array, " state"]) -> Float[Array, ""]:
        """The chain's length L = sum e_i (mm): the position of the driven end."""
        return jnp.sum(self.elongations(y))

    def forces(self, y: Float[Array, " state"]) -> Float[Array, " n"]:
        """Elastic force (N) carried by each element (without a parallel damper's
        eta de/dt, which needs the rates)."""
        f = self.bistable_force(self.phase_coordinates(y))
        if self.fold_index:
            idx = np.asarray(self.fold_index)
            f = f.at[idx].set(self.fold_stiffness * (y[idx] - y[self.n : self._nf]))
        return f

    @eqx.filter_jit
    def phases(self, y: Float[Array, " state"]) -> Float[Array, " n"]:
        """Phase code of each element (0, 1, 2 for "0", "s", "1")."""
        return phase_of(self.phase_coordinates(y), self.extrema())

    def state_from_phase_coordinates(self, p: Float[Array, " n"]) -> Float[Array, " state"]:
        """The state at rest-consistent internal coordinates: bistable parts at `p`,
        series springs carrying the same force as their bistable part."""
        if not self.fold_index:
            return self._with_velocities(p)
        idx = np.asarray(self.fold_index)
        fb = self.bistable_force(p)[idx]
        q = p.at[idx].add(fb / self.fold_stiffness)
        return self._with_velocities(jnp.concatenate([q, p[idx]]))

    def state_from_elongations(self, e: Float[Array, " n"]) -> Float[Array, " state"]:
        """Invert `elongations` at rest: find the bistable-part elongations whose
        element elongations are `e`. Exact for plain chains; a Newton solve per spring."""
        e = jnp.asarray(e, dtype=float)
        if not (self.spring_index or self.fold_index):
            return self._with_velocities(e)
        p = bistable_elongations(self, e)  # a Newton solve per sprung element
        if not self.fold_index:
            return self._with_velocities(p)
        idx = np.asarray(self.fold_index)
        return self._with_velocities(jnp.concatenate([p.at[idx].set(e[idx]), p[idx]]))

    def rest_state(self, phase1: Sequence[bool] | None = None) -> Float[Array, " state"]:
        """Rest at zero force: each element at e = 0, or at the zero of its phase-1
        branch where `phase1[i]` (default: all in phase 0)."""
        p = jnp.zeros(self.n)
        if phase1 is not None and any(phase1):
            p = jnp.where(jnp.asarray(phase1), self.rest_phase1(), p)
        return self.state_from_phase_coordinates(p)

    # -- dynamics --------------------------------------------------------------------

    def vector_field(
        self, t: Float[Array, ""], y: Float[Array, " state"], rate: Float[Array, ""]
    ) -> Float[Array, " state"]:
        """dy/dt at time t (s) for input rate `rate` = dL/dt (mm/s).

        Node balance c_j dx_j/dt = F_{j+1} - F_j for the inner nodes, x_0 fixed,
        dx_N/dt = rate; de_i/dt = dx_i/dt - dx_{i-1}/dt.
        """
        del t
        return field(self, y, rate, None)

    def stage_vector_field(self, t, y: Float[Array, " state"], args) -> Float[Array, " state"]:
        """The vector field of a stage up to its first crossing, `args = (rate, branch)`.

        `branch[i]` is -1 for the element's own law, or the phase (0 or 2) whose branch
        it stays on: a candidate cannot leave its branch before the stage's first
        crossing, so using that branch's smooth extension changes nothing before the
        event, and removes the kink of a tri-linear law from the step that contains it
        (the event is then located, and differentiated, on a smooth solution).
        """
        del t
        rate, branch = args
        return field(self, y, rate, branch)

    def elongation_thresholds(self) -> tuple[Float[Array, " n"], Float[Array, " n"]]:
        """Whole-element elongations (mm) at each element's force maximum and minimum:
        eps_max + f_max/k_s and eps_min + f_min/k_s (the bistable part's without a
        series spring)."""
        ext, c = self.extrema(), compliance(self)
        return ext.eps_max + ext.f_max * c, ext.eps_min + ext.f_min * c

    def turnovers(self) -> np.ndarray:
        """Per element, the bistable part's elongation (mm) where its law turns over
        past eps_min (`turnover_points`), inf where it does not (concrete)."""
        return self.turnover_points()[:, 1]

    def turnover_points(self) -> np.ndarray:
        """`(N, 2)`: per element, where its law turns over in compression (below 0) and
        past eps_min (mm, concrete; -inf / inf where it does not)."""
        return self.laws.turnover_points()

    def relaxation_time(self) -> float:
        """A characteristic relaxation time c/k (s) from the phase-0 slopes, concrete."""
        ext = self.extrema()
        k = float(jnp.max(ext.f_max / ext.eps_max))
        c = float(jnp.min(self.damping)) if self.n > 1 else 1.0
        return c / k
