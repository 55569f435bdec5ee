"""An outside trainer (rejax's PPO, unmodified) learns on the world through the gymnax adapter:
on one small bathroom with near starts, its policy beats the random walk on the same episodes."""

import pytest

pytest.importorskip("gymnax")
pytest.importorskip("rejax")

from experiments import gymnax_ppo  # noqa: E402

TINY = [
    "--room-types=bathroom",
    "--scenes-per-type=1",
    "--image-size=12",
    "--max-start-distance=3",
    "--max-steps=20",
    "--timesteps=24576",
    "--eval-freq=24576",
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
    assert r["timesteps"] >= 24576 and r["rooms"] == ["FloorPlan401"]
    assert sr["ppo (rejax)"] > sr["random walk"] + 0.2, sr
    assert r["spl"]["ppo (rejax)"] > r["spl"]["random walk"], r["spl"]
