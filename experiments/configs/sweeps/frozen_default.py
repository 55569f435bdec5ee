"""The rows `default.py` rests on (docs/learning.md), in one sweep: three seeds each at the
budget of sweeps/frozen_encoders.py (10,000 steps of 256 envs, 2,560,000 frames a run), the
same 400 held-out and 200 training-room episodes per run.

- ``dense``: the default encoder recipe, constant DAgger 0.5 (the baseline row);
- ``goal_diff``: the classifier also sees f(x) - f(g) (sweeps/frozen_regularisers.py);
- ``random``: the backbone frozen at its initialisation (does the encoder matter?);
- ``dense_procedural``: 25 procedural rooms of each type beside the 80 iTHOR training rooms;
- ``teacher_then_half``, ``half_then_on_policy``: DAgger schedules
  (sweeps/dagger_schedules.py).

    python -m experiments.sweep --config experiments/configs/sweeps/frozen_default.py \\
        --workdir runs/frozen_default
    python -m experiments.summarise_frozen runs/frozen_default
"""

import ml_collections

from experiments.configs.sweeps import dagger_schedules, frozen_encoders, frozen_regularisers


def get_config() -> ml_collections.ConfigDict:
    c = frozen_encoders.get_config()
    groups = {
        name: cfg
        for sweep in (frozen_encoders, frozen_regularisers, dagger_schedules)
        for name, cfg in sweep.get_config().groups.items()
    }
    picked = "dense goal_diff random dense_procedural teacher_then_half half_then_on_policy"
    c.groups = ml_collections.ConfigDict({name: groups[name] for name in picked.split()})
    return c
