"""What `make train` runs: NeoNav with a ResNeSt encoder and the KL term on a frozen
encoder's features, CPU-sized.

The variant is the best one measured on this path (docs/learning.md F4, F5: three seeds of
each at this recipe): NeoNav with split attention (ResNeSt + KL, the paper's Figure 8 C).
The paper's improved model (CSP-ResNeSt + Sinkhorn) is one override away,
`--config.model.variant=improved`, and scored lower here.

Three phases (docs/learning.md has the experiments behind each choice):
1. the encoder: the variant's ResNeSt backbone at CPU width, pretrained on the training rooms'
   views to predict coarse depth and semantic categories (`features.encoder` "dense"; no
   ImageNet weights can be fetched, so this world makes its own);
2. the feature tables: every view of the 80 training and 40 held-out rooms encoded once;
3. the heads: the NeoNav CVAE with the KL term of equation 4, its generator making the next
   view's feature (as NeoNav's public code does), trained by imitation on 5,120,000 frames
   (512 envs x 10,000 steps), DAgger, a start-distance curriculum and a cosine learning-rate
   decay.
The end-to-end path (the backbone trained with the heads on pixels) is `end_to_end.py`.
"""

from experiments.configs import base


def get_config():
    c = base.cpu_improved()
    c.model.variant = "neonav_resnest"  # = ablation_c; "improved" for CSP-ResNeSt + Sinkhorn
    c.features.frozen = True
    # The shipped encoder (experiments/pretrained/encoder: its README has the command that
    # remakes it); `--config.features.encoder=dense` makes one from scratch by this recipe,
    # which the file was made by (on a GPU: 4,000 steps take over an hour on 2 CPU cores).
    c.features.encoder = "file"
    c.features.encoder_file = "experiments/pretrained/encoder/encoder.msgpack"
    c.model.backbone_kwargs = dict(width=32, stage_sizes=(2, 2, 2, 2), stem_width=16)
    c.features.pretrain_steps = 4000
    c.features.pretrain_batch = 256
    c.features.pretrain_views = 0  # every view of the training rooms
    c.features.pretrain_procedural_per_type = 100  # and of 400 procedural rooms, encoder only
    # Its 1024-D features PCA-projected to 256 (fitted on training views, stored in the file):
    # the heads' cost per frame grows with the width (docs/learning.md F8)
    c.features.project_dim = 256
    c.model.kwargs = dict(
        generator="feature",
        latent_dim=64,
        hidden_dim=256,
        classifier_dims=(256, 128, 64),
        classifier_goal=True,
        goal_diff=False,  # True: the classifier also sees f(x) - f(g)
    )
    # 512 envs for 10,000 steps, not 256 for 20,000: the same frames and SR at 1.4x the
    # frames/s (docs/learning.md F7, three seeds each)
    c.num_envs = 512
    c.total_steps = 10_000  # 5,120,000 frames
    c.optimizer.decay_steps = c.total_steps
    c.curriculum.steps = c.total_steps // 2
    c.steps_per_chunk = 500
    c.chunk_loop = "scan"  # no convolution in the step: one lax.scan per chunk
    c.checkpoint_every = 1_000
    c.eval_every = 2_500
    c.eval.episodes = 1000  # the claims sweep's held-out episodes: SR to about +-1.5 points
    c.eval.episodes_during_training = 200
    c.log_every = 500
    return c


def in_run_encoder(c):
    """`c` with the encoder `default.py` read before the shipped one: the variant's own
    backbone at width 8 (stages 1-1-1-1), dense-pretrained inside the run for 600 steps of 128
    views on a sample of 16,384 training views. The claims sweeps and the frozen baselines keep
    it (each variant's backbone, made where it runs), so their folders mean what they did."""
    cpu = base.cpu_improved()  # base's encoder recipe at CPU width, with this run's switch
    cpu.features.frozen = c.features.frozen
    c.features = cpu.features
    c.model.backbone_kwargs = cpu.model.backbone_kwargs
    return c
