"""The ``segment`` and ``export-labels`` stages: Stage IV over the analysed collection (DESIGN §8).

``segment`` over-segments every analysed shape (``WS/segmentation/overseg/<id>.npy``),
links the segments of similar shapes through the Stage III matches, co-segments
the collection and writes

    WS/segmentation/labels/<id>.npy   part per analysis sample, (n,) int64
    WS/segmentation/input/<id>.npy    part per input point (point clouds) or face (meshes), input order
    WS/segmentation/ply/<id>.ply      the input shape in the normalised frame, labelled
    WS/segmentation/summary.json      num_parts, ids, per-shape label counts, settings

``export-labels`` writes ``<id>.txt`` (one integer per input point or face) to a folder.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from genanalysis import provenance
from genanalysis.analysis.angle_distance import normal_angle_distance
from genanalysis.analysis.stage import read_analysis
from genanalysis.config import Config, MatchConfig
from genanalysis.errors import ConfigError, GenAnalysisError, InputError, WorkspaceError
from genanalysis.io.dataset import Entry, load
from genanalysis.io.writers import write_ply
from genanalysis.matching.stage import READ_TIME_SETTINGS, match_purpose, read_correspondence
from genanalysis.progress import tqdm
from genanalysis.sdf.normalize import to_frame
from genanalysis.segmentation.affinity import Correspondence
from genanalysis.segmentation.cosegment import cosegment
from genanalysis.segmentation.overseg import oversegment
from genanalysis.segmentation.transfer import surface_face_labels, transfer_face_labels, transfer_point_labels
from genanalysis.stage_report import StageReport
from genanalysis.workspace import (Workspace, atomic_save_npy, atomic_write_json, atomic_write_text, is_readable,
    load_arrays, read_json)


def record_entry(record: dict[str, Any]):
    """The :class:`~genanalysis.io.Entry` of a shapes.json record (to re-read the input shape)."""
    return Entry(id=str(record["id"]), path=str(record.get("source_path") or record["source"]),
                 category=record.get("category"), split=record.get("official_split"),
                 format=str(record["format"]), files=dict(record.get("files") or {}), key=record.get("key"))


def read_input_shape(record: dict[str, Any]):
    """The input shape of a record, with its points in the normalised frame ``(x - center) * scale``."""
    shape = load(record_entry(record))
    shape.points = to_frame(record, shape.points)
    return shape


def input_labels(shape, sample_points: np.ndarray, sample_labels: np.ndarray, mapping: str = "surface",
                 smoothness: float = 3.0) -> np.ndarray:
    """Labels of the input shape's faces (meshes) or points (point clouds) from labelled samples
    (normalised frame). Meshes: ``"surface"``, the samples on each face vote, the rest of the
    mesh is filled along its adjacency and a graph cut of weight ``smoothness`` moves the
    boundaries onto concave creases (``surface_face_labels``); ``"centroid"``, the sample
    nearest each face's centroid. Point clouds: the nearest sample."""
    if shape.faces is not None and len(shape.faces):
        faces = np.asarray(shape.faces, np.int64)
        if mapping == "surface":
            return surface_face_labels(sample_points, sample_labels, shape.points, faces, smoothness=smoothness)
        return transfer_face_labels(sample_points, sample_labels, shape.points, faces)
    return transfer_point_labels(sample_points, sample_labels, shape.points)


def shape_distance(analysis: dict[str, np.ndarray], tangent_cue: bool) -> np.ndarray:
    """D of the analysis, or the No-TanAnal normal-angle distance when ``tangent_cue`` is False."""
    if tangent_cue:
        return np.asarray(analysis["D"], np.float64)
    return np.asarray(normal_angle_distance(analysis["points"], analysis["normals"], analysis["neighbors"]),
                      np.float64)


def _settings(cfg: Config, num_parts: int | None) -> dict[str, Any]:
    sc = cfg.segment
    return cosegment_options(cfg) | {"num_oversegments": sc.num_oversegments, "tangent_cue": sc.tangent_cue,
                                     "requested_parts": num_parts, "input_mapping": sc.input_mapping,
                                     "input_smoothness": sc.input_smoothness,
                                     "correspondence": _read_settings(cfg)}


def stage4_matches(cfg: Config) -> MatchConfig:
    """How Stage IV reads the matches: ``cfg.match`` with ``segment.correspondence``."""
    return dataclasses.replace(cfg.match, correspondence=cfg.segment.correspondence)


def _read_settings(cfg: Config) -> dict[str, Any]:
    """How Stage IV reads the matches (``segment.correspondence`` and the ``match.*`` reading settings)."""
    match = stage4_matches(cfg)
    if match.correspondence == "paper":
        return {"correspondence": "paper"}
    return {k: getattr(match, k) for k in READ_TIME_SETTINGS if k != "neighbours"}


def stored_oversegments(path: Path, num_samples: int, num_segments: int) -> np.ndarray | None:
    """The over-segment ids saved at ``path`` when they load and fit (n samples, m segments), else None."""
    try:
        seg = load_arrays(path, "over-segmentation")
    except WorkspaceError:
        return None
    return seg if seg.shape == (num_samples,) and seg.size and seg.max() + 1 == num_segments else None


def cosegment_options(cfg: Config) -> dict[str, Any]:
    """The keyword arguments of ``cosegment`` that the config sets (all but num_parts)."""
    sc = cfg.segment
    return {"num_similar": sc.num_similar, "cross_weight": sc.cross_weight, "k": cfg.analysis.k,
            "mirror_weight": sc.mirror_weight, "within_exponent": sc.within_exponent} | clustering_options(cfg)


def clustering_options(cfg: Config) -> dict[str, Any]:
    """The keyword arguments of ``cluster_segments`` that the config sets (all but num_parts)."""
    sc = cfg.segment
    return {"max_parts": sc.max_parts, "min_parts": sc.min_parts, "clustering": sc.clustering,
            "project_shapes": sc.project_shapes, "embedding_columns": sc.embedding_columns,
            "over_clustering": sc.over_clustering, "num_parts_rule": sc.num_parts_rule,
            "assignment": sc.assignment}


def segment_stage(ws: Workspace | str | Path, cfg: Config, num_parts: int | None = None,
                  force: bool = False) -> StageReport:
    """Co-segment every analysed shape; see the module docstring for the outputs.

    Parameters
    ----------
    num_parts : K, or None for ``cfg.segment.num_parts`` (None there: chosen automatically).
    force : redo even when summary.json already covers the analysed shapes with the same settings.

    Returns
    -------
    StageReport: ``done`` (the ids, when segmented now) or ``skipped`` (when up to date),
    ``failed`` (id -> message: input shapes whose labels could not be mapped back),
    ``details`` ``num_parts`` and ``ids``.

    Raises
    ------
    ConfigError when ``num_parts`` exceeds what the collection allows (nothing is written).
    """
    ws = Workspace(ws)
    sc = cfg.validate().segment  # a config changed in code is checked like one read from a file
    num_parts = sc.num_parts if num_parts is None else num_parts
    records = ws.records_by_id()
    ids = [i for i in records if ws.analysis(i).exists()]
    if not ids:
        raise WorkspaceError("no analysed shapes to segment (run `genanalysis analyze` first)", ws.analysis_dir)
    settings = _settings(cfg, num_parts)
    # Stage III's pairs only: matches made for a transfer (purpose "transfer") do not link shapes here
    linked = [(a, b) for a in ids for b in ids
              if a != b and ws.match(a, b).exists() and match_purpose(ws.match(a, b)) == "match"]
    match_names = sorted(f"{a}__{b}" for a, b in linked)
    previous = read_json(ws.segmentation_summary) if ws.segmentation_summary.exists() else {}
    inputs = _inputs(ws, ids, match_names)
    if not force and previous and _up_to_date(ws, previous, ids, settings, match_names, inputs):
        return StageReport("segment", skipped=ids, failed=previous.get("failed", {}),
                           details={"num_parts": previous["num_parts"], "ids": ids})
    # over-segments depend on the distance cue, m and k only: reuse them when those are unchanged
    same_cue = bool(previous) and all(previous.get("settings", {}).get(key) == settings[key]
                                      for key in ("num_oversegments", "tangent_cue", "k"))

    analyses = [read_analysis(ws, i) for i in ids]
    counts = [len(a["points"]) for a in analyses]
    m = sc.num_oversegments
    total = sum(min(m, c) for c in counts)
    if num_parts is not None:
        if num_parts < 1:
            raise ConfigError(f"--parts {num_parts}: need at least 1 part", ws.segmentation_dir)
        if num_parts > total:
            raise ConfigError(f"--parts {num_parts} is larger than possible: the collection has {total} "
                              f"over-segments ({len(ids)} shapes x at most {m})", ws.segmentation_dir)
    distances, segments = [], []
    for shape_id, a in tqdm(list(zip(ids, analyses)), desc="over-segment"):
        D = shape_distance(a, sc.tangent_cue)
        seg_path = ws.segmentation_overseg(shape_id)
        seg = None
        same_analysis = (previous.get("inputs") or {}).get(f"analysis/{shape_id}") == inputs[f"analysis/{shape_id}"]
        if same_cue and same_analysis and not force and seg_path.exists():
            seg = stored_oversegments(seg_path, len(a["points"]), min(m, len(a["points"])))
        if seg is None:
            seg = oversegment(D, a["points"], min(m, len(a["points"])), k=cfg.analysis.k)
            atomic_save_npy(seg_path, seg.astype(np.int64))
        distances.append(D)
        segments.append(seg)
    index = {i: s for s, i in enumerate(ids)}
    correspondences = {}
    for a, b in linked:
        mt = read_correspondence(ws, a, b, stage4_matches(cfg))
        nearest = np.asarray(mt["nearest"], np.int64)
        if nearest.shape != (counts[index[a]],) or (nearest.size and nearest.max() >= counts[index[b]]):
            tqdm.write(f"genanalysis: ignored {ws.match(a, b)}: it does not fit the current analyses")
            continue
        correspondences[(index[a], index[b])] = Correspondence(nearest, np.asarray(mt["weight"], np.float64))
    result = cosegment(distances, segments, [a["points"] for a in analyses], correspondences,
                       num_parts=num_parts, **cosegment_options(cfg))
    failed: dict[str, str] = {}
    per_shape: dict[str, dict[str, int]] = {}
    for shape_id, a, labels in zip(ids, analyses, result.sample_labels):
        labels = np.asarray(labels, np.int64)
        atomic_save_npy(ws.segmentation_labels(shape_id), labels)
        per_shape[shape_id] = {str(k): int(v) for k, v in zip(*np.unique(labels, return_counts=True))}
        try:
            _write_input_labels(ws, cfg, records[shape_id], a["points"], labels)
        except GenAnalysisError as err:
            failed[shape_id] = str(err)
            tqdm.write(f"genanalysis: labels of {shape_id} not mapped to its input: {err}")
    for shape_id in set(records) - set(ids):  # segmented before, not analysed now: nothing of theirs is current
        for path in (ws.segmentation_labels(shape_id), ws.segmentation_overseg(shape_id),
                     ws.segmentation_input_labels(shape_id), ws.segmentation_ply(shape_id)):
            path.unlink(missing_ok=True)
    summary = {"num_parts": int(result.num_parts), "ids": ids, "label_counts": per_shape,
               "matches_used": len(correspondences), "matches": match_names, "settings": settings, "failed": failed,
               "k_scores": result.k_scores.tolist(), "inputs": inputs}
    atomic_write_json(ws.segmentation_summary, summary)
    return StageReport("segment", done=ids, failed=failed, details={"num_parts": int(result.num_parts), "ids": ids})


def _inputs(ws: Workspace, ids: list[str], match_names: list[str]) -> dict[str, str | None]:
    """Content digest of every analysis and match Stage IV reads (:mod:`genanalysis.provenance`)."""
    return {f"analysis/{i}": provenance.file_digest(ws.analysis(i)) for i in ids} | \
        {f"matches/{m}": provenance.file_digest(ws.matches_dir / f"{m}.npz") for m in match_names}


def _up_to_date(ws: Workspace, summary: dict, ids: list[str], settings: dict, match_names: list[str],
                inputs: dict[str, str | None]) -> bool:
    """Whether summary.json was made from the same shapes, settings, analyses and matches."""
    if summary.get("ids") != ids or summary.get("settings") != settings or summary.get("matches") != match_names:
        return False
    outputs = [p for i in ids for p in (ws.segmentation_labels(i), ws.segmentation_overseg(i))]
    if not all(is_readable(p) for p in outputs):  # a damaged output is made again
        return False
    return summary.get("inputs") == inputs


def _write_input_labels(ws: Workspace, cfg: Config, record: dict[str, Any], sample_points: np.ndarray,
                        sample_labels: np.ndarray) -> None:

    shape = read_input_shape(record)
    labels = input_labels(shape, sample_points, sample_labels, cfg.segment.input_mapping,
                          cfg.segment.input_smoothness)
    atomic_save_npy(ws.segmentation_input_labels(str(record["id"])), labels)
    is_mesh = shape.faces is not None and len(shape.faces) > 0
    write_ply(ws.segmentation_ply(str(record["id"])), shape.points, shape.faces if is_mesh else None,
              labels=labels, label_on="face" if is_mesh else "vertex")


def export_labels(ws: Workspace | str | Path, out: str | Path | None = None) -> StageReport:
    """Write ``<out>/<id>.txt`` (default WS/segmentation/export): one label per input point or face.

    Returns
    -------
    StageReport: ``done`` (ids written), ``details`` ``out`` (folder) and ``counts`` (id -> number of labels).
    """
    ws = Workspace(ws)
    ws.require(ws.segmentation_summary, "segmentation", "genanalysis segment")
    summary = read_json(ws.segmentation_summary)
    folder = Path(out) if out is not None else ws.exported_labels_dir
    if folder.exists() and not folder.is_dir():
        raise InputError("is not a folder", folder)
    written, counts = [], {}
    for shape_id in summary.get("ids", []):
        path = ws.segmentation_input_labels(shape_id)
        if not path.exists():
            continue
        labels = load_arrays(path, "input labels")
        atomic_write_text(folder / f"{shape_id}.txt", "".join(f"{int(v)}\n" for v in labels))
        written.append(shape_id)
        counts[shape_id] = int(labels.size)
    if not written:
        raise WorkspaceError("no per-input labels to export (rerun `genanalysis segment`)", ws.segmentation_dir)
    return StageReport("export-labels", done=written, details={"out": str(folder), "counts": counts})
