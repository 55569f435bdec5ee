"""RW: uniform random actions over the seven, no training (`trainer = "none"`). Evaluated on
the same train- and test-room episodes as every other config."""

import ml_collections

from experiments.configs.baselines import common


def get_config():
    c = common.world_only("none")
    c.model = ml_collections.ConfigDict(dict(variant="random_walk"))
    return c
