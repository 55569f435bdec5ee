"""The GPU recipe's config is the sweep group its committed result was measured on."""

import json

from experiments.configs import gpu
from experiments.configs.sweeps import gpu_test
from neonav_jax.train.sweeps.config import expand_runs

# Keys that schedule a run's side work, not what it learns.
SCHEDULE = ("eval_every", "checkpoint_every", "seed")


def _learning(c) -> dict:
    d = json.loads(json.dumps(c.to_dict() if hasattr(c, "to_dict") else c))  # tuples as lists
    d["features"].pop("encoder_seed", None)  # the sweep's record of the seed its encoder used
    return {k: v for k, v in d.items() if k not in SCHEDULE}


def test_gpu_is_gpu_tests_chosen_group():
    run = json.loads(expand_runs(gpu_test.get_config(), "proc100_long")[0].options.source)
    assert _learning(gpu.get_config()) == _learning(run)


def test_gpu_differs_from_default_where_the_docstring_says():
    from experiments.configs import default

    g, d = gpu.get_config(), default.get_config()
    assert g.data.procedural_per_type == 100 and d.data.procedural_per_type == 0
    assert g.total_steps * g.num_envs == 4 * d.total_steps * d.num_envs
    assert g.optimizer.decay_steps == g.total_steps
