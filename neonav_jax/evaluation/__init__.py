"""Evaluation: a policy on the held-out rooms beside the random walk (`policy`: tables,
probes, strips), a run folder restored through its trainer's `workdir.Restored` interface
(`workdir`), and episodes as videos (`video`). Below the trainers: the trainers call it
during training; it restores their policies only through the function they hand it."""

from neonav_jax.evaluation.policy import *  # noqa: F403
from neonav_jax.evaluation.policy import __all__  # noqa: F401
