"""Measured force-displacement data as a test machine exports it: a CSV file with or
without a header row, comma, semicolon or tab delimited, with more columns than the
two a fit needs (time, extension, load, ...), in the machine's units, holding one or
several loading cycles.

`read_force_curve` returns elongation (mm) and force (N) of every data row, the
cycles of one file together (a fit takes them all, as the paper fitted four cycles).
Plain numbers only: this is set-up code, not traced.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

# unit -> factor to chaindiff's units (mm, N)
LENGTH_UNITS = {"m": 1e3, "cm": 10.0, "mm": 1.0, "um": 1e-3, "µm": 1e-3, "in": 25.4}
FORCE_UNITS = {"N": 1.0, "kN": 1e3, "mN": 1e-3, "lbf": 4.4482216152605}
DELIMITERS = ",;\t"


class MeasuredDataError(ValueError):
    """A measured-data file that cannot be read as asked (the message says why)."""


def read_force_curve(
    path: str | Path,
    eps: str | int = 0,
    force: str | int = 1,
    units: dict | None = None,
    scale: dict | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Elongation (mm) and force (N) of every data row of the CSV file `path`, shape
    `(m,)` each.

    - A header row (the first row that is not a `#` comment, if any of its fields is
      not a number) names the columns; `eps` and `force` choose them by that name, or
      by 0-based index (default: the first two columns). Rows under the header with
      no number in them (a units row) are skipped.
    - The delimiter is whichever of comma, semicolon and tab splits the first row into
      the most fields (a decimal comma is not read).
    - `units`: `{eps: "mm" | "m" | "cm" | "um" | "in", force: "N" | "kN" | "mN" |
      "lbf"}`, or `scale`: `{eps: factor, force: factor}` to mm and N (not both). Default
      mm and N.
    - Blank rows and `#` comments are skipped; every other row must hold numbers in the
      chosen columns (an error names the first that does not: its data row, counted
      from 1 after the header, and its 0-based column).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise MeasuredDataError(f"cannot read {path}: {err}") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise MeasuredDataError(f"{path} holds no data rows")
    delimiter = max(DELIMITERS, key=lambda d: len(lines[0].split(d)))
    rows = [[f.strip() for f in row] for row in csv.reader(lines, delimiter=delimiter)]
    header = None if all(_is_number(f) for f in rows[0]) else rows[0]
    data = rows[1:] if header is not None else rows
    while header is not None and data and not any(_is_number(f) for f in data[0]):
        data = data[1:]  # a units row under the header ("(s);(mm);(kN)"): no field a number
    if not data:
        raise MeasuredDataError(f"{path} has a header row but no data rows")
    columns = [_column(c, header, len(rows[0]), path, role) for c, role in ((eps, "eps"), (force, "force"))]
    values = np.empty((len(data), 2))
    for j, row in enumerate(data):
        for k, col in enumerate(columns):
            if col >= len(row) or not _is_number(row[col]):
                got = row[col] if col < len(row) else "nothing"
                raise MeasuredDataError(f"{path}, data row {j + 1}: column {col} is {got!r}, not a number")
            values[j, k] = float(row[col])
    e_factor, f_factor = _factors(units, scale)
    return values[:, 0] * e_factor, values[:, 1] * f_factor


def _is_number(field: str) -> bool:
    try:
        float(field)
    except ValueError:
        return False
    return True


def _column(choice, header, width: int, path: Path, role: str) -> int:
    """The 0-based index of column `choice` (a header name or an index)."""
    if isinstance(choice, bool) or not isinstance(choice, (int, str)):
        raise MeasuredDataError(f"the {role} column must be a header name or a 0-based index")
    if isinstance(choice, int):
        if not 0 <= choice < width:
            raise MeasuredDataError(f"{path} has {width} columns: no column {choice} (0-based) for {role}")
        return choice
    if header is None:
        raise MeasuredDataError(f"{path} has no header row: choose the {role} column by index")
    if choice not in header:
        raise MeasuredDataError(f"{path} has no column {choice!r} for {role}; its columns are {header}")
    return header.index(choice)


def _factors(units: dict | None, scale: dict | None) -> tuple[float, float]:
    """Factors from the file's units to mm and N."""
    if units is not None and scale is not None:
        raise MeasuredDataError("give units or scale, not both")
    for name, given in (("units", units), ("scale", scale)):
        if given is not None and (not isinstance(given, dict) or set(given) - {"eps", "force"}):
            raise MeasuredDataError(f"{name} must be a mapping with the keys eps and force")
    if scale is not None:
        out = []
        for key in ("eps", "force"):
            v = scale.get(key, 1.0)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v == 0:
                raise MeasuredDataError(f"scale.{key} must be a finite nonzero number")
            out.append(float(v))
        return out[0], out[1]
    units = units or {}
    e, f = units.get("eps", "mm"), units.get("force", "N")
    if e not in LENGTH_UNITS:
        raise MeasuredDataError(f"units.eps must be one of {', '.join(LENGTH_UNITS)}, not {e!r}")
    if f not in FORCE_UNITS:
        raise MeasuredDataError(f"units.force must be one of {', '.join(FORCE_UNITS)}, not {f!r}")
    return LENGTH_UNITS[e], FORCE_UNITS[f]


__all__ = ["MeasuredDataError", "read_force_curve"]
