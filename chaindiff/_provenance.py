"""Where an output came from: the chaindiff version and the scene file it was made
from (its path and a SHA-256 of its bytes), recorded in every JSON report, CSV and
written scene, so that a result can be traced to its input and reproduced."""

from __future__ import annotations

import hashlib
from pathlib import Path

VERSION = "0.1.0"  # chaindiff's version: `chaindiff.__version__` and the package's (pyproject.toml reads it)


def provenance(scene: str | Path) -> dict:
    """`{"chaindiff": version, "scene": path, "scene_sha256": hex digest}` of the scene
    file `scene` (the digest is None where the file cannot be read)."""
    path = Path(scene)
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        digest = None
    return {"chaindiff": VERSION, "scene": str(path), "scene_sha256": digest}


def comment(prov: dict) -> str:
    """The provenance as one `#` comment line (CSV files, written scenes)."""
    return f"# chaindiff {prov['chaindiff']}, from {prov['scene']} (sha256 {prov['scene_sha256']})"


__all__ = ["VERSION", "comment", "provenance"]
