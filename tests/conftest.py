"""Test-wide settings: JAX on the CPU, float32 matmuls, fixed seeds, one compilation cache."""

import os
from pathlib import Path

# Before any jax import: pin the CPU so a GPU machine gives the same numbers as CI.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# One persistent XLA cache for every test, in-process and subprocess (commands, notebook
# kernels and both xdist workers inherit the variable): the tiny configs' programs compile once
# per fresh clone, not once per test. Under the ignored .cache/, so a fresh clone starts cold.
os.environ.setdefault("NEONAV_JAX_CACHE", str(Path(__file__).resolve().parents[1] / ".cache/xla"))
# Every program, however quick to compile: the tests rebuild the same small programs (a
# render's lax.map, an env reset) in fresh closures hundreds of times, ~100 s of compiling in
# a cold run at the 1 s default.
os.environ.setdefault("NEONAV_JAX_CACHE_MIN_S", "0")
# One source frame per op in the lowered programs' locations, not JAX's default full traceback
# (100 frames): lowering is a large part of a test's time (py-spy), and tests/train/
# test_learner.py ran 90 s instead of 94 s cold, twice each way. Error messages do not use them.
os.environ.setdefault("JAX_INCLUDE_FULL_TRACEBACKS_IN_LOCATIONS", "false")
# The rendered view and goal-view tables likewise (`neonav_jax.env.render_cache`): a tiny
# world's table took ~20 s to render at the tests' XLA level and every training test built two.
os.environ.setdefault(
    "NEONAV_JAX_VIEW_CACHE", str(Path(__file__).resolve().parents[1] / ".cache/views")
)
# Tests run tiny programs once or twice: compiling them dominates (~70 % of a training test's
# time, from JAX_LOG_COMPILES), so tests compile for speed of compiling:
# - LLVM level 0: ~25 % faster to compile (a tiny baseline run's test: 93 s -> 69 s), but
#   loops and convolutions run several times slower: long computations stay optimised where
#   they are made (`expert.distance_fields`), and tests keep their training budgets tiny (a
#   24,576-frame PPO run took 17 min here).
# - XLA CPU's legacy elemental emitters instead of its MLIR fusion emitters: a tiny ResNeSt's
#   forward and backward compiled in 1.7 s instead of 6.2 s; tests/models/test_backbones.py and
#   test_layers.py ran in 84 s instead of 135 s, cold cache. Tests only: at the default level,
#   `make train`'s first chunk (compile included) took 61.9 s against 57.7 s and then trained
#   12 % slower (docs/performance.md).
# Subprocesses inherit the flags; tests that add flags (host device counts) append theirs.
FAST_COMPILE = {
    "xla_backend_optimization_level": "0",
    "xla_cpu_use_fusion_emitters": "false",
}
_flags = os.environ.get("XLA_FLAGS", "")
_extra = [f"--{k}={v}" for k, v in FAST_COMPILE.items() if k not in _flags]  # set by hand wins
os.environ["XLA_FLAGS"] = " ".join([_flags, *_extra]).strip()

# float32 matmuls at full precision (a GPU would use TF32), set through the environment so
# that the commands' subprocesses and the notebook kernels compile the same programs as the
# tests' own processes and share their cache entries (the precision is part of each program).
os.environ["JAX_DEFAULT_MATMUL_PRECISION"] = "highest"
# The commands' way of compiling (`cache.hoist_large_constants`), in every process.
os.environ["JAX_USE_SIMPLIFIED_JAXPR_CONSTANTS"] = "true"

import random  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from neonav_jax.train.cache import enable_compilation_cache, hoist_large_constants  # noqa: E402

jax.config.update("jax_default_matmul_precision", "highest")  # in case jax came in first
hoist_large_constants()
enable_compilation_cache()

SEED = 0


@pytest.fixture(autouse=True)
def _seed_everything():
    random.seed(SEED)
    np.random.seed(SEED)  # noqa: NPY002 (legacy global state some libraries still read)
    yield


@pytest.fixture
def key():
    """A fresh PRNG key per test; tests split it, never reuse it."""
    return jax.random.key(SEED)


@pytest.fixture
def rng():
    return np.random.default_rng(SEED)
