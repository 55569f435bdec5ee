"""Seeds x loss weights on one GPU: the improved model (CSP-ResNeSt-50 + Sinkhorn), 3 seeds x
3 alphas x 2 betas = 18 runs of 32 envs each in ONE compiled program (for the KL model, add a
group: groups.neonav = ("model.variant='neonav'",)).

    python -m experiments.sweep --config experiments/configs/sweeps/seeds_weights.py \
        --workdir runs/sweep_seeds_weights

Full-size model, 64x64 views; 2,000 steps x 32 envs = 64k frames per run (a sensitivity
study, not a convergence run). Shrink with --config.base.total_steps=... if time is short.
"""

import ml_collections

from experiments.configs import improved


def get_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.base = improved.get_config()
    budget = dict(num_envs=32, total_steps=2_000, steps_per_chunk=100, checkpoint_every=500)
    c.base.update(budget, eval_every=0)
    c.base.eval.episodes = 500
    c.axes = ml_collections.ConfigDict(
        dict(seed=[0, 1, 2], alpha=[0.001, 0.01, 0.1], beta=[0.0001, 0.001])
    )
    c.combine = "product"
    c.groups = ml_collections.ConfigDict(dict(improved=()))
    c.extra_eval_max_steps = ()
    return c
