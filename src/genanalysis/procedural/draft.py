"""What a family sampler returns: parts, keypoints on parts, sampled parameters."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from genanalysis.procedural.parts import PartSpec, affine


class KeypointSpec(NamedTuple):
    """A semantic keypoint: part-local coordinates ``local`` (3,) on part instance ``key``."""

    name: str
    key: str
    local: tuple[float, float, float]


class Draft(NamedTuple):
    """One sampled shape before assembly (world frame: y up, front +z, floor-ish at y = 0)."""

    parts: list[PartSpec]
    keypoints: list[KeypointSpec]
    params: dict[str, Any]


def uniform(rng: np.random.Generator, low: float, high: float) -> float:
    """One float drawn uniformly from [low, high)."""
    return float(rng.uniform(low, high))


def choice(rng: np.random.Generator, options: tuple, p: tuple[float, ...] | None = None):
    """One of ``options`` (plain Python value)."""
    i = int(rng.choice(len(options), p=p))
    return options[i]


def lifting_surface(root, forward, span, thickness) -> np.ndarray:
    """Placement of a wing-like box: local x = chord (towards ``forward``, a vector whose
    length is the root chord), local y = span (``span``: root centre to tip centre),
    local z = thickness (a vector whose length is the root thickness).

    The root face is local y = -0.5 at ``root``; a taper shrinks chord and thickness
    towards the tip. A span vector with a component along -forward gives sweep.
    """
    root = np.asarray(root, dtype=np.float64)
    span = np.asarray(span, dtype=np.float64)
    return affine(root + span / 2, [forward, span, thickness])
