"""What the baseline configs share: the main job's base (world, data, evaluation, logging) with
the imitation-only keys removed, an actor-critic model over a ResNet-50, and the `rl` group.

GPU-sized: the paper's 64x64 views and full ResNet-50; the budget is `BUDGET_FRAMES`
env frames (frames = total_steps * num_envs * rl.rollout_length). `TINY` shrinks any of them
to a CPU smoke run from the command line:

    python -m experiments.train --config experiments/configs/baselines/lstm_nav.py \
        --workdir runs/lstm_nav_tiny $(python -m experiments.configs.baselines.common lstm_nav)
"""

import ml_collections

from experiments.configs import base

BUDGET_FRAMES = 2_048_000  # per learned baseline on one GPU

#: Overrides for a CPU smoke run (tests use them, through `tiny`): 32x32 views, 4 scenes, a
#: tiny backbone and heads, 4 updates of 8 envs, 8 evaluation episodes of at most 20 steps.
TINY = (
    "env.image_size=32",
    "env_params.max_steps=20",
    "data.max_scenes_per_type=2",
    "data.room_types=('kitchen','bathroom')",
    "model.backbone_kwargs.width=8",
    "model.backbone_kwargs.stage_sizes=(1,1,1,1)",
    "model.backbone_kwargs.stem_width=8",
    "model.kwargs.hidden_dim=16",
    "model.kwargs.lstm_dim=16",
    "model.kwargs.sf_dim=16",
    "num_envs=8",
    "rl.rollout_length=4",
    "total_steps=4",
    "steps_per_chunk=2",
    "checkpoint_every=2",
    "eval_every=0",
    "tensorboard=False",
    "eval.episodes=8",
    "eval.train_episodes=8",
    "eval.episodes_during_training=8",
    "eval.max_steps=20",
)


#: Overrides for the CPU-size comparison (experiments/results/cpu_claims): the sizes of
#: `default.py` (32x32 views, width-8 backbone, 256-wide heads; 16 envs, so that A2C gets 300
#: updates) and the frame budget of the CPU claims sweep, `CPU_FRAMES` (total_steps is set from
#: it and the rollout length); evaluation as default.py's.
CPU_FRAMES = 96_000
CPU = (
    "env.image_size=32",
    "model.backbone_kwargs.width=8",
    "model.backbone_kwargs.stage_sizes=(1,1,1,1)",
    "model.backbone_kwargs.stem_width=8",
    "model.kwargs.hidden_dim=256",
    "model.kwargs.lstm_dim=256",
    "model.kwargs.sf_dim=64",
    "optimizer.learning_rate=1e-3",
    "num_envs=16",
    "steps_per_chunk=10",
    "log_every=10",
    "checkpoint_every=50",
    "tensorboard=False",
    "eval.episodes=400",
    "eval.train_episodes=400",
    "eval.max_steps=100",
    # The imitation learner's start-distance curriculum (default.py): episodes start within 3
    # actions of the goal, where a random policy still finds it, and the bound grows to 30
    # over the first half of the updates (`cpu` sets the steps), then the full task.
    "curriculum.start=3",
    "curriculum.final=30",
    # The paper's reward: rl.failed_stop_penalty and rl.progress_reward stay 0. Tried at this
    # size (docs/baselines.md): a failed-Stop penalty of 1 or 10 and geodesic shaping 0.1 with
    # penalties 1 and 3; each TD-A3C run still stopped at once or never stopped.
)


def cpu(config: ml_collections.ConfigDict) -> list[str]:
    """The `CPU` overrides whose keys `config` has; for a learned baseline also total_steps
    for `CPU_FRAMES` frames and the curriculum over the first half of them."""
    over = [o for o in CPU if _has(config, o)]
    if "rl" not in config:  # the random walk: no training
        return [o for o in over if not o.startswith("curriculum.")]
    steps = CPU_FRAMES // (16 * config.rl.rollout_length)
    steps -= steps % 10  # a multiple of steps_per_chunk
    return over + [f"total_steps={steps}", f"curriculum.steps={steps // 2}"]


#: The variant whose backbone the frozen baselines' encoder is (`frozen`).
BASELINE_ENCODER_VARIANT = "improved"

#: The frozen-feature recipe's frame budget per learned baseline (CPU; `frozen`).
FROZEN_FRAMES = 2_048_000


def frozen(config: ml_collections.ConfigDict, frames: int = FROZEN_FRAMES):
    """`config` (a learned baseline) on the imitation learners' frozen-feature path: the
    encoder of `default.py`'s recipe on the improved model's backbone (its width, views,
    rooms, dense pretraining and seed: the claims sweep's improved group's feature tables,
    from the render cache), the network's heads over the looked-up features, 256 envs for
    `frames` frames, default.py's evaluation, the curriculum from 3 to 30 actions over the
    first half of the updates, and the paper's reward. TD-A3C's authors trained the same
    way, on stored ResNet-50 features.
    """
    from experiments.configs import default  # a config module, not a package dependency

    d = default.in_run_encoder(default.get_config())
    c = frozen_world(config)
    c.features = d.features
    # The improved model's encoder (CSP-ResNeSt), whatever variant make train runs: the paper
    # compares the baselines with it (Tables 1-4), and their runs stay one world.
    c.features.backbone = _variant_backbone(BASELINE_ENCODER_VARIANT)
    # Their encoder's seed too, whatever the baseline's own: the reproduction's seeds of a
    # baseline vary its heads and draws on one feature table, as a sweep group's seeds do.
    c.features.encoder_seed = d.seed
    c.model.backbone_kwargs = d.model.backbone_kwargs
    c.num_envs = 256
    c.total_steps = frames // (c.num_envs * c.rl.rollout_length)
    c.steps_per_chunk = 20 if c.total_steps % 20 == 0 else 10
    c.total_steps -= c.total_steps % c.steps_per_chunk
    c.log_every = c.steps_per_chunk
    c.checkpoint_every = 10 * c.steps_per_chunk
    c.eval_every = c.total_steps // 4 - (c.total_steps // 4) % c.steps_per_chunk  # whole chunks
    c.curriculum.start = 3
    c.curriculum.final = 30
    c.curriculum.steps = c.total_steps // 2
    c.optimizer.learning_rate = 1e-3  # heads only, as default.py's
    return c


#: The shaped recipe's frames per learned baseline (`shaped`): the imitation learners' budget
#: (default.py: 512 envs x 10,000 steps), so that both kinds of learner see as many frames.
MATCHED_FRAMES = 5_120_000
#: The shaped recipe's reward shaping (`rl.progress_reward`): per action of progress along the
#: geodesic to the goal, minus as much per action away.
SHAPING = 0.1


def shaped(config: ml_collections.ConfigDict, frames: int = MATCHED_FRAMES):
    """`frozen(config, frames)` with the geodesic progress shaping `SHAPING`: potential-based,
    so the best policy stays the paper's (the env's reward, the returns it reports and every
    evaluation are unchanged). The reproduction's `--shaped` baselines: at 2,048,000 frames
    on the paper's reward TD-A3C and HAUSR stay under 20 % SR in the training rooms
    (docs/baselines.md)."""
    c = frozen(config, frames)
    c.rl.progress_reward = SHAPING
    return c


def frozen_world(config: ml_collections.ConfigDict) -> ml_collections.ConfigDict:
    """`config` on `default.py`'s world and evaluation (its views, rooms, episodes and
    view table): what the random walk needs to be evaluated beside the frozen learners."""
    from experiments.configs import default

    d = default.get_config()
    config.env = d.env
    config.data = d.data
    config.eval = d.eval
    config.view_table = d.view_table
    return config


def _variant_backbone(variant: str) -> str:
    from neonav_jax.models import VARIANTS

    return VARIANTS[variant].backbone


def _has(config: ml_collections.ConfigDict, override: str) -> bool:
    node = config
    for part in override.split("=")[0].split("."):
        if not isinstance(node, ml_collections.ConfigDict) or part not in node:
            return False
        node = node[part]
    return True


def tiny(config: ml_collections.ConfigDict) -> list[str]:
    """The `TINY` overrides whose keys `config` has (TD-A3C has no LSTM, RW no model)."""
    return [o for o in TINY if _has(config, o)]


def world_only(trainer: str) -> ml_collections.ConfigDict:
    """The base config without the imitation keys (loss, DAgger)."""
    c = base.get_config()
    c.trainer = trainer
    del c["loss"]
    del c["dagger_prob"]
    del c["dagger_schedule"]
    c.eval.train_episodes = 500  # episodes on the train rooms in the final evaluation
    return c


def get_config(variant: str, rollout_length: int = 20, **model_kwargs):
    """An A2C baseline `variant` (neonav_jax.models.baselines.BASELINES) with its kwargs."""
    c = world_only("rl")
    c.model = ml_collections.ConfigDict()
    c.model.variant = variant
    c.model.backbone = "resnet50"  # neonav_jax.models.backbones.get_backbone name
    # Full ResNet-50; the keys are spelled out so that TINY can override them.
    c.model.backbone_kwargs = ml_collections.ConfigDict(
        dict(width=64, stage_sizes=(3, 4, 6, 3), stem_width=64)
    )
    c.model.kwargs = ml_collections.ConfigDict(model_kwargs)

    # A3C used RMSProp 7e-4; Adam at 3e-4 (base's) is steadier for a backbone trained from
    # scratch. Gradients clipped at 0.5; no `decay_steps` key (a constant learning rate).
    c.optimizer = ml_collections.ConfigDict(
        {k: v for k, v in c.optimizer.items() if k != "decay_steps"}
    )
    c.optimizer.grad_clip = 0.5
    c.rl = ml_collections.ConfigDict()
    c.rl.algorithm = "a2c"  # a2c | ppo
    c.rl.rollout_length = rollout_length  # env steps per env per update (A3C's t_max)
    c.rl.gamma = 0.99
    c.rl.gae_lambda = 0.95  # 1.0: plain n-step returns, as A3C
    c.rl.ent_coef = 0.01  # Zhu et al.'s entropy weight
    c.rl.vf_coef = 0.5
    c.rl.clip_eps = 0.2  # PPO only: ratio and value clipping
    c.rl.num_epochs = 4  # PPO only
    c.rl.num_minibatches = 4  # PPO only (splits the env axis)
    c.rl.bootstrap_truncated = True  # episode-limit cuts bootstrap from V(final obs)
    # Subtracted from the learner's reward for a Stop away from the goal (the env's reward and
    # the reported returns keep theirs). 0: the paper's reward, where a failed Stop costs one
    # step and a policy that rarely finds the goal learns to stop at once.
    c.rl.failed_stop_penalty = 0.0
    # Added to the learner's reward per action of progress along the geodesic to the goal
    # (potential-based shaping: the best policy stays the same). 0: the paper's reward.
    c.rl.progress_reward = 0.0
    # The learner's reward (after the two terms above) clipped to [-C, C]; 0: off, the paper's.
    c.rl.reward_clip = 0.0
    # HAUSR only (0 elsewhere): successor-feature TD loss on psi and reward regression
    # r = phi . w, beside the value loss on V = psi . w.
    c.rl.sf_coef = 0.0
    c.rl.reward_coef = 0.0

    c.num_envs = 256
    c.total_steps = BUDGET_FRAMES // (c.num_envs * rollout_length)  # updates
    c.steps_per_chunk = 20  # updates per jitted call
    c.log_every = 20
    c.checkpoint_every = 100
    c.eval_every = 0
    return c


if __name__ == "__main__":  # print one baseline's tiny (or --cpu) overrides as flags
    import importlib
    import sys

    args = [a for a in sys.argv[1:] if a != "--cpu"]
    name = args[0] if args else "lstm_nav"
    cfg = importlib.import_module(f"experiments.configs.baselines.{name}").get_config()
    overrides = cpu(cfg) if "--cpu" in sys.argv else tiny(cfg)
    print(" ".join(f"--config.{o}" for o in overrides))
