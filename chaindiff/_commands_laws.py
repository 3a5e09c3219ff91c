"""`chaindiff laws`: every element's force law in numbers and a figure, and for
curved beams the files a maker prints (`--export DIR`: DXF and STL)."""

from __future__ import annotations

import json
from pathlib import Path

from ._cli_io import _out_dir, _print_json, _stamped, _write_text


def element_files(chain, export: Path | None):
    """Every element's law summary, each curved beam's shapes at rest, e_max and e_min
    (for `plot_law_summaries`), and where `export` names a folder, each beam's print
    files written there (`export_element`): `(summaries, shapes, exported)`."""
    from ._beam._export import export_element
    from ._beam._shape import beam_shape
    from ._laws import CurvedBeam, law_summary

    summaries, shapes, exported = [], {}, {}
    for i in range(chain.n):
        law = chain.law(i)
        s = law_summary(law)
        summaries.append(s)
        if isinstance(law, CurvedBeam):
            shapes[i] = [
                (f"{label} (e = {e:.3g} mm)", *beam_shape(law.geometry, e, law.stroke)[:2])
                for label, e in (("rest", 0.0), ("e_max", s["eps_max"]), ("e_min", s["eps_min"]))
            ]
            if export is not None:
                exported[f"element{i + 1}"] = export_element(law.geometry, export, f"element{i + 1}", stroke=law.stroke)
    return summaries, shapes, exported


def _laws(args, scene, initial) -> int:
    from ._plots import save
    from ._plots_beams import plot_law_summaries

    del initial
    summaries, shapes, exported = element_files(scene.chain, Path(args.export) if args.export else None)
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    figure = save(plot_law_summaries(summaries, shapes, title=f"{scene.name}: force laws"), out / "laws.png")
    files = {"figure": str(figure), "report": str(out / "laws.report.json")}
    for name, paths in exported.items():
        files[f"{name}.dxf"], files[f"{name}.stl"] = paths["dxf"], paths["stl"]
    doc = {"scene": scene.name, "elements": summaries, "files": files}
    if exported:
        doc["exported"] = {k: {"area": v["area"], "volume": v["volume"]} for k, v in exported.items()}
    _write_text(out / "laws.report.json", json.dumps(_stamped(args, doc), indent=1))
    if args.json:
        _print_json(args, doc)
    else:
        for i, s in enumerate(summaries):
            print(_text(i, s))
        for path in files.values():
            print(f"wrote {path}")
    return 0


def _text(i: int, s: dict) -> str:
    lo, hi = s["range"]
    span = f"[{'-inf' if lo is None else f'{lo:.4g}'}, {'inf' if hi is None else f'{hi:.4g}'}] mm"
    lines = [
        f"element {i + 1} ({s['law']}): f_max {s['f_max']:.5g} N at e_max {s['eps_max']:.5g} mm, "
        f"f_min {s['f_min']:.5g} N at e_min {s['eps_min']:.5g} mm",
        f"  zeros {', '.join(f'{z:.5g}' for z in s['zeros'])} mm; valid over {span}",
    ]
    if s["law"] == "curved_beam":
        g = s["geometry"]
        t = g["thickness"]
        t = f"{t:g}" if isinstance(t, float) else "[" + ", ".join(f"{x:g}" for x in t) + "] (clamp to midpoint)"
        material = s["material"] or f"E = {g['modulus']:g} MPa"
        mass = "" if s["mass"] is None else f", {s['mass']:.3g} g"
        lines.append(
            f"  {g['beams']} beams: span {g['span']:g}, apex {g['apex']:g}, thickness {t}, width {g['width']:g} mm; "
            f"{material}{mass}"
        )
        m = s["max_strain"]
        allowed = s["allowable_strain"]
        verdict = (
            ""
            if allowed is None
            else (" (above" if m["total"] > allowed else " (within") + (f" the allowable {100 * allowed:.3g} %)")
        )
        lines.append(
            f"  largest strain from rest to its second stable state {100 * m['total']:.2f} %{verdict} at e = "
            f"{m['e']:.4g} mm, x = {m['x']:.4g} mm from the clamp (bending {100 * m['bending']:.2f} %, "
            f"axial {100 * m['axial']:.2f} %); over the whole stroke {100 * s['max_strain_stroke']['total']:.2f} %"
        )
    return "\n".join(lines)
