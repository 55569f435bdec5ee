"""LSTM-Nav: an LSTM(512) actor-critic over the observation's and the target's 512-D
embeddings and the previous action."""

from experiments.configs.baselines import common


def get_config():
    return common.get_config("lstm_nav", hidden_dim=512, lstm_dim=512)
