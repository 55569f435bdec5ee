"""Which teacher-forcing schedule helps the held-out rooms (docs/learning.md): the learner's
share of the driving (`dagger_prob`, `dagger_schedule`) on the frozen-feature default, three
seeds each, at the budget of sweeps/frozen_encoders.py (10,000 steps, 2,560,000 frames a run;
its ``dense`` group is the constant 0.5 row):

- ``teacher_then_half``: the expert drives every env for the first 2,000 steps, then the
  learner's share grows linearly to 0.5 by step 5,000 (AllenAct's imitation recipes hold
  the teacher, then anneal it);
- ``half_then_on_policy``: 0.5 for the first 5,000 steps (the curriculum's ramp), then
  linearly to 0.9 by the end (towards on-policy training, as Enhanced-NeoNav).

    python -m experiments.sweep --config experiments/configs/sweeps/dagger_schedules.py \\
        --workdir runs/dagger_schedules
"""

import ml_collections

from experiments.configs.sweeps import frozen_encoders


def get_config() -> ml_collections.ConfigDict:
    c = frozen_encoders.get_config()
    c.groups = ml_collections.ConfigDict(
        dict(
            teacher_then_half=(
                "features.encoder=dense",
                "dagger_prob=0.0",
                "dagger_schedule.hold=2000",
                "dagger_schedule.steps=3000",
                "dagger_schedule.end=0.5",
            ),
            half_then_on_policy=(
                "features.encoder=dense",
                "dagger_schedule.hold=5000",
                "dagger_schedule.steps=5000",
                "dagger_schedule.end=0.9",
            ),
        )
    )
    return c
