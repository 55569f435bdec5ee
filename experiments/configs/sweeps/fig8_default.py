"""Figure 8 at `make train`'s budget: the ablations A (plain network), B (NeoNav),
C (NeoNav + split attention) and D (the improved model), each from `default.py` as it is
(3,000 steps, 192,000 frames a run), three seeds per model, evaluated on
the same 400 held-out episodes within 100 steps. Does the paper's order A < B < D appear with
twice the CPU claims' frames?

    python -m experiments.sweep --config experiments/configs/sweeps/fig8_default.py \
        --workdir runs/fig8_default
    python -m experiments.reproduce --results runs/fig8_default --out runs/fig8_default/tables

About 12 runs x 5 min on a 2-core CPU (so it is not part of the CPU reproduction); minutes on
one GPU (`SWEEP=fig8_default bash scripts/device_run.sh sweep pack`).
"""

import ml_collections

from experiments.configs import end_to_end
from experiments.configs.sweeps.common import over_seeds, variant_groups


def get_config() -> ml_collections.ConfigDict:
    c = over_seeds(end_to_end.get_config())
    c.base.eval_every = 1000  # Figure 8(b)'s curve: held-out SR at 1k, 2k and 3k steps
    # One run after another, as cpu_claims.py (faster on a CPU); on a GPU pass
    # --config.run_by_run=False --config.base.chunk_loop=scan (vmapped, one scan per chunk).
    c.run_by_run = True
    c.groups = variant_groups("ablation_a", "neonav", "ablation_c", "improved")
    return c
