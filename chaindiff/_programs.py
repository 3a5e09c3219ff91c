"""Traced programs kept on disk, so that a second run traces nothing.

JAX's persistent compilation cache (`_cache`) saves XLA's compilation, but every
process still traces each function it calls, and tracing a diffrax solve inside
vmaps, jvps and while loops takes seconds (a design step: about 10 s on the 2-core
CPU machine). `program(fn)` is `eqx.filter_jit(fn)` whose traced program is also
exported (`jax.export`) to the cache directory: a later process with the same
arguments' structure loads it (milliseconds) and compiles it from the compilation
cache, instead of tracing it again.

A program is keyed by a hash of everything its trace depends on: chaindiff's source
code, the versions of jax, jaxlib, diffrax, equinox, optimistix, lineax and optax, the
float precision, equinox's error mode, the backend and its devices, the function, the
structure of its arguments with every static value (`repr`), and the shape and dtype
of every array. A change to any of them is a new key; a stale program is never used.
Arguments that are being traced (the function called inside another transformation,
e.g. differentiated) and any failure to export fall back to plain `eqx.filter_jit`.

Programs compile with `XLA_OPTIONS` where the backend takes them (`compiler_options`):
on the CPU, XLA's older loop emitters instead of its fusion emitters, which compile
chaindiff's programs (thousands of small ops in while loops) about 20 % faster on the
2-core CPU machine, run them 10-15 % faster and use half the memory
(docs/development.md, "XLA's fusion emitters").
"""

from __future__ import annotations

import functools
import gc
import hashlib
import pickle
import threading
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

from ._cache import cache_dir
from ._files import write_atomically

_FALLBACK = object()


@functools.cache
def _environment() -> str:
    """What every program's trace depends on besides its arguments."""
    import importlib.metadata as md

    source = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        source.update(str(path.relative_to(root)).encode())
        source.update(path.read_bytes())
    versions = []
    for name in ("jax", "jaxlib", "diffrax", "equinox", "optimistix", "lineax", "optax", "numpy"):
        try:
            versions.append(f"{name}={md.version(name)}")
        except md.PackageNotFoundError:
            versions.append(f"{name}=?")
    import equinox._errors as errors  # the error mode changes what is traced

    devices = ",".join(sorted({d.device_kind for d in jax.devices()}))
    return "|".join(
        [
            source.hexdigest(),
            *versions,
            f"x64={bool(jax.config.jax_enable_x64)}",
            f"eqx_on_error={getattr(errors, 'EQX_ON_ERROR', '?')}",
            f"backend={jax.default_backend()}:{devices}:{jax.device_count()}",
        ]
    )


def _directory() -> Path | None:
    """Where programs are kept: `programs/` beside the compilation cache, only while
    the compilation cache is on in this process (a loaded program is compiled from it)."""
    if not jax.config.jax_compilation_cache_dir:
        return None
    root = cache_dir()
    return None if root is None else root / "programs"


XLA_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def compiler_options() -> dict:
    """`XLA_OPTIONS` where the default backend is the CPU and takes them (a compilation
    of a one-op program says so, once a process), else none: an XLA that no longer
    knows an option rejects it, and chaindiff then compiles with XLA's defaults."""
    if jax.default_backend() != "cpu":
        return {}
    try:
        jax.jit(lambda x: x + 1, compiler_options=XLA_OPTIONS).lower(np.float32(0)).compile()
    except Exception:  # noqa: BLE001 (an unknown option, or a jax without compiler_options)
        return {}
    return dict(XLA_OPTIONS)


def _jit(fn):
    """`eqx.filter_jit(fn)` compiling with `compiler_options()`."""
    options = compiler_options()
    return eqx.filter_jit(fn, compiler_options=options) if options else eqx.filter_jit(fn)


def program(fn):
    """`eqx.filter_jit(fn)`, with its traced program kept on disk (module docstring).
    `.jitted` is the `eqx.filter_jit` that compiles it with `compiler_options()` where
    it is not loaded, made at its first call (the backend is not started at import);
    called inside another trace, it is a plain `eqx.filter_jit` (JAX takes compile
    options only at the top level)."""
    loaded: dict = {}  # (structure, static values, avals) -> a callable of the flat arrays
    nested = eqx.filter_jit(fn)
    lock = threading.Lock()  # batches run in threads (`_workers.run_tasks`): load or make once

    def jitted(*args, **kwargs):
        if call.jitted is None:
            with lock:
                if call.jitted is None:
                    call.jitted = _jit(fn)
        return call.jitted(*args, **kwargs)

    @functools.wraps(fn)
    def call(*args, **kwargs):
        if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs))):
            return nested(*args, **kwargs)
        if not _one_at_a_time((*args, *kwargs.values())):
            return run(*args, **kwargs)
        with _LU_LOCK:
            return jax.block_until_ready(run(*args, **kwargs))

    def run(*args, **kwargs):
        folder = _directory()
        if folder is None or kwargs:
            return jitted(*args, **kwargs)
        dynamic, static = eqx.partition(args, eqx.is_array)
        leaves, treedef = jax.tree.flatten(dynamic)
        statics = jax.tree.leaves(static)
        avals = tuple((tuple(x.shape), str(x.dtype)) for x in leaves)
        # uncommitted arrays run on the default device: the same key as arrays
        # committed to it, so that one program is not loaded and compiled twice
        device = _device(leaves) or jax.local_devices()[0]
        try:
            memo = (treedef, avals, tuple(map(repr, statics)), device)
        except Exception:  # an unhashable static value: no key
            return jitted(*args)
        entry = loaded.get(memo)
        if entry is None:
            with lock:
                entry = loaded.get(memo)
                if entry is None:
                    entry = _load_or_export(fn, folder, treedef, static, leaves, avals, statics, device)
                    loaded[memo] = entry
        if entry is _FALLBACK:
            return jitted(*args)
        compiled, out_tree = entry
        return jax.tree.unflatten(out_tree, compiled(*leaves))

    call.jitted = None
    return call


# XLA's CPU LU kernel (LAPACK getrf over a batch, which Kvaerno5's Newton iteration
# calls) splits its batch over the intra-op thread pool and blocks its own pool thread
# until the parts are done. Two programs doing so at once, from batches run side by
# side (`_workers.run_tasks`), can hold every thread of the pool waiting for parts that
# no thread is left to run: a deadlock, seen on 2 cores (the 64-element chain's
# Kvaerno5 batches, benchmarks/alone_cost.py, 2026-12-23: both pool threads in
# `ParallelBatchMap`, the process idle). So on the CPU the programs of an implicit
# solver run one at a time; explicit ones still run side by side.
_LU_LOCK = threading.Lock()


def _one_at_a_time(args) -> bool:
    """Whether a program called with `args` solves with an implicit method on the CPU
    (a `Solver` among its arguments with `implicit` set)."""
    return any(getattr(x, "implicit", False) is True for x in args) and jax.default_backend() == "cpu"


def _device(leaves: list):
    """The device the arrays are committed to (the first committed one's), or None."""
    for x in leaves:
        if getattr(x, "committed", False):
            return next(iter(x.devices()))
    return None


def _compile(exported, leaves, device):
    """`exported` compiled ahead of time for arrays like `leaves` on `device` (the
    default one if None): it then takes them weakly typed or not, committed or not."""
    sharding = jax.sharding.SingleDeviceSharding(device or jax.local_devices()[0])
    specs = [jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding) for x in leaves]
    return jax.jit(exported.call, compiler_options=compiler_options() or None).lower(*specs).compile()


def _load_or_export(fn, folder: Path, treedef, static, leaves, avals, statics, device):
    from jax import export

    text = "\n".join([_environment(), f"{fn.__module__}.{fn.__qualname__}", str(treedef), repr(avals), repr(statics)])
    key = hashlib.sha256(text.encode()).hexdigest()
    path = folder / f"{fn.__name__}-{key[:40]}.jaxexport"
    if path.exists():
        try:
            blob, skeleton = pickle.loads(path.read_bytes())
            return _compile(export.deserialize(blob), leaves, device), jax.tree.structure(skeleton)
        except Exception:
            pass  # unreadable (a partial write, another version): export again
    out = {}

    def flat(*leaves):
        args = eqx.combine(jax.tree.unflatten(treedef, leaves), static)
        result, out["tree"] = jax.tree.flatten(fn(*args))
        return result

    try:
        specs = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves]
        exported = export.export(jax.jit(flat))(*specs)
        # the output's structure, as an object with placeholder leaves: a treedef
        # itself does not survive pickling (equinox's sentinels in its node data)
        skeleton = jax.tree.unflatten(out["tree"], [np.zeros(0)] * out["tree"].num_leaves)
        data = pickle.dumps((exported.serialize(), skeleton))
    except Exception:
        return _FALLBACK
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write_atomically(path, lambda tmp: tmp.write_bytes(data))
    except OSError:
        pass
    # Run the program as a later process would, from its serialised form: the traced
    # one holds its whole trace (a design step: about a million Python objects, which
    # every full garbage collection would walk, slowing each step threefold).
    tree = out.pop("tree")
    blob = exported.serialize()
    del exported, flat
    gc.collect()
    return _compile(export.deserialize(blob), leaves, device), tree
