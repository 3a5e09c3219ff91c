"""Beams fitted to a law (docs/beams.md, "Beams fitted to a law"): the geometry of a
double curved beam whose force law is closest to a given law (polynomial, tri-linear,
another beam) or to measured points, by gradient descent through the rod model.

The loss, over the target's curve from rest to its second stable state (or the
measured points): the mean square of the force difference over the target's f_max
squared, plus, for a target law, the squared relative errors of its four extrema.
The varied dimensions (`vary`, any of apex, thickness (the profile's values, kept
mirror-symmetric about the quarter span: its first half is varied, the second mirrors
it, from the start's first half), span and width) are optimised in log space with Adam
(optax), each kept within its bounds and
the arch within the range the model is checked for (apex at most 0.15 of the span)
after every step; a step whose beam is not a bistable beam the rod model can follow
is undone and the step size halved. The fit runs the rod at the law's own 200
segments, so that every step is checked on the law a scene then loads.

Why symmetric profiles: half the free values. A profile close to mirror-symmetric
but not exactly (an imperfect pitchfork) is followed too (`_path._advance`,
`_path._turn`; docs/beams.md, "Imperfect pitchforks").
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .._beam._geometry import BeamGeometry
from .._beam._materials import Material
from .._beam._path import NODES, SEGMENTS, STROKE, beam_curve
from .._errors import LawError
from ._base import AbstractLaw
from ._curved_beam import CurvedBeam

VARY = ("apex", "thickness", "span", "width")
FIT_SEGMENTS = SEGMENTS
CURVE_POINTS = 64  # points of a target law's curve the loss compares
DEFAULT_BOUNDS = {"apex": (0.5, 30.0), "thickness": (0.4, 5.0), "span": (10.0, 200.0), "width": (1.0, 20.0)}
MAX_APEX_SPAN = 0.15  # the steepest arch the law's accuracy is checked for (docs/beams.md, "Accuracy")


@dataclass(frozen=True)
class BeamFit:
    """A fitted beam: its `law` (`CurvedBeam`, at the default segments), the `residual`
    (root mean square of the force difference over the target's points, over the
    target's f_max), each extremum's relative error (`errors`: eps_max, f_max,
    eps_min, f_min; empty for measured points), the `steps` taken and the final `loss`."""

    law: CurvedBeam
    residual: float
    errors: dict
    steps: int
    loss: float

    def to_dict(self) -> dict:
        return {
            "beam": self.law.scene_spec(),
            "residual": self.residual,
            "extrema_errors": self.errors,
            "steps": self.steps,
            "loss": self.loss,
        }

    def summary(self) -> str:
        spec = self.law.scene_spec()
        t = spec["thickness"]
        t = f"{t:.4g}" if isinstance(t, float) else "[" + ", ".join(f"{x:.4g}" for x in t) + "]"
        errs = ", ".join(f"{k} {100 * v:+.2f} %" for k, v in self.errors.items())
        return (
            f"beam span {spec['span']:.4g}, apex {spec['apex']:.4g}, thickness {t}, width {spec['width']:.4g} mm: "
            f"residual {100 * self.residual:.2f} % of f_max" + (f"; extrema {errs}" if errs else "")
        )


def _target(target, n: int = CURVE_POINTS):
    """`(e, f, extrema or None)` (numpy) of a target law (from rest to its second
    stable state, or to 1.5 eps_min where it has none) or of measured points `(e, f)`."""
    if isinstance(target, AbstractLaw):
        ext = target.extrema()
        rest = float(target.rest_phase1())
        top = rest if np.isfinite(rest) else 1.5 * float(ext.eps_min)
        e = np.linspace(0.0, top, n)
        extrema = np.array([float(ext.eps_max), float(ext.f_max), float(ext.eps_min), float(ext.f_min)])
        return e, np.asarray(target.force(e), float), extrema
    e, f = (np.asarray(x, float) for x in target)
    if e.shape != f.shape or e.ndim != 1 or e.size < 4:
        raise LawError("a beam fit's measured points need matching e and f arrays of at least 4 points")
    return e, f, None


def _unpack(x, template: BeamGeometry, slots):
    """The geometry with the varied dimensions `exp(x)` in `slots` (name, index)."""
    values = {k: getattr(template, k) for k in ("span", "apex", "width", "modulus")}
    thickness = template.thickness
    last = thickness.shape[0] - 1
    for j, (name, k) in enumerate(slots):
        v = jnp.exp(x[j])
        if name == "thickness":  # mirror-symmetric about the quarter span (module docstring)
            thickness = thickness.at[k].set(v).at[last - k].set(v)
        else:
            values[name] = v
    return BeamGeometry(values["span"], values["apex"], thickness, values["width"], values["modulus"], template.beams)


def _loss(x, template, slots, e, f, extrema):
    g = _unpack(x, template, slots)
    curve = beam_curve(g, FIT_SEGMENTS, NODES, STROKE)
    law = CurvedBeam.from_curve(g, curve, FIT_SEGMENTS, STROKE)
    scale = jnp.max(jnp.abs(f)) if extrema is None else extrema[1]
    loss = jnp.mean((law.force(e) - f) ** 2) / scale**2
    if extrema is not None:
        ext = law.extrema()
        got = jnp.stack([ext.eps_max, ext.f_max, ext.eps_min, ext.f_min])
        loss = loss + jnp.sum((got / extrema - 1) ** 2)
        fine = curve.ok & (ext.f_min < 0)
    else:
        fine = curve.ok
    return loss, fine


_value_and_grad = jax.jit(jax.value_and_grad(_loss, has_aux=True), static_argnums=(2,))


def fit_loss(geometry: BeamGeometry, target, vary=("apex", "thickness", "span")):
    """The fit's loss at `geometry` (module docstring) as a function of the log of the
    varied dimensions, and that log: `(loss, x0)`, `loss(x) -> (value, fine)`
    (differentiable; tests/test_beam_fit.py checks its gradient)."""
    slots = _slots(geometry, vary)
    e, f, extrema = _target(target)
    x0 = jnp.log(jnp.array([_value(geometry, s) for s in slots]))
    ext = None if extrema is None else jnp.asarray(extrema)
    return (lambda x: _loss(x, geometry, slots, jnp.asarray(e), jnp.asarray(f), ext)), x0


def _slots(geometry: BeamGeometry, vary) -> tuple:
    bad = [v for v in vary if v not in VARY]
    if bad or not vary:
        raise LawError(f"a beam fit varies some of {', '.join(VARY)}, got {list(vary)}")
    slots = []
    for name in VARY:
        if name in vary:
            k = (geometry.thickness.shape[0] + 1) // 2 if name == "thickness" else 1
            slots += [(name, i) for i in range(k)]
    return tuple(slots)


def _value(g: BeamGeometry, slot) -> float:
    name, k = slot
    return float(g.thickness[k]) if name == "thickness" else float(getattr(g, name))


def _project(x, slots, bounds):
    """`x` (log dimensions) within the bounds, and the apex within MAX_APEX_SPAN of
    the span."""
    x = np.array(x, float)
    for j, (name, _) in enumerate(slots):
        lo, hi = bounds[name]
        x[j] = np.clip(x[j], np.log(lo), np.log(hi))
    names = [s[0] for s in slots]
    if "apex" in names:
        a = names.index("apex")
        span = np.exp(x[names.index("span")]) if "span" in names else None
        if span is not None:
            x[a] = min(x[a], np.log(MAX_APEX_SPAN * span))
    return x


def fit_beam(
    target,
    start: BeamGeometry,
    vary=("apex", "thickness", "span"),
    bounds: dict | None = None,
    material: Material | None = None,
    steps: int = 300,
    learning_rate: float = 0.03,
    tolerance: float = 1e-10,
) -> BeamFit:
    """The beam closest to `target` (an `AbstractLaw`, or measured points `(e, f)`
    in mm and N), from `start`, varying `vary` within `bounds` (mm, `{name: (lo,
    hi)}`, defaults `DEFAULT_BOUNDS`), for at most `steps` Adam steps or until the loss
    changes by less than `tolerance` over 20 steps (module docstring)."""
    import optax

    bounds = {**DEFAULT_BOUNDS, **(bounds or {})}
    for name, (lo, hi) in bounds.items():
        if not (0 < lo < hi):
            raise LawError(f"a beam fit's bounds for {name} must satisfy 0 < lo < hi, got [{lo}, {hi}]")
    slots = _slots(start, vary)
    e, f, extrema = _target(target)
    args = (start, slots, jnp.asarray(e), jnp.asarray(f), None if extrema is None else jnp.asarray(extrema))
    x = _project(np.log([_value(start, s) for s in slots]), slots, bounds)
    (loss, fine), grad = _value_and_grad(jnp.asarray(x), *args)
    if not bool(fine) or not np.isfinite(float(loss)):
        raise LawError("a beam fit's start is not a bistable beam the rod model can follow: give another start")
    rate = learning_rate
    opt = optax.adam(rate)
    state = opt.init(jnp.asarray(x))
    history, taken = [float(loss)], 0
    for _ in range(steps):
        update, new_state = opt.update(grad, state)
        trial = _project(np.asarray(x) + np.asarray(update), slots, bounds)
        (t_loss, t_fine), t_grad = _value_and_grad(jnp.asarray(trial), *args)
        taken += 1
        if not bool(t_fine) or not np.isfinite(float(t_loss)) or float(t_loss) > 4 * history[-1]:
            rate /= 2  # undo, and take smaller steps
            if rate < 1e-4 * learning_rate:
                break
            opt = optax.adam(rate)
            state = opt.init(jnp.asarray(x))
            continue
        x, loss, grad, state = trial, t_loss, t_grad, new_state
        history.append(float(loss))
        if len(history) > 20 and abs(history[-21] - history[-1]) < tolerance:
            break
    g = _unpack(jnp.asarray(x), start, slots)
    g = BeamGeometry(*(np.asarray(getattr(g, k)) for k in ("span", "apex", "thickness", "width", "modulus")), g.beams)
    law = CurvedBeam.of(g, segments=SEGMENTS, material=material)
    got = law.force(jnp.asarray(e))
    scale = float(np.max(np.abs(f))) if extrema is None else float(extrema[1])
    residual = float(np.sqrt(np.mean((np.asarray(got) - f) ** 2))) / scale
    errors = {}
    if extrema is not None:
        ext = law.extrema()
        got_ext = [float(ext.eps_max), float(ext.f_max), float(ext.eps_min), float(ext.f_min)]
        errors = {k: got_ext[i] / extrema[i] - 1 for i, k in enumerate(("eps_max", "f_max", "eps_min", "f_min"))}
    return BeamFit(law, residual, errors, taken, float(loss))


def start_geometry(
    target, material: Material, beams: int = 2, span: float = 60.0, width: float = 5.0, profile: int = 3
) -> BeamGeometry:
    """A start for `fit_beam` from the target's extrema: a uniform cosine double beam
    has e_min near 1.85 apex and, per beam, f_max near 740 E I apex / span^3 at Q ~ 8
    (docs/beams.md), so the apex from e_min and the thickness from f_max; where that
    thickness is below a printable 0.4 mm, 0.4 mm and the width from f_max instead
    (within the default bounds). Thickness uniform over `profile` values."""
    e, f, extrema = _target(target)
    e_min = extrema[2] if extrema is not None else float(e[np.argmin(f)])
    f_max = extrema[1] if extrema is not None else float(np.max(f))
    apex = min(e_min / 1.85, MAX_APEX_SPAN * span)
    per_width = beams * 740.0 * material.modulus * apex / (12 * span**3)  # N / (mm t^3)
    t = (f_max / (per_width * width)) ** (1 / 3)
    if t < 0.4:
        t = 0.4
        width = float(np.clip(f_max / (per_width * t**3), *DEFAULT_BOUNDS["width"]))
    t = float(min(t, apex / 2.5))
    return BeamGeometry(span, apex, [t] * profile if profile > 1 else t, width, material.modulus, beams)


def closest_beams(chain, requests: dict, measured: dict | None = None, log=None) -> dict:
    """The beam closest to the law of every element `i` of `requests` (0-based: a
    `BeamRequest`, the element's `fit: {beam: {...}}`) of `chain` (`fit_beam`, from
    the request's start or `start_geometry`), fitted to its measured points where
    `measured[i]` (a `FitReport`) has them: `{i: BeamFit}`. What `chaindiff fit`
    writes, and where a design in geometry of laws starts (`_scene_write.with_beams`
    puts them in a scene)."""
    fits = {}
    for i, request in sorted(requests.items()):
        report = (measured or {}).get(i)
        target = (report.eps, report.force) if report is not None else chain.law(i)
        start = request.start or start_geometry(
            target, request.material, request.beams, request.span, request.width, request.profile
        )
        if log is not None:
            log(f"element {i + 1}: fitting a beam ({', '.join(request.vary)}) ...")
        fits[i] = fit_beam(target, start, request.vary, request.bounds, request.material, request.steps)
    return fits
