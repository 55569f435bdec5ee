"""HAUSR (Siriwardhana et al. 2018): state and target branches 2048 -> 512 -> 512, LSTM(512),
universal successor features psi(s, g) and a reward vector w(g) of 512, V = psi . w; psi
trained by TD on the state features phi(s) (unit norm: `HAUSR.normalize_phi`) and w by
regressing the reward on phi . w."""

from experiments.configs.baselines import common


def get_config():
    c = common.get_config("hausr", hidden_dim=512, lstm_dim=512, sf_dim=512, normalize_phi=True)
    c.rl.sf_coef = 1.0
    c.rl.reward_coef = 1.0
    return c
