"""Tests: two runs of the tiny frozen-feature config (seeds 0 and 1, two alphas, two learning
rates, zipped) trained together in one vmapped program; 10 steps, 8 evaluation episodes of at
most 10 steps."""

import ml_collections

from experiments.configs import tiny_frozen


def get_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.base = tiny_frozen.get_config()  # the run config every run starts from
    c.base.total_steps = 10
    c.base.steps_per_chunk = 5
    c.base.checkpoint_every = 5
    c.base.eval.episodes = 8
    c.base.eval.max_steps = 10
    # Vmapped axes (neonav_jax.train.sweeps.config.NUMERIC_AXES): seed, alpha, beta, gamma, epsilon,
    # learning_rate. "product": every combination; "zip": the i-th values together.
    c.axes = ml_collections.ConfigDict(
        dict(seed=[0, 1], alpha=[0.01, 0.1], learning_rate=[3e-4, 1e-3])
    )
    c.combine = "zip"
    # Structural variants, one compiled program each: name -> run-config overrides.
    c.groups = ml_collections.ConfigDict(dict(neonav=()))
    c.extra_eval_max_steps = ()  # more step budgets for the final evaluation (Table 4: 1000)
    # True: each group's runs one after another (the same runs; faster on a CPU, where the
    # vmapped convolutions are slow: experiments/results/bench/sweep-cpu.json).
    c.run_by_run = False
    return c
