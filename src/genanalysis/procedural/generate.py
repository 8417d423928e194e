"""One procedural shape with its exact ground truth: labels, instances, keypoints."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from genanalysis.errors import InputError
from genanalysis.procedural.assemble import assemble
from genanalysis.procedural.families import FAMILIES, FAMILY_NAMES
from genanalysis.procedural.parts import snap_to_primitive, to_world


@dataclass(frozen=True)
class PartInstance:
    """One placed part.

    Attributes
    ----------
    key : str
        Stable key: the same key is the corresponding part on every shape of the family.
    label : int
        0-based id into the family's part names.
    matrix : (4, 4) float64
        Affine map from the canonical unit part frame to the world.
    primitive : str
        Canonical primitive (see :mod:`genanalysis.procedural.parts`).
    taper : float
        Taper of the canonical primitive along its local y (1 = none).
    op : str
        ``add``, ``sub`` (a cavity: its faces are the inner surface) or ``post``.
    """

    key: str
    label: int
    matrix: np.ndarray
    primitive: str
    taper: float = 1.0
    op: str = "add"


@dataclass
class ProceduralShape:
    """A generated shape: a watertight mesh with per-face part labels and instances.

    Attributes
    ----------
    family : str
    seed, index : int
        The shape is a pure function of (family, seed, index).
    vertices : (n, 3) float64
    faces : (m, 3) int64
    face_labels : (m,) int64
        0-based ids into ``part_names``.
    face_instances : (m,) int64
        Indices into ``instances``.
    instances : list of PartInstance
    keypoints : dict str -> (3,) float64
        Semantic keypoints present on this shape (names from the family's list).
    params : dict
        The sampled parameters (JSON-serialisable), including the structural variant.
    part_names : tuple of str
    keypoint_keys : dict str -> str
        Key of the part instance each keypoint lies on.
    """

    family: str
    seed: int
    index: int
    vertices: np.ndarray
    faces: np.ndarray
    face_labels: np.ndarray
    face_instances: np.ndarray
    instances: list[PartInstance]
    keypoints: dict[str, np.ndarray]
    params: dict[str, Any]
    part_names: tuple[str, ...] = field(default=())
    keypoint_keys: dict[str, str] = field(default_factory=dict)

    @property
    def id(self) -> str:
        return shape_id(self.family, self.index)

    @property
    def label_names(self) -> dict[int, str]:
        return dict(enumerate(self.part_names))

    @property
    def instance_keys(self) -> list[str]:
        return [inst.key for inst in self.instances]

    def instance_index(self, key: str) -> int | None:
        """Index of the instance with ``key`` in ``instances``, or None when absent."""
        for i, inst in enumerate(self.instances):
            if inst.key == key:
                return i
        return None


def shape_id(family: str, index: int) -> str:
    """``"<family>_<index:04d>"``, e.g. ``chair_0007``."""
    return f"{family}_{index:04d}"


def check_family(family: str) -> str:
    """Return ``family`` or raise an InputError listing the known families."""
    if family not in FAMILIES:
        raise InputError(f"unknown procedural family {family!r} (choose from {', '.join(FAMILY_NAMES)})")
    return family


def shape_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of shape ``index`` of the collection drawn with ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))


def generate(family: str, seed: int, index: int, segments: int = 24) -> ProceduralShape:
    """Generate shape ``index`` of the ``family`` collection drawn with ``seed``.

    The shape is centred so that its bounding box's centre is the origin; y is up,
    the front faces +z, sizes are about unit.

    Parameters
    ----------
    family : str
        One of ``chair``, ``table``, ``airplane``, ``lamp``, ``mug``.
    seed, index : int
        Non-negative; the parameters are drawn from ``SeedSequence([seed, index])``.
    segments : int
        Circular segments of cylinders, spheres and tori.

    Returns
    -------
    ProceduralShape
    """
    check_family(family)
    for name, value in (("seed", seed), ("index", index)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 0:
            raise InputError(f"{name} must be a non-negative integer, got {value!r}")
    if not isinstance(segments, (int, np.integer)) or segments < 8:
        raise InputError(f"segments must be an integer >= 8, got {segments!r}")
    fam = FAMILIES[family]
    draft = fam.sample(shape_rng(seed, index))
    label_of = {name: i for i, name in enumerate(fam.part_names)}
    mesh = assemble(draft.parts, segments=int(segments))
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    shift = -(lo + hi) / 2
    vertices = mesh.vertices + shift
    instances = []
    for part in draft.parts:
        matrix = part.matrix.astype(np.float64, copy=True)
        matrix[:3, 3] += shift
        instances.append(PartInstance(part.key, label_of[part.label], matrix, part.primitive, float(part.taper),
                                      part.op))
    by_key = {inst.key: inst for inst in instances}
    # keypoints are given on the ideal primitive: snap them onto its tessellation first
    keypoints = {kp.name: to_world(by_key[kp.key].matrix, by_key[kp.key].taper,
                                   snap_to_primitive(by_key[kp.key].primitive, segments, kp.local))[0]
                 for kp in draft.keypoints}
    labels = np.array([inst.label for inst in instances], dtype=np.int64)
    return ProceduralShape(family=family, seed=int(seed), index=int(index), vertices=vertices, faces=mesh.faces,
                           face_labels=labels[mesh.face_part], face_instances=mesh.face_part, instances=instances,
                           keypoints=keypoints, params=dict(draft.params), part_names=fam.part_names,
                           keypoint_keys={kp.name: kp.key for kp in draft.keypoints})
