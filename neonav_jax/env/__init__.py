"""The batched navigation world: dynamics (`core`), ray-cast observations (`render`), the
shortest-path expert (`expert`), reset/step (`api`) and episode metrics (`metrics`)."""

from neonav_jax.env.api import AutoReset, NavEnv
from neonav_jax.env.core import ACTIONS, NUM_ACTIONS, EnvConfig, EnvParams, EnvState

__all__ = ["NavEnv", "AutoReset", "EnvConfig", "EnvParams", "EnvState", "ACTIONS", "NUM_ACTIONS"]
