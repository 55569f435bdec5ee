"""The imitation trainer: the chunk of steps and the run (`learner`), the main job (`trainer`), the
imitation recipe of the frozen encoder (`encoder_phase`) and the policy of a run folder
(`restore`). The step machinery is re-exported here (`imitation.make_train_chunk`)."""

from neonav_jax.train.imitation.learner import *  # noqa: F403
from neonav_jax.train.imitation.learner import __all__  # noqa: F401
