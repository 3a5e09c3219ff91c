"""The curved-beam element as a force law (docs/beams.md, "The law"): its path
(`_path.beam_curve`) as a piecewise cubic Hermite interpolant, built once per geometry.

Between nodes the force is the cubic through both nodes' values and slopes (C1 inside
each smooth piece; at a kink the two nodes at one e carry the two sides' slopes, so
the law has the kink itself). The extrema are the interpolant's: on a kink, the kink;
elsewhere the zero of the cubic's slope. Its two stable branches extend smoothly past
the extrema along the symmetric branches they came from (to the first grid node past
the kink, then along its tangent: `branch_force`), so that a stage solved up to its
first crossing sees no kink. The law is valid over the computed
stroke; past it a chain's solve stops with "left the range where its law is valid".
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._beam._geometry import BeamGeometry, discretise
from .._beam._materials import MATERIALS, Material
from .._beam._path import NODES, SEGMENTS, STROKE, BeamCurve, beam_curve, hermite, hermite_root
from .._errors import LawError
from .._programs import program
from ._base import AbstractLaw, Extrema, _law_root


class StrainWarning(UserWarning):
    """A beam whose largest strain over the part of its path a cycle visits is above
    its material's allowable strain (`CurvedBeam.strain_check`)."""


def _nodes_up_to(eps, below: int, above: int, lo, hi):
    """How many of a path's evenly spaced nodes are at or below `eps` (mm, any
    shape): the `below` nodes lo k / below (k = 1 ... below, lo < 0: the tension side,
    none where `below` is 0) and the `above` + 1 nodes hi j / above (j = 0 ... above).
    Arithmetic, not a search: a node's own e may round to either side of it, which
    moves `eps` to the neighbouring segment's end, where the interpolant is the same."""
    count = jnp.clip(jnp.floor(eps * above / hi).astype(int) + 1, 0, above + 1)
    if below:
        r = jnp.maximum(jnp.ceil(eps * below / lo).astype(int), 1)
        count = count + jnp.clip(below - r + 1, 0, below)
    return count


def _evaluate(e_nodes, f, df, eps, count):
    """The interpolant on the sorted nodes `e_nodes` and its slope at `eps` (any
    shape), extended by its end tangents past the nodes; `count`: how many nodes are
    at or below `eps` (its segment starts at the last of them: the second of a kink's
    two nodes at one e starts the segment after it)."""
    eps = jnp.asarray(eps, dtype=f.dtype)
    i = jnp.clip(count - 1, 0, e_nodes.shape[0] - 2)
    a, b = e_nodes[i], e_nodes[i + 1]
    u = (eps - a) / jnp.where(b > a, b - a, 1.0)
    value, slope = hermite(e_nodes[i], e_nodes[i + 1], f[i], f[i + 1], df[i], df[i + 1], jnp.clip(u, 0.0, 1.0))
    below, above = eps < e_nodes[0], eps > e_nodes[-1]
    value = jnp.where(
        below, f[0] + df[0] * (eps - e_nodes[0]), jnp.where(above, f[-1] + df[-1] * (eps - e_nodes[-1]), value)
    )
    slope = jnp.where(below, df[0], jnp.where(above, df[-1], slope))
    return value, slope


def _turn(e_nodes, f, df, start, rising: bool):
    """The first local maximum (`rising`: the slope turns from + to -) or minimum of
    the interpolant at or after node `start`: (e, f, segment). At a kink the node
    itself; inside a segment the zero of the cubic's slope (`_laws._law_root`)."""
    k = e_nodes.shape[0]
    idx = jnp.arange(k - 1)
    sign = 1.0 if rising else -1.0
    turns = (idx >= start) & (sign * df[:-1] > 0) & (sign * df[1:] <= 0)
    i = jnp.argmax(turns)
    a, b = e_nodes[i], e_nodes[i + 1]
    kink = b <= a
    data = (a, jnp.where(kink, a + 1.0, b), f[i], f[i + 1], df[i], df[i + 1])

    def slope(u, data):
        return hermite(*data, u)[1]

    u, _ = _law_root(slope, jax.grad(slope), data, jnp.asarray(0.5), jnp.asarray(0.0), jnp.asarray(1.0))
    value = hermite(*data, u)[0]
    return jnp.where(kink, a, a + u * (data[1] - a)), jnp.where(kink, f[i], value), i


class CurvedBeam(AbstractLaw):
    """The force law of a double curved beam element (`BeamGeometry`), computed by
    the rod model over its stroke: nodes `e` (mm), forces `f` (N) and slopes `df`
    (N/mm) of the path, and of the two symmetric branches that extend its stable ones
    (`branch0`, `branch1`: `(e, f, df)`), and the e of the path's four nodes off
    its grids (`turn_nodes`: each kink twice, or each turning point of a smooth path
    twice; the lowest node, where it has none) by which a
    force finds its segment (`_counts`). Build it with `CurvedBeam.of(geometry)`;
    every array is differentiable in the geometry."""

    e: Float[Array, " K"]
    f: Float[Array, " K"]
    df: Float[Array, " K"]
    branch0: tuple
    branch1: tuple
    geometry: BeamGeometry
    strains: tuple
    turn_nodes: Float[Array, " 4"]
    segments: int = eqx.field(static=True, default=SEGMENTS)
    stroke: tuple = eqx.field(static=True, default=STROKE)
    material: Material | None = eqx.field(static=True, default=None)

    can_turn_over = True

    @classmethod
    def of(
        cls,
        geometry: BeamGeometry,
        segments: int = SEGMENTS,
        nodes: int = NODES,
        stroke=STROKE,
        material: Material | None = None,
    ) -> CurvedBeam:
        """The law of `geometry` (`beam_curve`, then checked: the path must be found and
        the beam bistable, f_min < 0); `material` (`MATERIALS`), where known, gives the
        allowable strain and the density (`strain_check`, `mass`)."""
        stroke = tuple(float(x) for x in stroke)
        curve = _curve(geometry, segments, nodes, stroke)
        law = cls.from_curve(geometry, curve, segments, stroke, material)
        _check_beam(law, curve)
        return law

    @classmethod
    def from_curve(
        cls, geometry: BeamGeometry, curve: BeamCurve, segments: int = SEGMENTS, stroke=STROKE, material=None
    ) -> CurvedBeam:
        """The law of `curve` (`beam_curve` of `geometry`, traced or not)."""
        return cls(
            curve.e,
            curve.f,
            curve.df,
            curve.phase0,
            curve.phase1,
            geometry,
            curve.strain,
            curve.turn_nodes,
            segments,
            tuple(stroke),
            material,
        )

    def mass(self) -> float | None:
        """The beams' mass (g: their volume times the material's density; the clamps
        and the shuttle not counted), or None where no material is known. Concrete."""
        if self.material is None or not np.isfinite(self.material.density):
            return None
        return float(beam_volume(self.geometry)) * self.material.density * 1e-3

    def strain_check(self) -> str | None:
        """Where the largest strain between rest and the second stable state (the part
        of the path every cycle visits) exceeds the material's allowable strain: a
        sentence with both values; else None (also where no material is known)."""
        if self.material is None or not np.isfinite(self.material.allowable_strain):
            return None
        within = (0.0, float(self.rest_phase1()))
        peak = self.peak_strain(within)
        allowed = self.material.allowable_strain
        if peak["total"] <= allowed:
            return None
        return (
            f"its largest strain between rest and its second stable state is {100 * peak['total']:.2f} % "
            f"(at e = {peak['e']:.4g} mm, x = {peak['x']:.4g} mm from the clamp), above {self.material.name}'s "
            f"allowable {100 * allowed:.2f} %"
        )

    def peak_strain(self, within=None) -> dict:
        """The largest strains (fractions) over the path's grid nodes with e in
        `within` (mm, default the whole stroke): `total` (bending plus axial at a
        surface fibre) with the `e` (mm) and the `x` along the beam (mm from the clamp)
        where it is, and the largest `bending` and `axial` strains alone. Concrete."""
        e, total, bending, axial, x = (np.asarray(a) for a in self.strains)
        lo, hi = (-np.inf, np.inf) if within is None else within
        inside = np.flatnonzero((e >= lo) & (e <= hi))
        k = inside[np.argmax(total[inside])]
        return {
            "total": float(total[k]),
            "e": float(e[k]),
            "x": float(x[k]),
            "bending": float(np.max(bending[inside])),
            "axial": float(np.max(axial[inside])),
        }

    def scene_spec(self) -> dict:
        """The element's law as scene data (`law: curved_beam`)."""
        g = self.geometry
        t = [float(x) for x in np.asarray(g.thickness)]
        spec = {
            "law": "curved_beam",
            **{k: float(getattr(g, k)) for k in ("span", "apex")},
            "thickness": t[0] if len(t) == 1 else t,
            "width": float(g.width),
            "modulus": float(g.modulus),
            "beams": g.beams,
        }
        if self.material is not None:
            if self.material.name in MATERIALS:
                spec["material"] = self.material.name
            if np.isfinite(self.material.allowable_strain):  # a modulus alone has none
                spec["allowable_strain"] = self.material.allowable_strain
        if self.stroke != STROKE:
            spec["stroke"] = list(self.stroke)
        if self.segments != SEGMENTS:
            spec["segments"] = self.segments
        return spec

    def _counts(self, eps):
        """How many nodes of the path, of `branch0` and of `branch1` are at or below
        `eps` (`_evaluate`): the path's are `beam_curve`'s evenly spaced grids in
        tension and over the stroke (`branch0` both, `branch1` the stroke's), and its
        four nodes off them (`turn_nodes`), counted without a search."""
        eps = jnp.asarray(eps, dtype=self.f.dtype)
        above = self.branch1[0].shape[0] - 1
        below = self.branch0[0].shape[0] - 1 - above
        lo, hi = (x * self.geometry.apex for x in self.stroke)
        grid = _nodes_up_to(eps, 0, above, lo, hi)
        both = _nodes_up_to(eps, below, above, lo, hi)
        turns = jnp.sum(self.turn_nodes <= eps[..., None], axis=-1)
        return both + turns, both, grid

    def force(self, eps):
        return _on_path(self, eps)[0]

    def stiffness(self, eps):
        return _on_path(self, eps)[1]

    def branch_force(self, eps, branch):
        return _on_branches(self, eps, branch)[0]

    def branch_stiffness(self, eps, branch):
        return _on_branches(self, eps, branch)[1]

    def extrema(self):
        start = jnp.argmax(self.e >= 0)
        e_max, f_max, i = _turn(self.e, self.f, self.df, start, rising=True)
        e_min, f_min, _ = _turn(self.e, self.f, self.df, i + 1, rising=False)
        return Extrema(e_max, f_max, e_min, f_min)

    def rest_phase1(self):
        ext = self.extrema()
        cross = (self.e[:-1] >= ext.eps_min) & (self.f[:-1] < 0) & (self.f[1:] >= 0)
        i = jnp.argmax(cross)
        u = hermite_root(self.e[i], self.e[i + 1], self.f[i], self.f[i + 1], self.df[i], self.df[i + 1])
        zero = self.e[i] + u * (self.e[i + 1] - self.e[i])
        return jnp.where(jnp.any(cross) & (ext.f_min < 0), zero, jnp.nan)

    def valid_range(self, extrema):
        del extrema
        return self.e[0], self.e[-1]

    def range_message(self, element, where, low, edge):
        end = self.stroke[0] if low else self.stroke[1]
        return (
            f"element {element} left the range its law was computed over: {where}, past the "
            f"{'lower' if low else 'upper'} end of its stroke (e = {edge:.4g} mm, {end:g} x apex: "
            f"{'in compression' if low else 'in tension past its second stable state'}); the rod model's curve "
            "ends there: give the element a wider `stroke` (in units of its apex), or keep the input within it"
        )

    def spinodal_stiffness(self):
        ext = self.extrema()
        inside = (self.e >= float(ext.eps_max)) & (self.e <= float(ext.eps_min))
        return float(np.max(np.abs(np.asarray(self.df)[np.asarray(inside)])))


# A law's force and stiffness, each one jitted function of the law's arrays. A stage's
# vector field is traced about 15 times (the solver's stages, its loop's body twice),
# each time under several transformations (vmap over members and over the stack of
# laws, the loop, custom derivatives), where every jnp operation costs 1-2 ms to trace:
# inlined, the path's interpolant made a 64-member stage program of two beams trace in
# 7 s (4835 equations); as a call traced once and reused, 2 s (569), the same program
# compiled and run (docs/development.md, "Tracing a beam's law once").
@jax.jit
def _on_path(law: CurvedBeam, eps):
    """(F, dF/de) of the path at `eps` (mm, any shape)."""
    return _evaluate(law.e, law.f, law.df, eps, law._counts(eps)[0])


@jax.jit
def _on_branches(law: CurvedBeam, eps, branch):
    """(F, dF/de) at `eps` on `branch` (0 or 2: the smooth extension of that stable
    branch; else the path itself)."""
    path, both, grid = law._counts(eps)
    own = _evaluate(law.e, law.f, law.df, eps, path)
    b0 = _evaluate(*law.branch0, eps, both)
    b1 = _evaluate(*law.branch1, eps, grid)
    return tuple(jnp.where(branch == 0, x, jnp.where(branch == 2, y, z)) for x, y, z in zip(b0, b1, own))


def beam_volume(geometry: BeamGeometry, segments: int = SEGMENTS) -> Float[Array, ""]:
    """The volume of the element's beams (mm^3): arc length times thickness times
    width, both halves of every beam."""
    rod = discretise(geometry, segments)
    t_seg = 0.5 * (rod.thickness_nodes[1:] + rod.thickness_nodes[:-1])
    return 2 * geometry.beams * geometry.width * jnp.sum(rod.length * t_seg)


@program
def _curve(geometry: BeamGeometry, segments: int, nodes: int, stroke) -> BeamCurve:
    """`beam_curve` as one of the project's programs: compiled once per geometry shape
    and kept in the compilation cache, traced programs included (`_programs`)."""
    return beam_curve(geometry, segments, nodes, stroke)


def _check_beam(law: CurvedBeam, curve: BeamCurve) -> None:
    if isinstance(law.f, jax.core.Tracer):
        return
    if not bool(curve.ok):
        single = "" if jax.config.jax_enable_x64 else "; in float32, as here, it cannot: enable jax_enable_x64"
        raise LawError(
            "curved_beam: the rod model could not follow this beam's path over its stroke "
            f"(an equilibrium did not converge, or a node is unstable under displacement control){single}"
        )
    ext = law.extrema()
    if not float(ext.f_min) < 0:
        q = float(law.geometry.slenderness)
        raise LawError(
            f"curved_beam: this geometry is not bistable (f_min = {float(ext.f_min):.4g} N >= 0): "
            f"apex/thickness Q = {q:.3g}, and a uniform shallow arch needs Q > 4/sqrt(3) = 2.309"
        )
