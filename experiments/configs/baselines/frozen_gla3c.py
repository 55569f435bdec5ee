"""`gla3c.py` on the frozen-feature path: default.py's encoder and feature tables, the
network's heads trained by A2C on 2,048,000 frames (`common.frozen`)."""

from experiments.configs.baselines import common, gla3c


def get_config():
    return common.frozen(gla3c.get_config())
