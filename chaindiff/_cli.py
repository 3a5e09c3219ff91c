"""The `chaindiff` command: a thin layer over the Python API.

Exit codes: 0 success; 2 bad scene or bad arguments (one line on stderr, no
traceback, nothing written); 1 a solve that failed (one line on stderr).
With `--json`, stdout carries exactly one JSON document; logs go to stderr.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
import time
from pathlib import Path

USAGE_ERROR = 2
RUN_ERROR = 1


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2, as for bad scenes
        self.exit(USAGE_ERROR, f"{self.prog}: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="chaindiff", description="Differentiable design of multistable chains (units: mm, N, s).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = sub.add_parser("simulate", help="integrate a scene under its input; write a CSV and figures")
    sim.add_argument("scene")
    sim.add_argument("--rate", type=float, help="constant rate v in mm/s (overrides the scene's input)")
    sim.add_argument(
        "--duration",
        type=float,
        help="duration in s (default: the schedule's end, or long enough for a full stage sequence)",
    )
    sim.add_argument("--initial", help="start configuration at rest: E1,...,EN in mm")
    sim.add_argument("--out", help="output directory (default results/<scene name>)")
    sim.add_argument("--json", action="store_true", help="print one JSON document on stdout")

    crit = sub.add_parser(
        "critical", help="critical rates of one stage, with the paper's closed forms where they apply"
    )
    crit.add_argument("scene")
    crit.add_argument("--direction", choices=["extend", "contract"], default="extend")
    crit.add_argument("--initial", help="start configuration at rest: E1,...,EN in mm")
    crit.add_argument("--rates", help="range of |v| as LO:HI in mm/s (default from the scene, else 0:1000)")
    crit.add_argument("--out", help="output directory for the figure (default results/<scene name>)")
    crit.add_argument("--no-figure", action="store_true", help="do not write the figure")
    crit.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from ._errors import ChainDiffError, SceneError, SolverError
    from ._scene import load_scene

    try:
        scene = load_scene(args.scene)
        initial = _floats(args.initial, "--initial", scene.chain.n) if args.initial else scene.initial
        if args.command == "simulate":
            return _simulate(args, scene, initial)
        return _critical(args, scene, initial)
    except SceneError as err:
        _say(f"chaindiff: error: {err}")
        return USAGE_ERROR
    except _UsageError as err:
        _say(f"chaindiff: error: {err}")
        return USAGE_ERROR
    except SolverError as err:
        _say(f"chaindiff: solver error: {err}")
        return RUN_ERROR
    except ChainDiffError as err:
        _say(f"chaindiff: error: {err}")
        return USAGE_ERROR
    except KeyboardInterrupt:
        _say("chaindiff: interrupted; nothing written")
        return 130


class _UsageError(Exception):
    pass


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _floats(text: str, flag: str, n: int | None = None) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise _UsageError(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    if n is not None and len(values) != n:
        raise _UsageError(f"{flag}: expected {n} values (one per element), got {len(values)}")
    if not all(map(_finite, values)):
        raise _UsageError(f"{flag}: values must be finite")
    return values


def _finite(x: float) -> bool:
    return x == x and abs(x) != float("inf")


def _out_dir(args, scene) -> Path:
    return Path(args.out) if args.out else Path("results") / scene.name.replace(" ", "_")


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# -- simulate --------------------------------------------------------------------------


def _simulate(args, scene, initial) -> int:
    from ._schedule import Schedule
    from ._simulate import default_duration, simulate

    if args.duration is not None and not (args.duration > 0 and _finite(args.duration)):
        raise _UsageError("--duration must be a positive number of seconds")
    if args.rate is not None:
        if args.rate == 0 or not _finite(args.rate):
            raise _UsageError("--rate must be a non-zero finite number (mm/s)")
        rate = args.rate
    else:
        rate = scene.rate
    if rate is not None:
        duration = args.duration or scene.duration or default_duration(scene.chain, rate, initial)
        schedule = Schedule.constant(rate, duration)
    elif scene.schedule is not None:
        schedule, duration = scene.schedule, args.duration or scene.duration
    else:
        raise _UsageError("no input: give --rate, or input.rate or input.schedule in the scene")
    t0 = time.perf_counter()
    _say(f"simulating {scene.name} ({scene.chain.n} elements) ...")
    sim = simulate(scene.chain, schedule, initial, duration, scene.solver)
    _say(f"done in {time.perf_counter() - t0:.1f} s: states {' -> '.join(sim.binary_states)}")

    from ._plots import plot_laws, plot_plane, plot_response, save

    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    files = {"timeseries": str(out / "timeseries.csv")}
    _write_text(out / "timeseries.csv", _timeseries_csv(sim))
    files["response"] = str(save(plot_response(sim, title=scene.name), out / "response.png"))
    files["laws"] = str(save(plot_laws(scene.chain), out / "laws.png"))
    if scene.chain.n == 2:
        files["plane"] = str(save(plot_plane(scene.chain, [("simulation", sim)]), out / "plane.png"))
    doc = {
        "scene": scene.name,
        "states": sim.states,
        "binary_states": sim.binary_states,
        "transitions": [
            {"time": tr.time, "element": tr.element, "from": tr.before, "to": tr.after, "state": tr.state}
            for tr in sim.transitions
        ],
        "duration": float(sim.times[-1]),
        "files": files,
    }
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"states visited: {' -> '.join(sim.states)}")
        for name, path in files.items():
            print(f"wrote {path}  ({name})")
    return 0


def _timeseries_csv(sim) -> str:
    buf = io.StringIO()
    n = sim.elongations.shape[1]
    w = csv.writer(buf)
    w.writerow(
        ["t_s", "rate_mm_per_s"]
        + [f"e{i + 1}_mm" for i in range(n)]
        + [f"force{i + 1}_N" for i in range(n)]
        + ["state"]
    )
    from ._start import state_string

    for k in range(sim.times.size):
        state = state_string(sim.phases[k])
        w.writerow(
            [f"{sim.times[k]:.9g}", f"{sim.rates[k]:.9g}"]
            + [f"{x:.9g}" for x in sim.elongations[k]]
            + [f"{x:.9g}" for x in sim.forces[k]]
            + [state]
        )
    return buf.getvalue()


# -- critical --------------------------------------------------------------------------


def _critical(args, scene, initial) -> int:
    from ._critical import critical_rates

    if args.rates:
        parts = _floats(args.rates.replace(":", ","), "--rates")
        if len(parts) != 2 or not 0 <= parts[0] < parts[1]:
            raise _UsageError("--rates must be LO:HI with 0 <= LO < HI (|v| in mm/s)")
        rates = (parts[0], parts[1])
    else:
        rates = scene.rates
    t0 = time.perf_counter()
    _say(f"critical rates of {scene.name}: {args.direction} over |v| in [{rates[0]:g}, {rates[1]:g}] mm/s ...")
    result = critical_rates(scene.chain, args.direction, initial, rates, scene.solver)
    _say(f"done in {time.perf_counter() - t0:.1f} s")
    doc = result.to_dict()
    if not args.no_figure and result.critical_rates:
        path = _critical_figure(args, scene, initial, result)
        doc["files"] = {"figure": str(path)}
    if args.json:
        print(json.dumps(doc))
    else:
        print(_critical_text(result))
        if "files" in doc:
            print(f"wrote {doc['files']['figure']}")
    return 0


def _critical_text(result) -> str:
    lines = [f"{result.direction} from {result.initial_state}:"]
    for iv in result.intervals:
        lo, hi = iv.rates
        lines.append(
            f"  |v| in [{abs(lo):9.4f}, {abs(hi):9.4f}] mm/s: element {iv.element} snaps first -> {iv.next_state}"
        )
    if result.critical_rates:
        lines.append("  critical rates (mm/s): " + ", ".join(f"{r:.4f}" for r in result.critical_rates))
    else:
        lines.append("  no critical rate in this range: the same element wins throughout")
    if result.analytic:
        lines.append(
            "  closed forms (tri-linear): asymptotic {asymptotic:.4f}, transcendental {transcendental:.4f}".format(
                **result.analytic
            )
        )
    return "\n".join(lines)


def _critical_figure(args, scene, initial, result) -> Path:
    from ._plots import plot_critical, save
    from ._schedule import Schedule
    from ._simulate import simulate

    v_c = result.critical_rates[0]
    runs = []
    for factor in (0.95, 1.05):
        rate = v_c * factor
        sim = simulate(
            scene.chain, Schedule.constant(rate, 1.0), initial, _stage_duration(scene, rate, initial), scene.solver
        )
        runs.append(sim)
    fig = plot_critical(scene.chain, result, *runs, title=scene.name)
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    return save(fig, out / f"critical_{result.direction}.png")


def _stage_duration(scene, rate, initial) -> float:
    from ._simulate import default_duration

    return 0.75 * default_duration(scene.chain, rate, initial)
