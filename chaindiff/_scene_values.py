"""Scene-file value checks: each raises `SceneError` with the key path of the
offending value (the scene format: docs/scenes.md)."""

from __future__ import annotations

import math

import numpy as np

from ._errors import SceneError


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
