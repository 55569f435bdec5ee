"""What the heads' width buys on make train's recipe: `default.py` as it is (its encoder,
5,120,000 frames, three seeds vmapped per group, the same 1,000 held-out and 200
training-room episodes), with heads half as wide: ``hidden128`` (hidden 128, classifier
128-64-32: 0.39x the heads' multiply-adds a frame). `default.py`'s own width (hidden 256,
classifier 256-128-64) is `frozen_default_seeds.py`'s group, on the same training code.
docs/learning.md F6 has the result.

    python -m experiments.sweep --config experiments/configs/sweeps/frozen_head_widths.py \\
        --workdir runs/frozen_head_widths
    python -m experiments.summarise_frozen runs/frozen_head_widths
"""

import ml_collections

from experiments.configs.sweeps import frozen_default_seeds


def _width(hidden: int) -> tuple[str, ...]:
    dims = (hidden, hidden // 2, hidden // 4)
    return (f"model.kwargs.hidden_dim={hidden}", f"model.kwargs.classifier_dims={dims}")


def get_config() -> ml_collections.ConfigDict:
    c = frozen_default_seeds.get_config()
    c.groups = ml_collections.ConfigDict(dict(hidden128=_width(128)))
    return c
