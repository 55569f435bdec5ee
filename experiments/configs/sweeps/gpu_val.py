"""Which heads' recipe for a GPU, chosen on the validation rooms: the shipped encoder's
features (`default.py`), the heads trained on the "fit" rooms (the first 16 of each type's 20
training rooms) and scored on the "val" rooms (the other 4: 1,000 episodes), three seeds
vmapped per group, the test rooms untouched.

The shipped encoder was made from all 80 training rooms' views (depth and semantic targets,
no navigation), the val rooms' among them: the groups share that, so it shifts every row alike.

- ``base``: `default.py` as it is, 5,120,000 frames (512 envs x 10,000 steps);
- ``long``: four times the frames (40,000 steps, 20,480,000 frames), the schedules stretched;
- ``proc25_long``: ``long`` with 25 procedural rooms of each type for the heads too (100 rooms
  beside the 64 fit rooms: the features of their views from the same encoder);
- ``proc100_long``: the same with 100 of each type (400 rooms).

`gpu_test.py` is the same groups trained on all 80 training rooms and scored on the test rooms;
`experiments/configs/gpu.py` is the group chosen here (the highest mean val SR).

    python -m experiments.sweep --config experiments/configs/sweeps/gpu_val.py \\
        --workdir runs/gpu_val [--groups base,long]
    python -m experiments.summarise_frozen runs/gpu_val
"""

import ml_collections

from experiments.configs import default
from experiments.configs.sweeps.common import frozen_seeds, on_validation

LONG_STEPS = 40_000
LONG = (
    f"total_steps={LONG_STEPS}",
    f"optimizer.decay_steps={LONG_STEPS}",
    f"curriculum.steps={LONG_STEPS // 2}",
    f"checkpoint_every={LONG_STEPS // 2}",
)
GROUPS = dict(
    base=(),
    long=LONG,
    proc25_long=(*LONG, "data.procedural_per_type=25"),
    proc100_long=(*LONG, "data.procedural_per_type=100"),
)


def get_config() -> ml_collections.ConfigDict:
    c = frozen_seeds(on_validation(default.get_config()))
    c.groups = ml_collections.ConfigDict(GROUPS)
    return c
