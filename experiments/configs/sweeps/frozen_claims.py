"""The paper's imitation models on the frozen-feature path, for the CPU reproduction
(`python -m experiments.reproduce run --cpu`): ablation A (the plain network), NeoNav (ResNet +
KL, = ablation B), ablation C (NeoNav + split attention) and the improved model (CSP-ResNeSt +
Sinkhorn, = ablation D), each `default.py` as it is (its encoder recipe on the variant's own
backbone, make train's 5,120,000 frames), three seeds vmapped in one program per model (each
group's encoder made once), evaluated on the same 1,000 held-out episodes within 100 steps and
within 1000 (Table 4), and on 200 training-room episodes.

    python -m experiments.sweep --config experiments/configs/sweeps/frozen_claims.py \\
        --workdir runs/claims/sweep
"""

import ml_collections

from experiments.configs import default
from experiments.configs.sweeps.common import over_seeds, variant_groups


def get_config() -> ml_collections.ConfigDict:
    c = over_seeds(default.in_run_encoder(default.get_config()))
    c.base.eval.episodes = 1000  # = experiments.reproduce.stages.EVAL_EPISODES
    c.base.eval_every = 0
    c.run_by_run = False  # no convolution in the step: the three seeds vmapped, one scan
    c.train_rooms_episodes = 200
    c.extra_eval_max_steps = (1000,)
    c.groups = variant_groups("ablation_a", "neonav", "ablation_c", "improved")
    return c
