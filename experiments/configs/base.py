"""The full spec of an imitation run; every other config calls this and overrides a few keys.

GPU-sized by default (the paper's 64x64 inputs, 2048-D features, 400-D latent, full
backbones; 256 envs x 20k steps = 5.12M frames, the paper's convergence budget). The paper's
models are this spec with their variant (`neonav.py`, `improved.py`, ...); `default.py` and
`tiny.py` shrink it for CPUs.
"""

import ml_collections


def get_config(variant: str = "neonav") -> ml_collections.ConfigDict:
    """The spec of `variant` (a key of `neonav_jax.models.VARIANTS`)."""
    c = ml_collections.ConfigDict()
    c.trainer = "imitation"  # imitation (NeoNav models) | rl (baselines) | none (random walk)
    c.seed = 0

    # World (neonav_jax.env.EnvConfig fields).
    c.env = ml_collections.ConfigDict()
    c.env.renderer = "fused"  # fused (pure-JAX ray-box kernel) | mjx (mujoco.mjx.ray)
    c.env.image_size = 64  # pixels, square; the paper's 64x64
    c.env.n_headings = 4  # 90 degree turns (8: 45 degrees)
    c.env.goal_mode = "pose"  # pose: stop at the displayed goal pose | object: at any of them
    c.env.success_distance = 0.5  # metres from a goal pose where Stop succeeds (NeoNav ~0.5)
    c.env.heading_tolerance_deg = 90.0
    c.env.success_on_arrival = False  # True: success on reaching the goal, no Stop needed
    # Numeric world parameters (neonav_jax.env.EnvParams fields; vmappable).
    c.env_params = ml_collections.ConfigDict()
    c.env_params.max_steps = 100  # episode limit while training
    c.env_params.min_start_distance = 1  # expert steps from start to goal, at least
    c.env_params.max_start_distance = 1_000_000

    # Scenes: the paper's split, first 20 of each room type train, last 10 test.
    c.data = ml_collections.ConfigDict()
    c.data.train_split = "train"
    c.data.test_split = "test"
    c.data.room_types = ()  # () = all four
    c.data.max_scenes_per_type = 0  # 0 = all scenes of the split
    c.data.procedural_per_type = 0  # extra procedural training rooms per room type (JAX-drawn)

    # Model (neonav_jax.models.build_model(variant, **kwargs)).
    c.model = ml_collections.ConfigDict()
    c.model.variant = variant
    c.model.backbone_kwargs = ml_collections.ConfigDict()  # e.g. width, stage_sizes (tiny nets)
    c.model.kwargs = ml_collections.ConfigDict(
        dict(generator="pixel", latent_dim=400, hidden_dim=1024)
    )

    # Loss (neonav_jax.losses): equation (4) weights; epsilon (absolute, squared-Euclidean latent
    # cost) for the Sinkhorn variant: the paper gives none; 10 converges in ~36 iterations.
    c.loss = ml_collections.ConfigDict()
    c.loss.weights = ml_collections.ConfigDict(
        dict(alpha=0.01, beta=0.0001, gamma=1.0, epsilon=10.0)
    )
    c.loss.kwargs = ml_collections.ConfigDict(dict(num_samples=16, ce="soft"))

    # Optimisation. NeoNav's public code: SGD lr 1e-5 momentum 0.9 batch 64; we default to Adam,
    # which trains the from-scratch backbones far faster at these budgets (see README).
    c.optimizer = ml_collections.ConfigDict(
        dict(
            name="adam",
            learning_rate=3e-4,
            momentum=0.9,
            weight_decay=0.0,
            grad_clip=1.0,
            warmup_steps=0,
            decay_steps=0,  # > 0: cosine decay of the learning rate to 5 % at this step
        )
    )
    c.num_envs = 256  # B: envs stepped together; one env step of B envs = one minibatch
    c.total_steps = 20_000  # optimizer steps; frames = total_steps * num_envs
    c.steps_per_chunk = 100  # scan length of one jitted call
    # New episodes' starts drawn for the finished envs only, this many per pass (the same
    # draws as for all B; 7-20 % of 256 envs finish a step): 0 draws all B every step.
    c.reset_block = 32
    # The learner drives half the envs (labels stay the expert's): on CPU (default.py) pure
    # expert driving gave 0% greedy SR, DAgger 0.5 beat the random walk (README).
    c.dagger_prob = 0.5
    # steps > 0: the learner's share held at dagger_prob for `hold` steps, then linearly to
    # `end` over `steps` steps (a teacher-forcing schedule); steps = 0: constant dagger_prob.
    c.dagger_schedule = ml_collections.ConfigDict(dict(hold=0, steps=0, end=0.5))
    # Learner's previous-action input replaced by "none" with this probability while training
    # (0 = the paper's classifier input as is).
    c.prev_action_dropout = 0.0
    # host: a Python loop over one jitted step; scan: one lax.scan per chunk (same numbers;
    # XLA CPU runs conv gradients inside a scan several times slower, docs/performance.md).
    c.chunk_loop = "host"
    # Training starts: at most `start` expert actions from the goal at step 0, growing linearly
    # to `final` at step `steps`, then env_params' bounds (start = 0: off). Evaluation unchanged.
    c.curriculum = ml_collections.ConfigDict(dict(start=0, final=0, steps=0))
    c.precision = "float32"  # float32 | bfloat16 (compute; params stay float32)
    # Every (room, free cell, heading) training view rendered once and looked up (the same
    # pixels, no ray casting per step); an error names the size if over the limit (MiB).
    c.view_table = True
    c.view_table_max_mb = 4096.0
    # The frozen-feature path (docs/learning.md): an encoder made once on this world turns the
    # view table into a feature table, and training steps gather features and train the heads
    # only (the generator then makes the next view's feature: model.kwargs.generator "feature").
    c.features = ml_collections.ConfigDict(
        dict(
            frozen=False,  # False: the backbone trains with the heads on pixels (end to end)
            # random | imitation (an end-to-end phase) | dense (depth+semantic) | file (shipped)
            encoder="dense",
            encoder_file="",  # the "file" recipe's encoder.msgpack (experiments.make_encoder)
            pretrain_steps=600,  # optimizer steps of the imitation or dense phase
            pretrain_envs=64,  # the imitation phase's envs
            pretrain_batch=128,  # the dense phase's views per step
            pretrain_views=16384,  # the dense phase's fixed sample of training views; 0: all
            pretrain_procedural_per_type=0,  # the dense phase's extra procedural rooms per type
            project_dim=0,  # > 0: the encoder's features PCA-projected to this width (a file's)
            project_views=16384,  # the training views the projection is fitted on
            pretrain_lr=1e-3,
            dense_grid=8,  # the dense targets' G x G cells (G divides the image side)
            dtype="float16",  # storage of the table: float16 | float32
            max_mb=2048.0,  # the table's memory budget (MiB); an error names the size if over
            encode_batch=1024,  # views per encoder call while building the table
            dropout=0.0,  # dropout on the input features while training the heads
        )
    )

    c.log_every = 100
    c.eval_every = 5_000  # 0 = only at the end
    c.checkpoint_every = 1_000
    c.keep_checkpoints = 3
    c.tensorboard = True

    c.eval = ml_collections.ConfigDict()
    c.eval.episodes = 1000
    c.eval.episodes_during_training = 200
    c.eval.train_episodes = 200  # the learner on the training rooms too, at the end (0: skip)
    c.eval.max_steps = 100
    c.eval.seed = 1234
    c.eval.at_end = True  # evaluate the learner and the random walk when training ends
    # Sample actions from the policy's softmax (False) or take the argmax (True). A greedy
    # policy that walks into a wall sees the same view again and repeats the move forever.
    c.eval.greedy = False
    return c


def cpu_improved() -> ml_collections.ConfigDict:
    """What `default.py` and `end_to_end.py` share: the improved model at CPU width (32x32
    views, a width-8 CSP-ResNeSt), 8 latent samples, Adam at 1e-3, DAgger 0.5, the previous
    action dropped half the time, a start-distance curriculum from 5 to 30 actions and the
    evaluation on 400 held-out and 200 training-room episodes within 100 steps. Each sets its
    heads (`model.kwargs`) and its budget."""
    c = get_config("improved")
    c.env.image_size = 32
    c.model.backbone_kwargs = dict(width=8, stage_sizes=(1, 1, 1, 1), stem_width=8)
    c.loss.kwargs.num_samples = 8
    c.optimizer.learning_rate = 1e-3
    # On-policy imitation (DAgger-style, as Enhanced-NeoNav): half the envs follow the learner,
    # so it sees, and gets expert labels for, the states its own mistakes lead to.
    c.dagger_prob = 0.5
    c.prev_action_dropout = 0.5
    c.curriculum.start = 5
    c.curriculum.final = 30
    c.eval.episodes = 400
    c.eval.train_episodes = 200
    c.eval.max_steps = 100
    return c
