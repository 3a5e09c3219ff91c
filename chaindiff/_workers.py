"""Worker processes for sweeps and atlases: one process per CPU core, each pinned to it.

Why processes: XLA's CPU runtime hands the many small kernels of a vmapped solve
between the threads of a pool that spans every core, and host devices of one process
share that pool; a hand-over costs more than these kernels. A process pinned to one
core never hands over. Measured on the 2-core CPU machine (N = 16 quintic chain of
benchmarks/sweep_throughput.py, 1000 rates, Tsit5 rtol 1e-7, same session): one
process with two host devices 2200-2800 rates/s, one process pinned to one core
2860, two pinned processes side by side 3300 each (6600 together).

    with Workers() as workers:                  # one process per available core
        result = sweep(chain, rates, workers=workers)

In one process, `run_tasks` runs the same tasks on a thread per core instead (a
compiled call releases the GIL): on the 2-core CPU the baseline sweep of
benchmarks/sweep_baseline.py then takes as long in process as in two workers (both
bound by one core's batch), and a pool pays off where the Python around the solves is
a large share (an atlas's plans) or for isolation.

Every batch of a sweep is one task, handed to whichever worker is free, slowest
(lowest |v|) first; in an atlas, the contractions after each extension order are one
task (`atlas(..., workers=...)`). A worker compiles each batch shape once and keeps it for the
pool's lifetime, so keep one pool open across sweeps. With the compilation cache on,
the pool's first task runs alone, so that the other workers load the programs it
compiled instead of compiling them at the same time (demo 2 of the design tool,
cold: the checks before its loop 86 s -> 65 s, one run each). Workers run on the CPU in the
parent's float precision; results equal the in-process sweep's (tests/test_workers.py).
Workers are started with "spawn", which re-imports the main script: as with any
multiprocessing pool, keep a script's work under `if __name__ == "__main__":`. A
script without it would start a pool inside each worker; `Workers` refuses that in
the worker, and the parent's error says what is missing.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import pickle
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from ._errors import ChainDiffError


def available_cores() -> list[int]:
    """The CPU cores this process may run on (all of `os.cpu_count()` where the
    platform cannot tell)."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


class Workers:
    """A pool of `count` worker processes for `sweep(..., workers=...)` (default: one
    per available core). Each worker is pinned to its own core where there are at
    least `count` cores and the platform allows it. Use it as a context manager, or
    call `close()`."""

    def __init__(self, count: int | None = None):
        import jax

        if _importing_main():
            # this is a worker re-importing the parent's script (spawn), and the script
            # starts a pool at import: the parent reports it (`_broken`)
            raise ChainDiffError(_no_main_guard(_main_script()))

        cores = available_cores()
        count = len(cores) if count is None else int(count)
        if count < 1:
            raise ChainDiffError("workers: the count must be at least 1")
        pin = count <= len(cores) and hasattr(os, "sched_setaffinity")
        ctx = multiprocessing.get_context("spawn")  # never fork a process that runs XLA
        slots = ctx.Queue()
        for k in range(count):
            slots.put(cores[k] if pin else None)
        self._started = ctx.Event()  # set by the first worker that starts
        x64 = bool(jax.config.jax_enable_x64)
        cache = bool(jax.config.jax_compilation_cache_dir)  # workers keep the parent's choice
        self.count = count
        self.pinned = pin
        self._closed = False
        self._first = True
        self._pool = ProcessPoolExecutor(
            count, mp_context=ctx, initializer=_start_worker, initargs=(slots, x64, cache, self._started)
        )

    def run(self, fn, shared, batches):
        """Yield `(k, fn(*shared, batches[k]))` as tasks finish, submitted in order.

        `shared` (a tuple) is pickled once per call and unpickled once per worker
        while it stays the same."""
        if self._closed:
            raise ChainDiffError("this Workers pool is closed; open a new one")
        blob = pickle.dumps(shared)
        key = hashlib.sha1(blob).hexdigest()
        futures = {}
        try:
            batches = list(batches)
            start = 0
            if self._first and self.count > 1 and len(batches) > 1 and _cache_on():
                # The pool's first task runs alone: it compiles (or loads) the programs
                # and leaves them in the compilation cache, so that the other workers
                # load them instead of each compiling them too at the same time.
                first = self._pool.submit(_run_task, fn, key, blob, batches[0])
                futures[first] = 0
                yield 0, first.result()
                start = 1
            self._first = False
            pending = set()
            for k in range(start, len(batches)):
                future = self._pool.submit(_run_task, fn, key, blob, batches[k])
                futures[future] = k
                pending.add(future)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    yield futures[future], future.result()
        except BrokenProcessPool as err:
            raise self._broken(err) from err
        finally:
            for future in futures:
                future.cancel()

    def _broken(self, err) -> ChainDiffError:
        """The error for a pool whose process died: one that never started (it failed
        while re-importing the main script), or one that died at work."""
        if not self._started.is_set():
            script = _main_script()
            if script is not None:
                return ChainDiffError(_no_main_guard(script))
            return ChainDiffError(f"the worker processes failed to start ({err}); see the errors they printed above")
        return ChainDiffError(
            f"a worker process died ({err}); it may have run out of memory: use fewer workers or smaller chunks"
        )

    def close(self) -> None:
        """Stop the workers (pending tasks are cancelled)."""
        self._closed = True
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _no_main_guard(script: str | None) -> str:
    where = f"the main script ({script})" if script else "the main script"
    return (
        f"the worker processes could not start: each one re-imports {where}, and the "
        "script starts its work (a Workers pool) at import. Put the script's work under "
        '`if __name__ == "__main__":` (multiprocessing\'s spawn start method, which '
        "Workers uses, requires it)"
    )


def _importing_main() -> bool:
    """Whether this process is a spawned worker still importing its parent's main
    module (multiprocessing's own test, `spawn._check_not_importing_main`)."""
    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))


def _main_script() -> str | None:
    """The file name of the main module, where it is a script (not a REPL or `-c`, nor
    a worker still importing it, whose main module has no file yet)."""
    path = getattr(sys.modules.get("__main__"), "__file__", None)
    return os.path.basename(path) if path else None


def _cache_on() -> bool:
    import jax

    return bool(jax.config.jax_compilation_cache_dir)


def run_tasks(workers: Workers | None, fn, shared: tuple, items):
    """Yield `(k, fn(*shared, items[k]))` for every item as the tasks finish: in
    `workers`, or where `workers` is None in this process, on `in_process_threads()`
    threads (a compiled call releases the GIL, so the tasks' solves run side by side)."""
    if workers is not None:
        yield from workers.run(fn, shared, items)
        return
    items = list(items)
    threads = min(in_process_threads(), len(items))
    if threads <= 1:
        for k, item in enumerate(items):
            yield k, fn(*shared, item)
        return
    futures = {_thread_pool(threads).submit(fn, *shared, item): k for k, item in enumerate(items)}
    try:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield futures[future], future.result()
    finally:
        for future in futures:
            future.cancel()


def in_process_threads() -> int:
    """Threads that run a call's tasks in this process: one per available core on the
    CPU with one device (several devices already split each batch between them), else
    one. On the 2-core CPU machine two batches of the baseline sweep (benchmarks/
    sweep_baseline.py) take 10 ms side by side against 26 ms one after the other
    (docs/development.md, "Batches side by side")."""
    import jax

    if getattr(_HERE, "in_pool", False):  # a task's own tasks run in its thread (no deadlock)
        return 1
    from ._sharding import device_count

    if jax.default_backend() != "cpu" or device_count() > 1:
        return 1
    return len(available_cores())


_POOLS: dict[int, ThreadPoolExecutor] = {}
_HERE = threading.local()


def _thread_pool(threads: int) -> ThreadPoolExecutor:
    """A pool of `threads` threads, made once and kept for the process."""
    if threads not in _POOLS:
        _POOLS[threads] = ThreadPoolExecutor(threads, thread_name_prefix="chaindiff", initializer=_in_pool)
    return _POOLS[threads]


def _in_pool() -> None:
    _HERE.in_pool = True


def _start_worker(slots, x64: bool, cache: bool = False, started=None) -> None:
    """Pin this worker to its core and configure JAX, before JAX makes its CPU client
    (whose thread pool is sized by the cores the process may use)."""
    if started is not None:
        started.set()
    core = slots.get()
    if core is not None:
        # Every thread of the process (sched_setaffinity(0) pins only the calling one),
        # in case the parent's main module, re-imported here, already started some.
        tasks = os.listdir("/proc/self/task") if os.path.isdir("/proc/self/task") else ["0"]
        for tid in tasks:
            try:
                os.sched_setaffinity(int(tid), {core})
            except OSError:
                pass
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if "xla_force_host_platform_device_count" not in f]
    os.environ["XLA_FLAGS"] = " ".join(flags)  # one device per worker
    os.environ["JAX_PLATFORMS"] = "cpu"
    import jax

    jax.config.update("jax_enable_x64", x64)
    if cache:  # the compiled and traced programs the parent uses, from the same cache
        from ._cache import enable_compilation_cache

        enable_compilation_cache()


_SHARED: dict[str, tuple] = {}


def _run_task(fn, key: str, blob: bytes, batch):
    if key not in _SHARED:
        _SHARED.clear()
        _SHARED[key] = pickle.loads(blob)
    return fn(*_SHARED[key], batch)
