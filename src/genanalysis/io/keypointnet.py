"""KeypointNet (You et al. 2020): semantic keypoints on ShapeNetCore models.

Layout: ``annotations/<cat>.json`` (list of ``{class_id, model_id, keypoints,
symmetries}``), ``pcds/<class_id>/<model_id>.pcd`` (ASCII, 2048 points, fields
``x y z rgb``), ``models/<class_id>/<model_id>/models/model_normalized.ply``
(the mesh the ``mesh_info`` face indices refer to) and
``splits/{train,val,test}.txt`` (``<class_id>-<model_id>`` lines).

A keypoint's position is ``pcd[point_index]`` on the point cloud, or
``face_uv @ vertices[faces[face_index]]`` (barycentric) on the mesh.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

import numpy as np

from genanalysis.errors import InputError
from genanalysis.io import shapenetpart_parts as parts
from genanalysis.io._parse import read_text
from genanalysis.io.mesh import read_mesh
from genanalysis.io.pointcloud import read_pcd
from genanalysis.io.shape import Shape

MESH_NAME = "model_normalized.ply"


def read_annotations(path: str | Path) -> list[dict]:
    """The annotation list of ``annotations/<cat>.json``, each entry checked for its keys."""
    try:
        items = json.loads(read_text(path, "annotation file"))
    except json.JSONDecodeError as err:
        raise InputError(f"invalid JSON: {err.msg} at line {err.lineno}", path) from None
    if not isinstance(items, list):
        raise InputError("expected a JSON list of annotated models", path)
    for i, item in enumerate(items):
        if not isinstance(item, dict) or not {"class_id", "model_id", "keypoints"} <= set(item):
            raise InputError(f"entry {i} lacks class_id / model_id / keypoints", path)
    return items


def read_splits(folder: str | Path) -> dict[str, str]:
    """``splits/{train,val,test}.txt`` -> {"<class_id>-<model_id>": split} (missing files skipped)."""
    out: dict[str, str] = {}
    for split in ("train", "val", "test"):
        path = Path(folder) / f"{split}.txt"
        if path.is_file():
            for line in path.read_text(encoding="utf-8").split():
                out.setdefault(line.strip(), split)
    return out


def pcd_path(root: str | Path, class_id: str, model_id: str) -> Path:
    return Path(root) / "pcds" / class_id / f"{model_id}.pcd"


def mesh_path(root: str | Path, class_id: str, model_id: str) -> Path:
    return Path(root) / "models" / class_id / model_id / "models" / MESH_NAME


def keypoints_on_mesh(vertices: np.ndarray, faces: np.ndarray, face_index: np.ndarray,
                      face_uv: np.ndarray) -> np.ndarray:
    """Barycentric keypoint positions.

    Parameters
    ----------
    vertices : (n, 3) float; faces : (m, 3) int
    face_index : (k,) int; face_uv : (k, 3) float barycentric weights

    Returns
    -------
    (k, 3) float64 ``sum_j face_uv[:, j] * vertices[faces[face_index, j]]``
    """
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)[np.asarray(face_index)]]
    return np.einsum("kj,kjd->kd", np.asarray(face_uv, dtype=np.float64), corners)


def read_keypointnet(annotation: dict | str | Path, root: str | Path, model_id: str | None = None,
                     geometry: Literal["auto", "pcd", "mesh"] = "auto", shape_id: str | None = None) -> Shape:
    """One annotated model, on its point cloud or mesh, with keypoints resolved to xyz.

    Parameters
    ----------
    annotation : one entry of :func:`read_annotations`, or the json path (then ``model_id`` is needed).
    root : KeypointNet root folder (holding ``pcds/`` and ``models/``).
    geometry : ``"pcd"``, ``"mesh"``, or ``"auto"`` (the pcd if present, else the mesh).

    Returns
    -------
    Shape
        ``labels`` None; ``extra["keypoints"]``: dict of ``xyz`` (k, 3) resolved
        on the geometry, ``xyz_annotated`` (k, 3) as stored, ``semantic_id`` (k,),
        ``point_index`` (k,) and ``face_index`` (k,) (-1 where absent),
        ``face_uv`` (k, 3); ``extra["symmetries"]`` as stored;
        ``extra["geometry"]`` ``"pcd"`` or ``"mesh"``.
    """
    json_path = None
    if not isinstance(annotation, dict):
        json_path = Path(annotation)
        found = [a for a in read_annotations(json_path) if a["model_id"] == model_id]
        if not found:
            raise InputError(f"no annotation for model {model_id}", json_path)
        annotation = found[0]
    class_id, model_id = str(annotation["class_id"]), str(annotation["model_id"])
    where = json_path or f"{class_id}-{model_id}"
    pcd_file, mesh_file = pcd_path(root, class_id, model_id), mesh_path(root, class_id, model_id)
    if geometry == "auto":
        geometry = "pcd" if pcd_file.is_file() else "mesh"
    kps = annotation["keypoints"]
    try:
        semantic = np.array([k["semantic_id"] for k in kps], dtype=np.int64)
        xyz_ann = np.array([k["xyz"] for k in kps], dtype=np.float64).reshape(-1, 3)
        point_index = np.array([k.get("pcd_info", {}).get("point_index", -1) for k in kps], dtype=np.int64)
        face_index = np.array([k.get("mesh_info", {}).get("face_index", -1) for k in kps], dtype=np.int64)
        face_uv = np.array([k.get("mesh_info", {}).get("face_uv", [np.nan] * 3) for k in kps],
                           dtype=np.float64).reshape(-1, 3)
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"malformed keypoints of model {model_id}: {err}", where) from None
    extra: dict = {}
    if geometry == "pcd":
        pcd = read_pcd(pcd_file)
        points, faces, normals, source = pcd.points, None, None, pcd_file
        if pcd.colors is not None:
            extra["colors"] = pcd.colors
        if np.any(point_index < 0) or np.any(point_index >= len(points)):
            raise InputError(f"keypoint point_index outside 0..{len(points) - 1}", pcd_file)
        xyz = points[point_index]
    elif geometry == "mesh":
        mesh = read_mesh(mesh_file, model_id)
        points, faces, normals, source = mesh.points, mesh.faces, mesh.normals, mesh_file
        if np.any(face_index < 0) or np.any(face_index >= len(faces)):
            raise InputError(f"keypoint face_index outside 0..{len(faces) - 1}", mesh_file)
        xyz = keypoints_on_mesh(points, faces, face_index, face_uv)
        extra.update({k: v for k, v in mesh.extra.items() if k == "colors"})
    else:
        raise ValueError(f"geometry must be 'auto', 'pcd' or 'mesh', not {geometry!r}")
    extra.update(keypoints={"xyz": xyz, "xyz_annotated": xyz_ann, "semantic_id": semantic,
                            "point_index": point_index, "face_index": face_index, "face_uv": face_uv},
                 symmetries=annotation.get("symmetries", {}), geometry=geometry,
                 class_id=class_id, model_id=model_id)
    return Shape(id=shape_id or f"{class_id}_{model_id}", points=points, faces=faces, normals=normals,
                 category=parts.CATEGORY_OF_SYNSET.get(class_id, class_id), source=str(source),
                 format="keypointnet", extra=extra)
