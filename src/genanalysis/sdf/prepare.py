"""The ``prepare`` stage: normalise every shape of a collection and sample its SDF (DESIGN §4.1, §3).

Writes ``WS/samples/<id>.npz`` (points, sdf, surface_points, surface_normals,
center, scale; float32), ``WS/shapes.json`` and ``WS/config.json``. Every run,
whatever its shard, loads and checks every shape (cheap next to sampling) so that
``shapes.json`` is the same whole list from any shard; only the shard's own
shapes are sampled. A shape whose samples exist is skipped unless ``force``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import zlib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Iterator, NamedTuple

import numpy as np

from genanalysis import provenance
from genanalysis.config import Config, DataConfig
from genanalysis.errors import ConfigError, GenAnalysisError, InputError, WorkspaceError
from genanalysis.io import load, scan
from genanalysis.io.shape import Shape
from genanalysis.procedural.make import make_shapes
from genanalysis.progress import tqdm
from genanalysis.sdf.mesh import sample_sdf_mesh
from genanalysis.sdf.normalize import Normalization, normalization, normalize
from genanalysis.sdf.normals import estimate_normals
from genanalysis.sdf.pointcloud import sample_sdf_pointcloud
from genanalysis.sdf.repair import repair_mesh
from genanalysis.sdf.sampling import SdfSamples
from genanalysis.stage_report import StageReport
from genanalysis.workspace import Workspace, atomic_save_npz, is_readable, read_json, shard_items

BUILTIN_COUNT = 16
"""Shapes made by ``builtin:<family>`` when no count is given."""


class PreparedShape(NamedTuple):
    """A shape in the normalised frame, ready for SDF sampling.

    Attributes
    ----------
    norm : Normalization
        Input units -> normalised frame.
    points : (n, 3) float64
        Normalised (repaired) mesh vertices, or point-cloud points.
    faces : (m, 3) int64 or None
        Repaired triangles; None for a point cloud.
    normals : (n, 3) float64 or None
        Point-cloud normals (given or estimated); None for a mesh.
    sign : str
        ``"winding_number"``, ``"normals"`` or ``"estimated_normals"``.
    watertight : bool or None
        For meshes, after repair.
    repair : list of str
        What the repair changed.
    """

    norm: Normalization
    points: np.ndarray
    faces: np.ndarray | None
    normals: np.ndarray | None
    sign: str
    watertight: bool | None
    repair: list[str]


def shape_rng(seed: int, shape_id: str) -> np.random.Generator:
    """The sampling RNG of one shape: depends on the seed and the id only (not on shard or order)."""
    return np.random.default_rng([int(seed), zlib.crc32(shape_id.encode("utf-8"))])


def prepare_shape(shape: Shape, cfg: DataConfig, rng: np.random.Generator) -> PreparedShape:
    """Normalise a shape; repair a mesh or orient a point cloud (raises InputError if impossible)."""
    norm = normalization(shape.points, cfg.margin)
    points = normalize(shape.points, norm)
    if shape.is_mesh:
        fixed = repair_mesh(points, shape.faces, repair=cfg.repair, max_ambiguous=cfg.max_ambiguous, rng=rng)
        return PreparedShape(norm, fixed.vertices, fixed.faces, None, "winding_number", fixed.watertight,
                             fixed.actions)
    if shape.normals is not None:
        return PreparedShape(norm, points, None, np.asarray(shape.normals, dtype=np.float64), "normals", None, [])
    return PreparedShape(norm, points, None, estimate_normals(points, cfg.normal_k), "estimated_normals", None,
                         [f"estimated normals (PCA on {cfg.normal_k} nearest points, oriented by ray visibility)"])


def sample_prepared(prepared: PreparedShape, cfg: DataConfig, rng: np.random.Generator) -> SdfSamples:
    """SDF samples of a prepared shape (mesh or oriented point cloud)."""
    if prepared.faces is not None:
        samples = sample_sdf_mesh(prepared.points, prepared.faces, cfg, rng)
    else:
        samples = sample_sdf_pointcloud(prepared.points, prepared.normals, cfg, rng)
    if not all(np.isfinite(a).all() for a in samples):
        raise InputError("SDF samples have non-finite values")
    return samples


def _label_info(shape: Shape) -> dict[str, Any] | None:
    if shape.labels is None:
        return None
    labels = np.asarray(shape.labels)
    if shape.extra.get("label_on") in ("vertex", "face"):
        kind = "point" if shape.extra["label_on"] == "vertex" else "face"
    elif shape.is_mesh and len(labels) == len(shape.faces):
        kind = "face"
    elif len(labels) == len(shape.points):
        kind = "point"
    else:
        kind = "other"  # e.g. MeshCNN's per-edge labels
    return {"per": kind, "count": int(len(labels)), "values": sorted(int(v) for v in np.unique(labels)),
            "base": getattr(shape, "label_base", None), "names": {str(k): v for k, v in shape.label_names.items()}}


def _source_digest(path: str | Path) -> str | None:
    """Content digest of a shape's source file (None for a folder or a missing file)."""
    return provenance.file_digest(path) if Path(path).is_file() else None


def _record(entry: Any, shape: Shape, prepared: PreparedShape) -> dict[str, Any]:
    source = str(entry.path)
    return {
        "id": entry.id,
        "source": source,
        "source_path": str(Path(source).resolve()),
        "source_digest": _source_digest(source),
        "format": entry.format or shape.format,
        "category": entry.category if entry.category is not None else shape.category,
        "split": None,
        "official_split": entry.split,
        "key": getattr(entry, "key", None),
        # absolute, so the workspace works from any working directory
        "files": {k: str(Path(v).resolve()) for k, v in (getattr(entry, "files", None) or {}).items()},
        "center": [float(c) for c in prepared.norm.center],
        "scale": float(prepared.norm.scale),
        "kind": "mesh" if shape.is_mesh else "pointcloud",
        "num_points": int(len(shape.points)),
        "num_faces": int(len(shape.faces)) if shape.is_mesh else 0,
        "sign": prepared.sign,
        "watertight": prepared.watertight,
        "repair": prepared.repair,
        "labels": _label_info(shape),
        "extra_keys": sorted(shape.extra),
    }


class _Task(NamedTuple):
    entry: Any
    cfg: DataConfig
    out: str
    sample: bool
    force: bool


class _Outcome(NamedTuple):
    id: str
    record: dict[str, Any] | None
    status: str
    """"sampled", "skipped" (samples existed), "checked" (other shard) or "failed"."""
    problem: str | None


def _process(task: _Task) -> _Outcome:
    entry, cfg = task.entry, task.cfg
    rng = shape_rng(cfg.seed, entry.id)
    try:
        try:
            shape = load(entry)
        except (OSError, ValueError, EOFError) as err:
            raise InputError(f"cannot read ({type(err).__name__}: {err})") from None
        prepared = prepare_shape(shape, cfg, rng)
        record = _record(entry, shape, prepared)
        out = Path(task.out)
        if not task.sample:
            return _Outcome(entry.id, record, "checked", None)
        if is_readable(out) and not task.force:
            return _Outcome(entry.id, record, "skipped", None)
        samples = sample_prepared(prepared, cfg, rng)
        atomic_save_npz(out, **samples._asdict(), center=prepared.norm.center.astype(np.float32),
                        scale=np.float32(prepared.norm.scale))
        return _Outcome(entry.id, record, "sampled", None)
    except GenAnalysisError as err:
        where = err.path or str(entry.path)
        return _Outcome(entry.id, None, "failed", f"{where}: {err.problem}")


def _run(tasks: list[_Task], workers: int) -> Iterator[_Outcome]:
    if workers <= 1 or len(tasks) <= 1:
        yield from map(_process, tasks)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        yield from pool.map(_process, tasks, chunksize=1)


def resolve_data(data: str, ws: Workspace, cfg: Config, force: bool = False) -> Path:
    """The dataset path of ``data``; ``builtin:<family>[:<count>]`` first makes the shapes in WS/data/<family>."""
    if not data.startswith("builtin:"):
        return Path(data)
    parts = data.split(":")
    if len(parts) not in (2, 3) or not parts[1]:
        raise InputError(f"expected builtin:<family>[:<count>], got {data!r}")
    family = parts[1]
    try:
        count = int(parts[2]) if len(parts) == 3 else BUILTIN_COUNT
    except ValueError:
        raise InputError(f"count in {data!r} must be an integer") from None
    if count < 1:
        raise InputError(f"count in {data!r} must be positive")
    folder = ws.builtin_data(family)
    if force or not _same_procedural(folder, family, count, cfg.data.seed):
        make_shapes(family, count, cfg.data.seed, folder, progress=False)
    return folder


def _same_procedural(folder: Path, family: str, count: int, seed: int) -> bool:
    """Whether ``folder`` already holds the procedural shapes (family, count, seed) asked for."""
    try:
        data = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and (data.get("family"), data.get("count"), data.get("seed")) == (family, count, seed)


def assign_splits(records: list[dict[str, Any]], test_count: int) -> None:
    """Set ``split`` in place: official splits if any (test -> test, train/val -> train), else last ``test_count``."""
    if any(r["official_split"] for r in records):
        for r in records:
            r["split"] = "test" if r["official_split"] == "test" else "train"
        return
    if test_count < 0:
        raise ConfigError(f"test count must be non-negative, got {test_count}")
    if records and test_count >= len(records):
        raise ConfigError(f"test count {test_count} leaves no training shape (only {len(records)} shapes)")
    for i, r in enumerate(sorted(records, key=lambda r: r["id"])):
        r["split"] = "test" if i >= len(records) - test_count else "train"


def _check_workspace(ws: Workspace, cfg: Config, force: bool) -> None:
    if ws.root.exists() and not ws.root.is_dir():
        raise WorkspaceError("is not a folder", ws.root)
    if force or not ws.config_json.exists():
        return
    old = read_json(ws.config_json).get("data")
    new = json.loads(json.dumps(dataclasses.asdict(cfg.data)))
    if isinstance(old, dict):
        old = {k: v for k, v in old.items() if k != "test_count"}
        new.pop("test_count", None)
        changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        if changed:
            raise WorkspaceError(f"was prepared with other data settings ({', '.join(changed)}); "
                                 "use --force to resample, or another workspace", ws.config_json)


def _check_collection(ws: Workspace, entries: list[Any], force: bool) -> None:
    """A workspace holds one collection, which may grow: refuse data that shares no shape with
    it, or that gives one of its shapes another source file (``--force`` replaces it)."""
    if force or not ws.shapes_json.exists():
        return
    old = ws.records_by_id()
    if not old:
        return
    new = {e.id: e for e in entries}
    hint = "use another --workspace, or --force to replace its results"
    if not set(old) & set(new):
        raise WorkspaceError(f"holds another collection ({len(old)} shapes, e.g. {next(iter(old))!r}; the data's "
                             f"{len(new)} shapes, e.g. {next(iter(new))!r}, are none of them); {hint}", ws.shapes_json)
    for i in sorted(set(old) & set(new)):
        was, now = old[i].get("source_digest"), _source_digest(new[i].path)
        if was is not None and now is not None and was != now:
            raise WorkspaceError(f"shape {i!r} was prepared from another file than {new[i].path} (its content "
                                 f"differs); {hint}", ws.shapes_json)


def _report(line: str) -> None:
    tqdm.write(f"genanalysis: skipped {line}", file=sys.stderr)


def prepare_stage(data: str, workspace: str | Path, cfg: Config, shard: tuple[int, int] = (0, 1),
                  force: bool = False, test_count: int | None = None, workers: int = 1,
                  progress: bool = True) -> StageReport:
    """Normalise and sample the SDF of every shape of ``data`` into ``workspace``.

    Parameters
    ----------
    data : str
        Dataset folder or file that :func:`genanalysis.io.scan` reads, or
        ``builtin:<family>[:<count>]``.
    workspace : str or Path
    cfg : Config
        ``cfg.data`` drives the sampling; the whole config goes to WS/config.json.
    shard : (i, N)
        Sample only every N-th shape starting at i (in id order).
    force : bool
        Resample shapes whose samples exist.
    test_count : int, optional
        Overrides ``cfg.data.test_count``.
    workers : int
        Worker processes.
    progress : bool
        Show a progress bar.

    Returns
    -------
    StageReport
        ``done``: the ids sampled now; ``skipped``: those whose samples existed; ``failed``:
        id (or unlisted file) -> "file: problem" for each bad shape of this shard (shard 0 also
        reports the files the scan could not read); ``details``: ``shapes`` (records written),
        ``checked`` (ids of other shards), ``repaired`` (id -> what the repair changed, for the
        shapes sampled now; also printed), ``workspace``.
    """
    ws = Workspace(workspace)
    if test_count is not None:
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, test_count=int(test_count)))
    if cfg.data.test_count < 0:
        raise ConfigError(f"'data.test_count' must be non-negative, got {cfg.data.test_count}")
    if workers < 1:
        raise ConfigError(f"workers must be at least 1, got {workers}")
    _check_workspace(ws, cfg, force)
    dataset = scan(resolve_data(data, ws, cfg, force))
    entries = sorted(dataset.entries, key=lambda e: e.id)
    if not entries:
        raise InputError("no shapes found", data)
    ids = [e.id for e in entries]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise InputError(f"shape ids are not unique ({', '.join(dup[:5])})", data)
    if cfg.data.test_count >= len(entries):
        raise ConfigError(f"test count {cfg.data.test_count} leaves no training shape ({len(entries)} shapes)")
    _check_collection(ws, entries, force)
    own = {e.id for e in shard_items(entries, shard)}
    tasks = [_Task(e, cfg.data, str(ws.samples(e.id)), e.id in own, force) for e in entries]

    records: list[dict[str, Any]] = []
    report = StageReport("prepare", details={"checked": [], "repaired": {}, "workspace": str(ws.root)})
    if shard[0] == 0:  # files the scan could not list: reported once, by the first shard
        for problem in getattr(dataset, "problems", []):
            report.failed[problem.split(": ")[0]] = problem
            _report(problem)
    bar = tqdm(_run(tasks, workers), total=len(tasks), desc="prepare", unit="shape", disable=not progress,
               file=sys.stderr)
    repaired = report.details["repaired"]
    for outcome in bar:
        if outcome.record is not None:
            records.append(outcome.record)
            {"sampled": report.done, "skipped": report.skipped, "checked": report.details["checked"]}[
                outcome.status].append(outcome.id)
            if outcome.status == "sampled" and outcome.record.get("repair"):
                repaired[outcome.id] = list(outcome.record["repair"])
                tqdm.write(f"genanalysis: {outcome.id}: {'; '.join(repaired[outcome.id])}", file=sys.stderr)
        elif outcome.id in own:
            report.failed[outcome.id] = outcome.problem
            _report(outcome.problem)
    assign_splits(records, cfg.data.test_count)
    ws.root.mkdir(parents=True, exist_ok=True)
    ws.write_shapes(records)
    ws.write_config(cfg)
    report.details["shapes"] = len(records)
    return report

