"""neonav-jax: NeoNav visual navigation in JAX/Flax on a batched, renderer-free iTHOR world.

Data flow, one subpackage per step:
scene graph (`scenes.schema`) -> scene bank (`scenes.compile`) -> env state (`env.core`) ->
observation (`env.render`) -> model (`models`) -> loss (`losses`) -> update (`train`).
"""

__version__ = "0.1.0"

import jax as _jax

# Programs here close over large arrays (the view table: 224 MiB for the training rooms at
# 32x32; the goal views). JAX's default embeds such constants in the program as literals,
# which cost XLA CPU ~18 s of compilation per program for the 224 MiB table and every
# evaluation batch size compiles one; as arguments they cost nothing (docs/performance.md).
_jax.config.update("jax_use_simplified_jaxpr_constants", True)
