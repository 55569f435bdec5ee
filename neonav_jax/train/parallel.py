"""Data parallelism over all local devices with `jax.sharding` (no pmap, nothing home-made).

The env batch (axis 0 of the world's arrays) is split over a 1-D mesh named "data"; the
learner is replicated. The jitted chunk then runs SPMD: XLA partitions the env steps, and the
batch means of the loss and the BatchNorm statistics become all-reduces. A sweep splits its
vmapped run axis instead (`runs_mesh`, `over_runs`; `stack` and `unstack` put runs on that
axis and take one off): every device trains whole runs, with no communication. With one
device every function here is the identity, so the same code runs everywhere. Multi-host:
call `jax.distributed.initialize()` first; `jax.devices()` then spans the hosts.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = [
    "data_mesh",
    "runs_mesh",
    "over_runs",
    "shard_batch_axis",
    "stack",
    "unstack",
    "replicate",
    "check_divisible",
    "initialize_distributed",
]


def data_mesh(devices=None) -> Mesh:
    devices = np.asarray(devices if devices is not None else jax.devices())
    return Mesh(devices.reshape(-1), ("data",))


def runs_mesh(num_runs: int, devices=None) -> Mesh:
    """A 1-D mesh over the most local devices that split `num_runs` evenly (a sweep of 6 runs on
    4 devices uses 3 of them; XLA cannot split an axis of 6 into 4 equal shards)."""
    devices = list(devices if devices is not None else jax.devices())
    n = max(d for d in range(1, len(devices) + 1) if num_runs % d == 0)
    return data_mesh(devices[:n])


def over_runs(fn, in_axes: tuple, mesh: Mesh | None = None):
    """`jax.vmap(fn, in_axes)` whose run axis (the 0 entries; None: shared) is split over
    `mesh` by `jax.shard_map`: each device vmaps its own runs; every output is split along axis 0.

    Why shard_map and not a sharded input to the vmapped program: XLA's SPMD partitioner
    miscompiles the grouped convolution that vmap makes of per-run 1x1 kernels when the groups
    are split (jax 0.10.2 on CPU: it all-gathers the input features but keeps the local kernel;
    a wrong answer, not an error). shard_map leaves nothing to partition.
    """
    fn = jax.vmap(fn, in_axes=in_axes)
    if mesh is None or mesh.devices.size == 1:
        return fn
    specs = tuple(PartitionSpec() if a is None else PartitionSpec("data") for a in in_axes)
    # check_vma off: a scan whose initial carry comes from the shared inputs (the evaluation's
    # episodes) and whose body mixes in per-run state is refused by the varying-axis type check,
    # though nothing here communicates across devices.
    return jax.shard_map(
        fn, mesh=mesh, in_specs=specs, out_specs=PartitionSpec("data"), check_vma=False
    )


def check_divisible(num_envs: int, mesh: Mesh) -> None:
    n = mesh.devices.size
    if num_envs % n:
        raise ValueError(
            f"config.num_envs={num_envs} must be a multiple of the {n} devices in use "
            f"(e.g. {max(n, num_envs // n * n)})"
        )


def on_host(x: Any) -> Any:
    """A leaf as numpy; `x` itself (a jax array) for typed PRNG keys, which numpy has no
    dtype for, and for arrays spread over other hosts' devices, which no one host holds.

    Host-side stacking, slicing and placing go through numpy: on a jax array each would
    compile one tiny XLA program per leaf shape (a device-to-sharded `device_put` is a
    compiled slice: 46 of them for the tiny model's carry)."""
    if isinstance(x, jax.Array) and (
        jnp.issubdtype(x.dtype, jax.dtypes.prng_key) or not x.is_fully_addressable
    ):
        return x
    return np.asarray(x)


def stack(trees: Sequence[Any]) -> Any:
    """R pytrees of one structure (R runs) -> one pytree with a leading ``[R]`` axis (jax
    arrays)."""

    def one(*xs):  # on the host (`on_host`): no XLA program per leaf shape
        host = [on_host(x) for x in xs]
        if any(isinstance(h, jax.Array) for h in host):
            return jnp.stack(xs)
        return jax.device_put(np.stack(host))

    return jax.tree_util.tree_map(one, *trees)


def unstack(tree: Any, i: int) -> Any:
    """Run `i` of a stacked pytree (jax arrays on the default device)."""

    def one(x):
        h = on_host(x)
        return x[i] if isinstance(h, jax.Array) else jax.device_put(h[i])

    return jax.tree_util.tree_map(one, tree)


def _place(tree: Any, sharding: NamedSharding) -> Any:
    return jax.tree_util.tree_map(lambda x: jax.device_put(on_host(x), sharding), tree)


def shard_batch_axis(tree: Any, mesh: Mesh) -> Any:
    """Place every array of `tree` split along axis 0 over the mesh's "data" axis."""
    if mesh.devices.size == 1:
        return tree
    return _place(tree, NamedSharding(mesh, PartitionSpec("data")))


def replicate(tree: Any, mesh: Mesh) -> Any:
    if mesh.devices.size == 1:
        return tree
    return _place(tree, NamedSharding(mesh, PartitionSpec()))


def initialize_distributed(
    coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None
) -> None:
    """`jax.distributed.initialize` for a multi-host run: every host runs the same command.

    Under Slurm or Open MPI all three may be None (jax reads them from the launcher); elsewhere
    give all three (coordinator ``host:port`` of process 0). Must run before any JAX computation.
    """
    given = [coordinator is not None, num_processes is not None, process_id is not None]
    if any(given) and not all(given):
        raise ValueError(
            "--coordinator, --num-processes and --process-id go together (or none of them, "
            "under Slurm or Open MPI)"
        )
    jax.distributed.initialize(
        coordinator_address=coordinator, num_processes=num_processes, process_id=process_id
    )
