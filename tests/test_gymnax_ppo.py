"""An outside trainer (rejax's PPO, unmodified) learns on the world through the gymnax adapter:
on one small bathroom with near starts, its policy beats the random walk on the same episodes;
the peer command trains ours beside it on the same task and frames."""

import json

import pytest

pytest.importorskip("gymnax")
pytest.importorskip("rejax")

from experiments import gymnax_ppo, peer_ppo  # noqa: E402

TINY = [
    "--room-types=bathroom",
    "--scenes-per-type=1",
    "--image-size=12",
    "--max-start-distance=3",
    "--max-steps=20",
    "--timesteps=12288",
    "--eval-freq=12288",
    "--num-envs=32",
    "--num-steps=32",
    "--epochs=4",
    "--minibatches=4",
    "--hidden=64",
    "--lr=1e-3",
    "--episodes=256",
]


def test_rejax_ppo_beats_the_random_walk(capsys):
    args = gymnax_ppo.parser().parse_args(TINY)
    r = gymnax_ppo.run(args)
    sr = r["sr"]
    print(r)
    assert r["timesteps"] >= 12288 and r["rooms"] == ["FloorPlan401"]
    assert sr["ppo (rejax)"] > sr["random walk"] + 0.2, sr
    assert r["spl"]["ppo (rejax)"] > r["spl"]["random walk"], r["spl"]


def test_peer_command_trains_both_on_one_task_and_episodes(tmp_path):
    """The peer command's machinery on a budget too small to learn (learning is the run's
    business, docs/gymnax.md; rejax's is tested above): ours trains at least rejax's frames
    in whole updates, all three policies run the same episodes, the table and JSON are
    written."""
    tiny = TINY[:5] + ["--timesteps=512", "--eval-freq=512", "--num-envs=16", "--num-steps=16"]
    tiny += ["--epochs=1", "--minibatches=1", "--hidden=16", "--episodes=16"]
    out = tmp_path / "peer.json"
    # Trained through the command: rejax and our trainer on the MLP (the TD-A3C network's
    # training is the baseline driver test's, tests/train/test_driver.py); its config below.
    argv = tiny + ["--nets=pixel_mlp", f"--workdir={tmp_path / 'ours'}", f"--out={out}"]
    assert peer_ppo.main(argv) == 0
    r = json.loads(out.read_text())
    p = r["policies"]
    rejax, ours = p["ppo (rejax)"], p["ppo (ours, rejax's MLP)"]
    assert set(p) == {"ppo (rejax)", "random walk", "ppo (ours, rejax's MLP)"}
    assert ours["frames"] >= rejax["frames"] >= 512 and ours["frames"] % (16 * 16) == 0
    assert ours["train_seconds"] > 0 and ours["frames_per_s"] > 0
    assert "| ppo (ours, rejax's MLP) |" in peer_ppo.markdown(r)
    assert r["task"]["rooms"] == ["FloorPlan401"] and r["task"]["episodes"] == 16
    mlp = json.loads((tmp_path / "ours" / "pixel_mlp" / "config.json").read_text())
    assert mlp["model"]["variant"] == "pixel_mlp"
    assert mlp["model"]["kwargs"] == {"hidden_dim": 16, "num_layers": 2}  # rejax's widths
    # The other network: the TD-A3C baseline config with the same schedule and task.
    args = peer_ppo.parser().parse_args(tiny)
    cfg, mlp_cfg = peer_ppo.our_config(args, 512), peer_ppo.our_config(args, 512, "pixel_mlp")
    assert cfg.model.variant == "td_a3c" and cfg.model.kwargs.hidden_dim == 16
    assert cfg.rl.algorithm == "ppo" and cfg.total_steps * 16 * 16 >= 512
    for k in ("rl", "optimizer", "env_params", "data", "total_steps", "num_envs", "seed"):
        assert json.dumps(cfg[k].to_dict() if hasattr(cfg[k], "to_dict") else cfg[k]) == (
            json.dumps(mlp_cfg[k].to_dict() if hasattr(mlp_cfg[k], "to_dict") else mlp_cfg[k])
        ), k
    with pytest.raises(ValueError, match="--nets"):
        peer_ppo.our_config(args, 512, "resnet")


def test_an_unknown_net_is_refused_before_anything_trains(capsys):
    with pytest.raises(SystemExit) as e:
        peer_ppo.parser().parse_args(TINY + ["--nets=td_a3c,resnet"])
    assert e.value.code == 2 and "resnet" in capsys.readouterr().err
