"""What `make train` runs: the improved model, CPU-sized, on the bundled iTHOR rooms.

A scaled-down CSP-ResNeSt backbone and heads (the structure of the paper's model at a width a
2-core CPU trains in minutes), the paper's split (80 training rooms, 40 test rooms), 32x32
views (a quarter of the rays and pixels of the paper's 64x64; the GPU configs use 64x64).
"""

from experiments.configs import base


def get_config():
    c = base.get_config()
    c.model.variant = "improved"
    c.env.image_size = 32
    c.model.backbone_kwargs = dict(width=16, stage_sizes=(1, 1, 1, 1), stem_width=16)
    c.model.kwargs = dict(
        generator="pixel",
        latent_dim=64,
        hidden_dim=256,
        classifier_dims=(256, 128, 64),
        deconv_channels=(64, 32, 32, 16, 16),
    )
    c.loss.kwargs.num_samples = 8
    c.optimizer.learning_rate = 1e-3
    # On-policy imitation (DAgger-style, as Enhanced-NeoNav): half the envs follow the learner,
    # so it sees, and gets expert labels for, the states its own mistakes lead to.
    c.dagger_prob = 0.5
    c.num_envs = 16
    c.total_steps = 3000  # about 9 min on 2 idle cores (1000 beat the random walk less clearly)
    c.steps_per_chunk = 50
    c.checkpoint_every = 250
    c.eval_every = 0
    c.eval.episodes = 400
    c.eval.max_steps = 100
    return c
