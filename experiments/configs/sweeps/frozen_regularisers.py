"""What helps the held-out rooms on the frozen-feature path (docs/learning.md), three seeds
each, at the budget of sweeps/frozen_encoders.py (2,560,000 frames a run; its ``dense`` and
``dense_dropout`` groups are the baseline and the dropout row):

- ``goal_diff``: the classifier also sees f(x) - f(g), the difference of the two views'
  features (`model.kwargs.goal_diff`);
- ``float32``: the feature table stored in float32 instead of float16 (does the storage
  change the results?).

    python -m experiments.sweep --config experiments/configs/sweeps/frozen_regularisers.py \
        --workdir runs/frozen_regularisers
"""

import ml_collections

from experiments.configs.sweeps import frozen_encoders


def get_config() -> ml_collections.ConfigDict:
    c = frozen_encoders.get_config()
    c.groups = ml_collections.ConfigDict(
        dict(
            goal_diff=("features.encoder=dense", "model.kwargs.goal_diff=True"),
            float32=("features.encoder=dense", "features.dtype=float32"),
        )
    )
    return c
