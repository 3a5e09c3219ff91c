"""The rest atlas's table on disk: every stage from rest, written a chunk of states at
a time as it is computed, and read back to resume an interrupted atlas.

`RestTable` is a gzip-compressed CSV (`rest_stages.csv.gz`): a first line `# chaindiff
rest atlas table {...}` with what the stages depend on (`_atlas_table.table_key`: the
chaindiff version, digests of the chain and the solver, the motor range), a header
row, then one row a stage from rest: `state`, `direction` (extend / contract),
`element` (1-based), `v_lo`, `v_hi` (its widest winning interval of |v| in the motor
range, mm/s; empty where it never wins), `rate` (mm/s, signed, the rate its stage is
held at; empty where not achievable), `duration` (s, its stage from rest), `achievable`
(1 / 0), `reason` and `failed` (1 where a solve failed, not the chain). Numbers are written to every digit (`repr`).

The stages of one chunk of states (one direction) are one gzip member, flushed to disk
when computed: an interrupted atlas loses at most the chunk in progress, and on resume
the stages of every whole member of a table with the same first line are read back.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import os
from pathlib import Path

from ._atlas_table import read_rows
from ._direction import Direction
from ._files import write_atomically
from ._rest import RestEdge

MAGIC = "# chaindiff rest atlas table "
COLUMNS = ["state", "direction", "element", "v_lo", "v_hi", "rate", "duration", "achievable", "reason", "failed"]


class RestTable:
    """The table at `path` for the rest atlas described by `key` (`table_key`)."""

    def __init__(self, path: str | Path, key: dict):
        self.path, self.key = Path(path), {**key, "handoff": "rest"}

    def resume(self) -> dict[tuple[str, int, int], RestEdge]:
        """The stages the table holds (none where it does not exist or was made for
        another atlas); the table is then written anew with just those."""
        held = [_edge(row) for row in (self._rows() if self.path.exists() else None) or []]
        block = self._block(held, header=True)
        write_atomically(self.path, lambda tmp: tmp.write_bytes(block))
        return {(e.state, e.direction, e.element): e for e in held}

    def append(self, edges: list[RestEdge]) -> None:
        """Write one chunk's stages (one gzip member), to disk now."""
        with open(self.path, "ab") as f:
            f.write(self._block(edges))
            f.flush()
            os.fsync(f.fileno())

    def finish(self, edges: dict) -> None:
        """Write the whole table again as one block, in the atlas's order of its stages,
        so that an atlas gives the same file whether or not it was interrupted."""
        block = self._block(list(edges.values()), header=True)
        write_atomically(self.path, lambda tmp: tmp.write_bytes(block))

    def _block(self, edges: list[RestEdge], header: bool = False) -> bytes:
        buf = io.StringIO()
        if header:
            buf.write(MAGIC + json.dumps(self.key, sort_keys=True) + "\n")
        w = csv.writer(buf, lineterminator="\n")
        if header:
            w.writerow(COLUMNS)
        w.writerows(_row(e) for e in edges)
        return gzip.compress(buf.getvalue().encode(), mtime=0)

    def _rows(self) -> list[dict] | None:
        return read_rows(self.path, MAGIC + json.dumps(self.key, sort_keys=True), COLUMNS)


def _number(x) -> str:
    return "" if x is None else repr(float(x))


def _row(e: RestEdge) -> list[str]:
    lo, hi = e.interval or (None, None)
    return [
        e.state, Direction(e.direction).word, str(e.element), _number(lo), _number(hi), _number(e.rate),
        repr(float(e.duration)), "1" if e.achievable else "0", e.reason, "1" if e.failed else "0",
    ]  # fmt: skip


def _edge(row: dict) -> RestEdge:
    interval = (float(row["v_lo"]), float(row["v_hi"])) if row["v_lo"] else None
    rate = float(row["rate"]) if row["rate"] else None
    direction = int(Direction.of(row["direction"]))
    return RestEdge(
        row["state"], direction, int(row["element"]), interval, rate, float(row["duration"]), row["reason"],
        row["failed"] == "1",
    )  # fmt: skip
