"""`frozen_td_a3c.py` with the shaping that makes TD-A3C clear 20 % SR in the training rooms:
+0.1 per action of progress along the geodesic, -0.1 per action away (`rl.progress_reward`,
potential-based: the best policy stays the same; the env's reward and every evaluation keep the
paper's), and 2,560,000 frames (2,000 updates of 256 envs x 5 steps) instead of 2,048,000.
Three seeds: 24.0 ± 4.8 % in the training rooms, 17.9 ± 1.8 % held-out (docs/baselines.md).

    python -m experiments.train --config experiments/configs/baselines/frozen_td_a3c_shaped.py \\
        --workdir runs/td_a3c_shaped --config.eval.episodes=1000
"""

from experiments.configs.baselines import common, td_a3c

SHAPED_FRAMES = 2_560_000


def get_config():
    return common.shaped(td_a3c.get_config(), frames=SHAPED_FRAMES)
