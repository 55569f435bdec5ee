"""Episode videos: frames of the three panels, files read back with the frame count and size
written, and `python -m experiments.evaluate --video N` on a workdir."""

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from neonav_jax import rollouts, trainers
from neonav_jax.env import EnvConfig, NavEnv
from neonav_jax.evaluation import video
from neonav_jax.options import decode
from neonav_jax.scenes import compile_bank, get_room

S = 16
CONFIGS = Path(__file__).resolve().parents[1] / "experiments" / "configs"


@pytest.fixture(scope="module")
def env():
    return NavEnv(compile_bank([get_room("FloorPlan401")]), EnvConfig(image_size=S))


@pytest.fixture(scope="module")
def episodes(env):
    params = env.default_params.replace(max_steps=12)
    return video.record_episodes(env, params, rollouts.random_policy, jax.random.key(3), 3, 12)


def test_record_episodes(env, episodes):
    assert len(episodes) == 3
    for ep in episodes:
        t = len(ep["actions"])
        assert 1 <= t <= 12
        assert ep["frames"].shape == (t + 1, S, S, 3) and ep["frames"].dtype == np.uint8
        assert ep["poses"].shape == (t + 1, 3)
        assert ep["goal_rgb"].shape == (S, S, 3)
        # the first pose is the episode's start cell, and every pose is a free cell
        free = np.asarray(env.bank.free)[ep["scene"]]
        assert free[ep["poses"][:, 0], ep["poses"][:, 1]].all()


def test_episode_frames_panels(env, episodes):
    ep = max(episodes, key=lambda e: len(e["actions"]))
    frames = video.episode_frames(env.bank, ep, n_headings=env.n_headings, panel=96, hold=2)
    t = len(ep["actions"])
    assert frames.shape[0] == t + 1 + 2 and frames.dtype == np.uint8
    assert frames.shape[1] % 16 == 0 and frames.shape[2] % 16 == 0
    assert frames.shape[2] >= 3 * 96
    np.testing.assert_array_equal(frames[-1], frames[-3])  # the held last frame
    # The goal panel (second) is the goal view scaled by 6 and does not change.
    top, gap = 22, 8
    goal = frames[:, top : top + 96, 2 * gap + 96 : 2 * gap + 192]
    np.testing.assert_array_equal(goal[0], np.repeat(np.repeat(ep["goal_rgb"], 6, 0), 6, 1))
    assert (goal == goal[0]).all()
    # The view panel is the frame at each step; the caption bar has text.
    view = frames[:, top : top + 96, gap : gap + 96]
    np.testing.assert_array_equal(view[1], np.repeat(np.repeat(ep["frames"][1], 6, 0), 6, 1))
    assert frames[0, :top].max() > 200


def test_draw_map_marks_path_agent_goal():
    free = np.ones((4, 5), bool)
    free[0, 4] = False
    poses = np.array([[0, 0, 0], [0, 1, 0], [1, 1, 1]])
    img = video.draw_map(free, poses, (3, 4, 0), n_headings=4, cell=8)
    assert img.shape == (32, 40, 3)
    px = lambda r, c: tuple(img[(4 - 1 - r) * 8 + 4, c * 8 + 4])  # noqa: E731 (cell centre)
    assert px(1, 1) == video.AGENT and px(0, 0) == video.START and px(3, 4) == video.GOAL
    assert px(0, 4) == video.BLOCKED and px(2, 2) == video.FREE


@pytest.mark.parametrize("fmt", ["mp4", "gif"])
def test_write_and_read_back(tmp_path, env, episodes, fmt):
    if fmt == "mp4":
        pytest.importorskip("imageio_ffmpeg")
    frames = video.episode_frames(env.bank, episodes[0], n_headings=env.n_headings)
    path = video.write_video(tmp_path / f"ep.{fmt}", frames, fps=4)
    back = video.read_video(path)
    t = len(episodes[0]["actions"])
    # a GIF keeps the held last frame as one longer frame
    n = t + 1 + 3 if fmt == "mp4" else t + 1
    assert video.stored_frames(frames, fmt) == n
    assert back.shape == (n, *frames.shape[1:]) and back.dtype == np.uint8
    # lossy codecs (H.264, GIF's palette): close on average, not exact
    assert np.abs(back.astype(int) - frames[:n].astype(int)).mean() < 12
    with pytest.raises(ValueError, match="mp4 or .gif"):
        video.write_video(tmp_path / "ep.avi", frames)


def _random_walk_workdir(path):
    """A random-walk baseline workdir (config.json only: nothing to restore), tiny world."""
    from experiments.configs.baselines import common
    from neonav_jax.config import apply_overrides, load_config, to_json, validate

    c = load_config(CONFIGS / "baselines" / "random_walk.py")
    c = validate(apply_overrides(c, common.tiny(c)))
    path.mkdir(parents=True)
    (path / "config.json").write_text(to_json(c))
    return path


def test_evaluate_cli_writes_videos(tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg")
    from experiments import evaluate as cli

    w = _random_walk_workdir(tmp_path / "rw")
    args = ["--workdir", str(w), "--episodes", "4", "--strip", "0", "--max-steps", "10"]
    assert cli.main([*args, "--video", "2"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(out["videos"]) == 2
    index = json.loads((w / "eval" / "test-step0-max10" / "videos" / "index.json").read_text())
    assert [e["file"] for e in index] == ["episode-00.mp4", "episode-01.mp4"]
    for e, path in zip(index, out["videos"], strict=True):
        frames = video.read_video(path)
        assert frames.shape == (e["frames"], e["height"], e["width"], 3)
        assert e["frames"] == e["steps"] + 1 + 3 and 1 <= e["steps"] <= 10


def test_workdir_videos_of_a_learner(tmp_path):
    """A tiny NeoNav learner's checkpoint (random weights): the learner path of
    `workdir_videos` (restore, greedy policy, episodes, GIF)."""
    from neonav_jax.config import load_config, to_json, validate
    from neonav_jax.train import build
    from neonav_jax.train.checkpoint import Checkpointer

    config = validate(load_config(CONFIGS / "tiny.py"))
    w = tmp_path / "tiny"
    w.mkdir()
    (w / "config.json").write_text(to_json(config))
    model, *_ = build.build_learner(decode(config))
    # Small random weights of the learner's shapes (initialising it op by op takes ~30 s).
    like = jax.eval_shape(
        lambda: build.create_train_state(model, decode(config), jax.random.key(0))
    )
    rng = np.random.default_rng(1)
    state = jax.tree.map(
        lambda x: (
            (0.05 * rng.standard_normal(x.shape)).astype(x.dtype)
            if np.issubdtype(x.dtype, np.floating)
            else np.zeros(x.shape, x.dtype)
        ),
        like,
    )
    ckpt = Checkpointer(w / "checkpoints")
    ckpt.save(0, {"train_state": state})
    ckpt.close()
    (path,) = trainers.workdir_videos(w, 1, max_steps=6, fmt="gif")
    assert path == w / "eval" / "test-step0-max6" / "videos" / "episode-00.gif"
    (e,) = json.loads((path.parent / "index.json").read_text())
    frames = video.read_video(path)
    assert frames.shape == (e["frames"], e["height"], e["width"], 3)
    assert e["frames"] == e["steps"] + 1 and 1 <= e["steps"] <= 6  # the hold: one GIF frame
