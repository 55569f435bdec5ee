"""The category vocabulary: AI2-THOR's iTHOR object types, structural boxes, and nav targets.

`CATEGORIES[i]` is the name of category id `i`. Ids 0-2 are the structural boxes every compiled
scene has ("Floor", "Wall", "Ceiling"); the rest are the 117 object types that occur in the 120
iTHOR rooms, sorted. The list is fixed here (not read from data) so ids never move.

Targets follow NeoNav's AI2-THOR setup (four per room type) plus the paper's cross-scene target
"Table" (DiningTable or CoffeeTable); "Refrigerator" and "Couch" are aliases of "Fridge" and
"Sofa". A target is a *name* whose object categories are `TARGET_CATEGORIES[name]` (e.g.
"Lamp" is a DeskLamp or a FloorLamp).
"""

from __future__ import annotations

import hashlib

import numpy as np

__all__ = [
    "STRUCTURAL",
    "OBJECT_TYPES",
    "CATEGORIES",
    "FLOOR_ID",
    "WALL_ID",
    "CEILING_ID",
    "category_id",
    "WALL_HUNG",
    "TARGETS",
    "TARGET_CATEGORIES",
    "TARGETS_BY_ROOM_TYPE",
    "CROSS_SCENE_TARGETS",
    "TARGET_ALIASES",
    "target_id",
    "target_membership",
    "category_color",
    "CATEGORY_COLORS",
]

STRUCTURAL = ("Floor", "Wall", "Ceiling")

# fmt: off
OBJECT_TYPES = (
    "AlarmClock", "AluminumFoil", "Apple", "ArmChair", "BaseballBat", "BasketBall", "Bathtub",
    "BathtubBasin", "Bed", "Blinds", "Book", "Boots", "Bottle", "Bowl", "Box", "Bread",
    "ButterKnife", "CD", "Cabinet", "Candle", "CellPhone", "Chair", "Cloth", "CoffeeMachine",
    "CoffeeTable", "CounterTop", "CreditCard", "Cup", "Curtains", "Desk", "DeskLamp", "Desktop",
    "DiningTable", "DishSponge", "DogBed", "Drawer", "Dresser", "Dumbbell", "Egg", "Faucet",
    "FloorLamp", "Footstool", "Fork", "Fridge", "GarbageBag", "GarbageCan", "HandTowel",
    "HandTowelHolder", "HousePlant", "Kettle", "KeyChain", "Knife", "Ladle", "Laptop",
    "LaundryHamper", "Lettuce", "LightSwitch", "Microwave", "Mirror", "Mug", "Newspaper",
    "Ottoman", "Painting", "Pan", "PaperTowelRoll", "Pen", "Pencil", "PepperShaker", "Pillow",
    "Plate", "Plunger", "Poster", "Pot", "Potato", "RemoteControl", "RoomDecor", "Safe",
    "SaltShaker", "ScrubBrush", "Shelf", "ShelvingUnit", "ShowerCurtain", "ShowerDoor",
    "ShowerGlass", "ShowerHead", "SideTable", "Sink", "SinkBasin", "SoapBar", "SoapBottle",
    "Sofa", "Spatula", "Spoon", "SprayBottle", "Statue", "Stool", "StoveBurner", "StoveKnob",
    "TVStand", "TableTopDecor", "TeddyBear", "Television", "TennisRacket", "TissueBox", "Toaster",
    "Toilet", "ToiletPaper", "ToiletPaperHanger", "Tomato", "Towel", "TowelHolder",
    "VacuumCleaner", "Vase", "Watch", "WateringCan", "Window", "WineBottle",
)
# fmt: on

CATEGORIES: tuple[str, ...] = STRUCTURAL + OBJECT_TYPES
FLOOR_ID, WALL_ID, CEILING_ID = 0, 1, 2
_INDEX = {name: i for i, name in enumerate(CATEGORIES)}

# Hung on walls: visible, but never block floor cells, whatever their height.
WALL_HUNG = frozenset({"Painting", "Window", "LightSwitch", "Mirror", "Poster", "Blinds"})

TARGETS_BY_ROOM_TYPE = {
    "kitchen": ("Toaster", "Microwave", "Fridge", "CoffeeMachine"),
    "living_room": ("Pillow", "Laptop", "Television", "Sofa"),
    "bedroom": ("Lamp", "Book", "AlarmClock", "Bed"),
    "bathroom": ("Sink", "ToiletPaper", "SoapBottle", "Towel"),
}
CROSS_SCENE_TARGETS = ("Fridge", "Table", "Sofa")  # the paper's Refrigerator, Table, Couch
TARGET_ALIASES = {"Refrigerator": "Fridge", "Couch": "Sofa"}
TARGETS: tuple[str, ...] = tuple(t for ts in TARGETS_BY_ROOM_TYPE.values() for t in ts) + ("Table",)
TARGET_CATEGORIES: dict[str, tuple[str, ...]] = {t: (t,) for t in TARGETS}
TARGET_CATEGORIES["Lamp"] = ("DeskLamp", "FloorLamp")
TARGET_CATEGORIES["Table"] = ("DiningTable", "CoffeeTable")


def category_id(name: str) -> int:
    """The id of category `name`; raises KeyError naming the closest valid names."""
    try:
        return _INDEX[name]
    except KeyError:
        import difflib

        close = difflib.get_close_matches(name, CATEGORIES, n=3)
        raise KeyError(f"unknown category {name!r}; did you mean {close}?") from None


def target_id(name: str) -> int:
    """Index of target `name` in `TARGETS` (aliases "Refrigerator", "Couch" accepted)."""
    name = TARGET_ALIASES.get(name, name)
    if name not in TARGETS:
        raise KeyError(f"unknown target {name!r}; targets are {TARGETS}")
    return TARGETS.index(name)


def target_membership() -> np.ndarray:
    """``[len(TARGETS), len(CATEGORIES)] bool``: category c counts as target t."""
    m = np.zeros((len(TARGETS), len(CATEGORIES)), dtype=bool)
    for t, name in enumerate(TARGETS):
        for c in TARGET_CATEGORIES[name]:
            m[t, _INDEX[c]] = True
    return m


def category_color(name: str) -> tuple[float, float, float]:
    """A fixed RGB colour in [0, 1] per category, from a hash of its name (stable everywhere)."""
    h = hashlib.md5(name.encode()).digest()
    rgb = np.frombuffer(h[:3], dtype=np.uint8).astype(np.float64) / 255.0
    rgb = 0.15 + 0.75 * rgb  # keep away from pure black/white so boxes read against walls
    return tuple(float(round(v, 4)) for v in rgb)


CATEGORY_COLORS = np.array([category_color(n) for n in CATEGORIES], dtype=np.float32)
