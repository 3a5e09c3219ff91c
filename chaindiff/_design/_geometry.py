"""A design in geometry (`vary: geometry`, docs/design.md, "Designing in geometry"):
how the parameters u move the tuned elements' curved beams, and the beams' laws
linearised in u at the point a step is taken from.

Parameters u, one row per tuned element: the relative change of each dimension the
design moves (`DesignSpec.geometry`, in the order of `GEOMETRY`): p = p_0 (1 + u),
with p = [apex, thickness values (clamp to midpoint), span, width] (mm), those named.

The laws are not recomputed inside the design step's compiled programs: a beam's law
is a whole path of rod equilibria (`beam_curve`), and tracing it into every solve,
every forward-mode tangent and the loss's reverse pass would compile for many
minutes. Instead each step starts from `linearised(u)`: the laws at u and their
derivatives in u (forward mode through every equilibrium by the implicit function
theorem, one program for all tuned elements), so that inside the step the laws are
L(u') = L(u) + dL/du (u' - u). At u' = u, where the step evaluates them, they and
their derivatives are the beams' own, exactly: the step's loss and gradient are those
of the beam model. Only the optimizer's step then moves u; the loop (`_loop.run`)
recomputes the laws once u has moved far from where they were computed
(`DesignSpec.relinearise`), and a step that meets the goals on laws from elsewhere is
taken again on the beams' own.

Units: mm, N, MPa.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._beam._geometry import BeamGeometry
from .._beam._path import NODES, beam_curve
from .._chain import Chain
from .._laws import CurvedBeam
from .._programs import program
from ._spec import GEOMETRY, DesignSpec


def parameters(law: CurvedBeam, names: tuple[str, ...]) -> np.ndarray:
    """The dimensions `names` (mm) of one beam law, in `GEOMETRY` order: `(d,)`."""
    g = law.geometry
    values = {
        "apex": [float(g.apex)],
        "thickness": [float(x) for x in np.asarray(g.thickness)],
        "span": [float(g.span)],
        "width": [float(g.width)],
    }
    return np.asarray([x for name in GEOMETRY if name in names for x in values[name]])


def labels(law: CurvedBeam, names: tuple[str, ...]) -> list[str]:
    """The names of `parameters`' entries ("thickness[2]" for a profile's third value)."""
    k = int(np.asarray(law.geometry.thickness).shape[0])
    out = []
    for name in GEOMETRY:
        if name in names:
            out += [f"thickness[{j}]" for j in range(k)] if name == "thickness" and k > 1 else [name]
    return out


def geometry_at(base: BeamGeometry, p, names: tuple[str, ...]) -> BeamGeometry:
    """`base` with the dimensions `names` set to `p` (`parameters`' layout; traceable)."""
    k = base.thickness.shape[0]
    at, fields = 0, {}
    for name in GEOMETRY:
        if name in names:
            size = k if name == "thickness" else 1
            fields[name] = p[at : at + size] if name == "thickness" else p[at]
            at += size
    return BeamGeometry(
        fields.get("span", base.span),
        fields.get("apex", base.apex),
        fields.get("thickness", base.thickness),
        fields.get("width", base.width),
        base.modulus,
        base.beams,
    )


def law_at(template: CurvedBeam, base: BeamGeometry, p, names: tuple[str, ...]):
    """The law of `base` with the dimensions `names` at `p` (`parameters`' layout),
    with `template`'s static settings, and whether the rod model followed its path
    over the whole stroke: `(law, ok)` (traceable)."""
    g = geometry_at(base, p, names)
    curve = beam_curve(g, template.segments, NODES, template.stroke)
    return CurvedBeam.from_curve(g, curve, template.segments, template.stroke, template.material), curve.ok


@program
def _laws_and_tangents(template: CurvedBeam, geometries: BeamGeometry, p, names: tuple[str, ...]):
    """The laws of the beams `geometries` (stacked, `(t,)`) with the dimensions
    `names` at `p` `(t, d)`, and their derivatives in p: `(laws, tangents, ok)`, the
    tangents' leaves `(t, d, ...)`. `template` carries the laws' static settings."""

    def law_of(g, p):
        return law_at(template, g, p, names)

    def one(g, p):
        (law, ok), (d_law, _) = jax.vmap(lambda t: jax.jvp(lambda q: law_of(g, q), (p,), (t,)), out_axes=(None, 0))(
            jnp.eye(p.shape[0], dtype=p.dtype)
        )
        return law, d_law, ok

    # one element after the other: the path's loops under vmap run every member until
    # the slowest is done, and its conds take both sides (two elements of demo 5:
    # 397 ms by lax.map, 1332 ms by vmap, 2-core CPU; docs/development.md)
    return jax.lax.map(lambda a: one(*a), (geometries, p))


def _floats(tree):
    return eqx.filter(tree, eqx.is_inexact_array)


class BeamLinearisation(eqx.Module):
    """The tuned beams' laws at `u_ref` (`laws`: a `CurvedBeam` stack of the tuned
    rows) and their derivatives in u (`tangents`: the same structure, leaves
    `(t, d, ...)`), by `linearise`; for a robust design also those of every drawn
    print, the beams at p0 (1 + u_ref + du_k) (`drawn`, `drawn_tangents`: leaves
    `(K, t, ...)` and `(K, t, d, ...)`; else None)."""

    laws: CurvedBeam
    tangents: CurvedBeam  # its inexact arrays only (`eqx.filter`)
    u_ref: jax.Array
    drawn: CurvedBeam | None = None  # its inexact arrays only, as `tangents`
    drawn_tangents: CurvedBeam | None = None

    def at(self, u) -> CurvedBeam:
        """The laws linearised at `u_ref`, at `u` (exact at `u_ref`; traceable)."""
        return _moved(self.laws, self.tangents, u - self.u_ref)

    def drawn_at(self, k, u) -> CurvedBeam:
        """Drawn print `k`'s laws linearised at `u_ref`, at `u`: the beams at
        p0 (1 + u + du_k), exact at `u_ref` (traceable, `k` too)."""
        pick = lambda tree: jax.tree.map(lambda x: x[k], tree)  # noqa: E731
        laws = eqx.combine(pick(self.drawn), eqx.filter(self.laws, eqx.is_inexact_array, inverse=True))
        return _moved(laws, pick(self.drawn_tangents), u - self.u_ref)


def _moved(laws: CurvedBeam, tangents: CurvedBeam, du) -> CurvedBeam:
    """`laws` moved by `du` `(t, d)` along `tangents` (leaves `(t, d, ...)`)."""
    moved = jax.tree.map(lambda x, dx: x + jnp.einsum("td...,td->t...", dx, du), _floats(laws), tangents)
    return eqx.combine(moved, laws)


def parameter_array(geometry: BeamGeometry, names: tuple[str, ...]):
    """The dimensions `names` of a stack of beam geometries (`(t,)` leaves), in
    `parameters`' layout: `(t, d)` (traceable)."""
    columns = {
        "apex": geometry.apex[:, None],
        "thickness": geometry.thickness.reshape(geometry.apex.shape[0], -1),
        "span": geometry.span[:, None],
        "width": geometry.width[:, None],
    }
    return jnp.concatenate([columns[name] for name in GEOMETRY if name in names], axis=1)


def linearise(stack: CurvedBeam, rows: tuple[int, ...], p0, u, names: tuple[str, ...], draws=None):
    """`BeamLinearisation` of the beams at `rows` of `stack` at parameters u `(t, d)`
    (p = p0 (1 + u)), with those of the drawn prints at u + draws[k] where `draws`
    `(K, t, d)` is given (one program for all), and which of them the rod model
    followed over the whole stroke (`(t,)` bools; with draws `(1 + K, t)`, the nominal
    beams first)."""
    r = jnp.asarray(rows)
    tuned = jax.tree.map(lambda x: x[r], stack)
    t = len(rows)
    zero = jnp.zeros((1, *u.shape), u.dtype)
    shifts = zero if draws is None else jnp.concatenate([zero, jnp.asarray(draws, u.dtype)])
    count = shifts.shape[0]
    p = (p0 * (1 + u + shifts)).reshape(count * t, -1)
    geometries = jax.tree.map(lambda x: jnp.tile(x, (count,) + (1,) * (x.ndim - 1)), tuned.geometry)
    laws, d_laws, ok = _laws_and_tangents(jax.tree.map(lambda x: x[0], stack), geometries, p, names)
    # dL/du = dL/dp p0 (p = p0 (1 + u + du_k), per dimension)
    scale = jnp.tile(p0, (count, 1))
    d_laws = jax.tree.map(lambda dx: dx * scale.reshape(scale.shape + (1,) * (dx.ndim - 2)), _floats(d_laws))
    if draws is None:
        return BeamLinearisation(laws, d_laws, u), ok
    split = lambda tree, sl: jax.tree.map(lambda x: x[sl], tree)  # noqa: E731
    per_draw = lambda tree: jax.tree.map(lambda x: x[t:].reshape((count - 1, t) + x.shape[1:]), tree)  # noqa: E731
    nominal = split(laws, slice(0, t))
    lin = BeamLinearisation(
        nominal,
        split(d_laws, slice(0, t)),
        u,
        per_draw(_floats(laws)),
        per_draw(d_laws),
    )
    return lin, ok.reshape(count, t)


def with_tuned(chain: Chain, stack: int, rows: tuple[int, ...], laws: CurvedBeam) -> Chain:
    """`chain` with the rows `rows` of its law stack `stack` replaced by `laws`."""
    r = jnp.asarray(rows)
    new = jax.tree.map(lambda old, x: old.at[r].set(x), _floats(chain.laws[stack]), _floats(laws))
    return eqx.tree_at(lambda c: c.laws[stack], chain, eqx.combine(new, chain.laws[stack]))


def designed_beams(chain: Chain, spec: DesignSpec, visited=None) -> list[dict]:
    """Every curved-beam element of `chain` as a maker needs it: its dimensions (mm),
    material, predicted extrema (mm, N), its largest strain (a fraction) over the
    elongations its cycles visit (`visited[i]`: [lo, hi] mm, as the safety check saw
    them; else from rest to its second stable state, the part every cycle visits) and
    where that range is (`strain_range`), what of the printer's bounds it breaks
    (`printable`: empty when none) and which it sits at (`at_bounds`)."""
    out = []
    for i in range(chain.n):
        law = chain.laws.law(i)
        if not isinstance(law, CurvedBeam):
            continue
        g, ext = law.geometry, law.extrema()
        t = [float(x) for x in np.asarray(g.thickness)]
        within = tuple(visited[i]) if visited else (0.0, float(law.rest_phase1()))
        peak = law.peak_strain(within)
        row = {
            "element": i + 1,
            "span": float(g.span),
            "apex": float(g.apex),
            "thickness": t[0] if len(t) == 1 else t,
            "width": float(g.width),
            "beams": g.beams,
            "material": None if law.material is None else law.material.name,
            "modulus": float(g.modulus),
            **{k: float(getattr(ext, k)) for k in ("eps_max", "f_max", "eps_min", "f_min")},
            "strain": peak["total"],
            "strain_range": [float(x) for x in within],
            "allowable_strain": None if law.material is None else float(law.material.allowable_strain),
        }
        row["printable"] = printable(row, spec)
        row["at_bounds"] = at_bounds(row, spec)
        out.append(row)
    for a, b, gap in indistinct(out, spec.printer.distinct):
        for row, other in ((a, b), (b, a)):
            row["printable"].append(
                f"differs from element {other['element']} by at most {gap:.3g} mm in every dimension "
                f"(distinct {spec.printer.distinct:g} mm): the two prints could be mixed up"
            )
    return out


def dimensions(row: dict) -> np.ndarray:
    """A designed beam's dimensions (mm: apex, every thickness value, span, width)."""
    return np.asarray([row["apex"], *np.atleast_1d(row["thickness"]), row["span"], row["width"]], float)


def indistinct(rows: list[dict], distinct: float) -> list[tuple[dict, dict, float]]:
    """The pairs of designed beams (`designed_beams`' rows) whose every dimension
    differs by less than `distinct` mm, each with its largest difference (mm). Beams
    of different profile lengths are told apart by their profiles."""
    out = []
    for k, a in enumerate(rows):
        for b in rows[k + 1 :]:
            da, db = dimensions(a), dimensions(b)
            if da.shape == db.shape and a["beams"] == b["beams"]:
                gap = float(np.max(np.abs(da - db)))
                if gap < distinct:
                    out.append((a, b, gap))
    return out


AT_BOUND = 1.05  # a dimension within 5 % of a printer bound (or a strain within 5 % of the allowable) sits at it


def printable(row: dict, spec: DesignSpec) -> list[str]:
    """What of the printer's bounds (`Printer`) and the material's strain one
    designed beam (`designed_beams`' row) breaks: sentences, empty when it keeps them."""
    return _bounds(row, spec, 1.0, "is below", "is above")


def at_bounds(row: dict, spec: DesignSpec) -> list[str]:
    """Which printer bounds one designed beam (`designed_beams`' row) sits at, within
    `AT_BOUND`: the bounds that bind where a goal is not met."""
    return _bounds(row, spec, AT_BOUND, "at", "at")


def _bounds(row: dict, spec: DesignSpec, slack: float, below: str, above: str) -> list[str]:
    """Each printer bound (and the allowable strain) that `row` is past when every
    bound is moved `slack` towards it (1: the bounds it breaks), as a sentence."""
    pr, out = spec.printer, []
    t = float(np.min(np.atleast_1d(row["thickness"])))
    if t < slack * pr.min_thickness:
        out.append(f"thickness {t:.4g} mm {below} min_thickness {pr.min_thickness:g} mm")
    allowed = row["allowable_strain"]
    strain = allowed if pr.strain and allowed is not None and np.isfinite(allowed) else np.inf
    for name, value, bound in (
        ("span", row["span"], pr.max_span),
        ("width", row["width"], pr.max_width),
        ("largest strain", row["strain"], strain),
    ):
        if value * slack > bound:
            if name == "largest strain":
                out.append(f"{name} {100 * value:.3g} % {above} the allowable {100 * bound:.3g} %")
            else:
                out.append(f"{name} {value:.4g} mm {above} max_{name} {bound:g} mm")
    return out
