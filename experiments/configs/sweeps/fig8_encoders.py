"""Figure 8 on make train's recipe, one encoder per backbone, five seeds (a GPU).

Ablation A (the plain network) and NeoNav (ResNet + KL, = ablation B) read a ResNet encoder,
ablation C (NeoNav + split attention) the shipped ResNeSt encoder itself, and the improved
model (CSP-ResNeSt + Sinkhorn, = ablation D) a CSP-ResNeSt encoder. Each encoder is made by
the shipped one's recipe (`make_encoder` on `default.py`: width 32, dense pretraining on every
view of the 80 training rooms and 400 procedural rooms, a PCA to 256), each model's heads are
`default.py`'s (5,120,000 frames), five seeds vmapped in one program per model, evaluated on
the same 1,000 held-out episodes within 100 steps and on 200 training-room episodes.

    python -m experiments.make_encoder --config experiments/configs/default.py \\
        --workdir runs/encoders/resnet50 --config.model.variant=neonav
    python -m experiments.make_encoder --config experiments/configs/default.py \\
        --workdir runs/encoders/csp_resnest50 --config.model.variant=improved
    python -m experiments.sweep --config experiments/configs/sweeps/fig8_encoders.py \\
        --workdir runs/fig8_encoders

(`scripts/device_run.sh encoders` makes the two encoders side by side.)
"""

import ml_collections

from experiments.configs import default
from experiments.configs.sweeps.common import over_seeds

ENCODERS = "runs/encoders"  # where the make_encoder commands above write


def _reads(variant: str, backbone: str | None = None) -> tuple[str, ...]:
    """A group: `variant`'s heads on the encoder of `backbone` (None: the shipped file)."""
    group = (f"model.variant={variant}",)
    if backbone is not None:
        group += (f"features.encoder_file={ENCODERS}/{backbone}/encoder.msgpack",)
    return group


def get_config() -> ml_collections.ConfigDict:
    c = over_seeds(default.get_config(), seeds=(0, 1, 2, 3, 4))
    c.base.eval_every = 0
    c.run_by_run = False  # no convolution in the step: the seeds vmapped, one scan
    c.train_rooms_episodes = 200
    c.groups = ml_collections.ConfigDict(
        dict(
            ablation_a=_reads("ablation_a", "resnet50"),
            neonav=_reads("neonav", "resnet50"),
            ablation_c=_reads("ablation_c"),
            improved=_reads("improved", "csp_resnest50"),
        )
    )
    return c
