"""The `chaindiff design` command: tune the laws, write the designed scene, its
report and figures, and print the independent verification."""

from __future__ import annotations

import json
import time
from pathlib import Path

from ._cli_io import RUN_ERROR, _fmt, _print_json, _say, _stamped, _UsageError, _workers, _write_text
from ._provenance import comment


def _design(args, scene, initial) -> int:
    import dataclasses

    from ._design import design
    from ._plots import plot_design_laws, plot_loss, save
    from ._scene import scene_dict, write_scene
    from ._workers import available_cores

    if scene.design is None:
        raise _UsageError(f"{scene.source}: the scene has no design section")
    spec = scene.design
    if args.steps is not None:
        if args.steps < 1:
            raise _UsageError("--steps must be a positive integer")
        spec = dataclasses.replace(spec, steps=args.steps)
    if args.export and not spec.in_geometry:
        raise _UsageError("--export writes designed beams: it needs design.vary: geometry")
    out = Path(args.out)
    if out.suffix not in (".yaml", ".yml"):
        raise _UsageError("--out must name a .yaml file (the designed scene)")
    stem = out.with_suffix("")
    checkpoint = Path(f"{stem}.checkpoint.json")
    if args.resume and not checkpoint.exists():
        raise _UsageError(f"--resume: no checkpoint at {checkpoint}")
    out.parent.mkdir(parents=True, exist_ok=True)
    goals = f"{len(spec.targets)} targets" if spec.targets else "every cycle"
    _say(f"designing {scene.name}: {goals}, tuning elements {list(spec.tune)}, up to {spec.steps} steps ...")
    if args.workers is None and spec.cycles and spec.handoff == "moving" and len(available_cores()) > 1:
        args.workers = 0  # the (moving) atlases of a whole-cycle goal take most of the time
    t0 = time.perf_counter()
    chain, fits = _start_beams(scene, spec)
    try:
        with _workers(args) as workers:
            result = design(
                chain, spec, scene.solver, checkpoint, args.resume, _say, rates=scene.rates, workers=workers
            )
    except KeyboardInterrupt:
        _say(f"interrupted: checkpoint saved to {checkpoint}; continue with --resume")
        return 130
    seconds = time.perf_counter() - t0
    files = {
        "scene": str(
            write_scene(
                scene_dict(dataclasses.replace(scene, design=None), chain=result.chain),
                out,
                header=f"# {scene.name}, designed by chaindiff ({result.stop_reason})\n{comment(args.provenance)}",
            )
        ),
        "laws": str(
            save(
                plot_design_laws(
                    result.initial_chain, result.chain, title=f"{scene.name}: force laws before and after"
                ),
                Path(f"{stem}.laws.png"),
            )
        ),
        "loss": str(save(plot_loss(result.history), Path(f"{stem}.loss.png"))),
        "checkpoint": str(checkpoint),
    }
    if spec.in_geometry:
        files.update(_beam_files(scene, result, stem, args.export))
    doc = {"scene": scene.name, **result.to_dict(seconds), "files": files}
    if fits:  # how far the beams the design started from are from the laws they replaced
        doc["start_beams"] = {str(i + 1): fit.to_dict() for i, fit in fits.items()}
    report = Path(f"{stem}.report.json")
    _write_text(report, json.dumps(_stamped(args, doc), indent=1))
    doc["files"]["report"] = str(report)
    if args.json:
        _print_json(args, doc)
    else:
        _design_text(result, doc, seconds)
    return 0 if result.verification["met"] else RUN_ERROR


def _start_beams(scene, spec):
    """The chain a design starts from, and the beam fits that made it: in geometry,
    every tuned element with a polynomial or tri-linear law is replaced by the beam
    closest to it (its `fit: {beam: ...}`, `closest_beams`), each fit printed with
    how far it is from the law it replaces."""
    import dataclasses

    from ._laws import CurvedBeam
    from ._laws._beam_fit import closest_beams
    from ._scene import parse_scene
    from ._scene_write import scene_dict, with_beams

    chain = scene.chain
    if not spec.in_geometry:
        return chain, {}
    requests = {i - 1: scene.beam_fits[i - 1] for i in spec.tune if not isinstance(chain.law(i - 1), CurvedBeam)}
    if not requests:
        return chain, {}
    fits = closest_beams(chain, requests, scene.fits, _say)
    for i, fit in fits.items():
        _say(f"element {i + 1} starts from the beam closest to its law: {fit.summary()}")
    data = with_beams(scene_dict(dataclasses.replace(scene, design=None)), fits)
    return parse_scene(data).chain, fits


def _beam_files(scene, result, stem: Path, export) -> dict:
    """A design in geometry: the designed beams' figure (shapes and laws) and, with
    `--export DIR`, their print files."""
    from ._commands_laws import element_files
    from ._plots import save
    from ._plots_beams import plot_law_summaries

    summaries, shapes, exported = element_files(result.chain, Path(export) if export else None)
    figure = plot_law_summaries(summaries, shapes, title=f"{scene.name}: the designed beams")
    files = {"beams": str(save(figure, Path(f"{stem}.beams.png")))}
    for name, paths in exported.items():
        files[f"{name}.dxf"], files[f"{name}.stl"] = paths["dxf"], paths["stl"]
    return files


def beam_table(beams: list[dict]) -> list[str]:
    """The designed beams as text lines: one per element, dimensions in mm."""
    lines = ["  designed beams (mm; strain over the cycles' elongations, against the material's allowable):"]
    for b in beams:
        t = b["thickness"]
        t = f"{t:.3f}" if isinstance(t, float) else "[" + ", ".join(f"{x:.3f}" for x in t) + "]"
        strain = f"{100 * b['strain']:.2f} %" + (
            f" of {100 * b['allowable_strain']:.2f} %" if b["allowable_strain"] is not None else ""
        )
        bad = f"  BREAKS: {'; '.join(b['printable'])}" if b["printable"] else ""
        bad += f"  (at a bound: {'; '.join(b['at_bounds'])})" if b["at_bounds"] and not b["printable"] else ""
        material = b["material"] or f"E = {b['modulus']:g} MPa"
        lines.append(
            f"    element {b['element']}: span {b['span']:.2f}, apex {b['apex']:.3f}, thickness {t}, width "
            f"{b['width']:.3f}, {b['beams']} beams of {material}; "
            f"f_max {b['f_max']:.4f} N at {b['eps_max']:.3f}, f_min {b['f_min']:.4f} N at {b['eps_min']:.3f}; "
            f"strain {strain}{bad}"
        )
    return lines


def _design_text(result, doc: dict, seconds: float) -> None:
    print(f"{result.stop_reason} after {result.steps} steps ({seconds:.0f} s)")
    t = result.timings
    print(
        f"  time: {t['verification_before_s']:.1f} s checks before, {t['first_step_s']:.1f} s first step "
        f"(tracing and compilation), {t['loop_s']:.1f} s loop ({1e3 * t['step_median_s']:.0f} ms a step), "
        f"{t['verification_after_s']:.1f} s verification"
    )
    print("independent verification (fresh sweeps):")
    for t in doc["targets"]:
        print(
            f"  {'met    ' if t['met'] else 'NOT met'}  {t['target']}  (won at {100 * t['fraction_won']:.0f} % of 41 rates, margin {t['margin']:+.2e})"
        )
    for b, a in zip(result.before["stages"], result.verification["stages"]):
        after = f"FAILED: {a['error']}" if "error" in a else f"{_fmt(a['critical_rates'])} mm/s"
        before = "failed" if "error" in b else _fmt(b["critical_rates"])
        print(f"  {a['direction']} from {a['initial_state']}: critical rates {before} -> {after}")
    if "error" in result.verification.get("atlas", {}):
        print(f"  atlas FAILED: {result.verification['atlas']['error']}")
    elif "atlas" in result.verification:
        a, b = result.verification["atlas"], result.before.get("atlas", {})
        narrow = (a["narrowest_interval"] or {}).get("width", 0.0)
        print(
            f"  atlas (motor {a['motor'][0]:g}-{a['motor'][1]:g} mm/s): {b.get('cycles_achievable', '?')} -> "
            f"{a['cycles_achievable']} of {a['cycles_total']} cycles, narrowest interval {narrow:.2f} mm/s "
            f"(asked {a['min_interval']:g})" + (f", {a['handoff']} handoffs" if a.get("handoff") == "rest" else "")
        )
        if "drawn" in a:
            print(f"  drawn cycles (rest handoffs): {a['replayed']} of {a['drawn']} planned and replayed")
            for c in a["not_replayed"]:
                print(f"    not replayed: {c['extend']} / {c['contract']}: {c.get('reason', '')}")
    if "error" in result.verification.get("monte_carlo", {}):
        print(f"  Monte-Carlo check FAILED: {result.verification['monte_carlo']['error']}")
    elif "monte_carlo" in result.verification:
        a, b = result.verification["monte_carlo"], result.before["monte_carlo"]
        m = a["model"]
        if "f_max" in m:
            errors = f"f_max/f_min +-{100 * m['f_max']:g}/{100 * m['f_min']:g} %"
        else:
            errors = ", ".join(f"{k[:-3]} +-{x:g} mm" for k, x in m.items() if k.endswith("_mm"))
        start = f"{b['probability']:.3f}" if "probability" in b else "?"
        print(
            f"  Monte-Carlo ({a['count']} chains, {errors}, motor +-{m['motor']:g} mm/s): P(all targets met) "
            f"{start} -> {a['probability']:.3f} (+- {a['stderr']:.3f})"
        )
    if "safety" in result.verification:
        print(f"  {_safety_text(result.verification['safety'])}")
    checked = result.verification.get("checked_range") or []
    if checked:
        print(
            "  designed laws checked (and trusted) on: "
            + "; ".join(
                f"element {c['element']} e in [{c['range'][0]:.2f}, {c['range'][1]:.2f}] mm"
                + (f" (its cycles: {c['visited'][0]:.2f} to {c['visited'][1]:.2f})" if "visited" in c else "")
                for c in checked
            )
        )
    if "beams" in result.verification:
        print("\n".join(beam_table(result.verification["beams"])))
    for name, path in doc["files"].items():
        print(f"wrote {path}  ({name})")


def _safety_text(safety: dict) -> str:
    cycles = safety["cycles"]
    done = sum(c["complete"] for c in cycles)
    span, stroke = safety["elongation_range"], safety.get("stroke")
    where = f", elongations {span[0]:.2f} to {span[1]:.2f} mm" if span else ""
    where += f", motor travel L from {stroke[0]:.2f} to {stroke[1]:.2f} mm" if stroke else ""
    crit = ", ".join(
        f"{d} {'skipped' if 'skipped' in c else 'answers' if c['ok'] else 'FAILS'}"
        for d, c in safety["critical"].items()
    )
    bad = next((c for c in cycles if not c["complete"]), None)
    text = f"safe to use: {done} of {len(cycles)} complete cycles over the motor range{where}; critical: {crit}"
    return text + (f"; first failure at {bad['rate']:.4g} mm/s: {bad['reason']}" if bad else "")
