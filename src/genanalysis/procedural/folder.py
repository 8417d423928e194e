"""The procedural shape folder: writer, and the reader of its ground truth (the shapes
themselves are read by ``genanalysis.io.procedural``, which this module re-exports).

The folder's layout is described in :mod:`genanalysis.io.procedural`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from genanalysis.errors import InputError
from genanalysis.io.procedural import (FORMAT, MANIFEST, VERSION, instances_path, is_procedural_folder,
                                       keypoints_path, labels_path, list_ids, manifest_path, mesh_path,
                                       read_manifest, read_shape)
from genanalysis.io.shape import Shape
from genanalysis.io.writers import write_ply
from genanalysis.procedural.families import FAMILIES
from genanalysis.procedural.generate import PartInstance, ProceduralShape
from genanalysis.workspace import atomic_write_json, atomic_write_text

__all__ = ["FORMAT", "MANIFEST", "VERSION", "from_shape", "instances_path", "is_procedural_folder", "keypoints_path",
           "labels_path", "list_ids", "manifest", "manifest_path", "mesh_path", "read_manifest", "read_procedural",
           "read_shape", "write_manifest", "write_shape_files"]


# --------------------------------------------------------------------- writer
def instance_record(inst: PartInstance) -> dict[str, Any]:
    """JSON record of one part instance."""
    return {"key": inst.key, "label": int(inst.label), "matrix": np.asarray(inst.matrix).tolist(),
            "primitive": inst.primitive, "taper": float(inst.taper), "op": inst.op}


def shape_record(shape: ProceduralShape) -> dict[str, Any]:
    """Manifest record of one shape."""
    return {"id": shape.id, "index": shape.index, "params": shape.params,
            "instances": [instance_record(inst) for inst in shape.instances]}


def write_shape_files(folder: str | Path, shape: ProceduralShape) -> None:
    """Write the mesh, labels, instances and keypoints of one shape (atomically, each)."""
    names = FAMILIES[shape.family].keypoint_names
    write_ply(mesh_path(folder, shape.id), shape.vertices, shape.faces)
    atomic_write_text(labels_path(folder, shape.id), "".join(f"{int(v)}\n" for v in shape.face_labels))
    atomic_write_text(instances_path(folder, shape.id), "".join(f"{int(v)}\n" for v in shape.face_instances))
    atomic_write_json(keypoints_path(folder, shape.id),
                      {name: {"xyz": [float(c) for c in xyz], "semantic_id": names.index(name),
                              "instance": shape.keypoint_keys.get(name)}
                       for name, xyz in shape.keypoints.items()})


def manifest(family: str, seed: int, records: list[dict[str, Any]]) -> dict[str, Any]:
    """The manifest of a folder holding the shapes of ``records``."""
    fam = FAMILIES[family]
    return {"format": FORMAT, "version": VERSION, "family": family, "category": fam.category, "seed": int(seed),
            "count": len(records), "parts": {str(i): name for i, name in enumerate(fam.part_names)},
            "keypoint_names": list(fam.keypoint_names), "shapes": records}


def write_manifest(folder: str | Path, data: dict[str, Any]) -> None:
    atomic_write_json(manifest_path(folder), data)


def _instance(rec: Any, path: Path) -> PartInstance:
    try:
        matrix = np.asarray(rec["matrix"], dtype=np.float64)
        inst = PartInstance(str(rec["key"]), int(rec["label"]), matrix, str(rec.get("primitive", "box")),
                            float(rec.get("taper", 1.0)), str(rec.get("op", "add")))
    except (KeyError, TypeError, ValueError):
        raise InputError("an instance record needs \"key\", \"label\" and a 4x4 \"matrix\"", path) from None
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        raise InputError(f"instance {inst.key!r}: \"matrix\" must be a finite 4x4 matrix", path)
    return inst



def from_shape(shape: Shape) -> ProceduralShape:
    """The :class:`ProceduralShape` of a shape read by :func:`read_shape` (for ground truth)."""
    if shape.format != "procedural":
        raise InputError(f"not a procedural shape (format {shape.format!r})", shape.source or None)
    path = Path(shape.source).parent / MANIFEST if shape.source else None
    instances = [_instance(r, path) for r in shape.extra["instance_table"]]
    return ProceduralShape(family=shape.category, seed=int(shape.extra.get("seed") or 0),
                           index=int(shape.extra.get("index", -1)), vertices=shape.points, faces=shape.faces,
                           face_labels=shape.labels, face_instances=shape.extra["instances"], instances=instances,
                           keypoints=dict(shape.extra["keypoints"]), params=dict(shape.extra["params"]),
                           part_names=FAMILIES[shape.category].part_names,
                           keypoint_keys=dict(shape.extra.get("keypoint_instances", {})))


def read_procedural(folder: str | Path, shape_id: str) -> ProceduralShape:
    """Read one shape of a procedural folder with its ground truth."""
    return from_shape(read_shape(folder, shape_id))
