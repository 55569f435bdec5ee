"""The paper's imitation models for the reproduction (Tables 1-4, Figures 8-12), on one GPU:
NeoNav (= ablation B), the improved model (= ablation D), ablation A (no generative part) and
ablation C (NeoNav + split attention), 3 seeds each vmapped in one program per model.

    python -m experiments.sweep --config experiments/configs/sweeps/reproduce.py \
        --workdir runs/repro/sweep

Full size (64x64 views, 2048-D features, 400-D latent), the paper's loss weights; 3 seeds x
128 envs x 5,000 steps = 640k frames per run (the paper trains to ~5M: raise
--config.base.total_steps if the budget allows). Evaluation during training every 1,000 steps
(Figure 10), final evaluation at 100 and 1000 steps (Tables 3 and 4). The baselines (RW,
TD-A3C, GLA3C, LSTM-Nav, HAUSR) are separate `experiments.train` runs under the same results
folder; `python -m experiments.reproduce --results runs/repro` reads them all.
"""

import ml_collections

from experiments.configs import base
from experiments.configs.sweeps.common import over_seeds, variant_groups


def get_config() -> ml_collections.ConfigDict:
    c = over_seeds(base.get_config())
    c.base.num_envs = 128
    c.base.total_steps = 5_000
    c.base.steps_per_chunk = 100
    c.base.checkpoint_every = 1_000
    c.base.eval_every = 1_000
    c.base.eval.episodes = 1000
    c.base.eval.episodes_during_training = 200
    c.groups = variant_groups("neonav", "improved", "ablation_a", "ablation_c")
    c.extra_eval_max_steps = (1000,)
    return c
