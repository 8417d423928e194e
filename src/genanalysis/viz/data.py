"""Reading the stage outputs that pictures show, validated once, from a workspace.

Each reader raises :class:`WorkspaceError` naming the file and the problem when a
file is missing or malformed; the report turns that into a note on the page, the
``render`` command into its one-line error.
"""

from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from genanalysis.errors import InputError, WorkspaceError
from genanalysis.io.mesh import read_mesh as read_mesh_file
from genanalysis.io.mesh import read_triangles
from genanalysis.matching.stage import read_correspondence
from genanalysis.workspace import Workspace, read_json

#: What to run to produce each stage output (for "missing" messages).
HINTS = {
    "samples": "genanalysis prepare",
    "reconstruction": "genanalysis reconstruct",
    "analysis": "genanalysis analyze",
    "labels": "genanalysis segment",
    "match": "genanalysis match",
    "interpolation": "genanalysis interpolate",
    "train log": "genanalysis train",
    "metrics": "genanalysis evaluate",
}


class Analysis(NamedTuple):
    """Stage II output of one shape."""

    points: np.ndarray       # (n, 3) float64
    fields: np.ndarray       # (l, n, 3) float64
    eigenvalues: np.ndarray  # (l,) float64
    D: np.ndarray | None     # (n, n) float32, when asked for


class Match(NamedTuple):
    """The correspondence of one ordered pair (Stage III's, as the workspace reads it)."""

    source_points: np.ndarray  # (n, 3) float64
    target_points: np.ndarray  # (n, 3) float64
    nearest: np.ndarray        # (n,) int64
    weight: np.ndarray         # (n,) float64


class Pair(NamedTuple):
    source: str
    target: str
    mean_weight: float


def _npz(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise WorkspaceError(f"lacks array(s) {', '.join(missing)}", path)
            return {k: z[k] for k in keys}
    except FileNotFoundError:
        raise WorkspaceError("missing", path) from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise WorkspaceError(f"not a readable .npz ({type(err).__name__}: {err})", path) from None


def _shape(path: Path, name: str, a: np.ndarray, shape: tuple[int | None, ...]) -> np.ndarray:
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise WorkspaceError(f"array {name} has shape {a.shape}, expected {want}", path)
    if not np.issubdtype(a.dtype, np.number):
        raise WorkspaceError(f"array {name} has dtype {a.dtype}, expected numbers", path)
    return a


def require(path: Path, what: str) -> Path:
    """``path``, or a WorkspaceError saying which stage output is missing and what makes it."""
    if not path.exists():
        raise WorkspaceError(f"no {what} (run `{HINTS.get(what, 'the stage')}` first)", path)
    return path


def shape_ids(ws: Workspace) -> tuple[list[dict], str | None]:
    """Shape records of shapes.json, or (when it is missing or malformed) records made
    from the ids found in samples/ reconstructions/ analysis/; with a note saying so."""
    note = None
    if ws.shapes_json.exists():
        try:
            records = ws.read_shapes()
            bad = [i for i, r in enumerate(records) if not isinstance(r, dict) or not isinstance(r.get("id"), str)]
            if not bad:
                return records, None
            note = f"{ws.shapes_json}: record {bad[0]} has no string id; shapes listed from the stage outputs"
        except WorkspaceError as err:
            note = f"{err}; shapes listed from the stage outputs"
    else:
        note = f"{ws.shapes_json}: missing; shapes listed from the stage outputs"
    found: set[str] = set()
    for folder, suffix in ((ws.samples_dir, ".npz"), (ws.reconstructions_dir, ".ply"), (ws.analysis_dir, ".npz")):
        if folder.is_dir():
            found.update(p.stem for p in folder.glob(f"*{suffix}") if not p.name.startswith("."))
    return [{"id": i} for i in sorted(found)], note


def read_surface_samples(ws: Workspace, shape_id: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Surface points (S, 3) and normals (S, 3) (or None) of WS/samples/<id>.npz."""
    path = require(ws.samples(shape_id), "samples")
    d = _npz(path, ("surface_points",))
    pts = _shape(path, "surface_points", d["surface_points"], (None, 3)).astype(np.float64)
    try:
        normals = _shape(path, "surface_normals", _npz(path, ("surface_normals",))["surface_normals"], (len(pts), 3))
    except WorkspaceError:
        normals = None
    return pts, None if normals is None else normals.astype(np.float64)


def read_mesh(path: Path, what: str = "reconstruction") -> tuple[np.ndarray, np.ndarray]:
    """Vertices (v, 3) float64 and faces (f, 3) int64 of a stage's mesh (``io.mesh.read_triangles``),
    or a WorkspaceError naming the file and the stage that makes it."""
    require(path, what)
    try:
        return read_triangles(path)
    except InputError as err:
        raise WorkspaceError(err.problem, path) from None

def read_labelled_input(ws: Workspace, shape_id: str) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """The input shape in the normalised frame with its part labels, from Stage IV's
    WS/segmentation/ply/<id>.ply and WS/segmentation/input/<id>.npy.

    Returns
    -------
    (vertices or points (v, 3) float64, faces (f, 3) int64 or None for a point cloud,
    labels (f,) per face or (v,) per point, int64)
    """
    path = require(ws.segmentation_ply(shape_id), "labels")
    try:
        shape = read_mesh_file(path)
    except InputError as err:
        raise WorkspaceError(err.problem, path) from None
    pts = np.asarray(shape.points, np.float64)
    faces = None if shape.faces is None or len(shape.faces) == 0 else np.asarray(shape.faces, np.int64)
    lpath = require(ws.segmentation_input_labels(shape_id), "labels")
    try:
        labels = np.load(lpath, allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise WorkspaceError(f"not a readable .npy ({err})", lpath) from None
    want = len(faces) if faces is not None else len(pts)
    if labels.ndim != 1 or len(labels) != want or not np.issubdtype(labels.dtype, np.integer):
        raise WorkspaceError(f"needs {want} integer labels (one per {'face' if faces is not None else 'point'}), "
                             f"got shape {labels.shape} dtype {labels.dtype}", lpath)
    return pts, faces, labels.astype(np.int64)


def read_analysis(ws: Workspace, shape_id: str, with_D: bool = False) -> Analysis:
    """Samples, fields and eigenvalues (and D) of WS/analysis/<id>.npz, shapes checked."""
    path = require(ws.analysis(shape_id), "analysis")
    d = _npz(path, ("points", "fields", "eigenvalues") + (("D",) if with_D else ()))
    pts = _shape(path, "points", d["points"], (None, 3)).astype(np.float64)
    n = len(pts)
    fields = _shape(path, "fields", d["fields"], (None, n, 3)).astype(np.float64)
    ev = _shape(path, "eigenvalues", d["eigenvalues"], (len(fields),)).astype(np.float64)
    D = _shape(path, "D", d["D"], (n, n)) if with_D else None
    return Analysis(pts, fields, ev, D)


def read_labels(ws: Workspace, shape_id: str, n: int | None = None) -> np.ndarray:
    """Part label per analysis sample, (n,) int64, from WS/segmentation/labels/<id>.npy."""
    path = require(ws.segmentation_labels(shape_id), "labels")
    try:
        labels = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise WorkspaceError(f"not a readable .npy ({err})", path) from None
    if labels.ndim != 1 or not np.issubdtype(labels.dtype, np.integer):
        raise WorkspaceError(f"labels must be a 1-D integer array, got shape {labels.shape} dtype {labels.dtype}", path)
    if n is not None and len(labels) != n:
        raise WorkspaceError(f"{len(labels)} labels for {n} analysis samples", path)
    return labels.astype(np.int64)


def read_match(ws: Workspace, source: str, target: str) -> Match:
    """WS/matches/<source>__<target>.npz, shapes and index range checked, read as the workspace's
    config says (``match.correspondence``, the reading transfer and evaluation use)."""
    path = require(ws.match(source, target), "match")
    d = _npz(path, ("source_points", "target_points", "nearest", "weight"))
    sp = _shape(path, "source_points", d["source_points"], (None, 3)).astype(np.float64)
    n = len(sp)
    tp = _shape(path, "target_points", d["target_points"], (n, 3)).astype(np.float64)
    nearest = _shape(path, "nearest", d["nearest"], (n,))
    if not np.issubdtype(nearest.dtype, np.integer) or (n and nearest.min() < 0):
        raise WorkspaceError("nearest must hold non-negative integer indices", path)
    weight = _shape(path, "weight", d["weight"], (n,)).astype(np.float64)
    match = ws.read_config().match if ws.config_json.exists() else None
    if match is not None and match.correspondence != "paper":
        read = read_correspondence(ws, source, target, match)
        return Match(read["source_points"], read["target_points"], read["nearest"], read["weight"])
    return Match(sp, tp, nearest.astype(np.int64), weight)


def split_pair(name: str, known: set[str]) -> tuple[str, str] | None:
    """``"<src>__<tgt>"`` -> (src, tgt), preferring a split into two known ids."""
    parts = name.split("__")
    splits = [("__".join(parts[:i]), "__".join(parts[i:])) for i in range(1, len(parts))]
    for s, t in splits:
        if s in known and t in known:
            return s, t
    return splits[0] if splits else None


def best_pairs(ws: Workspace, ids: list[str]) -> tuple[list[Pair], list[str]]:
    """For each source shape with matches, the target of highest mean weight.

    Returns
    -------
    (pairs sorted by source id, notes on unreadable match files)
    """
    notes: list[str] = []
    best: dict[str, Pair] = {}
    if not ws.matches_dir.is_dir():
        return [], notes
    known = set(ids)
    for path in sorted(ws.matches_dir.glob("*__*.npz")):
        if path.name.startswith("."):
            continue
        st = split_pair(path.stem, known)
        if st is None:
            continue
        try:
            w = _shape(path, "weight", _npz(path, ("weight",))["weight"], (None,)).astype(np.float64)
        except WorkspaceError as err:
            notes.append(str(err))
            continue
        mean = float(np.nanmean(w)) if np.isfinite(w).any() else float("nan")
        cur = best.get(st[0])
        if cur is None or (np.isfinite(mean) and not mean <= cur.mean_weight):
            best[st[0]] = Pair(st[0], st[1], mean)
    return [best[s] for s in sorted(best)], notes


def interpolation_meshes(folder: Path) -> list[Path]:
    """The ``<k>.ply`` (or ``t_<k>.ply``) files of an interpolation folder, in order of k."""
    if not folder.is_dir():
        return []
    files = [p for p in folder.glob("*.ply") if not p.name.startswith(".")]

    def key(p: Path):
        m = re.search(r"(\d+)$", p.stem)
        return (0, int(m.group(1)), p.stem) if m else (1, 0, p.stem)

    return sorted(files, key=key)


def interpolation_times(folder: Path, count: int) -> list[float] | None:
    """The t of each mesh from ``interpolation.json`` (when it lists ``count`` of them)."""
    path = folder / "interpolation.json"
    if not path.exists():
        return None
    try:
        t = read_json(path).get("t")
    except (WorkspaceError, AttributeError):
        return None
    if isinstance(t, list) and len(t) == count and all(isinstance(x, (int, float)) for x in t):
        return [float(x) for x in t]
    return None


def interpolation_pairs(base: Path) -> list[str]:
    """Names ``<src>__<tgt>`` of the interpolation folders under ``base`` that hold meshes."""
    if not base.is_dir():
        return []
    return sorted(p.name for p in base.iterdir() if p.is_dir() and interpolation_meshes(p))


def read_iou(ws: Workspace) -> tuple[dict[str, float], int | None]:
    """Per-shape IoU and the number of parts from WS/segmentation/summary.json ({} / None if absent)."""
    path = ws.segmentation_summary
    if not path.exists():
        return {}, None
    data = read_json(path)
    if not isinstance(data, dict):
        raise WorkspaceError("must hold a JSON object", path)
    iou = data.get("iou") or {}
    if not isinstance(iou, dict):
        raise WorkspaceError("'iou' must map shape ids to numbers", path)
    out = {}
    for k, v in iou.items():
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            out[str(k)] = float(v)
    parts = data.get("num_parts")
    return out, parts if isinstance(parts, int) and not isinstance(parts, bool) else None


def read_metrics(ws: Workspace) -> dict:
    """WS/metrics.json as a dict of metric name -> entry."""
    data = read_json(require(ws.metrics_json, "metrics"))
    if not isinstance(data, dict):
        raise WorkspaceError("must hold a JSON object of metric name -> entry", ws.metrics_json)
    return data


def compact_json(value, limit: int = 120) -> str:
    """One-line JSON of a value, cut to ``limit`` characters."""
    text = json.dumps(value, default=str, separators=(",", ":"))
    return text if len(text) <= limit else text[: limit - 1] + "…"
