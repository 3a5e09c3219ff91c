"""Scene-file sections other than the chain and the design: input (rate or
schedule, duration, initial), solver, critical, motor and mechanism."""

from __future__ import annotations

from ._errors import SceneError
from ._mechanism import ThreeLink
from ._scene_values import _keys, _mapping, _number, _positive, _vector
from ._schedule import DEFAULT_MOTOR, HANDOFFS, Schedule
from ._solver import NAMES, Solver

_INPUT = {"rate", "schedule", "duration", "initial"}
_SOLVER = {"name", "rtol", "atol", "max_steps"}
_CRITICAL = {"rates"}


def _input(value, n):
    if value is None:
        return None, None, None, None
    inp = _mapping(value, "input")
    _keys(inp, "input", required=set(), allowed=_INPUT)
    if "rate" in inp and "schedule" in inp:
        raise SceneError("input", "give either 'rate' or 'schedule', not both")
    duration = _positive(inp["duration"], "input.duration") if "duration" in inp else None
    rate, schedule = None, None
    if "rate" in inp:
        rate = _number(inp["rate"], "input.rate")
        if rate == 0:
            raise SceneError("input.rate", "must be non-zero (positive extends, negative contracts)")
    elif "schedule" in inp:
        rows = inp["schedule"]
        if not isinstance(rows, list) or not rows:
            raise SceneError("input.schedule", "must be a non-empty list of [t_start, t_end, rate] rows")
        parsed = []
        for k, row in enumerate(rows):
            p = f"input.schedule[{k}]"
            if isinstance(row, dict):
                _keys(row, p, required={"t_start", "t_end", "rate"}, allowed={"t_start", "t_end", "rate"})
                row = [row["t_start"], row["t_end"], row["rate"]]
            if not isinstance(row, list) or len(row) != 3:
                raise SceneError(p, "must be [t_start, t_end, rate]")
            parsed.append(tuple(_number(x, p) for x in row))
        try:
            schedule = Schedule.from_list(parsed)
        except ValueError as err:
            raise SceneError("input.schedule", str(err)) from None
    initial = None
    if "initial" in inp:
        initial = _vector(inp["initial"], "input.initial", n)
    return rate, schedule, duration, initial


def _solver(value):
    if value is None:
        return Solver()
    s = _mapping(value, "solver")
    _keys(s, "solver", required=set(), allowed=_SOLVER)
    kw = {}
    if "name" in s:
        if not isinstance(s["name"], str) or s["name"] not in NAMES:
            raise SceneError("solver.name", f"must be one of {', '.join(NAMES)}, got {s['name']!r}")
        kw["name"] = s["name"]
    for k in ("rtol", "atol"):
        if k in s:
            kw[k] = _positive(s[k], f"solver.{k}")
    if "max_steps" in s:
        m = s["max_steps"]
        if not isinstance(m, int) or isinstance(m, bool) or m <= 0:
            raise SceneError("solver.max_steps", "must be a positive integer")
        kw["max_steps"] = m
    return Solver(**kw)


def _critical(value):
    if value is None:
        return (0.0, 1000.0)
    c = _mapping(value, "critical")
    _keys(c, "critical", required=set(), allowed=_CRITICAL)
    if "rates" not in c:
        return (0.0, 1000.0)
    r = c["rates"]
    if not isinstance(r, list) or len(r) != 2:
        raise SceneError("critical.rates", "must be [lo, hi] (|v| in mm/s)")
    lo, hi = _number(r[0], "critical.rates[0]"), _number(r[1], "critical.rates[1]")
    if not 0 <= lo < hi:
        raise SceneError("critical.rates", "must satisfy 0 <= lo < hi")
    return (lo, hi)


def _motor(value) -> tuple[tuple[float, float], float, tuple[float, float] | None, str]:
    """The motor's rates (|v| range, mm/s), ramp (s), stroke (the range of the
    chain's length it can drive, mm; None: unbounded) and how plans hand one stage to
    the next ("moving" or "rest", `_rest`)."""
    if value is None:
        return DEFAULT_MOTOR, 0.0, None, "moving"
    m = _mapping(value, "motor")
    _keys(m, "motor", required=set(), allowed={"rates", "ramp", "stroke", "handoff"})
    handoff = m.get("handoff", "moving")
    if handoff not in HANDOFFS:
        raise SceneError(
            "motor.handoff",
            f"must be one of {', '.join(HANDOFFS)}: moving hands each stage to the next while the chain moves, "
            "rest brings it to rest at zero force first, auto plans with moving handoffs where that is proved and "
            "with rest handoffs elsewhere",
        )
    ramp = 0.0
    if "ramp" in m:
        ramp = _number(m["ramp"], "motor.ramp")
        if ramp < 0:
            raise SceneError("motor.ramp", "must be a time >= 0 (s): how long the motor takes to change its rate")
    stroke = None
    if "stroke" in m:
        r = m["stroke"]
        if not isinstance(r, list) or len(r) != 2:
            raise SceneError(
                "motor.stroke", "must be [lo, hi]: the range of the chain's length L (mm) the motor drives"
            )
        stroke = _number(r[0], "motor.stroke[0]"), _number(r[1], "motor.stroke[1]")
        if not stroke[0] < 0 < stroke[1]:
            raise SceneError(
                "motor.stroke", "must satisfy lo < 0 < hi (mm): the chain starts at rest at zero length, L = 0"
            )
    if "rates" not in m:
        return DEFAULT_MOTOR, ramp, stroke, handoff
    r = m["rates"]
    if not isinstance(r, list) or len(r) != 2:
        raise SceneError("motor.rates", "must be [lo, hi] (|v| in mm/s)")
    lo, hi = _number(r[0], "motor.rates[0]"), _number(r[1], "motor.rates[1]")
    if not 0 < lo < hi:
        raise SceneError("motor.rates", "must satisfy 0 < lo < hi")
    return (lo, hi), ramp, stroke, handoff


def _mechanism(value) -> ThreeLink:
    m = _mapping(value, "mechanism")
    _keys(m, "mechanism", required={"kind"}, allowed={"kind", "angles"})
    if m["kind"] != "three_link":
        raise SceneError("mechanism.kind", "must be 'three_link' (the paper's Fig. 5)")
    if "angles" not in m:
        return ThreeLink()
    a = m["angles"]
    if not isinstance(a, list) or len(a) != 2:
        raise SceneError("mechanism.angles", "must be [closed, open] joint angles in degrees")
    down, up = _number(a[0], "mechanism.angles[0]"), _number(a[1], "mechanism.angles[1]")
    if down == up:
        raise SceneError("mechanism.angles", "the closed and open angles must differ")
    return ThreeLink(down, up)
