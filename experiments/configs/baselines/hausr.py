"""HAUSR (Siriwardhana et al. 2018): state and target branches 2048 -> 512 -> 512, LSTM(512),
universal successor features psi(s, g) and a reward vector w(g) of 512, V = psi . w; psi
trained by TD on the state features phi(s) (unit norm: `HAUSR.normalize_phi`).

The losses as the authors' code weighs them: the successor-feature TD loss at 5e-4 beside the
value loss, and w trained by the value loss alone (no reward regression). With the +10
success regressed on phi . w at weight 1 and the TD loss at 1 (reward_coef=1, sf_coef=1) its
episodes swung between never stopping and stopping at once at every seed; their code also
clips the reward to [-1, 1] (`rl.reward_clip=1.0`), which here taught it to stop at once
(docs/baselines.md).
"""

from experiments.configs.baselines import common


def get_config():
    c = common.get_config("hausr", hidden_dim=512, lstm_dim=512, sf_dim=512, normalize_phi=True)
    c.rl.sf_coef = 5e-4
    c.rl.reward_coef = 0.0
    return c
