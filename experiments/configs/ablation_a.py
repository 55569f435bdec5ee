"""Fig. 8 A: plain navigation network, no generative part.

The paper's full size (`base.py`: 64x64 views, GPU).
"""

from experiments.configs import base


def get_config():
    return base.get_config(variant="ablation_a")
