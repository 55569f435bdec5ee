"""make train's frames in half the optimizer steps: `default.py`'s recipe (its encoder,
5,120,000 frames, three seeds vmapped per group, the same 1,000 held-out and 200
training-room episodes) with 512 envs a step for 10,000 steps instead of 256 for 20,000 (the
learning-rate decay and the curriculum over the same share of the run). It kept the SR
(docs/learning.md F7), and `default.py` runs this batch since c7af59a: the overrides pin it
should the default move again. 256 x 20,000 is `frozen_default_seeds.py` before c7af59a.

    python -m experiments.sweep --config experiments/configs/sweeps/frozen_batch.py \\
        --workdir runs/frozen_batch
    python -m experiments.summarise_frozen runs/frozen_batch
"""

import ml_collections

from experiments.configs.sweeps import frozen_default_seeds


def get_config() -> ml_collections.ConfigDict:
    c = frozen_default_seeds.get_config()
    c.groups = ml_collections.ConfigDict(
        dict(
            envs512=(
                "num_envs=512",
                "total_steps=10000",
                "optimizer.decay_steps=10000",
                "curriculum.steps=5000",
            )
        )
    )
    return c
