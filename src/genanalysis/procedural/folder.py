"""The procedural shape folder: writer and reader.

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
from genanalysis.io.shape import Shape
from genanalysis.procedural.families import FAMILIES
from genanalysis.procedural.generate import PartInstance, ProceduralShape
from genanalysis.workspace import atomic_path, atomic_write_json, atomic_write_text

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


# --------------------------------------------------------------------- writer
def instance_record(inst: PartInstance) -> dict[str, Any]:
    """JSON record of one part instance."""
    return {"key": inst.key, "label": int(inst.label), "matrix": np.asarray(inst.matrix).tolist(),
            "primitive": inst.primitive, "taper": float(inst.taper), "op": inst.op}


def shape_record(shape: ProceduralShape) -> dict[str, Any]:
    """Manifest record of one shape."""
    return {"id": shape.id, "index": shape.index, "params": shape.params,
            "instances": [instance_record(inst) for inst in shape.instances]}


def write_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary PLY with float64 vertices and int32 triangle indices, written atomically."""
    from plyfile import PlyData, PlyElement

    vert = np.empty(len(vertices), dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8")])
    vert["x"], vert["y"], vert["z"] = vertices[:, 0], vertices[:, 1], vertices[:, 2]
    face = np.empty(len(faces), dtype=[("vertex_indices", "<i4", (3,))])
    face["vertex_indices"] = faces.astype(np.int32)
    data = PlyData([PlyElement.describe(vert, "vertex"), PlyElement.describe(face, "face")], text=False)
    with atomic_path(path) as tmp:
        data.write(str(tmp))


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
    if data.get("family") not in FAMILIES:
        raise InputError(f"unknown family {data.get('family')!r}", path)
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


def _read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from plyfile import PlyData, PlyParseError

    try:
        data = PlyData.read(str(path))
        vert = data["vertex"]
        vertices = np.column_stack([vert["x"], vert["y"], vert["z"]]).astype(np.float64)
        faces = np.stack(list(data["face"]["vertex_indices"])).astype(np.int64) if data["face"].count else \
            np.zeros((0, 3), np.int64)
    except FileNotFoundError:
        raise InputError("missing", path) from None
    except (PlyParseError, KeyError, ValueError, IndexError, OSError) as err:
        raise InputError(f"not a readable triangle-mesh PLY ({err})", path) from None
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError("faces must be triangles", path)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise InputError("face vertex index out of range", path)
    return vertices, faces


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


def read_shape(folder: str | Path, shape_id: str) -> Shape:
    """Read one shape of a procedural folder as a :class:`~genanalysis.io.shape.Shape`.

    ``labels`` are the 0-based per-face part ids, ``label_names`` the family's parts,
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
    part_names = FAMILIES[family].part_names
    table = rec.get("instances")
    if not isinstance(table, list) or not table:
        raise InputError(f"shape {shape_id!r} has no \"instances\"", manifest_path(folder))
    instances = [_instance(r, manifest_path(folder)) for r in table]
    if any(not 0 <= inst.label < len(part_names) for inst in instances):
        raise InputError(f"shape {shape_id!r}: instance label outside 0..{len(part_names) - 1}", manifest_path(folder))
    path = mesh_path(folder, shape_id)
    vertices, faces = _read_mesh(path)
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
