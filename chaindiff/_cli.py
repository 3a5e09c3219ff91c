"""The `chaindiff` command: a thin layer over the Python API.

Exit codes: 0 success; 2 bad scene or bad arguments (one line on stderr, no
traceback, nothing written); 1 a solve that failed (one line on stderr); 3 an order
that `plan` cannot drive (the message names the first stage that fails and why).
With `--json`, stdout carries exactly one JSON document; logs go to stderr.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import time
from pathlib import Path

from ._files import write_text_atomically
from ._provenance import comment, provenance

USAGE_ERROR = 2
RUN_ERROR = 1
NOT_ACHIEVABLE = 3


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
    crit.add_argument("--rates", help="range of |v| as LO:HI in mm/s (default from the scene, else 0:1000)")
    crit.add_argument("--no-figure", action="store_true", help="do not write the figure")

    swp = command("sweep", "classify a batch of rates: which element snaps first at each", direction=True, initial=True)
    swp.add_argument("--rates", required=True, help="LO:HI:COUNT of |v| in mm/s")
    swp.add_argument("--log", action="store_true", help="log-spaced rates (default linear)")
    _workers_option(swp, "the chunks", "long sweeps")

    eq = command("equilibria", "all equilibria at a total length, with their stability", accuracy=False)
    eq.add_argument("--length", type=float, required=True, help="total length L in mm")

    plan = command("plan", "a rate schedule that drives a cycle in a given snapping order, proved by replay")
    plan.add_argument("--extend-order", required=True, help="elements in snapping order, e.g. 3,2,4,1")
    plan.add_argument("--contract-order", help="elements in snapping order on the way back")
    plan.add_argument("--rates", help="motor range of |v| as LO:HI in mm/s (default from the scene, else 1:100)")

    atl = command("atlas", "every extension and contraction order: which of the (N!)^2 cycles one motor can drive")
    atl.add_argument("--rates", help="motor range of |v| as LO:HI in mm/s (default from the scene, else 1:100)")
    atl.add_argument("--highlight", help="the cycle to highlight in the diagram, EXTEND:CONTRACT, e.g. 3,2,4,1:1,2,3,4")
    _workers_option(atl, "the contractions after each extension order", "chains of four or more elements")

    mech = command("mechanism", "complete cycles at given rates with the three-link mechanism's joint angles")
    mech.add_argument("--rates", required=True, help="|v| of each cycle in mm/s, e.g. 20,32 (slow and fast)")

    cmp = command("compare", "two scenes under the same complete cycle: responses, critical rates, stable states")
    cmp.add_argument("other", help="the second scene (e.g. the same elements with the pin released)")
    cmp.add_argument("--rate", type=float, required=True, help="|v| of the cycle in mm/s")

    command("fit", "fitted laws against their measured data: residuals, figures and a report", accuracy=False)

    des = command("design", "tune the polynomial laws until the scene's design targets hold", out=None)
    des.add_argument("--out", required=True, help="the designed scene file to write (report and figures beside it)")
    des.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    des.add_argument("--steps", type=int, help="override design.steps")
    _workers_option(
        des,
        "the verification's atlases (whole-cycle goals)",
        "whole-cycle goals, where it is the default: one per core on a machine with several",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from ._cache import enable_compilation_cache

    enable_compilation_cache()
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
        command = {
            "simulate": _simulate,
            "critical": _critical,
            "sweep": _sweep,
            "equilibria": _equilibria,
            "plan": _plan,
            "atlas": _atlas,
            "design": _design,
            "mechanism": _mechanism,
            "compare": _compare,
            "fit": _fit,
        }[args.command]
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


def _workers_option(parser, what: str, worth: str) -> None:
    parser.add_argument(
        "--workers",
        type=int,
        help=f"run {what} in K worker processes, each pinned to one CPU core (0: one per core; "
        f"default: in this process). Pays a start-up and a compilation per worker (~10-20 s); "
        f"worth it for {worth}",
    )


def _workers(args):
    """A `Workers` pool for `--workers K` (a context manager), or a null context."""
    import contextlib

    if args.workers is None:
        return contextlib.nullcontext()
    if args.workers < 0:
        raise _UsageError("--workers must be 0 (one per core) or a positive count")
    from ._workers import Workers

    return Workers(args.workers or None)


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


def _stamped(args, doc: dict) -> dict:
    """A JSON document with the run's provenance (`_provenance`) under "provenance"."""
    return {**doc, "provenance": args.provenance}


def _print_json(args, doc: dict) -> None:
    """The command's one JSON document on stdout, with its provenance."""
    print(json.dumps(_stamped(args, doc)))


def _stamp_csv(args, text: str) -> str:
    """CSV text with the run's provenance as a first `#` comment line (read it with
    `comment="#"` in pandas, or skip lines starting with `#`)."""
    return comment(args.provenance) + "\n" + text


def _write_text(path: Path, text: str) -> None:
    write_text_atomically(path, text)


# -- simulate --------------------------------------------------------------------------


def _simulate(args, scene, initial) -> int:
    from ._schedule import Schedule
    from ._simulate import default_schedule, simulate

    if args.duration is not None and not (args.duration > 0 and _finite(args.duration)):
        raise _UsageError("--duration must be a positive number of seconds")
    if args.rate is not None:
        if args.rate == 0 or not _finite(args.rate):
            raise _UsageError("--rate must be a non-zero finite number (mm/s)")
        rate = args.rate
    else:
        rate = scene.rate
    if rate is not None:
        duration = args.duration or scene.duration
        if duration is None:
            schedule = default_schedule(scene.chain, rate, initial).with_ramp(scene.ramp)
        else:
            schedule = Schedule.constant(rate, duration).with_ramp(scene.ramp)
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
    _write_text(out / "timeseries.csv", _stamp_csv(args, _timeseries_csv(sim)))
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
        _print_json(args, doc)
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
        _print_json(args, doc)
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


# -- sweep ---------------------------------------------------------------------------


def _sweep(args, scene, initial) -> int:
    import numpy as np

    from ._sweep import sweep

    parts = args.rates.split(":")
    if len(parts) != 3:
        raise _UsageError("--rates must be LO:HI:COUNT")
    lo, hi = _floats(f"{parts[0]},{parts[1]}", "--rates")
    try:
        count = int(parts[2])
    except ValueError:
        raise _UsageError("--rates: COUNT must be an integer") from None
    if not (0 < lo < hi and count >= 1):
        raise _UsageError("--rates must satisfy 0 < LO < HI and COUNT >= 1")
    speeds = np.geomspace(lo, hi, count) if args.log else np.linspace(lo, hi, count)
    t0 = time.perf_counter()
    _say(f"sweep of {scene.name}: {count} rates, {args.direction} ...")
    with _workers(args) as workers:
        result = sweep(scene.chain, speeds, args.direction, initial, scene.solver, progress=None, workers=workers)
    _say(f"done in {time.perf_counter() - t0:.1f} s ({count / (time.perf_counter() - t0):.0f} rates/s)")
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["rate_mm_per_s", "element", "next_state", "time_s", "ok", "result"])
    for k in range(result.rates.size):
        w.writerow(
            [
                f"{result.rates[k]:.12g}",
                int(result.element[k]),
                result.next_state[k],
                f"{result.time[k]:.9g}",
                bool(result.ok[k]),
                result.result[k],
            ]
        )
    _write_text(out / f"sweep_{args.direction}.csv", _stamp_csv(args, buf.getvalue()))
    doc = {
        "direction": args.direction,
        "initial_state": result.initial_state,
        "rates": [float(r) for r in result.rates],
        "element": [int(e) for e in result.element],
        "next_state": result.next_state,
        "time": [float(t) for t in result.time],
        "ok": [bool(o) for o in result.ok],
        "failed": int((~result.ok).sum()),
        "ambiguous": [bool(a) for a in result.ambiguous],
        "files": {"csv": str(out / f"sweep_{args.direction}.csv")},
    }
    if args.json:
        _print_json(args, doc)
    else:
        runs = []
        for r, e in zip(result.rates, result.element):
            if runs and runs[-1][2] == e:
                runs[-1][1] = r
            else:
                runs.append([r, r, e])
        amb = int(result.ambiguous.sum())
        print(
            f"{args.direction} from {result.initial_state}: {count} rates, {doc['failed']} failed"
            + (f", {amb} ambiguous (within solver error of a critical rate)" if amb else "")
        )
        for a, b, e in runs:
            print(f"  |v| in [{abs(a):9.4f}, {abs(b):9.4f}] mm/s: " + (f"element {e}" if e else "solve failed"))
        print(f"wrote {doc['files']['csv']}")
    return 0


# -- equilibria ------------------------------------------------------------------------


def _equilibria(args, scene, initial) -> int:
    from ._equilibria import MAX_ELEMENTS, branches, equilibria, stable_states
    from ._plots import plot_equilibria, save

    if not (args.length >= 0 and _finite(args.length)):
        raise _UsageError("--length must be a finite number >= 0 (mm)")
    if scene.chain.n > MAX_ELEMENTS:
        raise _UsageError(f"equilibria enumerates 3^N branches: N <= {MAX_ELEMENTS}, this chain has {scene.chain.n}")
    curves = branches(scene.chain)
    eqs = equilibria(scene.chain, args.length, curves)
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    fig = save(
        plot_equilibria(curves, args.length, eqs, title=f"{scene.name}: equilibria at rest"), out / "equilibria.png"
    )
    doc = {
        "length": args.length,
        "equilibria": [
            {
                "state": q.state,
                "force": q.force,
                "elongations": [float(x) for x in q.elongations],
                "stable": q.stable,
                "hessian_min_eigenvalue": q.hessian_min,
                "k_eq": q.k_eq,
            }
            for q in eqs
        ],
        "stable_states_any_length": stable_states(scene.chain, curves),
        "files": {"figure": str(fig)},
    }
    if args.json:
        _print_json(args, doc)
    else:
        print(f"equilibria of {scene.name} at L = {args.length:g} mm:")
        for q in eqs:
            print(
                f"  {q.state}  f = {q.force:+.5f} N  {'stable  ' if q.stable else 'unstable'}  e = "
                + ", ".join(f"{x:.4f}" for x in q.elongations)
            )
        print(f"stable states over all lengths: {len(doc['stable_states_any_length'])}")
        print(f"wrote {fig}")
    return 0


# -- plan and atlas ------------------------------------------------------------------


def _motor_range(args, scene):
    if args.rates:
        lo, hi = _floats(args.rates.replace(":", ","), "--rates")
        if not 0 < lo < hi:
            raise _UsageError("--rates must be LO:HI with 0 < LO < HI (|v| in mm/s)")
        return (lo, hi)
    return scene.motor


def _order(text, flag, n):
    values = _floats(text, flag)
    order = [int(v) for v in values]
    if order != values or sorted(order) != list(range(1, n + 1)):
        raise _UsageError(f"{flag}: must be a permutation of 1..{n}, got {text}")
    return order


def _plan(args, scene, initial) -> int:
    from ._plan import plan_cycle
    from ._plots import plot_response, plot_transitions, save
    from ._scene import scene_dict, write_scene

    n = scene.chain.n
    ext = _order(args.extend_order, "--extend-order", n)
    con = _order(args.contract_order, "--contract-order", n) if args.contract_order else None
    motor = _motor_range(args, scene)
    t0 = time.perf_counter()
    _say(
        f"planning {','.join(map(str, ext))}"
        + (f" / {','.join(map(str, con))}" if con else "")
        + f" for {scene.name} ..."
    )
    plan = plan_cycle(scene.chain, ext, con, motor, scene.solver, ramp=scene.ramp)
    _say(f"planned and verified by replay in {time.perf_counter() - t0:.1f} s")
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    tag = "plan_" + "".join(map(str, ext)) + ("_" + "".join(map(str, con)) if con else "")
    files = {
        "response": str(
            save(
                plot_response(plan.replay, title=f"{scene.name}: plan {' -> '.join(plan.states)}"),
                out / f"{tag}_response.png",
            )
        ),
        "diagram": str(
            save(
                plot_transitions(
                    n,
                    {(s.state, s.next_state): tuple(sorted(map(abs, s.rates))) for s in plan.stages},
                    [(s.state, s.next_state) for s in plan.stages],
                ),
                out / f"{tag}_diagram.png",
            )
        ),
        "scene": str(
            write_scene(
                scene_dict(scene, schedule=plan.schedule, duration=float(plan.replay.times[-1])),
                out / f"{tag}.yaml",
                header=f"# {scene.name} driven by the verified plan {' -> '.join(plan.states)}\n{comment(args.provenance)}",
            )
        ),
    }
    doc = {**plan.to_dict(), "files": files}
    if args.json:
        _print_json(args, doc)
    else:
        print(f"verified plan: {' -> '.join(plan.states)}")
        for k, st in enumerate(plan.stages, 1):
            lo, hi = sorted(abs(r) for r in st.rates)
            print(
                f"  stage {k}: element {st.element} {st.state} -> {st.next_state}: v = {st.rate:+8.3f} mm/s "
                f"(wins for |v| in [{lo:.3f}, {hi:.3f}]), t = {st.t_start:.4f} .. {st.t_end:.4f} s"
            )
        for name, path in files.items():
            print(f"wrote {path}  ({name})")
    return 0


def _atlas(args, scene, initial) -> int:
    from ._atlas import atlas, edge_label
    from ._plots import plot_transitions, save

    motor = _motor_range(args, scene)
    wanted = None
    if args.highlight:
        parts = args.highlight.split(":")
        if len(parts) != 2:
            raise _UsageError("--highlight must be EXTEND:CONTRACT, e.g. 3,2,4,1:1,2,3,4")
        n = scene.chain.n
        wanted = (tuple(_order(parts[0], "--highlight", n)), tuple(_order(parts[1], "--highlight", n)))
    t0 = time.perf_counter()
    _say(
        f"atlas of {scene.name}: all {scene.chain.n}! x {scene.chain.n}! cycles within |v| in [{motor[0]:g}, {motor[1]:g}] mm/s ..."
    )
    with _workers(args) as workers:
        result = atlas(scene.chain, motor, scene.solver, progress=True, workers=workers)
    _say(f"done in {time.perf_counter() - t0:.1f} s")
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    labels = {edge: edge_label(ivs) for edge, ivs in result.edges.items()}
    highlight = []
    chosen = next(
        (c for c in result.cycles if c.verified and (wanted is None or (c.extend, c.contract) == wanted)), None
    )
    if wanted is not None and chosen is None:
        _say(f"chaindiff: note: the highlighted cycle {args.highlight} is not achievable")
    if chosen is not None:
        highlight = [(s.state, s.next_state) for s in chosen.plan.stages]
    fig = save(
        plot_transitions(scene.chain.n, {k: v for k, v in labels.items() if v}, highlight), out / "atlas_diagram.png"
    )
    doc = {**result.to_dict(), "files": {"diagram": str(fig)}}
    if args.json:
        _print_json(args, doc)
    else:
        print(
            f"{len(result.achievable)} of {result.cycles_total} cycles achievable within |v| in [{motor[0]:g}, {motor[1]:g}] mm/s"
        )
        narrow = doc["narrowest_interval"]
        if narrow:
            print(
                f"narrowest stage interval: {narrow['width']:.3f} mm/s (element {narrow['element']} from {narrow['state']}, "
                f"cycle {narrow['extend']} / {narrow['contract']})"
            )
        bad = [o["order"] for o in doc["extension_orders"] if not o["achievable"]]
        print("extension orders not achievable: " + (", ".join(",".join(map(str, o)) for o in bad) if bad else "none"))
        print(f"wrote {fig}")
    return 0


# -- mechanism -------------------------------------------------------------------------


def _mechanism(args, scene, initial) -> int:
    import numpy as np

    from ._mechanism import ThreeLink, cycle
    from ._plots import plot_joint_angles, save

    del initial
    speeds = _floats(args.rates, "--rates")
    if not speeds or not all(v > 0 for v in speeds):
        raise _UsageError("--rates: give positive rates |v| in mm/s, e.g. 20,32")
    mechanism = scene.mechanism or ThreeLink()
    runs, cycles = [], []
    for v in speeds:
        _say(f"cycle at |v| = {v:g} mm/s ...")
        sim = cycle(scene.chain, v, scene.solver)
        angles = mechanism.angles(scene.chain, sim.elongations)
        runs.append((f"|v| = {v:g} mm/s", sim, angles))
        cycles.append(
            {
                "rate": v,
                "binary_states": sim.binary_states,
                "duration": float(sim.times[-1]),
                "joint_angles_at_transitions": [
                    [float(x) for x in angles[int(np.searchsorted(sim.times, tr.time))]]
                    for tr in sim.transitions
                    if tr.after != "s"
                ],
            }
        )
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    figure = save(plot_joint_angles(runs, title=f"{scene.name}: three-link mechanism"), out / "joint_angles.png")
    doc = {
        "scene": scene.name,
        "mechanism": {"kind": "three_link", "angles": [mechanism.down, mechanism.up]},
        "cycles": cycles,
        "files": {"joint_angles": str(figure)},
    }
    if args.json:
        _print_json(args, doc)
    else:
        for c in cycles:
            print(f"|v| = {c['rate']:g} mm/s: {' -> '.join(c['binary_states'])}")
        print(f"wrote {figure}  (joint_angles)")
    return 0


# -- compare ----------------------------------------------------------------------------


def _compare(args, scene, initial) -> int:
    import dataclasses

    from ._critical import critical_rates
    from ._equilibria import stable_states
    from ._mechanism import cycle
    from ._plots import plot_compare, save
    from ._scene import load_scene

    del initial
    if not (args.rate > 0 and _finite(args.rate)):
        raise _UsageError("--rate must be a positive speed |v| in mm/s")
    other = load_scene(args.other)
    if args.accuracy:
        other = dataclasses.replace(other, solver=scene.solver)
    if other.chain.n != scene.chain.n:
        raise _UsageError(f"the scenes have {scene.chain.n} and {other.chain.n} elements: compare like with like")
    runs, rows = [], []
    for sc in (scene, other):
        _say(f"{sc.name}: cycle at |v| = {args.rate:g} mm/s, critical rates, equilibria ...")
        sim = cycle(sc.chain, args.rate, sc.solver)
        crit = {  # within the motor's range
            d: critical_rates(sc.chain, d, rates=sc.motor, solver=sc.solver).critical_rates
            for d in ("extend", "contract")
        }
        rows.append(
            {
                "scene": sc.name,
                "states": sim.states,
                "binary_states": sim.binary_states,
                "critical_rates": crit,
                "stable_states": stable_states(sc.chain),
            }
        )
        runs.append((sc.name, sim))
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    figure = save(plot_compare(runs, title=f"|v| = {args.rate:g} mm/s"), out / f"compare_{other.name}.png")
    doc = {"rate": args.rate, "scenes": rows, "files": {"compare": str(figure)}}
    if args.json:
        _print_json(args, doc)
    else:
        for r in rows:
            print(
                f"{r['scene']}: {' -> '.join(r['states'])}; critical rates extend {_fmt(r['critical_rates']['extend'])}, "
                f"contract {_fmt(r['critical_rates']['contract'])} mm/s; {len(r['stable_states'])} stable states "
                f"({', '.join(r['stable_states'])})"
            )
        print(f"wrote {figure}  (compare)")
    return 0


# -- fit -----------------------------------------------------------------------------


def _fit(args, scene, initial) -> int:
    from ._plots import plot_fit, save

    del initial
    if not scene.fits:
        raise _UsageError(
            f"{scene.source}: no element's law is fitted to measured data (fit: {{csv: ...}} or fit: {{points: ...}})"
        )
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    fits, files = [], {}
    for i, report in sorted(scene.fits.items()):
        figure = save(plot_fit(report, title=f"{scene.name}: element {i + 1}"), out / f"fit_element{i + 1}.png")
        files[f"element{i + 1}"] = str(figure)
        fits.append({"element": i + 1, **report.to_dict(), "figure": str(figure)})
    files["report"] = str(out / "fit.report.json")
    doc = {"scene": scene.name, "fits": fits, "files": files}
    _write_text(out / "fit.report.json", json.dumps(_stamped(args, doc), indent=1))
    if args.json:
        _print_json(args, doc)
    else:
        for i, report in sorted(scene.fits.items()):
            print(f"element {i + 1}: {report.summary()}")
        for path in files.values():
            print(f"wrote {path}")
    return 0


# -- design --------------------------------------------------------------------------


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
    if args.workers is None and spec.cycles and len(available_cores()) > 1:
        args.workers = 0  # the atlases of a whole-cycle goal take most of the time
    t0 = time.perf_counter()
    try:
        with _workers(args) as workers:
            result = design(
                scene.chain, spec, scene.solver, checkpoint, args.resume, _say, rates=scene.rates, workers=workers
            )
    except KeyboardInterrupt:
        _say(f"interrupted: checkpoint saved to {checkpoint}; continue with --resume")
        return 130
    seconds = time.perf_counter() - t0
    last = result.history[-1] if result.history else {}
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
    margins = _target_margins(result)
    doc = {
        "scene": scene.name,
        "steps": result.steps,
        "stop_reason": result.stop_reason,
        "met_in_loss": result.met,
        "verified": result.verification["met"],
        "seconds": seconds,
        "timings": result.timings,
        "targets": [{**t, "margin": m, "met": t["met"]} for t, m in zip(result.verification["targets"], margins)],
        "before": result.before,
        "after": result.verification,
        "final_loss": last.get("loss"),
        "files": files,
    }
    report = Path(f"{stem}.report.json")
    _write_text(report, json.dumps(_stamped(args, doc), indent=1))
    doc["files"]["report"] = str(report)
    if args.json:
        _print_json(args, doc)
    else:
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
            print(
                f"  {a['direction']} from {a['initial_state']}: critical rates {_fmt(b['critical_rates'])} -> {_fmt(a['critical_rates'])} mm/s"
            )
        if "atlas" in result.verification:
            a, b = result.verification["atlas"], result.before.get("atlas", {})
            narrow = (a["narrowest_interval"] or {}).get("width", 0.0)
            print(
                f"  atlas (motor {a['motor'][0]:g}-{a['motor'][1]:g} mm/s): {b.get('cycles_achievable', '?')} -> "
                f"{a['cycles_achievable']} of {a['cycles_total']} cycles, narrowest interval {narrow:.2f} mm/s "
                f"(asked {a['min_interval']:g})"
            )
        if "monte_carlo" in result.verification:
            a, b = result.verification["monte_carlo"], result.before["monte_carlo"]
            print(
                f"  Monte-Carlo ({a['count']} chains, f_max/f_min +-{100 * a['model']['f_max']:g}/"
                f"{100 * a['model']['f_min']:g} %, motor +-{a['model']['motor']:g} mm/s): P(all targets met) "
                f"{b['probability']:.3f} -> {a['probability']:.3f} (+- {a['stderr']:.3f})"
            )
        if "safety" in result.verification:
            print(f"  {_safety_text(result.verification['safety'])}")
        for name, path in doc["files"].items():
            print(f"wrote {path}  ({name})")
    return 0 if result.verification["met"] else RUN_ERROR


def _safety_text(safety: dict) -> str:
    cycles = safety["cycles"]
    done = sum(c["complete"] for c in cycles)
    span = safety["elongation_range"]
    where = f", elongations {span[0]:.2f} to {span[1]:.2f} mm" if span else ""
    crit = ", ".join(f"{d} {'answers' if c['ok'] else 'FAILS'}" for d, c in safety["critical"].items())
    bad = next((c for c in cycles if not c["complete"]), None)
    text = f"safe to use: {done} of {len(cycles)} complete cycles over the motor range{where}; critical: {crit}"
    return text + (f"; first failure at {bad['rate']:.4g} mm/s: {bad['reason']}" if bad else "")


def _fmt(rates):
    return "[" + ", ".join(f"{r:.4f}" for r in rates) + "]"


def _target_margins(result):
    """Each target's smallest margin in the loss at the designed parameters (over its
    sample rates and, for a robust design, the drawn chains)."""
    import numpy as np

    from ._design import step

    _, report = step(result.problem, result.state)
    m = np.asarray(report.margins)
    owner = np.asarray(result.problem.sample_target)
    return [float(m[owner == k].min()) for k in range(len(result.problem.spec.targets))]
