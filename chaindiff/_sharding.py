"""Batches over every device: a one-axis mesh ("batch") over `jax.devices()`, the
placement of a batch on it, and `sharded_map`, which runs a jitted vmapped solve on
each device's shard. Results equal those on one device, member for member.

Each device runs its own compiled solve on its shard, dispatched asynchronously, and
the shards are assembled into one global array on the mesh. (A solve partitioned by
XLA over the mesh works too, but its vmapped while loop then steps every device until
the slowest member of the whole batch is done, with a synchronisation per step: 25 %
slower on 2 CPU devices, measured. shard_map and pmap of the solve do not trace in
diffrax 0.7's event root find.) Shards are interleaved: device k gets members k, k + D,
..., so a batch sorted by cost gives every device the same mix.

One CPU, several host devices (`XLA_FLAGS=--xla_force_host_platform_device_count=K`),
several GPUs, or every device of a multi-process run after `jax.distributed.initialize`
(see docs/accuracy.md, "Scale past one device"): the same code path.
"""

from __future__ import annotations

import contextlib

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def sharded_map(fn, *batches: np.ndarray):
    """`fn(*shards)` on each device's shard of `batches` (numpy arrays with the same
    leading axis, a multiple of the device count), results gathered into numpy arrays
    of the whole batch (in every process). `fn` returns a PyTree of arrays with the
    batch as their leading axis."""
    if device_count() == 1:  # (a jitted `fn` takes numpy arrays as they are)
        return jax.tree.map(np.asarray, fn(*batches))
    size, d = batches[0].shape[0], device_count()
    order = np.concatenate([np.arange(k, size, d) for k in range(d)])  # interleave
    placed = [shard_batch(np.asarray(b)[order]) for b in batches]
    sharding = placed[0].sharding
    outs = [fn(*parts) for parts in zip(*[[s.data for s in a.addressable_shards] for a in placed])]
    treedef = jax.tree.structure(outs[0])
    leaves = []
    for parts in zip(*[jax.tree.leaves(o) for o in outs]):
        shape = (size,) + parts[0].shape[1:]
        spec = NamedSharding(sharding.mesh, PartitionSpec("batch", *[None] * (len(shape) - 1)))
        leaves.append(jax.make_array_from_single_device_arrays(shape, spec, list(parts)))
    result = gather(jax.tree.unflatten(treedef, leaves))
    inverse = np.empty_like(order)
    inverse[order] = np.arange(size)
    return jax.tree.map(lambda x: x[inverse], result)


_LOCAL = [False]  # `local_devices_only`: batches stay on this process's devices


@contextlib.contextmanager
def local_devices_only():
    """Within it, batches are split over this process's own devices only, and each
    process computes its own work: for a multi-process run whose processes take shares
    of a task (an atlas's extension orders) rather than shares of every batch."""
    before, _LOCAL[0] = _LOCAL[0], True
    try:
        yield
    finally:
        _LOCAL[0] = before


def devices() -> list:
    """The devices batches are split over: every process's, or this process's own
    (`local_devices_only`)."""
    return jax.local_devices() if _LOCAL[0] else jax.devices()


def device_count() -> int:
    return len(devices())


def batch_sharding() -> NamedSharding:
    """Sharding of an array's leading (batch) axis over every device."""
    return NamedSharding(Mesh(np.asarray(devices()), ("batch",)), PartitionSpec("batch"))


def padded_size(size: int) -> int:
    """`size` rounded up to a multiple of the device count."""
    d = device_count()
    return -(-size // d) * d


def shard_batch(x) -> jax.Array:
    """`x` (numpy, leading axis a multiple of the device count, the same in every
    process) as a global array with its batch axis split over every device; on one
    device, as it is."""
    x = np.asarray(x)
    if device_count() == 1:
        return jax.numpy.asarray(x)
    return jax.make_array_from_callback(x.shape, batch_sharding(), lambda index: x[index])


def gather(tree):
    """Every leaf of `tree` as a numpy array holding the whole batch, in every process."""
    if jax.process_count() == 1 or _LOCAL[0]:
        return jax.tree.map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return jax.tree.map(lambda a: np.asarray(multihost_utils.process_allgather(a, tiled=True)), tree)


def initialize_distributed(
    coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None
):
    """Join a multi-process run (one process per host, or several on one machine):
    `jax.distributed.initialize` with CPU collectives over gloo, so that CPU-only
    processes can exchange their shares too. Call it before any other JAX work; with
    no arguments JAX detects the cluster (SLURM, Open MPI, Kubernetes, Cloud TPU).
    Afterwards `jax.devices()` lists every process's devices and every batch of
    chaindiff is split over all of them; each process gets the whole result."""
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator, num_processes, process_id)
