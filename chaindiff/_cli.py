"""The `chaindiff` command: a thin layer over the Python API.

Exit codes: 0 success; 2 bad scene or bad arguments (one line on stderr, no
traceback, nothing written); 1 a solve that failed (one line on stderr); 3 an order
that `plan` cannot drive (the message names the first stage that fails and why).
With `--json`, stdout carries exactly one JSON document; logs go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import NoReturn

from ._cli_io import (
    NOT_ACHIEVABLE,
    RUN_ERROR,
    USAGE_ERROR,
    _floats,
    _handoff_option,
    _out_dir,
    _print_json,
    _rates_option,
    _say,
    _stamped,
    _UsageError,
    _workers_option,
    _write_text,
)
from ._commands import COMMANDS
from ._provenance import provenance


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2, as for bad scenes
        self.exit(USAGE_ERROR, f"{self.prog}: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="chaindiff", description="Differentiable design of multistable chains (units: mm, N, s).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def command(
        name,
        help,
        *,
        direction=False,
        initial=False,
        accuracy=True,
        out="output directory (default results/<scene name>)",
    ):
        sp = sub.add_parser(name, help=help)
        sp.add_argument("scene")
        if direction:
            sp.add_argument("--direction", choices=["extend", "contract"], default="extend")
        if initial:
            sp.add_argument("--initial", help="start configuration at rest: E1,...,EN in mm")
        if out:
            sp.add_argument("--out", help=out)
        sp.add_argument("--json", action="store_true", help="print one JSON document on stdout")
        if accuracy:
            sp.add_argument(
                "--accuracy",
                choices=["fast", "default", "precise"],
                help="solver preset (overrides the scene's solver)",
            )
        return sp

    sim = command("simulate", "integrate a scene under its input; write a CSV and figures", initial=True)
    sim.add_argument("--rate", type=float, help="constant rate v in mm/s (overrides the scene's input)")
    sim.add_argument(
        "--duration",
        type=float,
        help="duration in s (default: the schedule's end, or long enough for a full stage sequence)",
    )

    crit = command(
        "critical",
        "critical rates of one stage, with the paper's closed forms where they apply",
        direction=True,
        initial=True,
    )
    _rates_option(crit, "range")
    crit.add_argument("--no-figure", action="store_true", help="do not write the figure")
    crit.add_argument(
        "--no-alone", action="store_true", help="the critical rates only: not where each winner snaps alone (faster)"
    )

    swp = command("sweep", "classify a batch of rates: which element snaps first at each", direction=True, initial=True)
    _rates_option(swp, "sweep", required=True)
    swp.add_argument(
        "--alone", action="store_true", help="also check whether each rate's winner snaps alone (a solve more a rate)"
    )
    swp.add_argument("--log", action="store_true", help="log-spaced rates (default linear)")
    _workers_option(swp, "the chunks", "long sweeps")

    eq = command("equilibria", "all equilibria at a total length, with their stability", accuracy=False)
    eq.add_argument("--length", type=float, required=True, help="total length L in mm")

    plan = command("plan", "a rate schedule that drives a cycle in a given snapping order, proved by replay")
    plan.add_argument("--extend-order", required=True, help="elements in snapping order, e.g. 3,2,4,1")
    plan.add_argument("--contract-order", help="elements in snapping order on the way back")
    _rates_option(plan, "motor")
    _handoff_option(plan)

    atl = command("atlas", "every extension and contraction order: which of the (N!)^2 cycles one motor can drive")
    _rates_option(atl, "motor")
    atl.add_argument("--highlight", help="the cycle to highlight in the diagram, EXTEND:CONTRACT, e.g. 3,2,4,1:1,2,3,4")
    _handoff_option(atl)
    atl.add_argument(
        "--cycles",
        type=int,
        default=20,
        metavar="K",
        help="with --handoff rest: plan and replay K cycles drawn at random among the achievable ones (default 20)",
    )
    atl.add_argument("--seed", type=int, default=0, help="with --handoff rest: the random seed of the drawn cycles")
    _workers_option(atl, "the contractions after each extension order", "chains of four or more elements")

    mech = command("mechanism", "complete cycles at given rates with the three-link mechanism's joint angles")
    _rates_option(mech, "list", required=True)

    cmp = command("compare", "two scenes under the same complete cycle: responses, critical rates, stable states")
    cmp.add_argument("other", help="the second scene (e.g. the same elements with the pin released)")
    cmp.add_argument("--rate", type=float, required=True, help="|v| of the cycle in mm/s")

    command("fit", "fitted laws against their measured data: residuals, figures and a report", accuracy=False)

    laws = command(
        "laws", "every element's force law: extrema, zeros, range, strain, a figure; beams' print files", accuracy=False
    )
    laws.add_argument("--export", metavar="DIR", help="write each curved-beam element's outline (DXF) and solid (STL)")

    des = command(
        "design", "tune the polynomial laws or the beams' geometry until the scene's design targets hold", out=None
    )
    des.add_argument("--out", required=True, help="the designed scene file to write (report and figures beside it)")
    des.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    des.add_argument("--steps", type=int, help="override design.steps")
    des.add_argument(
        "--export", metavar="DIR", help="a design in geometry: write each designed beam's outline (DXF) and solid (STL)"
    )
    _workers_option(
        des,
        "the verification's atlases (whole-cycle goals)",
        "whole-cycle goals, where it is the default: one per core on a machine with several",
    )
    return p


def run() -> NoReturn:
    """The `chaindiff` command: `main` on `sys.argv`, then exit with its status
    without the interpreter's teardown (`exit_without_teardown`: the `atexit` hooks
    run), which frees JAX's objects one by one for 0.3-0.5 s after every file is
    written (the files are closed by then)."""
    from ._workers import exit_without_teardown

    try:
        code = main()
    except SystemExit as stop:  # argparse's usage errors and --help
        code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 2)
        if not isinstance(stop.code, int | None):
            print(stop.code, file=sys.stderr)
    exit_without_teardown(code)


def _one_line_warnings() -> None:
    """chaindiff's own warnings (a beam's strain, float32) as one line on stderr,
    `chaindiff: warning: ...`, as errors are; others as Python shows them."""
    import warnings

    from ._laws import StrainWarning
    from ._session import PrecisionWarning

    shown = warnings.showwarning
    if getattr(shown, "chaindiff", False):  # installed already (`main` called again)
        return

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, StrainWarning | PrecisionWarning):
            _say(f"chaindiff: warning: {message}")
        else:
            shown(message, category, filename, lineno, file, line)

    show.chaindiff = True
    warnings.showwarning = show


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from ._cache import enable_compilation_cache

    enable_compilation_cache()
    _one_line_warnings()
    from ._design import DesignError
    from ._errors import ChainDiffError, SceneError, SolverError
    from ._plan import PlanError
    from ._scene import load_scene

    args.provenance = provenance(args.scene)
    try:
        scene = load_scene(args.scene)
        if getattr(args, "accuracy", None):
            import dataclasses

            from ._solver import ACCURACY

            scene = dataclasses.replace(scene, solver=ACCURACY[args.accuracy])
        initial = _floats(args.initial, "--initial", scene.chain.n) if getattr(args, "initial", None) else scene.initial
        command = {**COMMANDS, "fit": _fit}[args.command]
        return command(args, scene, initial)
    except SceneError as err:
        _say(f"chaindiff: error: {err}")
        return USAGE_ERROR
    except _UsageError as err:
        _say(f"chaindiff: error: {err}")
        return USAGE_ERROR
    except SolverError as err:
        _say(f"chaindiff: solver error: {err}")
        return RUN_ERROR
    except PlanError as err:
        _say(f"chaindiff: not achievable: {err}")
        return NOT_ACHIEVABLE
    except DesignError as err:
        _say(f"chaindiff: design error: {err}")
        return RUN_ERROR
    except ChainDiffError as err:
        _say(f"chaindiff: error: {err}")
        return USAGE_ERROR
    except KeyboardInterrupt:
        _say("chaindiff: interrupted; nothing written")
        return 130


# -- fit -----------------------------------------------------------------------------


def _fit(args, scene, initial) -> int:
    from ._plots import plot_fit, save

    del initial
    if not scene.fits and not scene.beam_fits:
        raise _UsageError(
            f"{scene.source}: no element's law is fitted to measured data (fit: {{csv: ...}} or fit: {{points: ...}}) "
            "or asks for its beam (fit: {beam: ...})"
        )
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    fits, files = [], {}
    for i, report in sorted(scene.fits.items()):
        figure = save(plot_fit(report, title=f"{scene.name}: element {i + 1}"), out / f"fit_element{i + 1}.png")
        files[f"element{i + 1}"] = str(figure)
        fits.append({"element": i + 1, **report.to_dict(), "figure": str(figure)})
    beams = _fit_beams(scene, out, files) if scene.beam_fits else []
    files["report"] = str(out / "fit.report.json")
    doc = {"scene": scene.name, "fits": fits, "files": files}
    if beams:
        doc["beams"] = [{"element": i + 1, **fit.to_dict()} for i, fit in beams]
    _write_text(out / "fit.report.json", json.dumps(_stamped(args, doc), indent=1))
    if args.json:
        _print_json(args, doc)
    else:
        for i, report in sorted(scene.fits.items()):
            print(f"element {i + 1}: {report.summary()}")
        for i, fit in beams:
            print(f"element {i + 1}: {fit.summary()}")
        for path in files.values():
            print(f"wrote {path}")
    return 0


def _fit_beams(scene, out, files) -> list:
    """The beam closest to each requested element's law (its measured points, where it
    was fitted to some), its figure, and the scene with those beams
    (`<name>_beams.yaml`) beside the report."""
    from ._laws._beam_fit import closest_beams
    from ._plots import save
    from ._plots_beams import plot_beam_fit
    from ._scene_write import scene_dict, with_beams, write_scene

    fits = closest_beams(scene.chain, scene.beam_fits, scene.fits, _say)
    results = []
    for i, fit in fits.items():
        report = scene.fits.get(i)
        target = (report.eps, report.force) if report is not None else scene.chain.law(i)
        figure = save(
            plot_beam_fit(target, fit, title=f"{scene.name}: element {i + 1}"), out / f"beam_element{i + 1}.png"
        )
        files[f"beam_element{i + 1}"] = str(figure)
        results.append((i, fit))
    data = with_beams(scene_dict(scene), fits)
    data["name"] = f"{scene.name}_beams"
    lines = [f"# The beams closest to the laws of {scene.source} (chaindiff fit):"]
    lines += [f"#   element {i + 1}: {fit.summary()}" for i, fit in results]
    path = write_scene(data, out / f"{scene.name}_beams.yaml", header="\n".join(lines))
    files["scene"] = str(path)
    return results
