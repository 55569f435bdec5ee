"""A trained imitation run as a shipped policy: a folder that evaluates without training.

`export_policy(workdir, out)` writes ``out/`` with

- ``config.json``: the run's config (what `experiments.evaluate` rebuilds the model from);
- ``policy.msgpack``: the learner's final parameters (and BatchNorm statistics), no optimizer
  state, in a versioned file (`params_file`; a file of another format version is refused with
  one line naming both versions and what to do);
- ``encoder.msgpack``: the frozen encoder, for a frozen-feature run (the feature tables are
  made again from it: a minute here);
- ``tables.md``, ``tables.json``: the run's final tables, as its training printed them.

`experiments.evaluate --workdir out` restores ``policy.msgpack`` where a folder has no
checkpoints (`restore_train_state`) and prints the same held-out table.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import jax

from neonav_jax.config import read_config
from neonav_jax.options import decode
from neonav_jax.tables import encoder, params_file
from neonav_jax.train import build
from neonav_jax.train.checkpoint import Checkpointer

__all__ = ["POLICY_FILE", "PolicyError", "export_policy", "restore_train_state"]

POLICY_FILE = "policy.msgpack"
FORMAT = 1  # bump when the file layout or the model's parameter tree changes


class PolicyError(RuntimeError):
    """A policy file that cannot be used; the message names it and what to do."""


def _fix() -> str:
    return (
        "use the release that wrote it, or train again (`make train`) and export the run "
        "(`python -m experiments.export --workdir runs/default --out DIR`)"
    )


def restore_train_state(workdir: Path, like, checkpoint: int | None, keep: int):
    """``(step, train_state)``: from the workdir's latest (or `checkpoint`) orbax checkpoint,
    or, in an exported folder without checkpoints, from ``policy.msgpack`` (its parameters
    placed into `like`, a freshly created train state of the run's config)."""
    workdir = Path(workdir)
    policy = workdir / POLICY_FILE
    if policy.exists() and not (workdir / "checkpoints").exists():
        if checkpoint is not None:
            raise PolicyError(f"{workdir} is an exported policy: it has no checkpoint {checkpoint}")
        tree = {"params": like.params, "batch_stats": like.batch_stats}
        tree, meta = params_file.read(policy, "policy", FORMAT, tree, PolicyError, _fix())
        return int(meta["step"]), like.replace(**tree)
    ckpt = Checkpointer(workdir / "checkpoints", keep=keep)
    step, items = ckpt.restore({"train_state": like}, step=checkpoint)
    return step, items["train_state"]


def export_policy(workdir: Path, out: Path, checkpoint: int | None = None) -> Path:
    """Write the shipped folder `out` from the imitation run in `workdir` (see the module
    docstring); returns `out`."""
    workdir, out = Path(workdir), Path(out)
    opts = decode(read_config(workdir))
    if opts.trainer != "imitation":
        raise PolicyError(f"{workdir}: only imitation runs export (trainer {opts.trainer!r})")
    model, *_ = build.build_learner(opts)
    like = build.create_train_state(model, opts, jax.random.PRNGKey(0))
    step, state = restore_train_state(workdir, like, checkpoint, opts.keep_checkpoints)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(workdir / "config.json", out / "config.json")
    tree = {"params": state.params, "batch_stats": state.batch_stats}
    meta = {"step": step, "variant": opts.model.variant, "frames": step * opts.num_envs}
    params_file.write(out / POLICY_FILE, "policy", FORMAT, tree, meta)
    if build.frozen_features(opts) and opts.features.encoder == "file":
        # the shipped encoder stays where it is, named by its path and bytes, not copied
        meta["encoder_file"] = opts.features.encoder_file
        meta["encoder_sha256"] = encoder.file_sha256(workdir / encoder.ENCODER_FILE)
    elif build.frozen_features(opts):
        shutil.copyfile(workdir / encoder.ENCODER_FILE, out / encoder.ENCODER_FILE)
    for name in ("tables.md", "tables.json"):
        if (workdir / "eval" / name).exists():
            shutil.copyfile(workdir / "eval" / name, out / name)
    (out / "export.json").write_text(json.dumps(meta, indent=2))
    return out
