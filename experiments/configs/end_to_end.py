"""The end-to-end path: the improved model with its backbone trained on pixels, CPU-sized.

What `make train` ran before the frozen-feature recipe (`default.py`), and the GPU path: every
frame runs the backbone forward and backward with the heads. The paper's structure (the NeoNav
CVAE with a CSP-ResNeSt backbone, the pixel generator and
the Sinkhorn term at the paper's weights) at the width a 2-core CPU trains in about ten
minutes, the paper's split (80 training rooms, 40 held-out test rooms), 32x32 views (the GPU
configs use 64x64), every training view looked up in the view table (rendered once, 224 MiB).
The training recipe (docs/learning.md has the experiments behind each
choice): image-goal episodes (the goal is the displayed pose), 64 envs, DAgger, the previous
action dropped half the time, a start-distance curriculum and a cosine learning-rate decay.
"""

from experiments.configs import base


def get_config():
    c = base.cpu_improved()
    c.model.kwargs = dict(
        generator="pixel",
        latent_dim=64,
        hidden_dim=256,
        classifier_dims=(256, 128, 64),
        deconv_channels=(64, 32, 32, 16, 16),
        classifier_goal=False,  # the paper's classifier inputs (True: the goal embedding too)
    )
    c.num_envs = 64
    c.total_steps = 3000  # 192,000 frames; about 6 min of training on 2 idle cores
    c.optimizer.decay_steps = c.total_steps
    c.curriculum.steps = 1500
    c.steps_per_chunk = 50
    c.checkpoint_every = 500
    c.eval_every = 1000
    c.eval.episodes_during_training = 100
    return c
