"""Tests and notebooks: a few scenes, 32x32 images, a tiny backbone; a run takes seconds."""

from experiments.configs import end_to_end


def get_config():
    c = end_to_end.get_config()
    # NeoNav (KL) compiles fastest; the improved variant has its own one-step tests.
    c.model.variant = "neonav"  # 32x32 views and the width-8 backbone of end_to_end.py ...
    # ... with two stages, not four: a smaller training step to trace, lower and compile
    # (9,059 -> 7,792 lines of StableHLO), and nearly every test that trains end to end, or
    # evaluates, compiles it or its policy.
    c.model.backbone_kwargs.stage_sizes = (1, 1)
    c.data.max_scenes_per_type = 2
    c.data.room_types = ("kitchen", "bathroom")
    # Narrower heads than end_to_end.py's (its pixel generator), the goal embedding in the
    # classifier.
    c.model.kwargs.update(
        latent_dim=16,
        hidden_dim=32,
        classifier_dims=(32, 32, 16),
        deconv_channels=(32, 16, 16, 8, 8),
        classifier_goal=True,
    )
    c.loss.kwargs.num_samples = 4
    c.num_envs = 8
    c.total_steps = 20
    c.steps_per_chunk = 5
    c.checkpoint_every = 10
    c.eval_every = 0
    c.tensorboard = False
    c.eval.update(episodes=16, episodes_during_training=8, max_steps=20, train_episodes=8)
    c.optimizer.decay_steps = 0
    c.curriculum.start = 0
    return c
