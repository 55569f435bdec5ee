"""Figure 8 at `make train`'s budget (issue 25): the ablations A (plain network), B (NeoNav),
C (NeoNav + split attention) and D (the improved model), each from `default.py` as it is
(3,000 steps, 192,000 frames a run), three seeds vmapped in one program per model, evaluated on
the same 400 held-out episodes within 100 steps. Does the paper's order A < B < D appear with
twice the CPU claims' frames?

    python -m experiments.sweep --config experiments/configs/sweeps/fig8_default.py \
        --workdir runs/fig8_default
    python -m experiments.reproduce --results runs/fig8_default --out runs/fig8_default/tables

About 4 x 3 x 6 min of training on a 2-core CPU (so it is not part of the CPU reproduction);
minutes on one GPU.
"""

import ml_collections

from experiments.configs import default


def get_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.base = default.get_config()
    c.base.eval_every = 1000  # Figure 8(b)'s curve: held-out SR at 1k, 2k and 3k steps
    c.axes = ml_collections.ConfigDict(dict(seed=[0, 1, 2]))
    c.combine = "product"
    c.groups = ml_collections.ConfigDict(
        dict(
            ablation_a=("model.variant=ablation_a",),
            neonav=("model.variant=neonav",),
            ablation_c=("model.variant=ablation_c",),
            improved=("model.variant=improved",),
        )
    )
    return c
