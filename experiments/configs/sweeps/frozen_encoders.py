"""Which encoder to freeze (docs/learning.md): the recipes of `features.encoder` on the
frozen-feature default, three seeds each, the same held-out and training-room episodes.

- ``random``: the backbone at its initialisation;
- ``imitation``: a short end-to-end imitation phase (600 steps of 64 envs), then frozen;
- ``dense``: 600 steps of depth and semantic-category pretraining on training views;
- ``dense_dropout``: the same encoder, dropout 0.3 on the heads' input features (a
  regulariser against the held-out gap);
- ``dense_procedural``: the same recipe with 25 procedural rooms of each type beside the 80
  iTHOR training rooms (their views rendered and encoded once too; the encoder pretrains on
  all of them).

The imitation phase took 3 min 17 s here (commit 853d1ae), the dense pretraining 73 s for
`default.py`'s ResNeSt encoder (b8f837b). Each group's encoder is made once (seed 0) and its
three seeds train heads on it, vmapped in one program; the heads train on half of
`default.py`'s frames (2,560,000 a run).

    python -m experiments.sweep --config experiments/configs/sweeps/frozen_encoders.py \
        --workdir runs/frozen_encoders
"""

import ml_collections

from experiments.configs import default
from experiments.configs.sweeps.common import over_seeds


def base(steps: int = 10_000) -> ml_collections.ConfigDict:
    c = default.in_run_encoder(default.get_config())
    # The recipe's rows (docs/learning.md F2) were measured on the improved variant over 400
    # held-out episodes, before default.py moved to ResNeSt + KL and 1,000 episodes.
    c.model.variant = "improved"
    c.eval.episodes = 400
    c.total_steps = steps
    c.optimizer.decay_steps = steps
    c.curriculum.steps = steps // 2  # as default.py: half the run
    c.eval_every = 0
    c.checkpoint_every = steps // 2
    return c


def get_config() -> ml_collections.ConfigDict:
    c = over_seeds(base())
    c.run_by_run = False  # no convolution in the step: the three runs vmapped, one scan
    c.train_rooms_episodes = 200  # each run in the training rooms too (the held-out gap)
    c.groups = ml_collections.ConfigDict(
        dict(
            dense=("features.encoder=dense",),
            dense_dropout=("features.encoder=dense", "features.dropout=0.3"),
            random=("features.encoder=random",),
            imitation=("features.encoder=imitation",),
            dense_procedural=("features.encoder=dense", "data.procedural_per_type=25"),
        )
    )
    return c
