"""Scene-file chain section: the elements, their laws (trilinear, polynomial from
coefficients or fitted to measured points) and the chain's damping and masses."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ._chain import Element
from ._errors import LawError, SceneError
from ._laws import FitReport, MeasuredDataError, Polynomial, Trilinear, fit_force_curve, read_force_curve
from ._scene_values import _keys, _mapping, _number, _positive, _range

_CHAIN = {"damping", "elements", "masses"}
_COMMON = {"law", "series_spring", "series_damping", "material_damping"}
_LAW_KEYS = {
    "trilinear": ({"eps_max", "f_max", "eps_min", "f_min"}, {"k1"}),
    "polynomial": (set(), {"coeffs", "fit", "span", "trusted"}),
    "curved_beam": (
        {"span", "apex", "thickness", "width"},
        {"modulus", "material", "allowable_strain", "strain", "beams", "stroke", "segments"},
    ),
}
_FIT = {"points", "csv", "columns", "units", "scale", "degree", "through_origin"}


def _chain(value, base):
    chain = _mapping(value, "chain")
    _keys(chain, "chain", required=_CHAIN - {"masses"}, allowed=_CHAIN)
    elems = chain["elements"]
    if not isinstance(elems, list):
        raise SceneError("chain.elements", "must be a list of elements")
    if not elems:
        raise SceneError("chain.elements", "the chain is empty: give at least one element")
    laws, elements, fits, requests = [], [], {}, {}
    for i, spec in enumerate(elems):
        law, element, fit, request = _element(spec, f"chain.elements[{i}]", base)
        laws.append(law)
        elements.append(element)
        if fit is not None:
            fits[i] = fit
        if request is not None:
            requests[i] = request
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
    return laws, elements, damping, masses, fits, requests


def _element(spec, path, base):
    spec = _mapping(spec, path)
    request = None
    if isinstance(spec.get("fit"), dict) and "beam" in spec["fit"]:
        rest = {k: v for k, v in spec["fit"].items() if k != "beam"}
        request = _beam_request(spec["fit"]["beam"], f"{path}.fit.beam")
        spec = {k: v for k, v in spec.items() if k != "fit"} | ({"fit": rest} if rest else {})
    if "law" not in spec:
        raise SceneError(f"{path}.law", "missing (trilinear, polynomial or curved_beam)")
    kind = spec["law"]
    if not isinstance(kind, str) or kind not in _LAW_KEYS:
        raise SceneError(f"{path}.law", f"must be 'trilinear', 'polynomial' or 'curved_beam', got {kind!r}")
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
        elif kind == "curved_beam":
            law = _curved_beam(spec, path)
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
    return law, Element(law, spring, damp, material), fit, request


def _curved_beam(spec, path):
    """`law: curved_beam`: the element's geometry (mm), its `material` (`MATERIALS`)
    or `modulus` (MPa) or both (the modulus then replaces the material's), an
    `allowable_strain` (a fraction, replacing the material's), what a strain above it
    does (`strain: warn`, the default, or `error`), the number of beams, and optionally
    its stroke (multiples of the apex) and half-beam segments."""
    import dataclasses
    import warnings

    from ._beam import BeamGeometry
    from ._beam._materials import Material, material
    from ._beam._path import STROKE
    from ._laws import CurvedBeam, StrainWarning

    dims = {k: _positive(spec[k], f"{path}.{k}") for k in ("span", "apex", "width")}
    t = spec["thickness"]
    if isinstance(t, list):
        if len(t) < 2:
            raise SceneError(
                f"{path}.thickness", "a profile needs at least 2 values (clamp to midpoint), or give one number"
            )
        thickness = [_positive(v, f"{path}.thickness[{k}]") for k, v in enumerate(t)]
    else:
        thickness = _positive(t, f"{path}.thickness")
    if "material" not in spec and "modulus" not in spec:
        raise SceneError(path, "a curved beam needs its material (PLA, PETG, ABS, TPU) or its modulus (MPa)")
    mat = None
    if "material" in spec:
        try:
            mat = material(spec["material"])
        except LawError as err:
            raise SceneError(f"{path}.material", str(err)) from None
    modulus = _positive(spec["modulus"], f"{path}.modulus") if "modulus" in spec else mat.modulus
    if "allowable_strain" in spec:
        allowed = _positive(spec["allowable_strain"], f"{path}.allowable_strain")
        if allowed >= 1:
            raise SceneError(f"{path}.allowable_strain", f"is a fraction (0.02 for 2 %), got {allowed:g}")
        mat = (
            Material("custom", modulus, allowed, float("nan"), "the scene")
            if mat is None
            else dataclasses.replace(mat, allowable_strain=allowed)
        )
    if mat is not None and modulus != mat.modulus:
        mat = dataclasses.replace(mat, modulus=modulus)
    policy = spec.get("strain", "warn")
    if policy not in ("warn", "error"):
        raise SceneError(f"{path}.strain", f"must be 'warn' or 'error', got {policy!r}")
    beams = spec.get("beams", 2)
    if not isinstance(beams, int) or isinstance(beams, bool) or beams < 1:
        raise SceneError(f"{path}.beams", f"must be a positive whole number, got {beams!r}")
    stroke = _range(spec["stroke"], f"{path}.stroke") if "stroke" in spec else STROKE
    if not (stroke[0] < 0 < 2 < stroke[1]):
        raise SceneError(f"{path}.stroke", f"must reach below 0 and past 2 (multiples of the apex), got {list(stroke)}")
    segments = spec.get("segments", 200)
    if not isinstance(segments, int) or isinstance(segments, bool) or segments < 20:
        raise SceneError(f"{path}.segments", f"must be a whole number >= 20, got {segments!r}")
    geometry = BeamGeometry(dims["span"], dims["apex"], thickness, dims["width"], modulus, beams)
    law = CurvedBeam.of(geometry, segments=segments, stroke=stroke, material=mat)
    excess = law.strain_check()
    if excess is not None:
        if policy == "error":
            raise SceneError(f"{path}.strain", excess + " (strain: error)")
        warnings.warn(f"{path}: {excess}", StrainWarning, stacklevel=2)
    return law


_BEAM_FIT = {"material", "modulus", "vary", "bounds", "start", "beams", "width", "span", "profile", "steps"}


@dataclass(frozen=True)
class BeamRequest:
    """`fit: {beam: {...}}` of an element: find the beam closest to its law
    (`chaindiff fit`, `_laws._beam_fit.fit_beam`). `start` is a `BeamGeometry` or None (a
    start from the law's extrema, `start_geometry`, with `beams`, `width`, `span` and
    `profile` values of thickness)."""

    material: object
    vary: tuple
    bounds: dict
    start: object
    beams: int
    width: float
    span: float
    profile: int
    steps: int


def _beam_request(value, path) -> BeamRequest:
    from ._beam import BeamGeometry
    from ._beam._materials import Material, material
    from ._laws._beam_fit import VARY

    spec = _mapping(value, path)
    _keys(spec, path, required=set(), allowed=_BEAM_FIT)
    if "material" not in spec and "modulus" not in spec:
        raise SceneError(path, "needs the beam's material (PLA, PETG, ABS, TPU) or its modulus (MPa)")
    try:
        mat = material(spec["material"]) if "material" in spec else None
    except LawError as err:
        raise SceneError(f"{path}.material", str(err)) from None
    if "modulus" in spec:
        e = _positive(spec["modulus"], f"{path}.modulus")
        mat = Material("custom", e, float("nan"), float("nan"), "the scene") if mat is None else replace(mat, modulus=e)
    vary = spec.get("vary", ["apex", "thickness", "span"])
    if not isinstance(vary, list) or not vary or any(v not in VARY for v in vary):
        raise SceneError(f"{path}.vary", f"must be a list of some of {', '.join(VARY)}, got {vary!r}")
    bounds = {}
    for name, pair in _mapping(spec.get("bounds", {}), f"{path}.bounds").items():
        if name not in VARY:
            raise SceneError(f"{path}.bounds.{name}", f"is not a dimension ({', '.join(VARY)})")
        lo, hi = _range(pair, f"{path}.bounds.{name}")
        if not 0 < lo < hi:
            raise SceneError(f"{path}.bounds.{name}", f"must satisfy 0 < lo < hi (mm), got [{lo:g}, {hi:g}]")
        bounds[name] = (lo, hi)
    ints = {}
    for key, default, least in (("beams", 2, 1), ("profile", 3, 1), ("steps", 300, 1)):
        v = spec.get(key, default)
        if not isinstance(v, int) or isinstance(v, bool) or v < least:
            raise SceneError(f"{path}.{key}", f"must be a whole number >= {least}, got {v!r}")
        ints[key] = v
    width = _positive(spec.get("width", 5.0), f"{path}.width")
    span = _positive(spec.get("span", 60.0), f"{path}.span")
    start = None
    if "start" in spec:
        st = _mapping(spec["start"], f"{path}.start")
        _keys(
            st, f"{path}.start", required={"span", "apex", "thickness"}, allowed={"span", "apex", "thickness", "width"}
        )
        t = st["thickness"]
        t = [_positive(x, f"{path}.start.thickness[{k}]") for k, x in enumerate(t)] if isinstance(t, list) else t
        try:
            start = BeamGeometry(
                _positive(st["span"], f"{path}.start.span"),
                _positive(st["apex"], f"{path}.start.apex"),
                t,
                _positive(st.get("width", width), f"{path}.start.width"),
                mat.modulus,
                ints["beams"],
            )
        except LawError as err:
            raise SceneError(f"{path}.start", str(err)) from None
    return BeamRequest(mat, tuple(vary), bounds, start, ints["beams"], width, span, ints["profile"], ints["steps"])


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
