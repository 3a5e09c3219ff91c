"""What a benchmark writes: its rows as benchmarks/out/<stem>.csv, and a caption with
a Markdown table of chosen columns as <stem>.md (printed too)."""

from __future__ import annotations

import csv
from pathlib import Path

OUT = Path(__file__).resolve().parent / "out"


def write_tables(stem: str, rows: list[dict], caption: str, columns: list[tuple[str, str]]) -> None:
    """`columns`: (header, format) pairs, the format a `str.format` of one row's keys,
    e.g. ("time (ms)", "{ms:.2f}")."""
    OUT.mkdir(parents=True, exist_ok=True)
    with open(OUT / f"{stem}.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [caption, "", "| " + " | ".join(h for h, _ in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt.format(**row) for _, fmt in columns) + " |" for row in rows]
    (OUT / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
