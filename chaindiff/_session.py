"""What chaindiff sets up the first time a process uses it (the first `Chain` built):
the compilation cache, on by default for the Python API as for the command line, and
one warning where float64 is off.

The cache (`_cache.enable_compilation_cache`) keeps compiled programs between runs,
so that a script's second run compiles nothing (the README's Python snippet: 25 s
cold, about 10 s warm on the 2-core CPU machine). `CHAINDIFF_CACHE_DIR` moves it or,
set to `off`, keeps it off, as for every command. With the cache on, equinox's runtime
checks return NaN in this process instead of raising (see `_cache`); chaindiff reports
a non-finite solve as failed all the same.

float64 is the caller's to switch on (`jax.config.update("jax_enable_x64", True)`
before building a chain): the library never does it on import. Without it every result
is float32 (the paper's critical rate 26.439976 instead of 26.440000): chaindiff warns
once, at the first chain.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import equinox as eqx
import jax

from ._cache import enable_compilation_cache


class PrecisionWarning(UserWarning):
    """float64 is off: chaindiff computes in float32."""


_started = False


def start() -> None:
    """Once per process: switch the compilation cache on (unless `CHAINDIFF_CACHE_DIR`
    says off) and warn where float64 is off. Cheap after the first call."""
    global _started
    if _started:
        return
    _started = True
    if not jax.config.jax_enable_x64:
        warnings.warn(
            "chaindiff: float64 is off (jax_enable_x64 is False), so results are float32 (about 7 digits): call "
            'jax.config.update("jax_enable_x64", True) before building a chain',
            PrecisionWarning,
            stacklevel=_caller_level(),
        )
    enable_compilation_cache()


_INSIDE = tuple(str(Path(m.__file__).resolve().parent) for m in (sys.modules[__package__], eqx, jax))


def _caller_level() -> int:
    """The `stacklevel` of the first frame outside chaindiff, equinox and jax: the
    user's line that built the chain."""
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_code.co_filename.startswith(_INSIDE):
        frame, level = frame.f_back, level + 1
    return level
