"""neonav-jax: NeoNav visual navigation in JAX/Flax on a batched, renderer-free iTHOR world.

Data flow, one subpackage per step:
scene graph (`scenes.schema`) -> scene bank (`scenes.compile`) -> env state (`env.core`) ->
observation (`env.render`) -> model (`models`) -> loss (`losses`) -> update (`train`).
"""

__version__ = "0.1.0"
