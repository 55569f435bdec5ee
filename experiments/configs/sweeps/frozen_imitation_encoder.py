"""Item (b) of the encoder comparison (docs/learning.md F2) on its own: the frozen-encoder
sweep's ``imitation`` group (a short end-to-end imitation phase, 600 steps of 64 envs, then
the backbone frozen), three seeds at the budget and episodes of sweeps/frozen_default.py, so
that its row sits beside that sweep's ``dense`` and ``random`` rows.

    python -m experiments.sweep --config experiments/configs/sweeps/frozen_imitation_encoder.py \\
        --workdir runs/frozen_imitation_encoder
    python -m experiments.summarise_frozen runs/frozen_imitation_encoder
"""

import ml_collections

from experiments.configs.sweeps import frozen_encoders
from experiments.configs.sweeps.common import only_group


def get_config() -> ml_collections.ConfigDict:
    return only_group(frozen_encoders.get_config(), "imitation")
