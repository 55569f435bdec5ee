"""The GPU recipe: `default.py`'s shipped encoder and heads, trained on four times the frames
(20,480,000: 512 envs x 40,000 steps) over the 80 iTHOR training rooms plus 100 procedural
rooms of each type (400 rooms, their views encoded by the same file).

Chosen on the validation rooms (`sweeps/gpu_val.py`: the highest mean val SR of four groups,
three seeds each), then scored once on the test rooms (`sweeps/gpu_test.py`, its
``proc100_long`` group is this config at seeds 0, 1, 2); the tables are in
experiments/results/gpu_recipe. More frames on the iTHOR rooms alone lowered held-out SR; the
procedural rooms are what the extra frames need. Not timed on a CPU: `make train`'s 5M
frames take its heads 6.3 minutes there, and this is four times the frames plus the 400 rooms'
views and features; on one H200 a group of three seeds trained at 1.9M frames/s.
"""

from experiments.configs import default


def get_config():
    c = default.get_config()
    c.total_steps = 40_000
    c.optimizer.decay_steps = c.total_steps
    c.curriculum.steps = c.total_steps // 2
    c.checkpoint_every = 5_000
    c.eval_every = 10_000
    c.data.procedural_per_type = 100  # the heads' rooms too, not only the encoder's
    return c
