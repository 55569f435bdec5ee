"""The paper's central claims at CPU size: the plain network (ablation A), NeoNav (ResNet + KL,
= ablation B) and the improved model (CSP-ResNeSt + Sinkhorn, = ablation D), each from
`default.py` (what `make train` runs: scaled-down backbones and heads, 32x32 views, 64 envs,
image-goal episodes, DAgger 0.5, previous-action dropout, the start-distance curriculum and the
cosine decay, each compressed to the shorter run) at 1,500 steps (96,000 frames a run), three
seeds (one after another: faster than vmapped on a CPU), evaluated on the same 400 test-room
episodes within 100 steps and within 1000 (Table 4).

    python -m experiments.sweep --config experiments/configs/sweeps/cpu_claims.py \
        --workdir runs/cpu_claims/sweep

The end-to-end CPU claims of experiments/results/cpu_claims (made when `experiments.reproduce
run --cpu` trained this sweep and the end-to-end baselines; it now trains the frozen-feature
recipe, sweeps/frozen_claims.py). A small-scale test of the direction of the claims, not of
the paper's full-size numbers (sweeps/reproduce.py is the GPU version).
"""

import ml_collections

from experiments.configs import end_to_end
from experiments.configs.sweeps.common import over_seeds, variant_groups


def get_config() -> ml_collections.ConfigDict:
    c = over_seeds(end_to_end.get_config())
    c.base.total_steps = 1500  # half of make train's, so three models x two seeds fit
    c.base.optimizer.decay_steps = c.base.total_steps
    c.base.curriculum.steps = c.base.total_steps // 2  # as default.py: half the run
    c.base.eval_every = 0
    c.groups = variant_groups("ablation_a", "neonav", "improved")
    c.extra_eval_max_steps = (1000,)  # Table 4: the same episodes within 1000 steps
    # One run after another: on XLA CPU the three runs vmapped train at 0.59x and evaluate at
    # 0.24x the speed of the same runs made one by one (experiments/results/bench/sweep-cpu.json).
    c.run_by_run = True
    return c
