"""The procedural families: their samplers, part names and keypoint names.

Part names and their order are those of ShapeNetPart's categories
(:data:`genanalysis.io.shapenetpart_parts.PART_NAMES`); 0-based ids into these tuples
are the per-face labels.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Callable, NamedTuple

import numpy as np

from genanalysis.io.shapenetpart_parts import PART_NAMES
from genanalysis.procedural import airplane, chair, lamp, mug, table
from genanalysis.procedural.draft import Draft


class Family(NamedTuple):
    """A family: ShapeNetPart category name, part names, keypoint names, sampler."""

    category: str
    part_names: tuple[str, ...]
    keypoint_names: tuple[str, ...]
    sample: Callable[[np.random.Generator], Draft]



def _family(category: str, keypoint_names: tuple[str, ...], sample) -> Family:
    return Family(category, tuple(PART_NAMES[category]), keypoint_names, sample)


FAMILIES = MappingProxyType({
    "chair": _family("Chair", chair.KEYPOINT_NAMES, chair.sample_chair),
    "table": _family("Table", table.KEYPOINT_NAMES, table.sample_table),
    "airplane": _family("Airplane", airplane.KEYPOINT_NAMES, airplane.sample_airplane),
    "lamp": _family("Lamp", lamp.KEYPOINT_NAMES, lamp.sample_lamp),
    "mug": _family("Mug", mug.KEYPOINT_NAMES, mug.sample_mug),
})
FAMILY_NAMES = tuple(FAMILIES)
