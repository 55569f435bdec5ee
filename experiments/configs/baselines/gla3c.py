"""GLA3C: the gated-LSTM A3C of House3D (Wu et al. 2018); the target gates the observation's
512-D embedding and the LSTM(256) output."""

from experiments.configs.baselines import common


def get_config():
    return common.get_config("gla3c", hidden_dim=512, lstm_dim=256)
