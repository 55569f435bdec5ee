"""Episode files (`neonav_jax.env.episodes`): the drawn episodes written, read back and run as
they are, with the records of the seeded draw; every way a file can be wrong is one
`EpisodeFileError` naming the episode; the committed files (experiments/episodes) are the
default evaluation's draw, and their geodesic lengths are the expert's shortest paths."""

import copy
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax import rollouts
from neonav_jax.env import EnvConfig, NavEnv, core, episodes
from neonav_jax.options import decode
from neonav_jax.scenes.bank import CELL_SIZE
from neonav_jax.tables.features import FeatureTableEnv, build_feature_table
from neonav_jax.tables.views import ViewTableEnv

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "experiments" / "episodes"
N = 24


@pytest.fixture(scope="module")
def env(toy_bank):
    return NavEnv(toy_bank, EnvConfig(image_size=4))


@pytest.fixture(scope="module")
def drawn(env):
    return rollouts.draw_episodes(env, env.default_params, jax.random.key(7), N)


@pytest.fixture(scope="module")
def doc(env, drawn):
    return episodes.document(env, drawn, {"split": "toy", "seed": 7})


def _write(tmp_path, doc, name="eps.json") -> Path:
    return episodes.write(tmp_path / name, doc)


def test_the_draw_is_what_the_episode_loop_runs(env, drawn, key):
    """`draw_episodes` draws what `run_episodes` of the same key runs, for any policy."""
    a = rollouts.draw_episodes(env, env.default_params, key, N)
    rec = rollouts.run_episodes(env, env.default_params, rollouts.random_policy, key, N, 5)
    np.testing.assert_array_equal(a.scene, rec["scene"])
    np.testing.assert_array_equal(a.target, rec["target"])
    np.testing.assert_array_equal(a.start, rec["start"])
    goal = np.asarray(env.bank.goal_pose)[a.scene, a.target, a.goal]
    np.testing.assert_array_equal(goal, rec["goal"])


def test_written_and_read_back(tmp_path, env, drawn, doc):
    path = _write(tmp_path, doc)
    text = path.read_text()
    assert len(text.splitlines()) > N  # one episode a line
    assert json.loads(text) == doc
    spec = episodes.read(path)
    assert spec.split == "toy" and spec.size == N and spec.meta["seed"] == 7
    assert spec.meta["success_distance"] == 0.5 and spec.meta["episodes"] == N
    got = episodes.resolve(spec, env)
    for k in ("scene", "target", "goal", "start"):
        np.testing.assert_array_equal(getattr(got, k), getattr(drawn, k), err_msg=k)
    row = doc["episodes"][0]
    assert row["scene"].startswith("Toy") and set(row) == set(episodes.KEYS)
    # the lengths are the start states': `shortest` in actions, `geodesic_metres` in metres
    state = jax.vmap(env.episode_state)(drawn)
    np.testing.assert_array_equal([r["geodesic_actions"] for r in doc["episodes"]], state.shortest)
    metres = np.asarray(jax.vmap(env.geodesic_metres)(state))
    np.testing.assert_allclose([r["geodesic_m"] for r in doc["episodes"]], metres, atol=1e-4)


@pytest.mark.parametrize("max_steps", [30, 140])  # one program; chunks that drop finished ones
def test_the_file_gives_the_records_of_the_seeded_draw(
    tmp_path, env, doc, key, monkeypatch, max_steps
):
    """The file of the draw of `key`, run with `key`: the same episodes and, since the steps'
    keys are the same, the same walk, episode by episode (so a table made from a file that is
    the seeded draw is the seeded table)."""
    monkeypatch.setattr(rollouts, "COMPACT_EVERY", 40)
    doc = episodes.document(
        env, rollouts.draw_episodes(env, env.default_params, key, N), {"split": "toy"}
    )
    fixed = episodes.load(_write(tmp_path, doc), env)
    params = env.default_params.replace(max_steps=max_steps)
    run = lambda **kw: rollouts.run_episodes(env, params, rollouts.random_policy, key, N, **kw)  # noqa: E731
    seeded, from_file = run(), run(episodes=fixed)
    assert seeded.keys() == from_file.keys()
    for k, v in seeded.items():
        if k != "wall_time_s":
            np.testing.assert_array_equal(from_file[k], v, err_msg=k)
    assert [e["start"] for e in doc["episodes"]] == from_file["start"].tolist()
    assert [e["goal"] for e in doc["episodes"]] == from_file["goal"].tolist()
    strip = lambda t: {k: v for k, v in t.items() if k != "wall_time_per_episode"}  # noqa: E731
    a, b = rollouts.summary_tables(seeded, env.bank), rollouts.summary_tables(from_file, env.bank)
    assert a["markdown"] == b["markdown"] and strip(a["overall"]) == strip(b["overall"])
    with pytest.raises(ValueError, match="num_episodes is 3 but the given episodes are 24"):
        rollouts.run_episodes(env, params, rollouts.random_policy, key, 3, episodes=fixed)


def test_every_env_resets_to_the_drawn_state(env, drawn):
    """``reset_to`` of a drawn episode is ``reset`` of its key, observation and state, for the
    pixel env, the view-table env and the feature-table env."""
    keys, _ = rollouts._reset_and_run_keys(jax.random.key(7), N)
    params = env.default_params
    table = build_feature_table(
        env,
        params,
        lambda x: x.reshape(x.shape[0], -1)[:, :5].astype(jnp.float32),
        "first-five-pixels",
        dim=5,
        dtype="float32",
        cache=False,
        verbose=False,
    )
    for e in (env, ViewTableEnv(env, params), FeatureTableEnv(env, table)):
        want = jax.jit(jax.vmap(e.reset, in_axes=(0, None)))(keys, params)
        got = jax.jit(jax.vmap(e.reset_to, in_axes=(0, None)))(drawn, params)
        for a, b in zip(
            jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want), strict=True
        ):
            np.testing.assert_array_equal(a, b, err_msg=type(e).__name__)


def _tampered(doc, i: int, **change) -> dict:
    out = copy.deepcopy(doc)
    out["episodes"][i].update(change)
    return out


def test_a_file_that_does_not_fit_the_env_names_the_episode(tmp_path, env, doc):
    rows = doc["episodes"]
    r = rows[3]
    blocked = np.argwhere(~np.asarray(env.bank.free)[env.bank.scene_names.index(r["scene"])])[0]
    other = next(x for x in rows if x["scene"] != r["scene"] or x["target"] != r["target"])
    d = r["geodesic_actions"]
    off_by_one = f"geodesic_actions {d + 1} in the file, {d} in this env"
    cases = {
        "scene 'FloorPlan999' is not among the env's rooms": _tampered(
            doc, 3, scene="FloorPlan999"
        ),
        "no target is named 'Spaceship'": _tampered(doc, 3, target="Spaceship"),
        "is off the": _tampered(doc, 3, start=[99, 0, 0]),
        "is not a free cell": _tampered(doc, 3, start=[int(blocked[0]), int(blocked[1]), 0]),
        "is none of the target's goal poses": _tampered(
            doc, 3, goal=[r["goal"][0], r["goal"][1], (r["goal"][2] + 1) % 4]
        ),
        off_by_one: _tampered(doc, 3, geodesic_actions=r["geodesic_actions"] + 1),
        "geodesic_m 9.5 in the file": _tampered(doc, 3, geodesic_m=9.5),
    }
    if other["scene"] == r["scene"]:  # the other target of the same room: its goal is not ours
        cases["is none of the target's goal poses "] = _tampered(doc, 3, goal=other["goal"])
    for want, bad in cases.items():
        path = _write(tmp_path, bad)
        with pytest.raises(episodes.EpisodeFileError) as e:
            episodes.load(path, env)
        msg = str(e.value)
        assert want.strip() in msg and "\n" not in msg, (want, msg)
        assert msg.startswith(f"{path}: episode 3") or "FloorPlan999" in msg, msg
    other_env = NavEnv(env.bank, EnvConfig(image_size=4, success_distance=0.25))
    with pytest.raises(
        episodes.EpisodeFileError,
        match=r"made for other env settings: success_distance 0\.5 \(the env: 0\.25\)",
    ):
        episodes.load(_write(tmp_path, doc), other_env)


MALFORMED = {
    "not JSON": "{not json",
    'not an episode file (no "format"': json.dumps({"episodes": []}),
    "version 2 is not the one this code reads": json.dumps(
        {"format": episodes.FORMAT, "version": 2}
    ),
    '"meta" must be an object': json.dumps({"format": episodes.FORMAT, "version": 1, "meta": []}),
}


def _bad_rows(doc) -> dict[str, dict]:
    no_start = copy.deepcopy(doc)
    del no_start["episodes"][1]["start"]
    no_settings = copy.deepcopy(doc)
    del no_settings["meta"]["goal_mode"]
    empty = copy.deepcopy(doc)
    empty["episodes"] = []
    return {
        "episode 1 has no 'start'": no_start,
        "episode 2: start must be [row, col, heading] (3 integers); got [1, 2]": _tampered(
            doc, 2, start=[1, 2]
        ),
        "episode 2: goal must be [row, col, heading] (3 integers); got [1, 2.5, 0]": _tampered(
            doc, 2, goal=[1, 2.5, 0]
        ),
        "episode 0: geodesic_actions must be an integer >= 1; got '7'": _tampered(
            doc, 0, geodesic_actions="7"
        ),
        "episode 0: geodesic_m must be a number of metres >= 0; got -1": _tampered(
            doc, 0, geodesic_m=-1
        ),
        "episode 0: scene must be a name": _tampered(doc, 0, scene=3),
        "episode 4: unknown key 'strat'": _tampered(doc, 4, strat=[0, 0, 0]),
        "\"meta\" has no 'goal_mode'": no_settings,
        '"episodes" must be a non-empty list': empty,
    }


def test_a_malformed_file_is_one_line(tmp_path, doc):
    cases = dict(MALFORMED)
    cases.update({k: json.dumps(v) for k, v in _bad_rows(doc).items()})
    for i, (want, text) in enumerate(cases.items()):
        path = tmp_path / f"bad{i}.json"
        path.write_text(text)
        with pytest.raises(episodes.EpisodeFileError) as e:
            episodes.read(path)
        msg = str(e.value)
        assert msg.startswith(f"{path}: ") and want in msg and "\n" not in msg, (want, msg)
    with pytest.raises(episodes.EpisodeFileError, match="no such episode file"):
        episodes.read(tmp_path / "missing.json")


# ------------------------------------------------------------------------- committed files
def _committed(name: str) -> dict:
    return json.loads((COMMITTED / name).read_text())


@pytest.mark.parametrize("name", ["test.json", "val.json"])
def test_the_committed_files_are_the_default_evaluations_draw(name):
    """Their meta: default.py's evaluation (eval.seed 1234, 1000 episodes, its env), small."""
    from neonav_jax.config import load_config

    c = load_config(ROOT / "experiments" / "configs" / "default.py")
    d = _committed(name)
    m = d["meta"]
    assert m["split"] == name.removesuffix(".json") and m["seed"] == c.eval.seed
    assert m["episodes"] == len(d["episodes"]) == c.eval.episodes == 1000
    assert {k: m[k] for k in episodes.SETTINGS} == {k: c.env[k] for k in episodes.SETTINGS}
    assert (m["min_start_distance"], m["max_start_distance"]) == (
        c.env_params.min_start_distance,
        c.env_params.max_start_distance,
    )
    assert m["command"].startswith(
        "python -m experiments.make_episodes --config experiments/configs/default.py"
    )
    assert (COMMITTED / name).stat().st_size < 200_000
    assert len({e["scene"] for e in d["episodes"]}) == len(m["rooms"])  # every room drawn


@pytest.mark.parametrize("name", ["test.json", "val.json"])
def test_the_committed_files_are_what_the_evaluation_draws(name):
    """Each committed file holds exactly the episodes `default.py`'s final evaluation draws in
    its rooms (`evaluation.evaluation_episodes`, the draw that wrote the shipped policy's
    held-out table: its episodes.json, not committed, matched it when test.json was made)."""
    from neonav_jax import evaluation
    from neonav_jax.config import load_config
    from neonav_jax.env import EnvParams
    from neonav_jax.train import build

    c = load_config(ROOT / "experiments" / "configs" / "default.py")
    split = name.removesuffix(".json")
    env = NavEnv(build.build_bank(decode(c).data, split, c.seed), EnvConfig(**c.env.to_dict()))
    drawn = evaluation.evaluation_episodes(decode(c), env, EnvParams(**c.env_params.to_dict()))
    want = episodes.document(env, drawn, {})["episodes"]
    assert _committed(name)["episodes"] == want


def _expert_walk(env, episode_set):
    """Follow the expert (its first optimal action) from each start until the episode ends:
    ``(actions, moves, success)`` per episode (numpy)."""
    params = env.default_params.replace(max_steps=500)

    def one(ep):
        def body(c):
            s, n, moves, _, _ = c
            a = jnp.argmax(env.optimal_actions(s)).astype(jnp.int32)
            s2, _, term, trunc, info = env.step_state(jax.random.key(0), s, a, params)
            return s2, n + 1, moves + (a < core.ROTATE_LEFT), term | trunc, info["success"]

        init = (env.episode_state(ep), 0, 0, jnp.array(False), jnp.array(False))
        _, n, moves, _, ok = jax.lax.while_loop(lambda c: ~c[3], body, init)
        return n, moves, ok

    return tuple(np.asarray(x) for x in jax.jit(jax.vmap(one))(episode_set))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["test.json", "val.json"])
def test_the_committed_lengths_are_the_experts_shortest_paths(name, reference):
    """Every episode of the committed file: the env checks its lengths against its fields
    (`resolve`); the expert, followed from the start, stops on the goal after exactly
    geodesic_actions actions (plus the Stop), geodesic_m / 0.25 of them moves; and on a sample
    an independent scipy BFS (tests/env/conftest.py) gives the same lengths. The standalone
    random walk (`python -m neonav_jax.evaluate --split <split>`) draws these episodes."""
    from neonav_jax import evaluate

    spec = episodes.read(COMMITTED / name)
    env, params, seed, n, _ = evaluate.random_walk_world(split=spec.split, image_size=4)
    fixed = episodes.resolve(spec, env)
    walked = rollouts.draw_episodes(env, params, jax.random.PRNGKey(seed), n)
    for k in ("scene", "target", "goal", "start"):
        np.testing.assert_array_equal(getattr(walked, k), getattr(fixed, k), err_msg=k)
    actions = np.array([r["geodesic_actions"] for r in spec.rows])
    metres = np.array([r["geodesic_m"] for r in spec.rows])
    n, moves, ok = _expert_walk(env, fixed)
    assert ok.all()
    np.testing.assert_array_equal(n, actions + 1)
    np.testing.assert_array_equal(moves * CELL_SIZE, metres)
    free, poses = np.asarray(env.bank.free), np.asarray(env.bank.goal_pose)
    for i in np.random.default_rng(0).choice(spec.size, 25, replace=False):
        s, t, g = int(fixed.scene[i]), int(fixed.target[i]), int(fixed.goal[i])
        ref = reference.distances(free[s], [tuple(poses[s, t, g])], 4, 0.5, 90.0, 4)
        r, c, h = spec.rows[i]["start"]
        assert ref[h, r, c] == actions[i] and ref[:, r, c].min() * CELL_SIZE == metres[i], i
