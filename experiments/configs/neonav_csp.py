"""NeoNav with CSP-ResNeSt-50 + KL.

Full size (GPU): 64x64 views, 2048-D features, 400-D latent; 256 envs x 20k steps =
5.12M frames, the paper's convergence budget.
"""

from experiments.configs import base


def get_config():
    c = base.get_config()
    c.model.variant = "neonav_csp"
    return c
