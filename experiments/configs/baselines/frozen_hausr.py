"""`hausr.py` on the frozen-feature path: default.py's encoder and feature tables, the
network's heads trained by A2C on 2,048,000 frames (`common.frozen`)."""

from experiments.configs.baselines import common, hausr


def get_config():
    return common.frozen(hausr.get_config())
