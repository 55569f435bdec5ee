"""`lstm_nav.py` on the frozen-feature path: default.py's encoder and feature tables, the
network's heads trained by A2C on 2,048,000 frames (`common.frozen`)."""

from experiments.configs.baselines import common, lstm_nav


def get_config():
    return common.frozen(lstm_nav.get_config())
