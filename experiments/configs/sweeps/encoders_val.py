"""Which encoder, chosen on the validation rooms: `default.py`'s heads and budget (5,120,000
frames a run, three seeds vmapped per group) on encoders made from more views, trained on the
"fit" rooms (the first 16 of each type's 20 training rooms) and scored on the "val" rooms
(the other 4 of each type: 1,000 episodes), the test rooms untouched. Each group's encoder is
made once (seed 0), from the fit rooms only.

- ``w8``: `default.py`'s encoder (width 8, stages (1, 1, 1, 1), 32x32 views, 600 dense
  steps on a sample of 16,384 views);
- ``w32``: width 32, stages (2, 2, 2, 2), 4,000 dense steps of 256 views, every fit view;
- ``w32_long``: the same, 12,000 steps;
- ``w32_proc``: ``w32`` with 100 procedural rooms of each type for the encoder alone;
- ``w16_64``: width 16, stages (2, 2, 2, 2) at 64x64 views, as ``w32``;
- ``w32_64``: ``w32`` at 64x64 views (too slow to encode on a 2-core CPU in `make train`).

    python -m experiments.sweep --config experiments/configs/sweeps/encoders_val.py \\
        --workdir runs/encoders_val [--groups w32,w32_64]
    python -m experiments.summarise_frozen runs/encoders_val
"""

import ml_collections

from experiments.configs import default
from experiments.configs.sweeps.common import frozen_seeds, on_validation

BIG = (  # the width-32 encoder made from every view
    "model.backbone_kwargs.width=32",
    "model.backbone_kwargs.stem_width=16",
    "model.backbone_kwargs.stage_sizes=(2, 2, 2, 2)",
    "features.pretrain_steps=4000",
    "features.pretrain_batch=256",
    "features.pretrain_views=0",
)


def _with(overrides: tuple[str, ...], *more: str) -> tuple[str, ...]:
    """`overrides` with `more` in place of the overrides of the same keys."""
    keys = {m.split("=", 1)[0] for m in more}
    return (*(o for o in overrides if o.split("=", 1)[0] not in keys), *more)


def base() -> ml_collections.ConfigDict:
    """`default.py`'s heads and budget on the encoder it had before the shipped one (the
    ``w8`` row): a dense encoder made in the run, from the fit rooms."""
    return on_validation(default.in_run_encoder(default.get_config()))


def get_config() -> ml_collections.ConfigDict:
    c = frozen_seeds(base())
    w16 = _with(BIG, "model.backbone_kwargs.width=16")
    c.groups = ml_collections.ConfigDict(
        dict(
            w8=(),
            w32=BIG,
            w32_long=_with(BIG, "features.pretrain_steps=12000"),
            w32_proc=(*BIG, "features.pretrain_procedural_per_type=100"),
            w16_64=(*w16, "env.image_size=64"),
            w32_64=(*BIG, "env.image_size=64"),
        )
    )
    return c
