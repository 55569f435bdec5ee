"""Make a frozen encoder once and save it as a file that `make train` (or any frozen-feature
config, ``features.encoder=file``) reads, as it would a timm weight:

    python -m experiments.make_encoder --config experiments/configs/encoders/<name>.py \
        --workdir experiments/pretrained/<name> [--config.features.pretrain_steps=4000 ...]

The config is an imitation config whose ``features`` section says how the encoder is made
(``features.encoder`` "dense" or "random"; "file", as `default.py` says, makes the dense
encoder such a config reads; the ``pretrain_*`` keys; ``data.train_split``: the
rooms it sees, "fit" while choosing on the validation rooms) and whose
``model.backbone_kwargs`` / ``env.image_size`` say what it is. The folder gets
``encoder.msgpack`` (weights and meta: recipe, settings, rooms, architecture, seconds),
``config.json`` and ``command.txt`` (this command line, to remake it). A folder that already
holds an encoder is kept (exit 2) unless ``--force``.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from experiments import cli


def main(argv: list[str] | None = None) -> int:
    args, overrides = cli.parse("python -m experiments.make_encoder", __doc__, argv, "encoder")
    from neonav_jax.train.config import ConfigError, to_json, validate

    config = cli.load(args, overrides, validate)
    if config is None:
        return 2
    if config.features.encoder == "file":  # the config reads a shipped file: make that file
        with config.unlocked():
            config.features.encoder = "dense"
    if config.features.encoder not in ("dense", "random"):
        print(
            f"error: features.encoder={config.features.encoder!r}: make_encoder makes a 'dense' "
            "or 'random' encoder (an 'imitation' one is a training run's first phase)",
            file=sys.stderr,
        )
        return 2
    out = Path(args.workdir)

    def job():
        from neonav_jax.train import encoder

        path = out / encoder.ENCODER_FILE
        if path.exists() and not args.force:
            raise ConfigError(f"{path} exists; pass --force to make it again")
        path.unlink(missing_ok=True)
        out.mkdir(parents=True, exist_ok=True)
        enc = encoder.make_encoder(config, out)
        (out / "config.json").write_text(to_json(config))
        argv_ = sys.argv[1:] if argv is None else argv
        cmd = shlex.join(["python", "-m", "experiments.make_encoder", *argv_])
        (out / "command.txt").write_text(cmd + "\n")
        mb = path.stat().st_size / 2**20
        print(f"encoder: {enc.dim}-D features, {mb:.1f} MiB, written to {path}", flush=True)

    return cli.run(args, job)


if __name__ == "__main__":
    sys.exit(main())
