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

import atexit
import hashlib
import multiprocessing
import os
import pickle
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from multiprocessing.connection import wait as wait_for_pipes
from typing import NoReturn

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
    call `close()`.

    Each worker has a pipe of its own: the parent writes a task to a free worker's
    pipe and waits on the pipes of the busy ones. No thread of the parent stands
    between (`concurrent.futures`' process pool hands every task and result through
    two threads of the parent, which must each get a core while every core runs a
    worker: about 1.4 ms of a 15 ms sweep on the 2-core CPU, docs/development.md,
    "Worker round trips")."""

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
        self._started = ctx.Event()  # set by the first worker that starts
        x64 = bool(jax.config.jax_enable_x64)
        cache = bool(jax.config.jax_compilation_cache_dir)  # workers keep the parent's choice
        self.count = count
        self.pinned = pin
        self._closed = False
        self._first = True
        self._pipes, self._processes = [], []
        self._seen: list[str | None] = [None] * count  # the shared arguments each worker holds
        for k in range(count):
            here, there = ctx.Pipe()
            process = ctx.Process(
                target=_serve, args=(there, cores[k] if pin else None, x64, cache, self._started), daemon=True
            )
            process.start()
            there.close()
            self._pipes.append(here)
            self._processes.append(process)

    def run(self, fn, shared, batches):
        """Yield `(k, fn(*shared, batches[k]))` as tasks finish, handed out in order to
        whichever worker is free.

        `shared` (a tuple) is pickled once per call and sent to a worker only when it
        differs from what that worker last received."""
        if self._closed:
            raise ChainDiffError("this Workers pool is closed; open a new one")
        blob = pickle.dumps(shared)
        key = hashlib.sha1(blob).hexdigest()
        batches = list(batches)
        busy: dict[int, int] = {}  # worker -> task
        free = list(range(self.count))
        # The pool's first task runs alone where the compilation cache is on: it
        # compiles (or loads) the programs and leaves them in the cache, so that the
        # other workers load them instead of each compiling them at the same time.
        alone = self._first and self.count > 1 and len(batches) > 1 and _cache_on()
        self._first = False
        following = 0
        try:
            while following < len(batches) or busy:
                while free and following < len(batches) and not (alone and busy):
                    worker = free.pop(0)
                    self._send(worker, fn, key, blob, batches[following])
                    busy[worker] = following
                    following += 1
                ready = wait_for_pipes([self._pipes[w] for w in busy])
                for worker in [w for w in list(busy) if self._pipes[w] in ready]:
                    k = busy.pop(worker)
                    free.append(worker)
                    alone = False
                    yield k, self._receive(worker)
        finally:
            for worker in list(busy):  # a task already handed out finishes; its result is dropped
                try:
                    self._receive(worker)
                except BaseException:  # noqa: BLE001 (the caller's error, not this one, is reported)
                    pass

    def _send(self, worker: int, fn, key: str, blob: bytes, batch) -> None:
        held = self._seen[worker] == key
        message = pickle.dumps((fn, key, None if held else blob, batch))
        try:
            self._pipes[worker].send_bytes(message)
        except (OSError, EOFError) as err:
            raise self._broken(err) from err
        self._seen[worker] = key

    def _receive(self, worker: int):
        try:
            ok, value = pickle.loads(self._pipes[worker].recv_bytes())
        except (OSError, EOFError) as err:
            self._seen[worker] = None
            raise self._broken(err) from err
        if not ok:
            self._seen[worker] = None  # (it may have failed before holding the shared arguments)
            raise value
        return value

    def _broken(self, err) -> ChainDiffError:
        """The error for a pool whose process died: one that never started (it failed
        while re-importing the main script), or one that died at work."""
        self._closed = True
        if not self._started.is_set():
            script = _main_script()
            if script is not None:
                return ChainDiffError(_no_main_guard(script))
            return ChainDiffError(f"the worker processes failed to start ({err!r}); see the errors they printed above")
        return ChainDiffError(
            f"a worker process died ({err!r}); it may have run out of memory: use fewer workers or smaller chunks"
        )

    def close(self) -> None:
        """Stop the workers."""
        if self._closed and not self._processes:
            return
        self._closed = True
        for pipe in self._pipes:
            try:
                pipe.send_bytes(b"")  # stop
            except (OSError, EOFError):
                pass
        for process in self._processes:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
                process.join()
        for pipe in self._pipes:
            pipe.close()
        self._pipes, self._processes = [], []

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


def _serve(pipe, core: int | None, x64: bool, cache: bool, started) -> None:
    """A worker: pin this process to `core`, configure JAX, then run the tasks that
    arrive on `pipe` until an empty message, sending back `(True, result)` or
    `(False, the exception)`. It then ends without the interpreter's teardown
    (`os._exit`): everything it owes has been sent, and tearing down JAX costs about
    0.4 s that the parent's `close` would wait for (docs/development.md, "Exit
    without teardown")."""
    started.set()
    _start_worker(core, x64, cache)
    shared: dict[str, tuple] = {}
    while True:
        try:
            message = pipe.recv_bytes()
        except (EOFError, OSError):  # the parent is gone
            exit_without_teardown(0)
        if not message:
            pipe.close()
            exit_without_teardown(0)
        fn, key, blob, batch = pickle.loads(message)
        try:
            if key not in shared:
                shared.clear()
                shared[key] = pickle.loads(blob)
            answer = (True, fn(*shared[key], batch))
        except Exception as err:  # noqa: BLE001 (sent to the parent, which raises it)
            answer = (False, err)
        try:
            reply = pickle.dumps(answer)
        except Exception as err:  # noqa: BLE001 (an answer that cannot be pickled)
            reply = pickle.dumps((False, ChainDiffError(f"a worker's result could not be sent back: {err!r}")))
        pipe.send_bytes(reply)


def exit_without_teardown(code: int) -> NoReturn:
    """End this process with exit status `code`: flush stdout and stderr, run the
    `atexit` hooks (multiprocessing's among them, which releases the semaphores the
    resource tracker would otherwise warn of; JAX's; 14 ms in all after a sweep), then
    `os._exit`, skipping the interpreter's teardown: for a process whose files are
    closed and whose results are out, 0.3-0.5 s of freeing, one object at a time, what
    the operating system frees at once."""
    _flush()
    try:
        atexit._run_exitfuncs()
    finally:
        _flush()
        os._exit(code)


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # closed, or a broken pipe
            pass


def _start_worker(core: int | None, x64: bool, cache: bool = False) -> None:
    """Pin this worker to its core and configure JAX, before JAX makes its CPU client
    (whose thread pool is sized by the cores the process may use)."""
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
