"""`make train`'s recipe (`default.py`: the shipped encoder's features, the heads' 5,120,000
frames) at three seeds vmapped in one program, scored once on the test rooms (1,000 episodes)
and in the training rooms (200); and the same with the file's full 1,024-D features (the
projection dropped).

    python -m experiments.sweep --config experiments/configs/sweeps/shipped_seeds.py \\
        --workdir runs/shipped_seeds
    python -m experiments.summarise_frozen runs/shipped_seeds
"""

import ml_collections

from experiments.configs import default
from experiments.configs.sweeps.common import frozen_seeds


def get_config() -> ml_collections.ConfigDict:
    c = default.get_config()
    c.eval_every = 0
    c.checkpoint_every = c.total_steps // 2
    s = frozen_seeds(c)
    # pca256: default.py as it is; full: the same file's backbone alone, 1024-D features
    s.groups = ml_collections.ConfigDict(dict(pca256=(), full=("features.project_dim=0",)))
    return s
