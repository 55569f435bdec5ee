"""TD-A3C (Zhu et al. 2017): siamese 512 layers over the features of the last 4 views (stacked)
and of the target, fusion 512, scene-specific 512 layers with policy and value heads (one head
per room type), t_max 5."""

from experiments.configs.baselines import common


def get_config():
    return common.get_config("td_a3c", rollout_length=5, hidden_dim=512, num_heads=4, history=4)
