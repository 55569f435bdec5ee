"""NeoNav: ResNet-50 + KL (equation 4).

The paper's full size (`base.py`: 64x64 views, GPU).
"""

from experiments.configs import base


def get_config():
    return base.get_config(variant="neonav")
