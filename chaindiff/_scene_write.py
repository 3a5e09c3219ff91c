"""Scenes written back: `scene_dict` (plain data that `parse_scene` accepts) and
`write_scene` (YAML, atomically)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from ._chain import Chain
from ._files import write_text_atomically
from ._laws import NEVER, CurvedBeam, Trilinear
from ._schedule import Schedule
from ._solver import Solver

if TYPE_CHECKING:
    from ._scene import Scene


def with_beams(data: dict, fits: dict) -> dict:
    """`data` (`scene_dict`'s) with element `i`'s law replaced by `fits[i]`'s beam
    (a `BeamFit`, 0-based keys), its series spring and dampers kept."""
    for i, fit in fits.items():
        old = data["chain"]["elements"][i]
        kept = {k: old[k] for k in ("series_spring", "series_damping", "material_damping") if k in old}
        data["chain"]["elements"][i] = fit.law.scene_spec() | kept
    return data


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
        if isinstance(law, CurvedBeam):
            spec = law.scene_spec()
        elif isinstance(law, Trilinear):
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
    if scene.handoff != "moving":
        out["motor"]["handoff"] = scene.handoff
    if chain.stroke is not None:
        out["motor"]["stroke"] = [float(x) for x in np.asarray(chain.stroke)]
    return out


def write_scene(data: dict, path: str | Path, header: str = "") -> Path:
    """Write scene data as YAML atomically (temporary file, then rename)."""
    path = Path(path)
    text = (header if header.endswith("\n") or not header else header + "\n") + yaml.safe_dump(
        data, sort_keys=False, default_flow_style=None
    )
    return write_text_atomically(path, text)
