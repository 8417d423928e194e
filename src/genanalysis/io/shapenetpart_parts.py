"""ShapeNetPart categories, synsets and part names (PointNet++ global part ids 0..49).

The benchmark's ``.seg`` files store per-category part ids 1..k; the
``_normal`` layout stores the global id 0..49 (the offset of the category plus
the 0-based local id). The names follow the ShapeNet PartAnnotation part names
(the last part of Car, Earphone, Laptop, Motorbike, Mug, Skateboard and Table is
the benchmark's remainder part). Their order was checked on one shape per
category of the benchmark (e.g. Airplane 2 spans the wings, Lamp 1 is the flat
bottom, Mug 1 the small side part).
"""

from __future__ import annotations

import numpy as np

#: category -> part names, in global-id order (local id = position in the list).
#: A constant table: never modify it.
PART_NAMES: dict[str, list[str]] = {
    "Airplane": ["body", "wing", "tail", "engine"],
    "Bag": ["handle", "body"],
    "Cap": ["panels", "peak"],
    "Car": ["roof", "hood", "wheel", "body"],
    "Chair": ["back", "seat", "leg", "arm"],
    "Earphone": ["earcup", "headband", "data_wire"],
    "Guitar": ["head", "neck", "body"],
    "Knife": ["blade", "handle"],
    "Lamp": ["base", "lampshade", "canopy", "tube"],
    "Laptop": ["keyboard", "screen"],
    "Motorbike": ["gas_tank", "seat", "wheel", "handle", "light", "body"],
    "Mug": ["handle", "body"],
    "Pistol": ["barrel", "handle", "trigger_and_guard"],
    "Rocket": ["body", "fin", "nose"],
    "Skateboard": ["wheel", "deck", "belt_for_foot"],
    "Table": ["desktop", "leg", "support"],
}

#: category -> ShapeNetCore synset id (as in ``synsetoffset2category.txt``).
SYNSETS: dict[str, str] = {
    "Airplane": "02691156", "Bag": "02773838", "Cap": "02954340", "Car": "02958343",
    "Chair": "03001627", "Earphone": "03261776", "Guitar": "03467517", "Knife": "03624134",
    "Lamp": "03636649", "Laptop": "03642806", "Motorbike": "03790512", "Mug": "03797390",
    "Pistol": "03948459", "Rocket": "04099429", "Skateboard": "04225987", "Table": "04379243",
}

#: synset id -> category.
CATEGORY_OF_SYNSET: dict[str, str] = {s: c for c, s in SYNSETS.items()}

NUM_PARTS = sum(len(v) for v in PART_NAMES.values())


def _offsets() -> dict[str, int]:
    out, start = {}, 0
    for cat, names in PART_NAMES.items():
        out[cat] = start
        start += len(names)
    return out


#: category -> global id of its first part (Airplane 0, Bag 4, ..., Table 47).
OFFSETS: dict[str, int] = _offsets()


def _check_category(category: str) -> None:
    if category not in PART_NAMES:
        raise KeyError(f"unknown ShapeNetPart category {category!r} (known: {', '.join(PART_NAMES)})")


def global_part_ids(category: str) -> range:
    """Global ids of the parts of ``category`` (e.g. ``range(12, 16)`` for Chair)."""
    _check_category(category)
    return range(OFFSETS[category], OFFSETS[category] + len(PART_NAMES[category]))


def local_to_global(category: str, local):
    """Global part id(s) of 0-based local id(s) (int or integer array)."""
    _check_category(category)
    return local + OFFSETS[category]


def global_to_local(category: str, global_id):
    """0-based local part id(s) of global id(s); raises ValueError outside the category."""

    ids = global_part_ids(category)
    arr = np.asarray(global_id)
    if arr.size and (arr.min() < ids.start or arr.max() >= ids.stop):
        raise ValueError(f"global part ids outside {category} ({ids.start}..{ids.stop - 1})")
    return global_id - OFFSETS[category]


def category_of_global(global_id: int) -> str:
    """Category owning global part id ``global_id`` (0..49)."""
    for cat in PART_NAMES:
        if global_id in global_part_ids(cat):
            return cat
    raise ValueError(f"global part id {global_id} outside 0..{NUM_PARTS - 1}")


def part_name(category: str, local: int) -> str:
    """Name of the 0-based local part ``local`` of ``category``."""
    _check_category(category)
    return PART_NAMES[category][local]
