"""`python -m experiments.make_episodes` and `python -m experiments.evaluate --episodes-file`:
a run scored on an episode file runs exactly its episodes, and on the file of the seeded draw
gives the seeded tables; a bad file is one line and exit status 2."""

import json
import types
from pathlib import Path

import jax.numpy as jnp
import pytest

from experiments import evaluate, make_episodes
from experiments.configs.baselines import common
from neonav_jax import evaluation
from neonav_jax.config import apply_overrides, load_config, to_json, validate
from neonav_jax.env import EnvConfig, EnvParams, NavEnv, episodes
from neonav_jax.options import decode
from neonav_jax.train import build

CONFIGS = Path(__file__).resolve().parents[1] / "experiments" / "configs"
RANDOM_WALK = CONFIGS / "baselines" / "random_walk.py"


@pytest.fixture(scope="module")
def walk_run(tmp_path_factory):
    """A tiny random-walk run folder (trainer "none": nothing to train) and the episode file
    of its evaluation's draw."""
    tmp = tmp_path_factory.mktemp("rw")
    overrides = common.tiny(load_config(RANDOM_WALK))
    config = validate(apply_overrides(load_config(RANDOM_WALK), overrides))
    workdir = tmp / "run"
    workdir.mkdir()
    (workdir / "config.json").write_text(to_json(config))
    path = tmp / "tiny_test.json"
    argv = ["--config", str(RANDOM_WALK), *(f"--config.{o}" for o in overrides)]
    assert make_episodes.main([*argv, "--out", str(path)]) == 0
    return config, workdir, path


def _without_wall_time(tables: dict) -> dict:
    out = json.loads(json.dumps(tables))
    for part in ("learner", "random_walk"):
        out[part]["overall"].pop("wall_time_per_episode")
    out["meta"].pop("episodes_file", None)
    return out


def test_a_run_on_its_seeded_file_gives_the_seeded_tables(walk_run, capsys):
    config, workdir, path = walk_run
    spec = episodes.read(path)
    assert spec.size == config.eval.episodes and spec.meta["seed"] == config.eval.seed
    assert evaluate.main(["--workdir", str(workdir), "--strip", "0"]) == 0
    plain = workdir / "eval" / f"test-step0-max{config.eval.max_steps}"
    argv = ["--workdir", str(workdir), "--strip", "0", "--episodes-file", str(path)]
    assert evaluate.main(argv) == 0
    wrote = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["wrote"]
    assert Path(wrote) == plain.with_name(plain.name + "-episodes-tiny_test")
    ran = json.loads((Path(wrote) / "episodes.json").read_text())
    episode = lambda r: (r["scene"], r["target"], r["start"], r["goal"])  # noqa: E731
    assert [episode(r) for r in ran] == [episode(r) for r in spec.rows]  # exactly the file's
    assert [r["geodesic"] for r in ran] == [r["geodesic_actions"] for r in spec.rows]
    assert [r["geodesic_m"] for r in ran] == [r["geodesic_m"] for r in spec.rows]
    assert ran == json.loads((plain / "episodes.json").read_text())  # the seeded walk's
    a = json.loads((plain / "tables.json").read_text())
    b = json.loads((Path(wrote) / "tables.json").read_text())
    assert b["meta"]["episodes_file"]["path"] == str(path)
    assert _without_wall_time(a) == _without_wall_time(b)
    assert (plain / "tables.md").read_text() == (Path(wrote) / "tables.md").read_text()


def test_the_learners_final_table_on_the_drawn_episodes_is_the_seeded_one(tmp_path):
    """The imitation path (`final_evaluation`, a sampling stand-in learner): given the drawn
    episodes (`evaluation_episodes`), the same records and tables as the seeded draw."""
    c = load_config(CONFIGS / "tiny.py")
    env = NavEnv(build.build_bank(decode(c).data, c.data.test_split), EnvConfig(**c.env.to_dict()))
    env_params = EnvParams(**c.env_params.to_dict())
    state = types.SimpleNamespace(params=None, batch_stats=None)

    def act_fn(params, batch_stats, obs, prev_action):
        return jnp.zeros((prev_action.shape[0], 7), jnp.float32)

    fixed = evaluation.evaluation_episodes(decode(c), env, env_params)
    run = lambda out, **kw: evaluation.final_evaluation(  # noqa: E731
        decode(c), env, env_params, state, act_fn, tmp_path / out, verbose=False, **kw
    )
    a, b = run("seeded"), run("fixed", episode_set=fixed)
    for f in ("episodes.json", "episodes_random_walk.json", "tables.md"):
        assert (tmp_path / "seeded" / f).read_text() == (tmp_path / "fixed" / f).read_text(), f
    assert _without_wall_time(a) == _without_wall_time(b)


def _one_line_exit_2(argv, capsys) -> str:
    assert evaluate.main(argv) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.startswith("error: ") and cap.err.count("\n") == 1, cap.err
    assert "Traceback" not in cap.err
    return cap.err


def test_a_malformed_file_is_one_line_and_status_2(tmp_path, walk_run, capsys):
    _, workdir, path = walk_run
    doc = json.loads(path.read_text())
    del doc["episodes"][2]["goal"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    err = _one_line_exit_2(["--workdir", str(workdir), "--episodes-file", str(bad)], capsys)
    assert f"{bad}: episode 2 has no 'goal'" in err
    # read before any run folder: the same line for a folder that is not there
    err = _one_line_exit_2(
        ["--workdir", str(tmp_path / "nope"), "--episodes-file", str(bad)], capsys
    )
    assert "episode 2 has no 'goal'" in err
    (tmp_path / "cut.json").write_text(path.read_text()[:500])
    err = _one_line_exit_2(
        ["--workdir", str(workdir), "--episodes-file", str(tmp_path / "cut.json")], capsys
    )
    assert "not JSON" in err


def test_a_file_for_another_world_or_split_is_one_line(tmp_path, walk_run, capsys):
    _, workdir, path = walk_run
    doc = json.loads(path.read_text())
    doc["episodes"][1]["geodesic_actions"] += 1
    off = tmp_path / "off.json"
    off.write_text(json.dumps(doc))
    err = _one_line_exit_2(
        ["--workdir", str(workdir), "--strip", "0", "--episodes-file", str(off)], capsys
    )
    assert "episode 1 (" in err and "in the file" in err and "in this env" in err
    argv = ["--workdir", str(workdir), "--split", "val", "--episodes-file", str(path)]
    err = _one_line_exit_2(argv, capsys)
    assert "its episodes are on the 'test' split, not 'val'" in err
    with pytest.raises(SystemExit) as e:  # a count and a file: argparse's usage error
        evaluate.main(["--workdir", str(workdir), "--episodes", "4", "--episodes-file", str(path)])
    assert e.value.code == 2
