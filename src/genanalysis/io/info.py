"""``genanalysis info``: summary of a file or dataset folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from genanalysis.errors import GenAnalysisError
from genanalysis.io.dataset import Dataset, load, scan
from genanalysis.progress import tqdm


def summarize(path: str | Path, check: bool = True) -> dict[str, Any]:
    """Detect the format of ``path`` and summarise it as a JSON-ready dict.

    Keys: ``path``, ``format`` (layout family), ``entry_formats`` (reader ->
    count), ``num_shapes``, ``categories`` (name -> count), ``labels``
    (category -> sorted label values, as stored in the label files), ``splits``
    (split -> count), ``problems`` (files that could not be read), ``notes``
    (layout facts), and ``datasets`` (one summary per layout of a folder holding
    several; their own ``labels`` keep label numberings of different layouts
    apart). For a single file the shape is loaded and ``shape`` describes it. For a folder,
    ``check`` reads every shape too, so ``problems`` also lists the files that are found but
    do not load (what ``prepare`` would skip).

    Raises
    ------
    InputError
        Missing path, unknown format, folder without shapes, or (single file) a bad file.
    """
    path = Path(path)
    ds = scan(path)
    out = _summary(ds)
    out["path"] = str(path)
    if ds.parts:
        out["datasets"] = [_summary(p) for p in ds.parts]
    if check and not path.is_file():
        for entry in tqdm(ds.entries, desc="info: reading", unit="shape", leave=False):
            try:
                load(entry)
            except GenAnalysisError as err:
                out["problems"].append(str(err) if err.path is not None else f"{entry.path}: {err.problem}")
    if path.is_file():
        shape = load(ds.entries[0])
        out["shape"] = _shape_summary(shape)
        if shape.labels is not None and not out["labels"].get(_cat(shape.category)):
            out["labels"] = {_cat(shape.category): sorted(int(v) for v in np.unique(shape.labels))}
    return out


def _cat(category: str | None) -> str:
    return category if category is not None else "unknown"


def _summary(ds: Dataset) -> dict[str, Any]:
    formats: dict[str, int] = {}
    for e in ds.entries:
        formats[e.format] = formats.get(e.format, 0) + 1
    return {"format": ds.format, "root": ds.root, "entry_formats": dict(sorted(formats.items())),
            "num_shapes": len(ds), "categories": ds.categories, "labels": ds.labels, "splits": ds.splits,
            "problems": list(ds.problems), "notes": dict(ds.notes)}


def _shape_summary(shape) -> dict[str, Any]:
    pts = np.asarray(shape.points)
    out = {"id": shape.id, "format": shape.format, "category": shape.category, "num_points": int(len(pts)),
           "num_faces": None if shape.faces is None else int(len(shape.faces)),
           "has_normals": shape.normals is not None,
           "bbox_min": [float(v) for v in pts.min(axis=0)], "bbox_max": [float(v) for v in pts.max(axis=0)],
           "num_labels": None if shape.labels is None else int(len(np.unique(shape.labels))),
           "label_base": shape.label_base,
           "label_names": {str(k): v for k, v in shape.label_names.items()}}
    if "segmentations" in shape.extra:
        out["num_segmentations"] = len(shape.extra["segmentations"])
    if "keypoints" in shape.extra:
        out["num_keypoints"] = int(len(shape.extra["keypoints"]["semantic_id"]))
    if "edges" in shape.extra:
        out["num_edges"] = int(len(shape.extra["edges"]))
    if "regions" in shape.extra:
        out["regions"] = list(shape.extra["region_names"])
    return out


def format_summary(summary: dict[str, Any]) -> str:
    """Human-readable text of :func:`summarize`'s dict."""
    lines = [f"{summary['path']}: {summary['format']} ({', '.join(f'{k} {v}' for k, v in summary['entry_formats'].items())})",
             f"  shapes: {summary['num_shapes']} in {len(summary['categories'])} categories"]
    for cat, n in summary["categories"].items():
        labels = summary["labels"].get(cat)
        lab = "" if not labels else f"  labels {_ranges(labels)}"
        lines.append(f"    {cat:<16} {n:>5}{lab}")
    if summary["splits"]:
        lines.append("  splits: " + ", ".join(f"{k} {v}" for k, v in summary["splits"].items()))
    for key, value in summary.get("notes", {}).items():
        lines.append(f"  {key.replace('_', ' ')}: {value}")
    for sub in summary.get("datasets", []):
        lines.append(f"  part {sub['root']}: {sub['format']}, {sub['num_shapes']} shapes")
    if "shape" in summary:
        s = summary["shape"]
        kind = f"{s['num_faces']} faces" if s["num_faces"] is not None else "point cloud"
        lines.append(f"  shape {s['id']}: {s['num_points']} points, {kind}"
                     + (f", {s['num_labels']} labels" if s["num_labels"] is not None else ""))
    if summary["problems"]:
        lines.append(f"  problems ({len(summary['problems'])}):")
        lines += [f"    {p}" for p in summary["problems"][:20]]
    return "\n".join(lines)


def _ranges(values: list[int]) -> str:
    """[0, 1, 2, 5] -> '0-2,5'."""
    out, start, prev = [], None, None
    for v in values:
        if start is None:
            start = prev = v
        elif v == prev + 1:
            prev = v
        else:
            out.append(f"{start}-{prev}" if prev != start else f"{start}")
            start = prev = v
    if start is not None:
        out.append(f"{start}-{prev}" if prev != start else f"{start}")
    return ",".join(out)
