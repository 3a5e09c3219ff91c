"""Scene files: YAML parsed once into a frozen, validated `Scene`.

Units everywhere: mm, N, s (damping N s/mm, stiffness N/mm, rates mm/s).

```yaml
name: my chain                  # optional
chain:
  damping: 0.015                # a number, or one value per inner node
  masses: 0.01                  # optional cart masses (kg), a number or one per inner node
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 6.0, f_min: -0.35}
    - {law: polynomial, coeffs: [0.0, 0.60, -0.158, -0.00185, 0.00174], series_spring: 0.8}
    - {law: polynomial, fit: {points: [[0, 0], [1, 0.3], ...], degree: 5}}
    - {law: polynomial, fit: {csv: test.csv, columns: {eps: Extension, force: Load}, units: {eps: mm, force: kN}}}
    - {law: trilinear, eps_max: 2.0, f_max: 0.4, eps_min: 6.0, f_min: -0.4, material_damping: 0.002}
input:                          # optional
  rate: 26.0                    # constant rate, or
  schedule: [[0.0, 0.3, 24.0], [0.3, 0.6, -24.0]]   # (t_start, t_end, rate) rows
  duration: 1.0                 # optional
  initial: [0.0, 0.0]           # optional start configuration at rest (mm)
solver: {name: dopri8, rtol: 1.0e-11, atol: 1.0e-13, max_steps: 16384}   # optional
critical: {rates: [0.0, 1000.0]}                                          # optional
motor: {rates: [1.0, 100.0], ramp: 0.0}   # optional: the rates plans may use (|v|, mm/s),
                                  # and the time (s) the motor takes to change rate
mechanism: {kind: three_link, angles: [-30, 30]}   # optional kinematic output (deg)
```

Every problem raises `SceneError` with the key path of the offending value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ._chain import Chain, Element
from ._design._spec import DesignSpec, parse_design
from ._errors import LawError, SceneError
from ._files import write_text_atomically
from ._fit import FitReport, fit_force_curve
from ._laws import NEVER, AbstractLaw, Polynomial, Trilinear
from ._measured import MeasuredDataError, read_force_curve
from ._mechanism import ThreeLink
from ._schedule import DEFAULT_MOTOR, Schedule
from ._solver import NAMES, Solver

_TOP = {"name", "description", "chain", "input", "solver", "critical", "motor", "design", "mechanism"}
_CHAIN = {"damping", "elements", "masses"}
_COMMON = {"law", "series_spring", "series_damping", "material_damping"}
_LAW_KEYS = {
    "trilinear": ({"eps_max", "f_max", "eps_min", "f_min"}, {"k1"}),
    "polynomial": (set(), {"coeffs", "fit", "span", "trusted"}),
}
_FIT = {"points", "csv", "columns", "units", "scale", "degree", "through_origin"}
_INPUT = {"rate", "schedule", "duration", "initial"}
_SOLVER = {"name", "rtol", "atol", "max_steps"}
_CRITICAL = {"rates"}


@dataclass(frozen=True)
class Scene:
    """A validated scene. The input is a constant `rate` or a `schedule` (or neither);
    `duration` (s) is optional; `initial` is a start configuration at rest (mm). `fits`:
    the report of each element whose law was fitted to measured points (`fit:`), by
    0-based element index."""

    chain: Chain
    rate: float | None
    schedule: Schedule | None
    duration: float | None
    initial: np.ndarray | None
    solver: Solver
    rates: tuple[float, float]
    motor: tuple[float, float]
    name: str
    source: str
    laws: tuple[AbstractLaw, ...]
    design: DesignSpec | None = None
    mechanism: ThreeLink | None = None
    ramp: float = 0.0
    fits: dict[int, FitReport] = field(default_factory=dict)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file. Raises `SceneError` naming the key path."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise SceneError(str(path), f"cannot read scene file: {err.strerror or err}") from None
    except UnicodeDecodeError:
        raise SceneError(str(path), "cannot read scene file: not UTF-8 text") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or "syntax error"
        raise SceneError(str(path), f"invalid YAML{where}: {problem}") from None
    return parse_scene(data, source=str(path), base=path.parent)


def parse_scene(data: Any, source: str = "<scene>", base: Path | None = None) -> Scene:
    """Validate a scene given as plain Python data (as `yaml.safe_load` returns)."""
    top = _mapping(data, "", "the scene must be a mapping with a 'chain' key")
    _keys(top, "", required={"chain"}, allowed=_TOP)
    name = top.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise SceneError("name", "must be a string")
    laws, elements, damping, masses, fits = _chain(top["chain"], base)
    laws = tuple(laws)
    try:
        chain = Chain(elements, damping, masses)
    except LawError as err:
        raise SceneError("chain", str(err)) from None
    rate, schedule, duration, initial = _input(top.get("input"), len(elements))
    solver = _solver(top.get("solver"))
    rates = _critical(top.get("critical"))
    motor, ramp = _motor(top.get("motor"))
    if schedule is not None and ramp > 0:
        schedule = schedule.with_ramp(ramp)
    spec = None
    if "design" in top:
        poly = [i + 1 for i, law in enumerate(laws) if isinstance(law, Polynomial)]
        spec = parse_design(top["design"], len(laws), poly, motor, _number, _keys, _mapping)
    mechanism = _mechanism(top["mechanism"]) if "mechanism" in top else None
    return Scene(
        chain, rate, schedule, duration, initial, solver, rates, motor, name, source, laws, spec, mechanism, ramp, fits
    )


# -- pieces ------------------------------------------------------------------------


def _chain(value, base):
    chain = _mapping(value, "chain")
    _keys(chain, "chain", required=_CHAIN - {"masses"}, allowed=_CHAIN)
    elems = chain["elements"]
    if not isinstance(elems, list):
        raise SceneError("chain.elements", "must be a list of elements")
    if not elems:
        raise SceneError("chain.elements", "the chain is empty: give at least one element")
    laws, elements, fits = [], [], {}
    for i, spec in enumerate(elems):
        law, element, fit = _element(spec, f"chain.elements[{i}]", base)
        laws.append(law)
        elements.append(element)
        if fit is not None:
            fits[i] = fit
    n = len(elems)
    damping = chain["damping"]
    if isinstance(damping, list):
        if len(damping) != n - 1:
            raise SceneError(
                "chain.damping", f"a list needs one value per inner node: {n - 1} for {n} elements, got {len(damping)}"
            )
        damping = [_positive(d, f"chain.damping[{j}]") for j, d in enumerate(damping)]
    else:
        damping = _positive(damping, "chain.damping")
    masses = None
    if "masses" in chain:
        if n < 2:
            raise SceneError("chain.masses", "a single element has no inner node to carry a mass")
        masses = chain["masses"]
        if isinstance(masses, list):
            if len(masses) != n - 1:
                raise SceneError("chain.masses", f"a list needs one mass per inner node (kg): {n - 1} for {n} elements")
            masses = [_positive(m, f"chain.masses[{j}]") for j, m in enumerate(masses)]
        else:
            masses = _positive(masses, "chain.masses")
    return laws, elements, damping, masses, fits


def _element(spec, path, base):
    spec = _mapping(spec, path)
    if "law" not in spec:
        raise SceneError(f"{path}.law", "missing (trilinear or polynomial)")
    kind = spec["law"]
    if not isinstance(kind, str) or kind not in _LAW_KEYS:
        raise SceneError(f"{path}.law", f"must be 'trilinear' or 'polynomial', got {kind!r}")
    required, optional = _LAW_KEYS[kind]
    _keys(spec, path, required=required | {"law"}, allowed=required | optional | _COMMON)
    fit = None
    try:
        if kind == "trilinear":
            vals = {k: _number(spec[k], f"{path}.{k}") for k in ("eps_max", "f_max", "eps_min", "f_min")}
            if vals["eps_max"] <= 0:
                raise SceneError(f"{path}.eps_max", "must be positive")
            if vals["f_max"] <= 0:
                raise SceneError(f"{path}.f_max", "must be positive")
            if vals["eps_min"] <= vals["eps_max"]:
                raise SceneError(f"{path}.eps_min", f"must be greater than eps_max ({vals['eps_max']:g})")
            if vals["f_min"] >= vals["f_max"]:
                raise SceneError(f"{path}.f_min", f"must be less than f_max ({vals['f_max']:g})")
            k1 = _positive(spec["k1"], f"{path}.k1") if "k1" in spec else None
            law = Trilinear(**vals, k1=k1)
        else:
            law, fit = _polynomial(spec, path, base)
    except LawError as err:
        raise SceneError(path, str(err)) from None
    spring = _positive(spec["series_spring"], f"{path}.series_spring") if "series_spring" in spec else None
    damp = _positive(spec["series_damping"], f"{path}.series_damping") if "series_damping" in spec else None
    if damp is not None and spring is None:
        raise SceneError(f"{path}.series_damping", "needs series_spring")
    material = _positive(spec["material_damping"], f"{path}.material_damping") if "material_damping" in spec else None
    if material is not None and spring is not None:
        raise SceneError(f"{path}.material_damping", "material damping together with a series spring is not modelled")
    return law, Element(law, spring, damp, material), fit


def _polynomial(spec, path, base) -> tuple[Polynomial, FitReport | None]:
    """A polynomial law from `coeffs` or `fit` (with the fit's report, else None)."""
    has_coeffs, has_fit = "coeffs" in spec, "fit" in spec
    if has_coeffs == has_fit:
        raise SceneError(path, "a polynomial law needs exactly one of 'coeffs' or 'fit'")
    span = _positive(spec["span"], f"{path}.span") if "span" in spec else None
    trusted = _range(spec["trusted"], f"{path}.trusted") if "trusted" in spec else None
    if has_coeffs:
        coeffs = spec["coeffs"]
        if not isinstance(coeffs, list) or len(coeffs) < 4:
            raise SceneError(f"{path}.coeffs", "must be a list of at least 4 numbers (ascending, degree >= 3)")
        coeffs = [_number(c, f"{path}.coeffs[{k}]") for k, c in enumerate(coeffs)]
        return Polynomial(coeffs, span, trusted), None
    law, report = _fit(spec["fit"], f"{path}.fit", base)
    if trusted is not None:  # the scene's range replaces the data's
        report = replace(report, trusted=trusted)
    if span is not None or trusted is not None:
        law = Polynomial(law.coeffs, span, report.trusted)
    return law, report


def _fit(value, path, base) -> tuple[Polynomial, FitReport]:
    """`fit: {points | csv, ...}`: the least-squares law and its report."""
    fit = _mapping(value, path)
    _keys(fit, path, required=set(), allowed=_FIT)
    if ("points" in fit) == ("csv" in fit):
        raise SceneError(path, "needs exactly one of 'points' or 'csv'")
    degree = fit.get("degree", 5)
    if not isinstance(degree, int) or isinstance(degree, bool) or degree < 3:
        raise SceneError(f"{path}.degree", "must be an integer >= 3")
    origin = fit.get("through_origin", True)
    if not isinstance(origin, bool):
        raise SceneError(f"{path}.through_origin", "must be true or false")
    if "points" in fit:
        pts = fit["points"]
        if not isinstance(pts, list) or not pts or not all(isinstance(p, list) and len(p) == 2 for p in pts):
            raise SceneError(f"{path}.points", "must be a list of [eps, force] pairs")
        eps, force = np.array([[_number(v, f"{path}.points[{j}]") for v in p] for j, p in enumerate(pts)]).T
        source = "points"
    else:
        csv = Path(fit["csv"]) if isinstance(fit["csv"], str) else None
        if csv is None:
            raise SceneError(f"{path}.csv", "must be a file name")
        csv = csv if csv.is_absolute() or base is None else base / csv
        columns = _mapping(fit.get("columns", {}), f"{path}.columns")
        _keys(columns, f"{path}.columns", required=set(), allowed={"eps", "force"})
        try:
            eps, force = read_force_curve(
                csv, columns.get("eps", 0), columns.get("force", 1), fit.get("units"), fit.get("scale")
            )
        except MeasuredDataError as err:
            raise SceneError(path, str(err)) from None
        source = str(csv)
    return fit_force_curve(eps, force, degree, origin, source)


def _input(value, n):
    if value is None:
        return None, None, None, None
    inp = _mapping(value, "input")
    _keys(inp, "input", required=set(), allowed=_INPUT)
    if "rate" in inp and "schedule" in inp:
        raise SceneError("input", "give either 'rate' or 'schedule', not both")
    duration = _positive(inp["duration"], "input.duration") if "duration" in inp else None
    rate, schedule = None, None
    if "rate" in inp:
        rate = _number(inp["rate"], "input.rate")
        if rate == 0:
            raise SceneError("input.rate", "must be non-zero (positive extends, negative contracts)")
    elif "schedule" in inp:
        rows = inp["schedule"]
        if not isinstance(rows, list) or not rows:
            raise SceneError("input.schedule", "must be a non-empty list of [t_start, t_end, rate] rows")
        parsed = []
        for k, row in enumerate(rows):
            p = f"input.schedule[{k}]"
            if isinstance(row, dict):
                _keys(row, p, required={"t_start", "t_end", "rate"}, allowed={"t_start", "t_end", "rate"})
                row = [row["t_start"], row["t_end"], row["rate"]]
            if not isinstance(row, list) or len(row) != 3:
                raise SceneError(p, "must be [t_start, t_end, rate]")
            parsed.append(tuple(_number(x, p) for x in row))
        try:
            schedule = Schedule.from_list(parsed)
        except ValueError as err:
            raise SceneError("input.schedule", str(err)) from None
    initial = None
    if "initial" in inp:
        initial = _vector(inp["initial"], "input.initial", n)
    return rate, schedule, duration, initial


def _solver(value):
    if value is None:
        return Solver()
    s = _mapping(value, "solver")
    _keys(s, "solver", required=set(), allowed=_SOLVER)
    kw = {}
    if "name" in s:
        if not isinstance(s["name"], str) or s["name"] not in NAMES:
            raise SceneError("solver.name", f"must be one of {', '.join(NAMES)}, got {s['name']!r}")
        kw["name"] = s["name"]
    for k in ("rtol", "atol"):
        if k in s:
            kw[k] = _positive(s[k], f"solver.{k}")
    if "max_steps" in s:
        m = s["max_steps"]
        if not isinstance(m, int) or isinstance(m, bool) or m <= 0:
            raise SceneError("solver.max_steps", "must be a positive integer")
        kw["max_steps"] = m
    return Solver(**kw)


def _critical(value):
    if value is None:
        return (0.0, 1000.0)
    c = _mapping(value, "critical")
    _keys(c, "critical", required=set(), allowed=_CRITICAL)
    if "rates" not in c:
        return (0.0, 1000.0)
    r = c["rates"]
    if not isinstance(r, list) or len(r) != 2:
        raise SceneError("critical.rates", "must be [lo, hi] (|v| in mm/s)")
    lo, hi = _number(r[0], "critical.rates[0]"), _number(r[1], "critical.rates[1]")
    if not 0 <= lo < hi:
        raise SceneError("critical.rates", "must satisfy 0 <= lo < hi")
    return (lo, hi)


def _motor(value) -> tuple[tuple[float, float], float]:
    if value is None:
        return DEFAULT_MOTOR, 0.0
    m = _mapping(value, "motor")
    _keys(m, "motor", required=set(), allowed={"rates", "ramp"})
    ramp = 0.0
    if "ramp" in m:
        ramp = _number(m["ramp"], "motor.ramp")
        if ramp < 0:
            raise SceneError("motor.ramp", "must be a time >= 0 (s): how long the motor takes to change its rate")
    if "rates" not in m:
        return DEFAULT_MOTOR, ramp
    r = m["rates"]
    if not isinstance(r, list) or len(r) != 2:
        raise SceneError("motor.rates", "must be [lo, hi] (|v| in mm/s)")
    lo, hi = _number(r[0], "motor.rates[0]"), _number(r[1], "motor.rates[1]")
    if not 0 < lo < hi:
        raise SceneError("motor.rates", "must satisfy 0 < lo < hi")
    return (lo, hi), ramp


def _mechanism(value) -> ThreeLink:
    m = _mapping(value, "mechanism")
    _keys(m, "mechanism", required={"kind"}, allowed={"kind", "angles"})
    if m["kind"] != "three_link":
        raise SceneError("mechanism.kind", "must be 'three_link' (the paper's Fig. 5)")
    if "angles" not in m:
        return ThreeLink()
    a = m["angles"]
    if not isinstance(a, list) or len(a) != 2:
        raise SceneError("mechanism.angles", "must be [closed, open] joint angles in degrees")
    down, up = _number(a[0], "mechanism.angles[0]"), _number(a[1], "mechanism.angles[1]")
    if down == up:
        raise SceneError("mechanism.angles", "the closed and open angles must differ")
    return ThreeLink(down, up)


# -- primitives ----------------------------------------------------------------------


def _mapping(value, path, message="must be a mapping of keys to values"):
    if not isinstance(value, dict):
        raise SceneError(path, message)
    for k in value:
        if not isinstance(k, str):
            raise SceneError(path, f"keys must be strings, got {k!r}")
    return value


def _keys(mapping, path, required, allowed):
    prefix = f"{path}." if path else ""
    for k in mapping:
        if k not in allowed:
            raise SceneError(f"{prefix}{k}", f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for k in sorted(required):
        if k not in mapping:
            raise SceneError(f"{prefix}{k}", "missing")


def _number(value, path):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(path, "must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise SceneError(path, "must be a finite number (not NaN or inf)")
    return value


def _positive(value, path):
    value = _number(value, path)
    if value <= 0:
        raise SceneError(path, "must be positive")
    return value


def _range(value, path) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise SceneError(path, "must be [lo, hi] (mm)")
    lo, hi = _number(value[0], f"{path}[0]"), _number(value[1], f"{path}[1]")
    if not lo < hi:
        raise SceneError(path, "must satisfy lo < hi")
    return lo, hi


def _vector(value, path, n):
    if not isinstance(value, list) or len(value) != n:
        raise SceneError(path, f"must be a list of {n} numbers (one per element)")
    return np.array([_number(v, f"{path}[{k}]") for k, v in enumerate(value)])


def scene_dict(
    scene: Scene, chain: Chain | None = None, schedule: Schedule | None = None, duration: float | None = None
) -> dict:
    """A scene as plain data that `parse_scene` accepts: `scene` with its chain (or
    `chain`, e.g. a designed one) and its input (or `schedule` and `duration`)."""
    chain = scene.chain if chain is None else chain
    springs = dict(zip(chain.spring_index, np.asarray(chain.spring_stiffness)))
    springs.update(zip(chain.fold_index, np.asarray(chain.fold_stiffness)))
    fold_damping = dict(zip(chain.fold_index, np.asarray(chain.fold_damping)))
    material = dict(zip(chain.material_index, np.asarray(chain.material_damping)))
    elements = []
    for i in range(chain.n):
        law = chain.law(i)
        if isinstance(law, Trilinear):
            spec = {
                "law": "trilinear",
                **{k: float(getattr(law, k)) for k in ("eps_max", "f_max", "eps_min", "f_min", "k1")},
            }
        else:
            coeffs = np.asarray(law.coeffs)
            last = max(3, int(np.max(np.flatnonzero(coeffs))) if np.any(coeffs) else 3)
            spec = {"law": "polynomial", "coeffs": [float(c) for c in coeffs[: last + 1]]}
            trusted = [float(x) for x in np.asarray(law.trusted)]
            if -NEVER < trusted[0] or trusted[1] < NEVER:  # a fitted law's: kept with its coefficients
                spec["trusted"] = trusted
        if i in springs:
            spec["series_spring"] = float(springs[i])
        if i in fold_damping:
            spec["series_damping"] = float(fold_damping[i])
        if i in material:
            spec["material_damping"] = float(material[i])
        elements.append(spec)
    damping = np.asarray(chain.damping)
    out = {
        "name": scene.name,
        "chain": {
            "damping": float(damping[0])
            if damping.size and np.all(damping == damping[0])
            else [float(c) for c in damping],
            "elements": elements,
        },
    }
    if chain.masses is not None:
        m = np.asarray(chain.masses)
        out["chain"]["masses"] = float(m[0]) if np.all(m == m[0]) else [float(x) for x in m]
    if scene.mechanism is not None:
        out["mechanism"] = {"kind": "three_link", "angles": [scene.mechanism.down, scene.mechanism.up]}
    inp = {}
    if schedule is not None:
        inp["schedule"] = [[s.t_start, s.t_end, s.rate] for s in schedule.segments]
    elif scene.schedule is not None:
        inp["schedule"] = [[s.t_start, s.t_end, s.rate] for s in scene.schedule.segments]
    elif scene.rate is not None:
        inp["rate"] = scene.rate
    if duration is not None:
        inp["duration"] = float(duration)
    elif scene.duration is not None and schedule is None:
        inp["duration"] = scene.duration
    if inp:
        out["input"] = inp
    solver = scene.solver
    if solver != Solver():
        out["solver"] = {"name": solver.name, "rtol": solver.rtol, "atol": solver.atol, "max_steps": solver.max_steps}
    out["critical"] = {"rates": list(scene.rates)}
    out["motor"] = {"rates": list(scene.motor)}
    if scene.ramp > 0:
        out["motor"]["ramp"] = scene.ramp
    return out


def write_scene(data: dict, path: str | Path, header: str = "") -> Path:
    """Write scene data as YAML atomically (temporary file, then rename)."""
    path = Path(path)
    text = (header if header.endswith("\n") or not header else header + "\n") + yaml.safe_dump(
        data, sort_keys=False, default_flow_style=None
    )
    return write_text_atomically(path, text)
