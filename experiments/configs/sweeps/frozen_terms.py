"""Which of the improved model's two changes costs it held-out SR on the frozen path: the
encoder (CSP-ResNeSt against ResNeSt) or the latent term (Sinkhorn against KL).

The claims sweep (`frozen_claims.py`) has ResNet + KL (NeoNav), ResNeSt + KL (ablation C) and
CSP-ResNeSt + Sinkhorn (improved); these three groups complete the comparison at its recipe
(`default.py` as it is, 5,120,000 frames, three seeds, the same 1,000 held-out and 200
training-room episodes):

- ``neonav_csp``: CSP-ResNeSt + KL (the improved model with the KL term of equation 4);
- ``neonav_resnest_sinkhorn``: ResNeSt + Sinkhorn (C with the term of equation 11);
- ``neonav_sinkhorn``: ResNet + Sinkhorn (NeoNav with the term of equation 11).

    python -m experiments.sweep --config experiments/configs/sweeps/frozen_terms.py \\
        --workdir runs/frozen_terms
"""

import ml_collections

from experiments.configs.sweeps import frozen_claims
from experiments.configs.sweeps.common import variant_groups


def get_config() -> ml_collections.ConfigDict:
    c = frozen_claims.get_config()
    c.groups = variant_groups("neonav_csp", "neonav_resnest_sinkhorn", "neonav_sinkhorn")
    return c
