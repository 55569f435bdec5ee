"""An outside trainer (rejax's PPO, unmodified) learns on the world through the gymnax adapter:
on one small bathroom with near starts, its policy beats the random walk on the same episodes;
the peer command trains ours beside it on the same task and frames (one test: one rejax run)."""

import json

import pytest

pytest.importorskip("gymnax")
pytest.importorskip("rejax")

from experiments import peer_ppo  # noqa: E402

TINY = [
    "--room-types=bathroom",
    "--scenes-per-type=1",
    "--image-size=12",
    "--max-start-distance=3",
    "--max-steps=20",
    "--timesteps=8192",
    "--eval-freq=8192",
    "--num-envs=32",
    "--num-steps=32",
    "--epochs=4",
    "--minibatches=4",
    "--hidden=64",
    "--lr=1e-3",
    "--episodes=256",
]


def test_rejax_learns_and_the_peer_command_trains_ours_beside_it(tmp_path):
    """One rejax training serves both: the peer command (rejax's PPO through
    `gymnax_ppo.train_and_evaluate`, then ours) on TINY's task, where rejax's policy beats the
    random walk on the same episodes (37 % SR against 4 % when measured). Ours trains at
    least rejax's frames in whole updates on rejax's MLP (whether it learns is the run's
    business, docs/gymnax.md); the table and JSON are written."""
    out = tmp_path / "peer.json"
    # Trained through the command: rejax and our trainer on the MLP (the TD-A3C network's
    # training is the baseline driver test's, tests/train/test_driver.py); its config below.
    argv = TINY + ["--nets=pixel_mlp", f"--workdir={tmp_path / 'ours'}", f"--out={out}"]
    assert peer_ppo.main(argv) == 0
    r = json.loads(out.read_text())
    p = r["policies"]
    rejax, ours, walk = p["ppo (rejax)"], p["ppo (ours, rejax's MLP)"], p["random walk"]
    assert set(p) == {"ppo (rejax)", "random walk", "ppo (ours, rejax's MLP)"}
    assert rejax["sr"] > walk["sr"] + 0.2 and rejax["spl"] > walk["spl"], p
    assert ours["frames"] >= rejax["frames"] >= 8192 and ours["frames"] % (32 * 32) == 0
    assert ours["train_seconds"] > 0 and ours["frames_per_s"] > 0
    assert "| ppo (ours, rejax's MLP) |" in peer_ppo.markdown(r)
    assert r["task"]["rooms"] == ["FloorPlan401"] and r["task"]["episodes"] == 256
    # rejax's own record, as `python -m experiments.gymnax_ppo` prints it: the same numbers.
    alone = r["rejax"]
    assert alone["rooms"] == ["FloorPlan401"] and alone["timesteps"] == rejax["frames"]
    assert alone["sr"] == {"ppo (rejax)": rejax["sr"], "random walk": walk["sr"]}
    assert len(alone["rejax_eval_return"]) >= 1 and alone["env_steps_per_s"] > 0
    mlp = json.loads((tmp_path / "ours" / "pixel_mlp" / "config.json").read_text())
    assert mlp["model"]["variant"] == "pixel_mlp"
    assert mlp["model"]["kwargs"] == {"hidden_dim": 64, "num_layers": 2}  # rejax's widths
    # The other network: the TD-A3C baseline config with the same schedule and task.
    args = peer_ppo.parser().parse_args(TINY)
    frames = rejax["frames"]
    cfg, mlp_cfg = peer_ppo.our_config(args, frames), peer_ppo.our_config(args, frames, "pixel_mlp")
    assert cfg.model.variant == "td_a3c" and cfg.model.kwargs.hidden_dim == 64
    assert cfg.rl.algorithm == "ppo" and cfg.total_steps * 32 * 32 >= frames
    for k in ("rl", "optimizer", "env_params", "data", "total_steps", "num_envs", "seed"):
        assert json.dumps(cfg[k].to_dict() if hasattr(cfg[k], "to_dict") else cfg[k]) == (
            json.dumps(mlp_cfg[k].to_dict() if hasattr(mlp_cfg[k], "to_dict") else mlp_cfg[k])
        ), k
    with pytest.raises(ValueError, match="--nets"):
        peer_ppo.our_config(args, frames, "resnet")


def test_an_unknown_net_is_refused_before_anything_trains(capsys):
    with pytest.raises(SystemExit) as e:
        peer_ppo.parser().parse_args(TINY + ["--nets=td_a3c,resnet"])
    assert e.value.code == 2 and "resnet" in capsys.readouterr().err
