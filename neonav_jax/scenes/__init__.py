"""Scene graphs (real iTHOR and procedural rooms) and their compilation to a `SceneBank`.

    from neonav_jax.scenes import load_ithor, compile_bank, sample_rooms
    bank = compile_bank(load_ithor("train"))

See docs/scenes.md for the conventions and docs/interfaces.md for the contract.
"""

from neonav_jax.scenes.bank import CELL_SIZE, ROOM_TYPES, SceneBank
from neonav_jax.scenes.categories import CATEGORIES, TARGETS, category_id, target_id
from neonav_jax.scenes.compile import compile_bank, concat_banks, pad_bank
from neonav_jax.scenes.grid import GridOptions
from neonav_jax.scenes.ithor import get_room, ithor_names, load_ithor
from neonav_jax.scenes.schema import Room, SceneError, SceneObject, load_room, save_room

__all__ = [
    "CELL_SIZE",
    "ROOM_TYPES",
    "SceneBank",
    "CATEGORIES",
    "TARGETS",
    "category_id",
    "target_id",
    "compile_bank",
    "concat_banks",
    "pad_bank",
    "GridOptions",
    "get_room",
    "ithor_names",
    "load_ithor",
    "Room",
    "SceneError",
    "SceneObject",
    "load_room",
    "save_room",
]
