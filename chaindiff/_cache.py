"""A persistent compilation cache, so that a second run of any command pays no XLA
compilation.

The command line, the test suite, the benchmarks and worker processes call
`enable_compilation_cache()`, and the Python API does at the first chain a process
builds (`_session.start`), so that it is on by default everywhere. Compiled programs
are stored in a user cache directory:

- `$CHAINDIFF_CACHE_DIR` if set (`off`, `0` or an empty value disables the cache);
- else `$XDG_CACHE_HOME/chaindiff/jax`, or `~/.cache/chaindiff/jax`.

JAX keys every entry on the program, the compile options, its own version and the
device, so a stale entry is never used; deleting the directory is always safe (`rm -r
~/.cache/chaindiff`). What the cache cannot save is tracing: each process still
traces every function it calls once per shape, which is why chaindiff keeps its
compiled functions few and large.

JAX does not store programs that call back into Python, and equinox's runtime checks
(`eqx.error_if`, inside diffrax, optimistix and lineax) are such callbacks. With the
cache on, they return NaN instead of raising (equinox's `EQX_ON_ERROR=nan`, unless
the environment sets it otherwise): chaindiff counts a solve that ends in a
non-finite state as failed, and a design step with a non-finite loss stops the run,
so what would have raised is reported all the same.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "CHAINDIFF_CACHE_DIR"
_OFF = {"", "0", "off", "none", "false", "no"}


def cache_dir() -> Path | None:
    """The directory compiled programs are kept in, or None where disabled."""
    value = os.environ.get(ENV)
    if value is not None:
        return None if value.strip().lower() in _OFF else Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "chaindiff" / "jax"


def enable_compilation_cache() -> Path | None:
    """Point JAX's persistent compilation cache at `cache_dir()` (every program, however
    quickly it compiles). Returns the directory, or None where the cache is off or the
    directory cannot be created."""
    path = cache_dir()
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if "EQX_ON_ERROR" not in os.environ:
        os.environ["EQX_ON_ERROR"] = "nan"  # read by processes started from here on
        _equinox_checks_return_nan()
    import jax

    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def _equinox_checks_return_nan() -> None:
    """Make equinox's runtime checks in this process return NaN: equinox reads
    `EQX_ON_ERROR` once, at import, into `equinox._errors` (private: where that
    changes, the checks keep raising and only callback-free programs are cached)."""
    try:
        import equinox._errors as errors
    except ImportError:
        return
    if getattr(errors, "EQX_ON_ERROR", None) == "raise":
        errors.EQX_ON_ERROR = "nan"
