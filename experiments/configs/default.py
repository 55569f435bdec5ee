"""What `make train` runs: the improved model, CPU-sized, on the bundled iTHOR rooms.

A scaled-down CSP-ResNeSt backbone and heads (the structure of the paper's model at a width a
2-core CPU trains in minutes), the paper's split and 64x64 views.
"""

from experiments.configs import base


def get_config():
    c = base.get_config()
    c.model.variant = "improved"
    c.model.backbone_kwargs = dict(width=16, stage_sizes=(1, 1, 1, 1), stem_width=16)
    c.model.kwargs = dict(
        generator="pixel",
        latent_dim=64,
        hidden_dim=256,
        classifier_dims=(256, 128, 64),
        deconv_channels=(64, 32, 32, 16, 16),
    )
    c.loss.kwargs.num_samples = 8
    c.num_envs = 32
    c.total_steps = 2000
    c.steps_per_chunk = 50
    c.checkpoint_every = 250
    c.eval_every = 0
    c.eval.episodes = 200
    c.eval.max_steps = 100
    return c
