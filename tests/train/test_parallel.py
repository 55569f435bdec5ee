"""`parallel.over_runs` on 2 host devices: the runs split over devices give each run's own
answer (a subprocess, since the host device count is fixed when jax starts)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = textwrap.dedent(
    """
    import jax, numpy as np
    from neonav_jax.train import parallel

    assert jax.device_count() == 2, jax.devices()
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    # Per-run 1x1 kernels: the case XLA's SPMD partitioner got wrong (see over_runs).
    x = jax.random.normal(k1, (4, 16, 8, 8, 8))
    w = jax.random.normal(k2, (4, 1, 1, 8, 8))
    dn = ("NHWC", "HWIO", "NHWC")

    def conv(x, w, scale):
        return scale * jax.lax.conv_general_dilated(x, w, (1, 1), "SAME", dimension_numbers=dn)

    want = np.stack([np.asarray(conv(x[i], w[i], 2.0)) for i in range(4)])
    mesh = parallel.runs_mesh(4)
    assert mesh.devices.size == 2
    fn = jax.jit(parallel.over_runs(conv, (0, 0, None), mesh))
    got = fn(*parallel.shard_batch_axis((x, w), mesh), 2.0)
    assert len(got.sharding.device_set) == 2, got.sharding
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5, atol=1e-5)
    # 3 runs do not split over 2 devices: the mesh falls back to one.
    assert parallel.runs_mesh(3).devices.size == 1
    print("ok")
    """
)


def test_over_runs_on_two_host_devices_equals_each_run_alone():
    flags = "--xla_force_host_platform_device_count=2"
    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=os.environ["XLA_FLAGS"] + " " + flags)
    cmd = [sys.executable, "-c", SCRIPT]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("ok")


@pytest.mark.parametrize("command", ["train", "sweep"])
def test_partial_multi_host_arguments_are_refused(capsys, tmp_path, command):
    import importlib

    cli = importlib.import_module(f"experiments.{command}")
    configs = ROOT / "experiments" / "configs"
    cfg = str(configs / ("tiny.py" if command == "train" else "sweeps/tiny.py"))
    argv = ["--config", cfg, "--workdir", str(tmp_path / "w"), "--distributed"]
    assert cli.main([*argv, "--coordinator", "localhost:1234"]) == 2
    assert "--num-processes" in capsys.readouterr().err
    assert not (tmp_path / "w").exists()
