"""Atomic writes: every file chaindiff writes (scenes, reports, CSVs, figures,
checkpoints, kept programs) is written to a temporary file beside it and renamed
into place, so that an interrupted run leaves either the old file or the new one,
never a partial one."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def write_atomically(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call `write(tmp)` to write a temporary file beside `path` (same folder, so the
    rename is atomic), then rename it to `path`. The temporary file is removed if
    `write` fails. Returns `path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_text_atomically(path: str | Path, text: str) -> Path:
    """`text` written to `path` atomically (`write_atomically`)."""
    return write_atomically(path, lambda tmp: tmp.write_text(text))
