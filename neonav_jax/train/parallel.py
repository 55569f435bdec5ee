"""Data parallelism over all local devices with `jax.sharding` (no pmap, nothing home-made).

The env batch (axis 0 of the world's arrays) is split over a 1-D mesh named "data"; the
learner is replicated. The jitted chunk then runs SPMD: XLA partitions the env steps, and the
batch means of the loss and the BatchNorm statistics become all-reduces. With one device every
function here is the identity, so the same code runs everywhere. Multi-host: call
`jax.distributed.initialize()` first; `jax.devices()` then spans the hosts.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["data_mesh", "shard_batch_axis", "replicate", "check_divisible"]


def data_mesh(devices=None) -> Mesh:
    devices = np.asarray(devices if devices is not None else jax.devices())
    return Mesh(devices.reshape(-1), ("data",))


def check_divisible(num_envs: int, mesh: Mesh) -> None:
    n = mesh.devices.size
    if num_envs % n:
        raise ValueError(
            f"config.num_envs={num_envs} must be a multiple of the {n} devices in use "
            f"(e.g. {max(n, num_envs // n * n)})"
        )


def shard_batch_axis(tree: Any, mesh: Mesh) -> Any:
    """Place every array of `tree` split along axis 0 over the mesh's "data" axis."""
    if mesh.devices.size == 1:
        return tree
    sharding = NamedSharding(mesh, PartitionSpec("data"))
    return jax.tree_util.tree_map(lambda x: jax.device_put(x, sharding), tree)


def replicate(tree: Any, mesh: Mesh) -> Any:
    if mesh.devices.size == 1:
        return tree
    sharding = NamedSharding(mesh, PartitionSpec())
    return jax.tree_util.tree_map(lambda x: jax.device_put(x, sharding), tree)
