"""Measured force-displacement data as a test machine exports it: a CSV file with or
without metadata lines and a header row, comma, semicolon or tab delimited, with more
columns than the two a fit needs (time, extension, load, ...), in the machine's units,
holding one or several loading cycles (docs/scenes.md, "Polynomial laws").

`read_force_curve` returns elongation (mm) and force (N) of every data row, the
cycles of one file together (a fit takes them all, as the paper fitted four cycles);
`loading_cycles` counts the cycles.
Plain numbers only: this is set-up code, not traced.
"""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import numpy as np

# unit -> factor to chaindiff's units (mm, N)
LENGTH_UNITS = {"m": 1e3, "cm": 10.0, "mm": 1.0, "um": 1e-3, "µm": 1e-3, "in": 25.4}
FORCE_UNITS = {"N": 1.0, "kN": 1e3, "mN": 1e-3, "lbf": 4.4482216152605}
DELIMITERS = ",;\t"
# A reversal of the elongation by less than this fraction of its range is noise (a
# machine dwelling at a turning point reads back jitter of a few um), not a new leg of
# a loading cycle: 2 % of a 10 mm stroke is 0.2 mm.
REVERSAL_NOISE = 0.02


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

    - The table is as wide as most of its rows. Its header is the first row of that
      width with no number in it, where that row comes before the first row of numbers;
      the lines above it are the export's metadata ("Specimen;B3", "Speed;1;mm/s") and
      are skipped. The header names the columns, and `eps` and `force` choose them by
      that name, or by 0-based index (default: the first two columns). Rows under the
      header with no number in them (a units row) are skipped. Without a header the
      data start at the first row of the table's width.
    - The delimiter is whichever of comma, semicolon and tab makes the table widest
      (a decimal comma is not read).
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
    delimiter = max(DELIMITERS, key=lambda d: _table_width(_split(lines, d)))
    rows = _split(lines, delimiter)
    width = _table_width(rows)
    header, data = _header_and_data(rows, width)
    while header is not None and data and not any(_is_number(f) for f in data[0]):
        data = data[1:]  # a units row under the header ("(s);(mm);(kN)"): no field a number
    if not data:
        raise MeasuredDataError(f"{path} has a header row but no data rows")
    columns = [_column(c, header, width, path, role) for c, role in ((eps, "eps"), (force, "force"))]
    values = np.empty((len(data), 2))
    for j, row in enumerate(data):
        for k, col in enumerate(columns):
            if col >= len(row) or not _is_number(row[col]):
                got = row[col] if col < len(row) else "nothing"
                raise MeasuredDataError(f"{path}, data row {j + 1}: column {col} is {got!r}, not a number")
            values[j, k] = float(row[col])
    e_factor, f_factor = _factors(units, scale)
    return values[:, 0] * e_factor, values[:, 1] * f_factor


def _split(lines: list[str], delimiter: str) -> list[list[str]]:
    return [[f.strip() for f in row] for row in csv.reader(lines, delimiter=delimiter)]


def _header_and_data(rows: list[list[str]], width: int) -> tuple[list[str] | None, list[list[str]]]:
    """The header row (None if there is none) and the rows under it (or from the first
    row of the table's width): see `read_force_curve`."""
    full = [k for k, row in enumerate(rows) if len(row) == width]
    words = next((k for k in full if not any(_is_number(f) for f in rows[k])), None)
    numbers = next((k for k in full if any(rows[k]) and all(_is_number(f) for f in rows[k] if f)), None)
    if words is None or (numbers is not None and numbers < words):
        return None, rows[full[0] :]
    return rows[words], rows[words + 1 :]


def _table_width(rows: list[list[str]]) -> int:
    """The number of fields most rows have (the larger on a tie)."""
    counts = Counter(len(row) for row in rows)
    return max(counts, key=lambda w: (counts[w], w))


def loading_cycles(eps, noise: float = REVERSAL_NOISE) -> int:
    """How many loading cycles the elongations `eps` (shape `(m,)`, in file order) hold:
    the number of legs along which the extension rises, at least 1 for any data.

    Legs are told apart by the direction reversals of `eps`, each counted once the
    extension has moved back from its running extreme by more than `noise` times the
    range of `eps` (so jitter at a turning point is not a reversal). Up and down once is
    one cycle, up-down four times is four, a monotone list of points is one.
    """
    eps = np.asarray(eps, dtype=float).ravel()
    if eps.size == 0:
        return 0
    threshold = noise * float(np.ptp(eps))
    direction, extreme, rising = 0, eps[0], 0
    for x in eps[1:]:
        step = x - extreme
        if direction and step * direction > 0:
            extreme = x  # further along the current leg
        elif abs(step) > threshold:  # a new leg: the first one, or a reversal
            direction, extreme = (1 if step > 0 else -1), x
            rising += direction > 0
    return max(rising, 1)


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


__all__ = ["MeasuredDataError", "loading_cycles", "read_force_curve"]
