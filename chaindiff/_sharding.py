"""Batches over every device: a one-axis mesh ("batch") over `jax.devices()`, and the
placement of a batch on it. A jitted vmapped solve whose batch argument is placed so
is partitioned by XLA over the devices (each runs its share of the batch); results
equal those on one device, member for member.

One CPU, several host devices (`XLA_FLAGS=--xla_force_host_platform_device_count=K`),
several GPUs, or every device of a multi-process run after `jax.distributed.initialize`
(see the README): the same code path.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def device_count() -> int:
    return len(jax.devices())


def batch_sharding() -> NamedSharding:
    """Sharding of an array's leading (batch) axis over every device."""
    return NamedSharding(Mesh(np.asarray(jax.devices()), ("batch",)), PartitionSpec("batch"))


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
    if jax.process_count() == 1:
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
