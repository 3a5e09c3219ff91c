"""The atlas's table on disk: every cycle, written as it is found, and read back to
resume an interrupted atlas.

`CycleTable` is a gzip-compressed CSV (`cycles.csv.gz`): a first line `# chaindiff
atlas table {...}` with what the cycles depend on (chaindiff's version, a SHA-256 of the
chain's arrays and structure, the motor range, the solver), a header row, then one row
a cycle:

- `extend`, `contract`: the orders, 1-based elements separated by spaces;
- `achievable`: 1 where the cycle replays, 0 where not, and `reason` why not;
- per stage k = 1 .. 2N of an achievable cycle: `s<k>_element`, its winning interval
  `s<k>_lo`, `s<k>_hi` (signed rates, mm/s, by increasing |v|), the rate held
  `s<k>_rate` (mm/s) and the stage's start and end times `s<k>_t_start`, `s<k>_t_end`
  (s). Numbers are written to every digit (Python's `repr`): read back, they are the
  same floats.

The cycles after one extension order (N! rows, one task of the atlas) are written as
one gzip member and flushed to disk as soon as they are found, so an interrupted atlas
loses at most the orders in progress. On resume the complete orders of a table with
the same first line are read back, the file is written again without any part-written
tail (atomically), and the atlas computes only the orders missing.
"""

from __future__ import annotations

import csv
import gzip
import hashlib
import io
import json
import os
import zlib
from math import factorial
from pathlib import Path

import jax
import numpy as np

from ._files import write_atomically
from ._plan import Plan, Stage, schedule_of, states_of
from ._provenance import VERSION
from ._stage import CONTRACT, EXTEND
from ._start import next_state

MAGIC = "# chaindiff atlas table "
FIELDS = ("element", "lo", "hi", "rate", "t_start", "t_end")


def table_key(chain, motor, solver) -> dict:
    """What an atlas's cycles depend on, as the table's first line records it."""
    return {
        "chaindiff": VERSION,
        "chain_sha256": _digest(chain),
        "n": chain.n,
        "motor": [float(motor[0]), float(motor[1])],
        "solver_sha256": _digest(solver),
    }


def _digest(tree) -> str:
    """A SHA-256 of a PyTree's structure (its static fields included) and arrays."""
    arrays, structure = jax.tree.flatten(tree)
    digest = hashlib.sha256(str(structure).encode())
    for x in arrays:
        x = np.ascontiguousarray(np.asarray(x))
        digest.update(f"{x.dtype}{x.shape}".encode() + x.tobytes())
    return digest.hexdigest()


class CycleTable:
    """The table at `path` for the atlas described by `key` (`table_key`)."""

    def __init__(self, path: str | Path, key: dict):
        self.path, self.key, self.n = Path(path), key, int(key["n"])
        self.columns = ["extend", "contract", "achievable", "reason"] + [
            f"s{k}_{f}" for k in range(1, 2 * self.n + 1) for f in FIELDS
        ]

    def resume(self) -> dict[tuple[int, ...], list]:
        """The cycles of every extension order the table holds in full (order -> its
        `Cycle`s), where the table exists and was made for the same atlas; the table is
        then rewritten with just those, or started anew (with its first line)."""
        from ._atlas import Cycle

        held = self._orders()
        self._write(held.values())
        return {order: [self._cycle(row, Cycle) for row in rows] for order, rows in held.items()}

    def merge(self, parts: list[str | Path]) -> None:
        """Write this table anew from the extension orders held in full by the tables
        `parts` (shares of one atlas, made for the same atlas), as they hold them."""
        self._write([rows for part in parts for rows in CycleTable(part, self.key)._orders().values()])

    def _orders(self) -> dict[tuple[int, ...], list[dict]]:
        """The rows of every extension order held in full (none where the table does not
        exist or was made for another atlas)."""
        by_order: dict[tuple[int, ...], list[dict]] = {}
        for row in (self._rows() if self.path.exists() else None) or []:
            by_order.setdefault(_order(row["extend"]), []).append(row)
        return {order: rows for order, rows in by_order.items() if len(rows) == factorial(self.n)}

    def _write(self, orders) -> None:
        """The table anew, atomically: its first line, the header, one block an order."""
        blocks = [self._block([[row[c] for c in self.columns] for row in rows]) for rows in orders]
        write_atomically(self.path, lambda tmp: tmp.write_bytes(self._block([], header=True) + b"".join(blocks)))

    def append(self, cycles: list) -> None:
        """Write the cycles of one extension order (one gzip member), to disk now."""
        with open(self.path, "ab") as f:
            f.write(self._block([self._row(c) for c in cycles]))
            f.flush()
            os.fsync(f.fileno())

    def finish(self, cycles: list) -> None:
        """Write the whole table again as one block, in order of the cycles' orders, so
        that an atlas gives the same file whether or not it was interrupted."""
        ordered = sorted(cycles, key=lambda c: (c.extend, c.contract))
        block = self._block([self._row(c) for c in ordered], header=True)
        write_atomically(self.path, lambda tmp: tmp.write_bytes(block))

    def _block(self, rows: list[list[str]], header: bool = False) -> bytes:
        buf = io.StringIO()
        if header:
            buf.write(MAGIC + json.dumps(self.key, sort_keys=True) + "\n")
        w = csv.writer(buf, lineterminator="\n")
        if header:
            w.writerow(self.columns)
        w.writerows(rows)
        return gzip.compress(buf.getvalue().encode(), mtime=0)

    def _rows(self) -> list[dict] | None:
        """The rows of the table (those before a part-written tail), or None where it
        was made for another atlas or cannot be read as a table."""
        return read_rows(self.path, MAGIC + json.dumps(self.key, sort_keys=True), self.columns)

    def _row(self, cycle) -> list[str]:
        row = [" ".join(map(str, cycle.extend)), " ".join(map(str, cycle.contract)), "1" if cycle.verified else "0"]
        row.append(cycle.reason)
        stages = cycle.plan.stages if cycle.verified else []
        for s in stages:
            row += [str(s.element), repr(float(s.rates[0])), repr(float(s.rates[1])), repr(float(s.rate))]
            row += [repr(float(s.t_start)), repr(float(s.t_end))]
        return row + [""] * (len(self.columns) - len(row))

    def _cycle(self, row: dict, cycle_type):
        extend, contract = _order(row["extend"]), _order(row["contract"])
        if row["achievable"] != "1":
            return cycle_type(extend, contract, False, row["reason"])
        stages, state = [], "0" * self.n
        for k in range(1, 2 * self.n + 1):
            direction = EXTEND if k <= self.n else CONTRACT
            element = int(row[f"s{k}_element"])
            after = next_state(state, element - 1, direction)
            lo, hi, rate, t0, t1 = (float(row[f"s{k}_{f}"]) for f in FIELDS[1:])
            stages.append(Stage(element, direction, state, after, (lo, hi), rate, t0, t1))
            state = after
        plan = Plan(schedule_of(stages), states_of(stages), stages, None)
        return cycle_type(extend, contract, True, plan=plan)


def _order(text: str) -> tuple[int, ...]:
    return tuple(int(x) for x in text.split())


def read_rows(path: Path, header: str, columns: list[str]) -> list[dict] | None:
    """The rows of a table written as gzip members (`header` its first line, then CSV
    with `columns`), those before a part-written tail; None where its header or columns
    differ (a table for another atlas) or it cannot be read. The atlas's and the rest
    atlas's tables (`_rest_table`) share it."""
    text = _read_members(path)
    lines = text.split("\n")
    if not lines or lines[0] != header:
        return None
    complete = "\n".join(lines[1:]) if text.endswith("\n") else "\n".join(lines[1:-1])
    reader = csv.DictReader(io.StringIO(complete))
    if reader.fieldnames != columns:
        return None
    return [row for row in reader if None not in row.values()]


def _read_members(path: Path) -> str:
    """The text of the gzip members of `path` that are whole (a member cut short by an
    interruption, and anything after it, is left out)."""
    data = path.read_bytes()
    out, start = [], 0
    while start < len(data):
        member = zlib.decompressobj(16 + zlib.MAX_WBITS)  # one gzip member
        try:
            chunk = member.decompress(data[start:])
        except zlib.error:  # a damaged member: the rest is not trusted
            break
        if not member.eof:
            break  # cut short
        out.append(chunk.decode(errors="replace"))
        start = len(data) - len(member.unused_data)
    return "".join(out)
