"""Tests and notebooks: a few scenes, 32x32 images, a tiny backbone; a run takes seconds."""

from experiments.configs import end_to_end


def get_config():
    c = end_to_end.get_config()
    # NeoNav (KL) compiles fastest; the improved variant has its own one-step tests.
    c.model.variant = "neonav"
    c.env.image_size = 32
    c.data.max_scenes_per_type = 2
    c.data.room_types = ("kitchen", "bathroom")
    c.model.backbone_kwargs = dict(width=8, stage_sizes=(1, 1, 1, 1), stem_width=8)
    c.model.kwargs = dict(
        generator="pixel",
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
    c.eval.episodes = 16
    c.eval.episodes_during_training = 8
    c.eval.max_steps = 20
    c.eval.train_episodes = 8
    c.optimizer.decay_steps = 0
    c.curriculum.start = 0
    return c
