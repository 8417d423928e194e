"""Reading the procedural shape folders that ``genanalysis make-shapes`` writes
(``genanalysis.procedural.folder`` writes them and reads their ground truth).

Layout of a folder written by ``genanalysis make-shapes``::

    manifest.json            {"format": "genanalysis-procedural", "version": 1, "family", "category",
                              "seed", "count", "parts": {id: name}, "keypoint_names": [...],
                              "shapes": [{"id", "index", "params",
                                          "instances": [{"key", "label", "matrix", "primitive",
                                                         "taper", "op"}]}]}
    <id>.ply                 the watertight mesh (binary PLY, float64 vertices)
    <id>.labels.txt          one 0-based part id per face, in face order
    <id>.instances.txt       one index into the shape's "instances" per face
    <id>.keypoints.json      {name: {"xyz": [x, y, z], "semantic_id": int, "instance": key}}

Ids look like ``chair_0007``. Every file is written atomically and the manifest last,
so a folder whose manifest exists is complete.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from genanalysis.errors import InputError
from genanalysis.io.mesh import read_triangles
from genanalysis.io.shape import Shape

FORMAT = "genanalysis-procedural"
VERSION = 1
MANIFEST = "manifest.json"


# ---------------------------------------------------------------------- names
def mesh_path(folder: str | Path, shape_id: str) -> Path:
    return Path(folder) / f"{shape_id}.ply"


def labels_path(folder: str | Path, shape_id: str) -> Path:
    return Path(folder) / f"{shape_id}.labels.txt"


def instances_path(folder: str | Path, shape_id: str) -> Path:
    return Path(folder) / f"{shape_id}.instances.txt"


def keypoints_path(folder: str | Path, shape_id: str) -> Path:
    return Path(folder) / f"{shape_id}.keypoints.json"


def manifest_path(folder: str | Path) -> Path:
    return Path(folder) / MANIFEST


# --------------------------------------------------------------------- reader
def is_procedural_folder(path: str | Path) -> bool:
    """Whether ``path`` is a folder with a procedural ``manifest.json``."""
    path = Path(path)
    try:
        data = json.loads(manifest_path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("format") == FORMAT


def read_manifest(folder: str | Path) -> dict[str, Any]:
    """The validated manifest of a procedural folder (InputError naming the file otherwise)."""
    path = manifest_path(folder)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("missing (not a procedural shape folder)", path) from None
    except OSError as err:
        raise InputError(f"cannot read ({err.strerror})", path) from None
    except ValueError as err:
        raise InputError(f"not valid JSON ({err})", path) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"not a procedural manifest (\"format\" must be {FORMAT!r})", path)
    if data.get("version") != VERSION:
        raise InputError(f"unsupported version {data.get('version')!r} (expected {VERSION})", path)
    if not isinstance(data.get("family"), str):
        raise InputError("\"family\" must be a name", path)
    parts = data.get("parts")
    if not isinstance(parts, dict) or sorted(parts) != sorted(str(i) for i in range(len(parts))) \
            or not all(isinstance(v, str) for v in parts.values()):
        raise InputError("\"parts\" must map 0..P-1 to part names", path)
    shapes = data.get("shapes")
    if not isinstance(shapes, list) or not all(isinstance(s, dict) and isinstance(s.get("id"), str) for s in shapes):
        raise InputError("\"shapes\" must be a list of records with a string \"id\"", path)
    return data


def list_ids(folder: str | Path) -> list[str]:
    """Shape ids of a procedural folder, in manifest order."""
    return [s["id"] for s in read_manifest(folder)["shapes"]]


def _read_ints(path: Path, count: int, upper: int, what: str) -> np.ndarray:
    try:
        values = np.loadtxt(path, dtype=np.int64, ndmin=1)
    except FileNotFoundError:
        raise InputError("missing", path) from None
    except ValueError as err:
        raise InputError(f"must hold one integer per line ({err})", path) from None
    if values.ndim != 1 or len(values) != count:
        raise InputError(f"holds {values.size} {what} for {count} faces", path)
    if len(values) and (values.min() < 0 or values.max() >= upper):
        raise InputError(f"{what} must lie in 0..{upper - 1}, found {values.min()}..{values.max()}", path)
    return values


def _check_instance(rec: Any, path: Path) -> dict[str, Any]:
    """An instance record of the manifest, checked (its geometry is read by genanalysis.procedural)."""
    try:
        out = {"key": str(rec["key"]), "label": int(rec["label"]), "matrix": np.asarray(rec["matrix"], np.float64)}
    except (KeyError, TypeError, ValueError):
        raise InputError("an instance record needs \"key\", \"label\" and a 4x4 \"matrix\"", path) from None
    if out["matrix"].shape != (4, 4) or not np.isfinite(out["matrix"]).all():
        raise InputError(f"instance {out['key']!r}: \"matrix\" must be a finite 4x4 matrix", path)
    return out


def read_shape(folder: str | Path, shape_id: str) -> Shape:
    """Read one shape of a procedural folder as a :class:`~genanalysis.io.shape.Shape`.

    ``labels`` are the 0-based per-face part ids, ``label_names`` the manifest's parts,
    ``extra`` holds ``instances`` (per-face instance index, (m,) int64),
    ``instance_table`` (the manifest's instance records), ``keypoints``
    (name -> (3,) float64), ``keypoint_ids`` (name -> semantic id),
    ``keypoint_instances`` (name -> instance key), ``params``, ``index`` and ``seed``.
    """
    folder = Path(folder)
    data = read_manifest(folder)
    records = {s["id"]: s for s in data["shapes"]}
    if shape_id not in records:
        raise InputError(f"no shape {shape_id!r} in the manifest", manifest_path(folder))
    rec = records[shape_id]
    family = data["family"]
    part_names = [data["parts"][str(i)] for i in range(len(data["parts"]))]
    table = rec.get("instances")
    if not isinstance(table, list) or not table:
        raise InputError(f"shape {shape_id!r} has no \"instances\"", manifest_path(folder))
    instances = [_check_instance(r, manifest_path(folder)) for r in table]
    if any(not 0 <= inst["label"] < len(part_names) for inst in instances):
        raise InputError(f"shape {shape_id!r}: instance label outside 0..{len(part_names) - 1}", manifest_path(folder))
    path = mesh_path(folder, shape_id)
    vertices, faces = read_triangles(path)
    labels = _read_ints(labels_path(folder, shape_id), len(faces), len(part_names), "part labels")
    inst = _read_ints(instances_path(folder, shape_id), len(faces), len(instances), "instance indices")
    kp_file = keypoints_path(folder, shape_id)
    try:
        kp_data = json.loads(kp_file.read_text(encoding="utf-8"))
        keypoints = {str(k): np.asarray(v["xyz"], dtype=np.float64) for k, v in kp_data.items()}
        keypoint_ids = {str(k): int(v["semantic_id"]) for k, v in kp_data.items()}
        keypoint_instances = {str(k): v.get("instance") for k, v in kp_data.items()}
    except FileNotFoundError:
        raise InputError("missing", kp_file) from None
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise InputError(f"must map names to {{\"xyz\": [x, y, z], \"semantic_id\": int}} ({err})", kp_file) from None
    if any(v.shape != (3,) for v in keypoints.values()):
        raise InputError("every keypoint \"xyz\" must have 3 numbers", kp_file)
    return Shape(id=shape_id, points=vertices, faces=faces, labels=labels, label_names=dict(enumerate(part_names)),
                 category=family, source=str(path), format="procedural",
                 extra={"instances": inst, "instance_table": table, "keypoints": keypoints,
                        "keypoint_ids": keypoint_ids, "keypoint_instances": keypoint_instances,
                        "params": rec.get("params", {}),
                        "index": int(rec.get("index", -1)), "seed": data.get("seed")})
