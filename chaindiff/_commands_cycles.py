"""The bodies of the `chaindiff` commands about cycles: `plan` (one verified cycle
plan), `atlas` (every cycle of a chain) and `mechanism` (cycles driving the three-link
mechanism). The other commands are in `_commands` (whose `COMMANDS` names them all).

Each takes the parsed arguments, the loaded scene and the start, calls the Python
API, writes its files and prints either text or one JSON document (the result's
`to_dict()`, with the files written). Units: rates in mm/s, times in s.
"""

from __future__ import annotations

import time

from ._cli_io import _order, _out_dir, _print_json, _rates, _say, _UsageError, _workers
from ._provenance import comment

# -- plan and atlas ------------------------------------------------------------------


def _plan(args, scene, initial) -> int:
    from ._plan import plan_cycle
    from ._plots import plot_response, plot_transitions, save
    from ._rest import TOL as REST_TOL
    from ._rest import plan_auto_cycle, plan_rest_cycle
    from ._scene import scene_dict, write_scene

    n = scene.chain.n
    ext = _order(args.extend_order, "--extend-order", n)
    con = _order(args.contract_order, "--contract-order", n) if args.contract_order else None
    motor = _rates(args) or scene.motor
    t0 = time.perf_counter()
    _say(
        f"planning {','.join(map(str, ext))}"
        + (f" / {','.join(map(str, con))}" if con else "")
        + f" for {scene.name} ..."
    )
    handoff = args.handoff or scene.handoff
    if handoff == "rest":
        if scene.ramp > 0:
            raise _UsageError("rest handoffs are planned for an ideal motor: this scene's motor.ramp must be 0")
        plan = plan_rest_cycle(scene.chain, ext, con, motor, scene.solver)
    elif handoff == "auto":
        plan = plan_auto_cycle(scene.chain, ext, con, motor, scene.solver, ramp=scene.ramp)
    else:
        plan = plan_cycle(scene.chain, ext, con, motor, scene.solver, ramp=scene.ramp, alone=True)
    _say(f"planned and verified by replay in {time.perf_counter() - t0:.1f} s")
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    tag = "plan_" + "".join(map(str, ext)) + ("_" + "".join(map(str, con)) if con else "")
    tag += "_rest" if plan.handoff == "rest" else ""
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
                scene_dict(scene, schedule=plan.schedule, duration=plan.duration),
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
        if plan.chosen:
            print(f"  handoff: auto chose {plan.handoff} ({plan.chosen})")
        print(f"  motor travel (stroke): L from {plan.stroke[0]:.4g} to {plan.stroke[1]:.4g} mm")
        if plan.handoff == "rest":
            print(
                f"  rest handoffs: {plan.handoff_time:.4g} s of the cycle's {plan.duration:.4g} s (the motor to each "
                f"state's zero-force length at {motor[0]:g} mm/s, then held until every node moves slower than "
                f"{REST_TOL:g} mm/s)"
            )
        for k, st in enumerate(plan.stages, 1):
            lo, hi = sorted(abs(r) for r in st.rates)
            alone = "" if st.alone is None else f", alone in [{abs(st.alone[0]):.3f}, {abs(st.alone[1]):.3f}]"
            print(
                f"  stage {k}: element {st.element} {st.state} -> {st.next_state}: v = {st.rate:+8.3f} mm/s "
                f"(wins for |v| in [{lo:.3f}, {hi:.3f}]{alone}), t = {st.t_start:.4f} .. {st.t_end:.4f} s"
            )
        for name, path in files.items():
            print(f"wrote {path}  ({name})")
    return 0


def _atlas(args, scene, initial) -> int:
    from ._atlas import atlas
    from ._plots import plot_transitions, save

    motor = _rates(args) or scene.motor
    wanted = None
    if args.highlight:
        parts = args.highlight.split(":")
        if len(parts) != 2:
            raise _UsageError("--highlight must be EXTEND:CONTRACT, e.g. 3,2,4,1:1,2,3,4")
        n = scene.chain.n
        wanted = tuple(tuple(_order(part, "--highlight", n)) for part in parts)
    handoff = args.handoff or scene.handoff
    if handoff == "auto":
        raise _UsageError(
            "an atlas counts cycles under one handoff: give --handoff moving or rest (auto chooses per plan)"
        )
    if handoff == "rest":
        return _rest_atlas(args, scene, motor, wanted)
    t0 = time.perf_counter()
    _say(
        f"atlas of {scene.name}: all {scene.chain.n}! x {scene.chain.n}! cycles within |v| in [{motor[0]:g}, {motor[1]:g}] mm/s ..."
    )
    out, table = _table_in(args, scene, "cycles.csv.gz", "orders")
    with _workers(args) as workers:
        result = atlas(scene.chain, motor, scene.solver, progress=True, workers=workers, table=table)
    _say(f"done in {time.perf_counter() - t0:.1f} s")
    chosen = result.achievable_cycle(*(wanted or ()))
    if wanted is not None and chosen is None:
        _say(f"chaindiff: note: the highlighted cycle {args.highlight} is not achievable")
    highlight = [(s.state, s.next_state) for s in chosen.plan.stages] if chosen is not None else []
    fig = save(plot_transitions(scene.chain.n, result.edge_labels(), highlight), out / "atlas_diagram.png")
    doc = {**result.to_dict(), "files": {"diagram": str(fig), "table": str(table)}}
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
        if doc["stroke"]:
            lo, hi = doc["stroke"]["range"]
            wide = doc["stroke"]["widest"]
            print(
                f"motor travel: the cycles need L from {lo:.4g} to {hi:.4g} mm (the widest, {wide['extend']} / "
                f"{wide['contract']}, from {wide['stroke'][0]:.4g} to {wide['stroke'][1]:.4g} mm)"
            )
        bad = [o["order"] for o in doc["extension_orders"] if not o["achievable"]]
        print("extension orders not achievable: " + (", ".join(",".join(map(str, o)) for o in bad) if bad else "none"))
        print(f"wrote {fig}")
        print(f"wrote {table}  (every cycle, its stages and rates)")
    return 0


def _table_in(args, scene, name: str, what: str):
    """The output folder (made) and the atlas's table in it, saying where a table from
    an earlier run is read back."""
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    table = out / name
    if table.exists():
        _say(
            f"{table} exists: the {what} it holds for this atlas are read back, not computed (delete it to start anew)"
        )
    return out, table


def _rest_atlas(args, scene, motor, wanted) -> int:
    from ._plan import PlanError
    from ._plots import DRAWN_STATES, plot_interval_widths, plot_transitions, save
    from ._rest import plan_rest_cycle
    from ._rest_atlas import rest_atlas

    if args.cycles < 0:
        raise _UsageError(f"--cycles must be >= 0, got {args.cycles}")
    n = scene.chain.n
    t0 = time.perf_counter()
    _say(
        f"atlas of {scene.name} with rest handoffs: every stage from rest in its {2**n} states, both ways, within "
        f"|v| in [{motor[0]:g}, {motor[1]:g}] mm/s, then {args.cycles} cycles drawn and replayed ..."
    )
    out, table = _table_in(args, scene, "rest_stages.csv.gz", "stages")
    result = rest_atlas(
        scene.chain, motor, scene.solver, cycles=args.cycles, seed=args.seed, progress=True, table=table
    )
    _say(f"done in {time.perf_counter() - t0:.1f} s")
    highlight = next((c.plan for c in result.drawn if c.plan is not None), None)
    if wanted is not None:
        try:
            highlight = plan_rest_cycle(scene.chain, *wanted, result.motor, scene.solver, edges=result.edges)
        except PlanError as err:
            highlight = None
            _say(f"chaindiff: note: the highlighted cycle {args.highlight} is not achievable: {err}")
    path = [(s.state, s.next_state) for s in highlight.stages] if highlight is not None else []
    if n <= DRAWN_STATES:
        fig, what = save(plot_transitions(n, result.edge_labels(), path), out / "rest_atlas_diagram.png"), "diagram"
    else:
        title = f"{scene.name}: the {2**n} states' stages from rest on achievable cycles"
        fig, what = save(plot_interval_widths(result.on_cycles(), title), out / "rest_atlas_widths.png"), "widths"
    doc = {**result.to_dict(), "files": {what: str(fig), "table": str(table)}}
    if args.json:
        _print_json(args, doc)
    else:
        print(
            f"{result.cycles_achievable} of {result.cycles_total} cycles achievable with rest handoffs within |v| in "
            f"[{motor[0]:g}, {motor[1]:g}] mm/s ({result.extension_orders} extension orders x "
            f"{result.contraction_orders} contraction orders)"
        )
        if result.failed:
            print(
                f"note: {len(result.failed)} stages could not be solved (their reasons are in the table): the count "
                "is a lower bound"
            )
        narrow = doc["narrowest_interval"]
        if narrow:
            print(
                f"narrowest stage interval: {narrow['width']:.3f} mm/s (element {narrow['element']} from rest in "
                f"{narrow['state']}, {narrow['direction']}ing)"
            )
        proved = [c for c in result.drawn if c.verified]
        print(f"drawn cycles planned with rest handoffs and replayed: {len(proved)} of {len(result.drawn)}")
        for c in result.drawn:
            if not c.verified:
                print(f"  {','.join(map(str, c.extend))} / {','.join(map(str, c.contract))}: {c.reason}")
        if proved:
            lo, hi = doc["stroke"]
            times = [c.plan.duration for c in proved]
            spent = [c.plan.handoff_time for c in proved]
            print(
                f"  motor travel L from {lo:.4g} to {hi:.4g} mm; a cycle takes {min(times):.4g}-{max(times):.4g} s, "
                f"of which the handoffs {min(spent):.4g}-{max(spent):.4g} s"
            )
        print(f"wrote {fig}")
        print(f"wrote {table}  (every stage from rest, its interval and rate)")
    return 0


# -- mechanism -------------------------------------------------------------------------


def _mechanism(args, scene, initial) -> int:
    from ._mechanism import ThreeLink, mechanism_cycle
    from ._plots import plot_joint_angles, save

    del initial
    speeds = _rates(args)
    mechanism = scene.mechanism or ThreeLink()
    cycles = []
    for v in speeds:
        _say(f"cycle at |v| = {v:g} mm/s ...")
        cycles.append(mechanism_cycle(scene.chain, v, mechanism, scene.solver))
    out = _out_dir(args, scene)
    out.mkdir(parents=True, exist_ok=True)
    runs = [(f"|v| = {c.rate:g} mm/s", c.simulation, c.angles) for c in cycles]
    figure = save(plot_joint_angles(runs, title=f"{scene.name}: three-link mechanism"), out / "joint_angles.png")
    doc = {
        "scene": scene.name,
        "mechanism": mechanism.to_dict(),
        "cycles": [c.to_dict() for c in cycles],
        "files": {"joint_angles": str(figure)},
    }
    if args.json:
        _print_json(args, doc)
    else:
        for c in cycles:
            print(f"|v| = {c.rate:g} mm/s: {' -> '.join(c.simulation.binary_states)}")
        print(f"wrote {figure}  (joint_angles)")
    return 0
