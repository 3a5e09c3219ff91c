"""What a design asks for: rate intervals in which given elements must win given
stages, constraints the laws must keep, and how they are parsed from a scene's
`design` section.

Units: rates |v| in mm/s, forces N, elongations mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._direction import Direction
from .._errors import SceneError

MIN_SPEED = 1e-6  # mm/s: slowest |v| sampled, so that a rate less the motor error stays positive (by hand)
DEGREES = (3, 12)  # design.degree: from a cubic, the lowest degree with two extrema, to 12 (by hand)


@dataclass(frozen=True)
class Target:
    """`element` (an element number, counted from 1) must win the stage of `direction`
    ("extend" / "contract", or +1 / -1; kept as a `Direction`) from `initial`
    (elongations at rest in mm, or `None` for the default start) for every |v| in
    `rates` (mm/s)."""

    direction: int
    element: int
    rates: tuple[float, float]
    initial: tuple[float, ...] | None = None

    def __post_init__(self):
        object.__setattr__(self, "direction", Direction.of(self.direction))

    @property
    def stage_key(self):
        return (self.direction, self.initial)

    def describe(self) -> str:
        where = "" if self.initial is None else f" from {list(self.initial)}"
        return (
            f"{Direction(self.direction)}{where}: element {self.element} on [{self.rates[0]:g}, {self.rates[1]:g}] mm/s"
        )


@dataclass(frozen=True)
class Constraints:
    """Constraints every design step keeps (each can be switched off).

    - `bistable`: stiffness above `stiffness_floor` (N/mm) wherever a chain takes the
      element outside its spinodal branch, negative curvature at eps_max and positive
      at eps_min. Phase 0 is checked in compression down to where the chain's cycles
      take it (`_loss.checked_range`): by default where the element, at `STIFFENING`
      of its stiffness at zero, carries `COMPRESSION_MARGIN` times the most negative
      force a cycle needs (the smallest f_min of the chain: the last element to snap
      back needs it, and every closed element carries it then), and at least 2
      eps_max; or `compression` times eps_max below zero where given. Up to 0.9
      eps_max; phase 1 from 1.1 eps_min up to `reach` (mm), by default the length of
      the whole chain at 1.5 times its zero-force open length plus every other
      element's compression margin: no element of a cycle is longer than that. The
      designed laws are trusted on that range (`Polynomial.trusted`): a solve that
      takes an element outside it stops and names the element and its elongation.
    - `stiffening`: in compression (phase 0 below zero) the stiffness stays at least
      `STIFFENING` of its value at zero: the element does not soften when pushed back,
      as the paper's arches stiffen, so that the range above covers every state at
      rest the cycles reach.
    - `rest_states`: every designed element keeps a rest state in both phases at zero
      force, f_max >= delta and f_min <= -delta, with delta = `rest_margin` (N), by
      default `REST_FRACTION` of the smallest f_max of the starting chain: what the
      default contraction start and its check need. A goal the loop meets (a start
      without it is moved there); False opts out, and the verification then skips the
      contraction from rest that cannot exist.
    - `ordered`: f_max,i < f_max,i+1 and f_min,i > f_min,i+1 (paper Eq. 1; docs/model.md, "Force laws").
    - `intermediates`: "stable" or "unstable" (K_eq criterion, see `_loss`), or None.
    - `extrema_tolerance`: relative drift allowed for eps_max, f_max, eps_min, f_min
      of each tuned element from the starting laws, or None.
    - `f_max_bounds`, `eps_min_max`: printable bounds (N, mm), or None.
    - `regularization`: weight of the squared relative change of the coefficients.
    - `working_range`: the span of the Bernstein basis, in units of eps_min.
    """

    bistable: bool = True
    compression: float | None = None
    reach: float | None = None
    stiffening: bool = True
    rest_states: bool = True
    rest_margin: float | None = None
    ordered: bool = True
    intermediates: str | None = None
    extrema_tolerance: float | None = None
    f_max_bounds: tuple[float, float] | None = None
    eps_min_max: float | None = None
    regularization: float = 1e-4
    working_range: float = 1.4
    stiffness_floor: float = 0.02


@dataclass(frozen=True)
class Printer:
    """What a printer and a material allow a design in geometry (`vary: geometry`),
    kept by every step (the box `_problem._box`, 2 % inside; the strain a penalty) and
    checked by the verification: every thickness value at least `min_thickness` (mm,
    default 0.4, one nozzle width), the span at most `max_span` and the width at most
    `max_width` (mm: the print bed and the chain's carts; no bound by default), where
    `strain`, the largest surface strain over the chain's cycles at most the
    material's allowable strain, and every two curved-beam elements `distinct`: some
    dimension of theirs (apex, a thickness value, span, width) differs by at least
    that much (mm, default 0.1: twice a printer's typical +-0.05 mm, so that two prints
    of different elements differ in a dimension a caliper reads; checked by the
    verification only)."""

    min_thickness: float = 0.4
    max_span: float = float("inf")
    max_width: float = float("inf")
    strain: bool = True
    distinct: float = 0.1


# What a design in geometry may move, per tuned element (`DesignSpec.geometry`)
GEOMETRY = ("apex", "thickness", "span", "width")
# How far (the largest relative change of any tuned dimension) u may move from where
# the beams' laws were last linearised before a step recomputes them (`_loop.run`,
# docs/design.md, "How a step runs"): 0 recomputes them every step.
RELINEARISE = 0.02


@dataclass(frozen=True)
class Robust:
    """Fabrication and motor error the targets must survive: relative error on each
    f_max and f_min (uniform in +-; polynomial and tri-linear laws), or, in a design in
    geometry, `tolerances` in mm on the beams' dimensions (`(name, mm)` pairs of
    `GEOMETRY`; the forces then follow from the rod model); motor error (mm/s, widens
    every target interval), `samples` perturbed chains per step, `mc` chains for the
    Monte-Carlo check. Error model: `chaindiff._design._robust`."""

    f_max: float = 0.05
    f_min: float = 0.05
    motor: float = 1.0
    samples: int = 8
    mc: int = 200
    seed: int = 0
    tolerances: tuple[tuple[str, float], ...] = ()

    @property
    def in_mm(self) -> bool:
        """Whether the fabrication error is in the beams' dimensions (mm), not in forces."""
        return bool(self.tolerances)


@dataclass(frozen=True)
class Handoffs:
    """Rounds of stages from moving handoffs, for a whole-cycle goal (docs/design.md,
    "Stages from moving handoffs"): after the loop, an atlas of the designed chain; if
    it falls short, its `stages` narrowest stages from moving handoffs join the loss
    and the loop goes on for up to `steps` more steps; at most `rounds` times."""

    rounds: int = 2
    stages: int = 16
    steps: int = 100


# How the design moves each tuned law (see `_problem.DesignProblem`): "monomial", relative
# changes of the coefficients a_1 .. a_d; "bernstein", changes of the law's Bernstein
# coefficients on [0, working_range x eps_min] in units of its f_max: well conditioned
# for degrees above 5, where monomial terms cancel each other by orders of magnitude.
BASES = ("monomial", "bernstein")


@dataclass(frozen=True)
class DesignSpec:
    """A scene's `design` section, validated.

    `basis` is how the tuned laws move (`BASES`); `degree` raises every polynomial law
    to that degree before tuning (zero leading coefficients: the starting laws are
    unchanged), giving the design more shape to work with than the extrema fix.
    `rtol` is the relative tolerance of the solves inside the loop (at most the
    scene's; see `chaindiff._design._problem.loop_solver`): the loss needs margins and
    critical rates to ~1e-9, not the scene's 1e-11, and a looser tolerance takes 3-4
    times fewer steps. The verification always uses the scene's solver.
    """

    tune: tuple[int, ...]
    targets: tuple[Target, ...]
    cycles: bool = False
    motor: tuple[float, float] = (5.0, 60.0)
    min_interval: float = 0.0
    steps: int = 400
    learning_rate: float = 0.01
    optimizer: str = "adam"
    margin: float = 1e-3
    samples: int = 5
    checkpoint_every: int = 10
    constraints: Constraints = field(default_factory=Constraints)
    robust: Robust | None = None
    handoffs: Handoffs | None = None
    basis: str = "monomial"
    degree: int | None = None
    rtol: float = 1e-8
    vary: str = "laws"
    geometry: tuple[str, ...] = ("apex", "thickness")
    printer: Printer = field(default_factory=Printer)
    relinearise: float = RELINEARISE
    handoff: str = "moving"  # the scene's motor.handoff: how the verification's atlas hands stages over

    @property
    def in_geometry(self) -> bool:
        """Whether the design moves beams' geometry (`vary: geometry`), not polynomial coefficients."""
        return self.vary == "geometry"


# -- parsing -------------------------------------------------------------------------

_DESIGN_KEYS = {
    "tune", "targets", "cycles", "motor", "min_interval", "steps", "optimizer", "learning_rate",
    "margin", "samples", "checkpoint_every", "constraints", "intermediates", "robust", "basis", "degree", "rtol",
    "handoffs", "vary", "geometry", "printer", "relinearise",
}  # fmt: skip
_PRINTER_KEYS = {"min_thickness", "max_span", "max_width", "strain", "distinct"}
_TARGET_KEYS = {"direction", "element", "rates", "initial"}
_CONSTRAINT_KEYS = {
    "bistable", "ordered", "intermediates", "extrema_tolerance", "bounds", "regularization", "working_range",
    "compression", "reach", "stiffening", "rest_states", "rest_margin",
}  # fmt: skip
_ROBUST_KEYS = {"f_max", "f_min", "motor", "samples", "mc", "seed", *GEOMETRY}
_HANDOFF_KEYS = {"rounds", "stages", "steps"}


def parse_design(
    value,
    n: int,
    polynomial: list[int],
    motor: tuple[float, float],
    number,
    keys,
    mapping,
    beams: list[int] = (),
    fitted: list[int] = (),
    handoff: str = "moving",
) -> DesignSpec:
    """Validate a `design` section. `polynomial` and `beams` list the 1-based indices
    of the polynomial and the curved-beam elements, `fitted` those of the other
    elements that ask for the beam closest to their law (`fit: {beam: ...}`: a design
    in geometry starts them from it); `handoff` is the scene's `motor.handoff`;
    `number`, `keys`, `mapping` are the scene parser's primitives."""
    d = mapping(value, "design")
    keys(d, "design", required=set(), allowed=_DESIGN_KEYS)
    vary = d.get("vary", "laws")
    if vary not in ("laws", "geometry"):
        raise SceneError("design.vary", "must be 'laws' (polynomial coefficients) or 'geometry' (curved beams)")
    tunable, kind = (sorted([*beams, *fitted]), "curved_beam") if vary == "geometry" else (polynomial, "polynomial")
    tune = d.get("tune", tunable)
    if not tune:
        raise SceneError("design.tune", f"no {kind} element to tune" + _beam_hint(vary, polynomial))
    if not isinstance(tune, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in tune):
        raise SceneError("design.tune", "must be a non-empty list of element numbers (1-based)")
    for i in tune:
        if not 1 <= i <= n:
            raise SceneError("design.tune", f"element {i} does not exist (1..{n})")
        if i not in tunable:
            what = "its geometry is tuned" if vary == "geometry" else "only polynomial coefficients are tuned"
            raise SceneError("design.tune", f"element {i} is not {kind}; {what}" + _beam_hint(vary, polynomial))
    targets = []
    for k, t in enumerate(d.get("targets", []) or []):
        p = f"design.targets[{k}]"
        t = mapping(t, p)
        keys(t, p, required={"direction", "element", "rates"}, allowed=_TARGET_KEYS)
        if t["direction"] not in ("extend", "contract"):
            raise SceneError(f"{p}.direction", "must be 'extend' or 'contract'")
        el = t["element"]
        if not isinstance(el, int) or isinstance(el, bool) or not 1 <= el <= n:
            raise SceneError(f"{p}.element", f"must be an element number 1..{n}")
        r = t["rates"]
        if not isinstance(r, list) or len(r) != 2:
            raise SceneError(f"{p}.rates", "must be [lo, hi] (|v| in mm/s)")
        lo, hi = number(r[0], f"{p}.rates[0]"), number(r[1], f"{p}.rates[1]")
        if not 0 < lo < hi:
            raise SceneError(f"{p}.rates", "must satisfy 0 < lo < hi")
        init = None
        if "initial" in t:
            v = t["initial"]
            if not isinstance(v, list) or len(v) != n:
                raise SceneError(f"{p}.initial", f"must be a list of {n} numbers")
            init = tuple(number(x, f"{p}.initial[{j}]") for j, x in enumerate(v))
        targets.append(Target(Direction.of(t["direction"]), el, (lo, hi), init))
    cycles = d.get("cycles", None)
    if cycles not in (None, "all"):
        raise SceneError("design.cycles", "must be 'all' (every (N!)^2 cycle achievable)")
    if not targets and cycles is None:
        raise SceneError("design", "needs targets, or cycles: all")
    if cycles == "all" and "min_interval" not in d:
        raise SceneError("design.min_interval", "missing: cycles: all needs the narrowest stage interval (mm/s)")
    if "motor" in d:
        m = mapping(d["motor"], "design.motor")
        keys(m, "design.motor", required={"rates"}, allowed={"rates"})
        r = m["rates"]
        if not isinstance(r, list) or len(r) != 2:
            raise SceneError("design.motor.rates", "must be [lo, hi]")
        motor = (number(r[0], "design.motor.rates[0]"), number(r[1], "design.motor.rates[1]"))
        if not 0 < motor[0] < motor[1]:
            raise SceneError("design.motor.rates", "must satisfy 0 < lo < hi")
    kw = {}
    for name in ("min_interval", "learning_rate", "margin", "rtol"):
        if name in d:
            x = number(d[name], f"design.{name}")
            if x < 0 or (name != "min_interval" and x == 0):
                raise SceneError(f"design.{name}", "must be positive")
            kw[name] = x
    kw.update(_positive_integers(d, "design", ("steps", "samples", "checkpoint_every")))
    if "optimizer" in d:
        opt = d["optimizer"]
        if opt not in ("adam", "sgd", "adabelief", "lbfgs"):
            raise SceneError("design.optimizer", "must be adam, sgd, adabelief or lbfgs")
        kw["optimizer"] = opt
    if "basis" in d:
        if d["basis"] not in BASES:
            raise SceneError("design.basis", f"must be one of {', '.join(BASES)}")
        kw["basis"] = d["basis"]
    if "degree" in d:
        x = d["degree"]
        if not isinstance(x, int) or isinstance(x, bool) or not DEGREES[0] <= x <= DEGREES[1]:
            raise SceneError("design.degree", f"must be an integer from {DEGREES[0]} to {DEGREES[1]}")
        kw["degree"] = x
    constraints = _constraints(d.get("constraints"), d.get("intermediates"), number, keys, mapping)
    robust = _robust(d["robust"], number, keys, mapping) if "robust" in d else None
    if vary == "geometry":
        kw.update(_geometry(d, number, keys, mapping))
        for name in ("basis", "degree"):
            if name in d:
                raise SceneError(f"design.{name}", "belongs to a design of polynomial laws, not vary: geometry")
        if robust is not None:
            _robust_in_mm(d["robust"], robust, kw.get("geometry", DesignSpec.geometry), tune, [*beams, *fitted])
    elif any(k in d for k in ("geometry", "printer", "relinearise")):
        name = next(k for k in ("geometry", "printer", "relinearise") if k in d)
        raise SceneError(f"design.{name}", "needs vary: geometry")
    elif robust is not None and robust.in_mm:
        name = robust.tolerances[0][0]
        raise SceneError(f"design.robust.{name}", "a tolerance in mm belongs to vary: geometry (curved beams)")
    if "handoffs" in d:
        if cycles != "all":
            raise SceneError("design.handoffs", "needs cycles: all (stages from an atlas's moving handoffs)")
        if handoff == "rest":
            raise SceneError(
                "design.handoffs",
                "rounds of stages from moving handoffs belong to motor.handoff: moving; with rest handoffs the "
                "loss's stages from rest are the atlas's stages, and no round is needed",
            )
        kw["handoffs"] = _handoffs(d["handoffs"], keys, mapping)
    if handoff == "auto" and cycles == "all":
        raise SceneError(
            "motor.handoff",
            "a whole-cycle design is verified under one handoff: moving or rest (auto chooses per plan)",
        )
    kw["handoff"] = handoff
    return DesignSpec(tuple(tune), tuple(targets), cycles == "all", motor, constraints=constraints, robust=robust, **kw)


def _beam_hint(vary: str, polynomial) -> str:
    if vary != "geometry":
        return ""
    return (
        ": a design in geometry starts a polynomial or tri-linear element from the beam closest to its law, "
        "so give it fit: {beam: {material: PLA}} (docs/beams.md, 'Beams fitted to a law')"
        + ("; design.vary: laws tunes the polynomial laws themselves" if polynomial else "")
    )


def _geometry(d: dict, number, keys, mapping) -> dict:
    """`vary: geometry`'s own keys: which dimensions move (`geometry`) and what the
    printer allows (`printer`)."""
    out: dict = {"vary": "geometry"}
    if "geometry" in d:
        g = d["geometry"]
        if not isinstance(g, list) or not g or any(x not in GEOMETRY for x in g) or len(set(g)) != len(g):
            raise SceneError("design.geometry", f"must be a list of distinct names from {', '.join(GEOMETRY)}")
        out["geometry"] = tuple(x for x in GEOMETRY if x in g)
    p = {} if d.get("printer") is None else mapping(d["printer"], "design.printer")
    keys(p, "design.printer", required=set(), allowed=_PRINTER_KEYS)
    kw = {}
    for name in ("min_thickness", "max_span", "max_width"):
        if name in p:
            x = number(p[name], f"design.printer.{name}")
            if not x > 0:
                raise SceneError(f"design.printer.{name}", "must be a positive length (mm)")
            kw[name] = x
    if "distinct" in p:
        x = number(p["distinct"], "design.printer.distinct")
        if x < 0:
            raise SceneError("design.printer.distinct", "must be >= 0 (mm; 0 checks nothing)")
        kw["distinct"] = x
    if "strain" in p:
        if not isinstance(p["strain"], bool):
            raise SceneError("design.printer.strain", "must be true or false")
        kw["strain"] = p["strain"]
    out["printer"] = Printer(**kw)
    if "relinearise" in d:
        x = number(d["relinearise"], "design.relinearise")
        if not 0 <= x <= 0.5:
            raise SceneError("design.relinearise", "must be from 0 (every step) to 0.5 (a relative change of u)")
        out["relinearise"] = x
    return out


def _handoffs(value, keys, mapping) -> Handoffs:
    h = mapping(value, "design.handoffs")
    keys(h, "design.handoffs", required=set(), allowed=_HANDOFF_KEYS)
    return Handoffs(**_positive_integers(h, "design.handoffs", ("rounds", "stages", "steps")))


def _positive_integers(section: dict, path: str, names) -> dict:
    """The integers `names` of `section` that are given, each checked >= 1."""
    out = {}
    for name in names:
        if name in section:
            x = section[name]
            if not isinstance(x, int) or isinstance(x, bool) or x < 1:
                raise SceneError(f"{path}.{name}", "must be a positive integer")
            out[name] = x
    return out


def _constraints(value, intermediates, number, keys, mapping) -> Constraints:
    c = {} if value is None else mapping(value, "design.constraints")
    keys(c, "design.constraints", required=set(), allowed=_CONSTRAINT_KEYS)
    kw = {}
    for name in ("bistable", "ordered", "stiffening", "rest_states"):
        if name in c:
            if not isinstance(c[name], bool):
                raise SceneError(f"design.constraints.{name}", "must be true or false")
            kw[name] = c[name]
    inter = c.get("intermediates", intermediates)
    if inter not in (None, "stable", "unstable"):
        raise SceneError("design.constraints.intermediates", "must be 'stable' or 'unstable'")
    kw["intermediates"] = inter
    if "extrema_tolerance" in c:
        x = number(c["extrema_tolerance"], "design.constraints.extrema_tolerance")
        if not x > 0:
            raise SceneError("design.constraints.extrema_tolerance", "must be positive")
        kw["extrema_tolerance"] = x
    kw.update(_non_negative(c, "design.constraints", ("regularization", "working_range", "compression"), number))
    if "rest_margin" in c:
        x = number(c["rest_margin"], "design.constraints.rest_margin")
        if not x > 0:
            raise SceneError("design.constraints.rest_margin", "must be a positive force (N)")
        kw["rest_margin"] = x
    if "reach" in c:
        x = number(c["reach"], "design.constraints.reach")
        if not x > 0:
            raise SceneError("design.constraints.reach", "must be a positive elongation (mm)")
        kw["reach"] = x
    if "bounds" in c:
        b = mapping(c["bounds"], "design.constraints.bounds")
        keys(b, "design.constraints.bounds", required=set(), allowed={"f_max", "eps_min"})
        if "f_max" in b:
            r = b["f_max"]
            if not isinstance(r, list) or len(r) != 2:
                raise SceneError("design.constraints.bounds.f_max", "must be [lo, hi] in N")
            kw["f_max_bounds"] = (
                number(r[0], "design.constraints.bounds.f_max[0]"),
                number(r[1], "design.constraints.bounds.f_max[1]"),
            )
        if "eps_min" in b:
            kw["eps_min_max"] = number(b["eps_min"], "design.constraints.bounds.eps_min")
    return Constraints(**kw)


def _non_negative(section: dict, path: str, names, number) -> dict:
    """The numbers `names` of `section` that are given, each checked >= 0."""
    out = {}
    for name in names:
        if name in section:
            x = number(section[name], f"{path}.{name}")
            if x < 0:
                raise SceneError(f"{path}.{name}", "must be >= 0")
            out[name] = x
    return out


def _robust(value, number, keys, mapping) -> Robust:
    r = mapping(value, "design.robust")
    keys(r, "design.robust", required=set(), allowed=_ROBUST_KEYS)
    kw = {}
    kw.update(_non_negative(r, "design.robust", ("f_max", "f_min", "motor"), number))
    mm = _non_negative(r, "design.robust", GEOMETRY, number)
    kw["tolerances"] = tuple((name, mm[name]) for name in GEOMETRY if name in mm)
    for name in ("samples", "mc", "seed"):
        if name in r:
            x = r[name]
            if not isinstance(x, int) or isinstance(x, bool) or x < (0 if name == "seed" else 1):
                raise SceneError(f"design.robust.{name}", "must be a positive integer")
            kw[name] = x
    return Robust(**kw)


def _robust_in_mm(given: dict, robust: Robust, geometry, tune, beams) -> None:
    """Refuse a `robust` section a design in geometry cannot honour: force errors
    (f_max, f_min: the forces follow from the dimensions), a tolerance on a dimension
    the design does not move (its derivative is not computed), or a curved beam left
    untuned (its error would not be drawn)."""
    for name in ("f_max", "f_min"):
        if name in given:
            raise SceneError(
                f"design.robust.{name}",
                "is a relative force error of polynomial laws; in geometry give tolerances in mm "
                "(thickness, apex, span, width), and the forces follow from the rod model",
            )
    if not robust.in_mm:
        raise SceneError("design.robust", "needs a tolerance in mm: thickness, apex, span or width")
    for name, _ in robust.tolerances:
        if name not in geometry:
            raise SceneError(
                f"design.robust.{name}",
                f"the design does not move {name} (design.geometry: [{', '.join(geometry)}]); add it there",
            )
    left = [i for i in beams if i not in tune]
    if left:
        raise SceneError(
            "design.tune",
            f"a robust design in geometry draws the error of the tuned beams only: tune element {left[0]} too",
        )


def sample_rates(target: Target, count: int, widen: float = 0.0) -> np.ndarray:
    """`count` log-spaced speeds covering the target interval, widened by `widen` mm/s
    on each side (the motor error of a robust design)."""
    lo, hi = target.rates
    return np.geomspace(max(lo - widen, MIN_SPEED), hi + widen, count)
