"""`make train`'s recipe at three seeds: the claims sweep's ablation C group (`default.py`'s
variant, NeoNav + split attention) alone, on the same 1,000 held-out and 200 training-room
episodes, without its 1000-step evaluation. One make train run is one draw: this tells a
typical result from a lucky or an unlucky one, and a change of the code that should only move
rounding from one that moves the mean.

    python -m experiments.sweep --config experiments/configs/sweeps/frozen_default_seeds.py \\
        --workdir runs/frozen_default_seeds
    python -m experiments.summarise_frozen runs/frozen_default_seeds
"""

import ml_collections

from experiments.configs.sweeps import frozen_claims
from experiments.configs.sweeps.common import only_group


def get_config() -> ml_collections.ConfigDict:
    c = only_group(frozen_claims.get_config(), "ablation_c")
    c.extra_eval_max_steps = ()
    return c
