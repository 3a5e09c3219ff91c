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
motor: {rates: [1.0, 100.0], ramp: 0.0, stroke: [-10.0, 60.0]}   # optional: the rates plans
                                  # may use (|v|, mm/s), the time (s) the motor takes to
                                  # change rate, and the range of the chain's length L
                                  # (mm) it can drive (default: as far as the chain needs)
mechanism: {kind: three_link, angles: [-30, 30]}   # optional kinematic output (deg)
```

Every problem raises `SceneError` with the key path of the offending value.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ._chain import Chain
from ._design._spec import DesignSpec, parse_design
from ._errors import LawError, SceneError
from ._laws import AbstractLaw, CurvedBeam, FitReport, Polynomial
from ._mechanism import ThreeLink
from ._scene_elements import _chain
from ._scene_sections import _critical, _input, _mechanism, _motor, _solver
from ._scene_values import _keys, _mapping, _number
from ._scene_write import scene_dict, write_scene
from ._schedule import Schedule
from ._solver import Solver

__all__ = ["Scene", "load_scene", "parse_scene", "scene_dict", "write_scene"]

_TOP = {"name", "description", "chain", "input", "solver", "critical", "motor", "design", "mechanism"}


@dataclass(frozen=True)
class Scene:
    """A validated scene. The input is a constant `rate` or a `schedule` (or neither);
    `duration` (s) is optional; `initial` is a start configuration at rest (mm). `fits`:
    the report of each element whose law was fitted to measured points (`fit:`), by
    0-based element index; `beam_fits`: each element's request for the beam closest to
    its law (`fit: {beam: ...}`, `_scene_elements.BeamRequest`), likewise."""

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
    beam_fits: dict = field(default_factory=dict)
    handoff: str = "moving"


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
    laws, elements, damping, masses, fits, beam_fits = _chain(top["chain"], base)
    laws = tuple(laws)
    motor, ramp, stroke, handoff = _motor(top.get("motor"))
    try:
        chain = Chain(elements, damping, masses, stroke)
    except LawError as err:
        raise SceneError("chain", str(err)) from None
    rate, schedule, duration, initial = _input(top.get("input"), len(elements))
    solver = _solver(top.get("solver"))
    rates = _critical(top.get("critical"))
    if schedule is not None and ramp > 0:
        schedule = schedule.with_ramp(ramp)
    spec = None
    if "design" in top:
        poly = [i + 1 for i, law in enumerate(laws) if isinstance(law, Polynomial)]
        beams = [i + 1 for i, law in enumerate(laws) if isinstance(law, CurvedBeam)]
        fitted = sorted(i + 1 for i in beam_fits if i + 1 not in beams)
        spec = parse_design(top["design"], len(laws), poly, motor, _number, _keys, _mapping, beams, fitted, handoff)
    mechanism = _mechanism(top["mechanism"]) if "mechanism" in top else None
    return Scene(
        chain, rate, schedule, duration, initial, solver, rates, motor, name, source, laws, spec, mechanism, ramp, fits,
        beam_fits, handoff,
    )  # fmt: skip
