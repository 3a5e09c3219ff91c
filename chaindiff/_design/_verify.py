"""The independent verification of a design: fresh sweeps of every target, fresh
critical-rate searches, the atlas of a whole-cycle goal, the Monte-Carlo probability
of a robust one, and complete cycles at rates over the motor range, all with the
scene's solver, none of them the loss.

A design is verified when every target is won at every swept rate, the atlas (where
asked) reaches every cycle with intervals as wide as asked, and the designed chain is
safe to use: complete cycles, extension then contraction, at every sampled rate of
the motor range (and just below and above every critical rate) run through
0...0 -> 1...1 -> 0...0, and `critical_rates` answers in both directions over the
scene's range.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import numpy as np

from .._chain import Chain
from .._critical import critical_rates
from .._direction import Direction
from .._drive import cycle
from .._errors import ChainDiffError
from .._solver import Solver
from .._sweep import sweep
from ._spec import DesignSpec

CYCLE_RATES = 10  # log-spaced rates of the motor range at which complete cycles run
NEAR = 0.05  # ... and these fractions below and above every critical rate
SWEEP_RATES = 41  # rates per target of the fresh sweeps (docs/design.md, "Independent verification")
CRITICAL_RATES = (0.0, 1000.0)  # |v| range `critical` is checked over: the scene's default (docs/scenes.md)
VERIFY_BELOW = 0.5  # a stage's critical rates are searched from half its lowest target or motor rate (by hand)
VERIFY_ABOVE = 1.5  # ... to 1.5 times its highest (by hand)
CYCLE_SAMPLES = 2001  # output times of each cycle
DRAWN_CYCLES = 20  # cycles a rest-handoff atlas draws, plans and replays (as `atlas --cycles` does by default)


def evaluate(
    chain: Chain,
    spec: DesignSpec,
    solver: Solver = Solver(),
    log: Callable[[str], None] = lambda m: None,
    samples: int = SWEEP_RATES,
    rates: tuple[float, float] = CRITICAL_RATES,
    safety: bool = True,
    workers=None,
    atlas=None,
    drawn: int = DRAWN_CYCLES,
) -> dict:
    """Check `chain` against `spec` with fresh solves (see the module docstring).
    `rates` is the scene's range of |v| for `critical`; `safety` runs the complete
    cycles and the critical-rate searches over it; `workers` (a `Workers` pool) runs
    the atlas of a whole-cycle goal in worker processes; `atlas`, an atlas of `chain`
    within `spec.motor` already computed (by the rounds of `design.handoffs`), is used
    instead of computing it again; `drawn`: the cycles a rest-handoff atlas draws, plans
    and replays (0 for the starting chain's, which only reports its count)."""
    out = {"targets": [], "stages": []}
    seen = set()
    lo_m, hi_m = spec.motor
    for t in spec.targets:
        init = None if t.initial is None else np.asarray(t.initial)
        res = sweep(chain, np.geomspace(t.rates[0], t.rates[1], samples), t.direction, init, solver, progress=False)
        wins = res.element == t.element
        out["targets"].append(
            {
                "target": t.describe(),
                "met": bool(wins.all() and res.ok.all()),
                "fraction_won": float(wins.mean()),
                "element": t.element,
                "direction": Direction(t.direction).word,
                "rates": list(t.rates),
            }
        )
        if t.stage_key in seen:
            continue
        seen.add(t.stage_key)
        lo = min(lo_m, min(x.rates[0] for x in spec.targets if x.stage_key == t.stage_key))
        hi = max(hi_m, max(x.rates[1] for x in spec.targets if x.stage_key == t.stage_key))
        try:
            cr = critical_rates(chain, t.direction, init, rates=(VERIFY_BELOW * lo, VERIFY_ABOVE * hi), solver=solver)
        except ChainDiffError as err:  # a search that fails fails the verification, and says why
            d = Direction(t.direction).word
            out["stages"].append(
                {
                    "direction": d,
                    "initial_state": res.initial_state,
                    "critical_rates": None,
                    "intervals": [],
                    "error": str(err),
                }
            )
            continue
        out["stages"].append(
            {
                "direction": cr.direction,
                "initial_state": cr.initial_state,
                "critical_rates": cr.critical_rates,
                "intervals": [{"rates": list(iv.rates), "element": iv.element} for iv in cr.intervals],
            }
        )
    if spec.cycles:
        try:
            out["atlas"] = atlas_report(_atlas_of(chain, spec, solver, log, workers, atlas, drawn), spec)
        except ChainDiffError as err:
            out["atlas"] = {"met": False, "error": str(err), "handoff": spec.handoff, "motor": list(spec.motor)}
            log(f"the atlas failed: {err}")
    if spec.robust is not None:
        from ._robust import monte_carlo

        r = spec.robust
        what = "beams drawn within their tolerances (laws recomputed)" if r.in_mm else "chains"
        log(f"Monte-Carlo check: {r.mc} {what} with fabrication and motor error ...")
        try:
            out["monte_carlo"] = monte_carlo(chain, spec.targets, r, solver).as_dict()
        except ChainDiffError as err:
            out["monte_carlo"] = {"met": False, "error": str(err)}
            log(f"the Monte-Carlo check failed: {err}")
        fabrication = {f"{k}_mm": x for k, x in r.tolerances} if r.in_mm else {"f_max": r.f_max, "f_min": r.f_min}
        out["monte_carlo"]["model"] = {**fabrication, "motor": r.motor}
    ext = jax.tree.map(np.asarray, chain.extrema())
    out["extrema"] = {k: [float(x) for x in getattr(ext, k)] for k in ("eps_max", "f_max", "eps_min", "f_min")}
    if safety:
        log("checking that the chain is safe to use: complete cycles over the motor range, critical rates ...")
        out["safety"] = safe_to_use(chain, spec.motor, solver, rates, spec.constraints.rest_states)
    if spec.in_geometry:
        from ._geometry import designed_beams

        seen = (out.get("safety") or {}).get("elongations")
        out["beams"] = designed_beams(chain, spec, seen)
    out["met"] = (
        all(t["met"] for t in out["targets"])
        and not any("error" in st for st in out["stages"])
        and "error" not in out.get("monte_carlo", {})
        and out.get("atlas", {}).get("met", True)
        and out.get("safety", {}).get("met", True)
        and not any(b["printable"] for b in out.get("beams", []) if b["element"] in spec.tune)
    )
    return out


def _atlas_of(chain: Chain, spec: DesignSpec, solver: Solver, log, workers, atlas, drawn: int):
    """The atlas of a whole-cycle goal: `atlas` where already computed, else a
    rest-handoff atlas (`drawn` cycles drawn, planned and replayed) or a moving one
    (every cycle replayed), by `spec.handoff`."""
    if atlas is not None:
        return atlas
    if spec.handoff == "rest":
        from .._rest_atlas import rest_atlas

        log(
            "verifying the whole-cycle goal with a rest-handoff atlas (every stage from rest, "
            f"{drawn} cycles drawn, planned and replayed) ..."
        )
        return rest_atlas(chain, spec.motor, solver, cycles=drawn)
    from .._atlas import atlas as _atlas

    log("verifying the whole-cycle goal with an atlas (every cycle replayed) ...")
    return _atlas(chain, spec.motor, solver, workers=workers)


def atlas_report(atlas, spec: DesignSpec) -> dict:
    """What the verification says of an atlas (`chaindiff.Atlas`) of a whole-cycle
    goal: the counts, the narrowest interval, and whether every cycle is achievable with
    intervals at least `min_interval` wide."""
    result = atlas.to_dict()
    narrow = result["narrowest_interval"]
    width = narrow["width"] if narrow else 0.0
    out = {
        "handoff": spec.handoff,
        "cycles_total": result["cycles_total"],
        "cycles_achievable": result["cycles_achievable"],
        "narrowest_interval": narrow,
        "motor": list(spec.motor),
        "min_interval": spec.min_interval,
        "met": result["cycles_achievable"] == result["cycles_total"] and width >= spec.min_interval,
    }
    if "drawn" in result:  # a rest-handoff atlas (`RestAtlas`): its drawn cycles, each planned and replayed
        drawn = result["drawn"]
        replayed = sum(c["verified"] for c in drawn)
        out.update(drawn=len(drawn), replayed=replayed, stages_failed=result["stages_failed"])
        out["met"] = out["met"] and replayed == len(drawn)
        out["not_replayed"] = [c for c in drawn if not c["verified"]][:3]  # (the first few, with their reasons)
        out["longest_cycle_s"] = max((c["duration"] for c in drawn if c["verified"]), default=None)
    return out


def prepare(chain: Chain, motor: tuple[float, float], solver: Solver = Solver()) -> None:
    """Trace and compile the programs of `safe_to_use`'s complete cycles for chains
    shaped like `chain`, by running one (its outcome is not used): `design` does it in
    a thread while the loop runs, so that the verification after it compiles nothing
    the loop did not."""
    try:
        cycle(chain, float(np.sqrt(motor[0] * motor[1])), solver, samples=CYCLE_SAMPLES)
    except ChainDiffError:
        pass


def safe_to_use(
    chain: Chain, motor: tuple[float, float], solver: Solver, rates=CRITICAL_RATES, rest_states: bool = True
) -> dict:
    """Complete cycles (`_drive.cycle`: out to 1...1 and back to 0...0, however far the
    motor must travel, within the chain's stroke where it has one) at `CYCLE_RATES`
    log-spaced rates of `motor` and `NEAR` below and above every critical rate of the
    default stages inside it, and the critical rates of both default stages over
    `rates` (|v|, mm/s). Says which failed and why, the motor travel the cycles
    needed (`stroke`, mm) and the elongations (mm) they took each element through
    (`elongations`, per element [lo, hi]; `elongation_range` over all). Where
    `rest_states` is off and some element has no rest state in phase 1 at zero force,
    the contraction from rest, which cannot exist, is skipped and says so."""
    out = {"critical": {}, "cycles": []}
    critical = []
    no_rest = not np.all(np.isfinite(np.asarray(chain.rest_phase1())))
    for direction in ("extend", "contract"):
        if direction == "contract" and no_rest and not rest_states:
            out["critical"][direction] = {
                "ok": True,
                "skipped": "no rest state in phase 1 at zero force (constraints.rest_states is off)",
            }
            continue
        try:
            cr = critical_rates(chain, direction, rates=rates, solver=solver)
        except ChainDiffError as err:
            out["critical"][direction] = {"ok": False, "reason": str(err)}
        else:
            out["critical"][direction] = {"ok": True, "critical_rates": cr.critical_rates}
            critical += [abs(v) for v in cr.critical_rates if motor[0] <= abs(v) <= motor[1]]
    speeds = list(np.geomspace(motor[0], motor[1], CYCLE_RATES))
    speeds += [v * (1 + s * NEAR) for v in critical for s in (-1, 1)]
    n = chain.n
    low, high = np.full(n, np.inf), np.full(n, -np.inf)
    travel = [np.inf, -np.inf]
    for v in sorted(speeds):
        try:
            sim = cycle(chain, float(v), solver, samples=CYCLE_SAMPLES)
        except ChainDiffError as err:
            out["cycles"].append({"rate": float(v), "complete": False, "reason": str(err)})
            continue
        states = sim.binary_states
        complete = states[0] == "0" * n and "1" * n in states and states[-1] == "0" * n and not sim.note
        entry = {"rate": float(v), "complete": bool(complete), "states": states, "stroke": list(sim.stroke)}
        if not complete:
            entry["reason"] = sim.note or f"visits {' -> '.join(states)}, not 0...0 -> 1...1 -> 0...0"
        out["cycles"].append(entry)
        low = np.minimum(low, sim.phase_coordinates.min(axis=0))
        high = np.maximum(high, sim.phase_coordinates.max(axis=0))
        travel = [min(travel[0], sim.stroke[0]), max(travel[1], sim.stroke[1])]
    seen = np.isfinite(low)
    out["elongations"] = [[float(a), float(b)] for a, b in zip(low, high)] if seen.all() else None
    out["elongation_range"] = [float(low.min()), float(high.max())] if seen.all() else None
    out["stroke"] = travel if np.isfinite(travel[0]) else None
    out["met"] = all(c["complete"] for c in out["cycles"]) and all(c["ok"] for c in out["critical"].values())
    return out
