"""What every `chaindiff` command shares: argument checks (`--rates` is parsed here
and nowhere else), the output folder, and the JSON and CSV outputs with their
provenance. The commands themselves are in `_commands` (and `_commands_cycles`,
`_cli`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ._files import write_text_atomically
from ._provenance import comment
from ._schedule import HANDOFFS

USAGE_ERROR = 2
RUN_ERROR = 1
NOT_ACHIEVABLE = 3


class _UsageError(Exception):
    """Bad arguments: one line on stderr, exit code 2."""


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _finite(x: float) -> bool:
    return x == x and abs(x) != float("inf")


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


def _order(text: str, flag: str, n: int) -> list[int]:
    """A snapping order: a permutation of the elements 1..`n`, e.g. "3,1,2"."""
    values = _floats(text, flag)
    order = [int(v) for v in values]
    if order != values or sorted(order) != list(range(1, n + 1)):
        raise _UsageError(f"{flag}: must be a permutation of 1..{n}, got {text}")
    return order


# The forms `--rates` takes, by command: (what it means, its help text).
RATES = {
    "range": "range of |v| as LO:HI in mm/s (default from the scene, else 0:1000)",
    "motor": "motor range of |v| as LO:HI in mm/s (default from the scene, else 1:100)",
    "sweep": "LO:HI:COUNT of |v| in mm/s",
    "list": "|v| of each cycle in mm/s, e.g. 20,32 (slow and fast)",
}


def _rates_option(parser, form: str, required: bool = False) -> None:
    """Add `--rates` in one of the `RATES` forms; `_rates` parses it."""
    parser.add_argument("--rates", required=required, help=RATES[form])
    parser.set_defaults(rates_form=form)


def _rates(args):
    """`--rates`, parsed in the command's form (`RATES`), `None` where not given.

    - "range": (LO, HI), 0 <= LO < HI, a range of |v| in mm/s (`critical`);
    - "motor": (LO, HI), 0 < LO < HI, the motor's range of |v| in mm/s (`plan`, `atlas`);
    - "sweep": (LO, HI, COUNT), 0 < LO < HI and COUNT >= 1 (`sweep`);
    - "list": a list of positive |v| in mm/s (`mechanism`).
    """
    text, form = args.rates, args.rates_form
    if form in ("range", "motor"):
        if not text:
            return None
        parts = _floats(text.replace(":", ","), "--rates")
        low = "0 <= LO" if form == "range" else "0 < LO"
        if len(parts) != 2 or not (0 <= parts[0] if form == "range" else 0 < parts[0]) or not parts[0] < parts[1]:
            raise _UsageError(f"--rates must be LO:HI with {low} < HI (|v| in mm/s)")
        return (parts[0], parts[1])
    if form == "sweep":
        parts = text.split(":")
        if len(parts) != 3:
            raise _UsageError("--rates must be LO:HI:COUNT")
        lo, hi = _floats(f"{parts[0]},{parts[1]}", "--rates")
        try:
            count = int(parts[2])
        except ValueError:
            raise _UsageError("--rates: COUNT must be an integer") from None
        if not (0 < lo < hi and count >= 1):
            raise _UsageError("--rates must satisfy 0 < LO < HI and COUNT >= 1")
        return (lo, hi, count)
    speeds = _floats(text, "--rates")
    if not speeds or not all(v > 0 for v in speeds):
        raise _UsageError("--rates: give positive rates |v| in mm/s, e.g. 20,32")
    return speeds


def _workers_option(parser, what: str, worth: str) -> None:
    parser.add_argument(
        "--workers",
        type=int,
        help=f"run {what} in K worker processes, each pinned to one CPU core (0: one per core; "
        f"default: in this process). Pays a start-up and a compilation per worker (~10-20 s); "
        f"worth it for {worth}",
    )


def _handoff_option(parser) -> None:
    parser.add_argument(
        "--handoff",
        choices=HANDOFFS,
        help="how each stage hands over to the next: moving (while the chain still moves), rest (the motor "
        "brings the chain to rest at zero force first, so a stage depends only on its state and rate) or, for "
        "plan, auto (moving where that plan is proved, else rest); default from the scene's motor.handoff, "
        "else moving",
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


def _fmt(rates) -> str:
    return "[" + ", ".join(f"{r:.4f}" for r in rates) + "]"
