"""Make a frozen encoder once and save it as a file that `make train` (or any frozen-feature
config, ``features.encoder=file``) reads, as it would a timm weight:

    python -m experiments.make_encoder --config experiments/configs/default.py \
        --workdir experiments/pretrained/encoder [--config.features.pretrain_steps=4000 ...]
    python -m experiments.make_encoder --config experiments/configs/default.py \
        --workdir experiments/pretrained/encoder --from gpu/encoder.msgpack   # projection only

The config is an imitation config whose ``features`` section says how the encoder is made
(``features.encoder`` "dense" or "random"; "file", as `default.py` says, makes the dense
encoder such a config reads; the ``pretrain_*`` keys; ``data.train_split``: the rooms it
sees, "fit" while choosing on the validation rooms) and whose ``model.backbone_kwargs`` /
``env.image_size`` say what it is. With ``features.project_dim = K`` the encoder's features
are then projected onto their top K principal directions over ``features.project_views``
(16,384) views of the training rooms (a PCA, stored in the file: the heads read K-wide
features). ``--from FILE`` skips the pretraining and starts from FILE's backbone (made on a
GPU, say). The folder gets ``encoder.msgpack`` (weights and meta: recipe, settings, rooms,
architecture, seconds), ``config.json``, ``meta.json`` and ``command.txt`` (this command
line, after FILE's folder's own with ``--from``). A folder that already holds an encoder
is kept (exit 2) unless ``--force``.
"""

from __future__ import annotations

import json
import shlex
import sys
import time
from pathlib import Path

from experiments import cli
from neonav_jax.options import decode


def _args(parser) -> None:
    parser.add_argument("--from", dest="source", default="", help="start from this encoder file")


def main(argv: list[str] | None = None) -> int:
    args, overrides = cli.parse(
        "python -m experiments.make_encoder", __doc__, argv, "encoder", add_args=_args
    )
    from neonav_jax.config import ConfigError, to_json, validate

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
        from neonav_jax.env import EnvParams
        from neonav_jax.tables import encoder
        from neonav_jax.train import build

        path = out / encoder.ENCODER_FILE
        if path.exists() and not args.force:
            raise ConfigError(f"{path} exists; pass --force to make it again")
        k = encoder.project_dim(decode(config))
        plain = config.copy_and_resolve_references()  # the backbone alone, no projection
        with plain.unlocked():
            plain.features.project_dim = 0
        t0 = time.perf_counter()
        commands = []
        if args.source:
            src = Path(args.source)
            if not src.exists():
                raise ConfigError(f"--from {src}: no such file")
            enc, meta = encoder.load_encoder(
                src, encoder.backbone_of(decode(plain)), plain.env.image_size
            )
            encoder.check_architecture(src, meta, decode(plain))
            if (src.parent / "command.txt").exists():
                commands.append((src.parent / "command.txt").read_text().strip())
        else:
            enc = encoder.make_encoder(decode(plain), None)
            meta = encoder.encoder_meta(decode(plain), time.perf_counter() - t0)
        if k:
            env = build.build_env(decode(plain), plain.data.train_split)
            params = EnvParams(**plain.env_params.to_dict())
            n = int(config.features.get("project_views", 16384))
            enc, kept = encoder.fit_projection(enc, env, params, k, views=n)
            meta["projection"] = {"dim": k, "views": n, "variance_kept": round(kept, 4)}
            print(f"encoder: PCA to {k} of {enc.module.num_features} dims keeps {kept:.1%}")
        meta["architecture"] = encoder.architecture_of(decode(config))
        out.mkdir(parents=True, exist_ok=True)
        path.unlink(missing_ok=True)
        encoder.save_encoder(path, enc, meta)
        (out / "config.json").write_text(to_json(config))
        argv_ = sys.argv[1:] if argv is None else argv
        commands.append(shlex.join(["python", "-m", "experiments.make_encoder", *argv_]))
        (out / "command.txt").write_text("\n".join(commands) + "\n")
        (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
        mb = path.stat().st_size / 2**20
        print(f"encoder: {enc.dim}-D features, {mb:.1f} MiB, written to {path}", flush=True)

    return cli.run(args, job)


if __name__ == "__main__":
    sys.exit(main())
