"""`python -m neonav_jax.evaluate` walks the learner's episodes: those of the learner's final
table (`train.evaluation.final_evaluation`: key ``PRNGKey(eval.seed)``, the evaluation's env
params), by default the configs' draw and with `--config` a config's."""

import dataclasses
import json
import types
from pathlib import Path

import jax.numpy as jnp
import pytest

from neonav_jax import evaluate, evaluation
from neonav_jax.config import load_config
from neonav_jax.env import EnvConfig, EnvParams, NavEnv
from neonav_jax.options import decode
from neonav_jax.train import build

CONFIGS = Path(__file__).resolve().parents[2] / "experiments" / "configs"
# EnvConfig fields that change which episodes are drawn (the renderer and image size do not).
DRAW_FIELDS = [
    f.name for f in dataclasses.fields(EnvConfig) if f.name not in ("renderer", "image_size")
]


@pytest.mark.parametrize("name", ["default.py", "base.py", "end_to_end.py"])
def test_the_defaults_are_the_configs_draw(name):
    """Without `--config` the walk draws what these configs' evaluations draw: the same seed,
    rooms, count, limit, episode-shaping env options and start-distance bounds."""
    c = load_config(CONFIGS / name)
    assert c.eval.seed == evaluate.EVAL_SEED
    assert c.data.test_split == "test"
    assert tuple(c.data.room_types) == () and c.data.max_scenes_per_type == 0
    cfg, default = EnvConfig(**c.env.to_dict()), EnvConfig()
    assert {k: getattr(cfg, k) for k in DRAW_FIELDS} == {
        k: getattr(default, k) for k in DRAW_FIELDS
    }
    params = evaluation.eval_params(decode(c), EnvParams(**c.env_params.to_dict()))
    if name == "default.py":  # the claims' evaluation: 1000 episodes within 100 steps
        assert (c.eval.episodes, c.eval.max_steps) == (evaluate.EPISODES, evaluate.MAX_STEPS)
        assert params == EnvParams(max_steps=evaluate.MAX_STEPS)


def test_the_random_walk_runs_the_learners_episodes(tmp_path):
    """tiny.py: the learner's final table (a uniform-logit stand-in learner) and the walk of
    `--config tiny.py` run the same episodes (scene, target, start, goal), and the walk's
    records are the table's random-walk records, episode by episode."""
    c = load_config(CONFIGS / "tiny.py")
    env = NavEnv(build.build_bank(decode(c).data, c.data.test_split), EnvConfig(**c.env.to_dict()))
    state = types.SimpleNamespace(params=None, batch_stats=None)

    def act_fn(params, batch_stats, obs, prev_action):
        return jnp.zeros((prev_action.shape[0], 7), jnp.float32)

    env_params = EnvParams(**c.env_params.to_dict())
    out = tmp_path / "learner"
    evaluation.final_evaluation(decode(c), env, env_params, state, act_fn, out, verbose=False)
    learner = json.loads((out / "episodes.json").read_text())
    table_walk = json.loads((out / "episodes_random_walk.json").read_text())
    rec = tmp_path / "walk.json"
    argv = ["--config", str(CONFIGS / "tiny.py"), "--records", str(rec), "--image-size", "8"]
    assert evaluate.main(argv) == 0
    walk = json.loads(rec.read_text())
    assert len(walk) == len(learner) == c.eval.episodes
    episode = lambda r: (r["scene"], r["target"], r["start"], r["goal"], r["geodesic"])  # noqa: E731
    assert [episode(r) for r in walk] == [episode(r) for r in learner]
    assert len({r["scene"] for r in walk}) > 1  # more than one room drawn
    assert walk == table_walk


def test_a_bad_config_is_one_line(tmp_path, capsys):
    assert evaluate.main(["--config", str(tmp_path / "nope.py")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --config: no such file") and err.count("\n") == 1
