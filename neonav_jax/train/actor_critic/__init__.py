"""The actor-critic baselines' trainer: the losses and returns (`nets`), the rollout
(`rollout`), the update and policy (`rl`), the run and its evaluation (`baselines`). The
losses are re-exported here (`actor_critic.compute_gae`)."""

from neonav_jax.train.actor_critic.nets import *  # noqa: F403
from neonav_jax.train.actor_critic.nets import __all__  # noqa: F401
