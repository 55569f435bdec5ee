"""`gpu_val.py`'s groups, trained on all 80 training rooms and scored once on the 40 test
rooms (1,000 episodes) and in the training rooms (200), three seeds vmapped per group. The
group `gpu_val.py` chose (`experiments/configs/gpu.py`) is the GPU recipe's result; the others
are printed beside it and chose nothing.

    python -m experiments.sweep --config experiments/configs/sweeps/gpu_test.py \\
        --workdir runs/gpu_test [--groups long]
    python -m experiments.summarise_frozen runs/gpu_test
"""

import ml_collections

from experiments.configs.sweeps import gpu_val


def get_config() -> ml_collections.ConfigDict:
    c = gpu_val.get_config()
    c.base.data.train_split = "train"
    c.base.data.test_split = "test"
    return c
