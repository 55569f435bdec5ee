"""Orbax checkpoints of the whole training carry (train state, env state, step).

Orbax writes each step to a temporary folder and renames it when complete, so a run killed
mid-write leaves the previous checkpoint as the latest one; resuming restores it exactly, and
`Checkpointer.incomplete` names the folders such a kill left behind.

Test hook: ``NEONAV_JAX_TEST_SAVE_DELAY="STEP:SECONDS"`` holds the save of checkpoint STEP
for SECONDS after its data are written and before orbax's rename commits it (announced on
stderr), so a test can SIGKILL a run inside that window deterministically.
"""

from __future__ import annotations

import asyncio
import os
import sys
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp
from orbax.checkpoint._src.path import atomicity

TEST_SAVE_DELAY = "NEONAV_JAX_TEST_SAVE_DELAY"

__all__ = ["CheckpointError", "Checkpointer"]


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read; the message names the folder and what to do."""


class Checkpointer:
    """Keeps the last `keep` checkpoints of a pytree under `directory`.

    Args:
      directory: folder for the step subfolders (created).
      keep: how many checkpoints to keep.
    """

    def __init__(self, directory: str | Path, keep: int = 3):
        _install_test_save_delay()
        self.directory = Path(directory).absolute()
        self.directory.mkdir(parents=True, exist_ok=True)
        self._manager = ocp.CheckpointManager(
            self.directory,
            options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True),
        )

    def incomplete(self) -> list[Path]:
        """Temporary folders of saves that never finished (ignored by `latest_step`)."""
        return sorted(p for p in self.directory.iterdir() if ".orbax-checkpoint-tmp" in p.name)

    def latest_step(self) -> int | None:
        return self._manager.latest_step()

    def all_steps(self) -> list[int]:
        return sorted(self._manager.all_steps())

    def save(self, step: int, items: dict[str, Any], *, wait: bool = True) -> None:
        """Save named pytrees (e.g. ``{"train_state": ..., "world": ...}``) as one step."""
        args = ocp.args.Composite(**{k: ocp.args.StandardSave(v) for k, v in items.items()})
        self._manager.save(step, args=args, force=True)
        if wait:
            self._manager.wait_until_finished()

    def restore(self, like: dict[str, Any], step: int | None = None) -> tuple[int, dict]:
        """Restore `step` (default: latest) into the structure, shapes and dtypes of `like`,
        a dict of some or all of the saved items (the evaluator restores only the learner)."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        if step not in self.all_steps():
            raise CheckpointError(
                f"no checkpoint for step {step} in {self.directory}; have {self.all_steps()}"
            )
        args = ocp.args.Composite(
            **{
                k: ocp.args.StandardRestore(
                    jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, v)
                )
                for k, v in like.items()
            }
        )
        try:
            restored = self._manager.restore(step, args=args)
            tree = {k: restored[k] for k in like}
        except Exception as e:  # orbax raises many types for a damaged folder
            if "tree structures do not match" in str(e):  # whole, but not this code's layout
                raise CheckpointError(
                    f"checkpoint {self.directory / str(step)} holds a train state of another "
                    f"layout than this code builds ({str(e).splitlines()[0]}): it was written "
                    f"by another version of neonav-jax (the optimizer state is one flat vector "
                    f"since commit eb4d2e2) or for another model. Resume it with the code that "
                    f"wrote it, or start a new workdir."
                ) from e
            raise CheckpointError(
                f"checkpoint {self.directory / str(step)} is unreadable ({type(e).__name__}: "
                f"{str(e).splitlines()[0] if str(e) else ''}). Move that folder aside to resume "
                f"from the one before ({[s for s in self.all_steps() if s < step]}), or start a "
                f"new workdir."
            ) from e
        return step, jax.tree_util.tree_map(_like_placement, tree, like)

    def close(self) -> None:
        self._manager.wait_until_finished()
        self._manager.close()


def _like_placement(restored, like):
    """`restored` placed as `like`: orbax returns arrays committed to a device, which a jitted
    program lowers with a sharding annotation that fresh (uncommitted) arrays lack; so a
    resumed run compiled its step again and missed the persistent cache. An uncommitted
    `like` gets an uncommitted copy (same values), so fresh and resumed runs share programs."""
    if isinstance(like, jax.Array) and not like.committed and isinstance(restored, jax.Array):
        if jax.dtypes.issubdtype(restored.dtype, jax.dtypes.prng_key):
            data = jax.device_put(np.asarray(jax.random.key_data(restored)))
            return jax.random.wrap_key_data(data, impl=jax.random.key_impl(restored))
        return jax.device_put(np.asarray(restored))
    return restored


def _install_test_save_delay() -> None:
    """`TEST_SAVE_DELAY` (tests only): wrap orbax's atomic rename so that the save of one step
    waits before it commits. A no-op when the variable is unset."""
    spec = os.environ.get(TEST_SAVE_DELAY)
    cls = atomicity.AtomicRenameTemporaryPath
    if not spec or getattr(cls.finalize, "_neonav_delay", False):
        return
    step, seconds = spec.split(":")
    finalize = cls.finalize

    async def delayed(self, *args, **kwargs):
        if self.get_final().name == step:
            print(f"test save delay: holding checkpoint {step} for {seconds} s", file=sys.stderr)
            sys.stderr.flush()
            await asyncio.sleep(float(seconds))
        return await finalize(self, *args, **kwargs)

    delayed._neonav_delay = True
    cls.finalize = delayed
