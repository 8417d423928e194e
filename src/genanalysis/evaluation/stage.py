"""The ``evaluate`` stage: compute one protocol's metric and merge it into WS/metrics.json.

Protocols are a plain dict, name -> function ``(ws, cfg, gt) -> metrics entry``;
add a protocol by adding an entry to :data:`PROTOCOLS` (and an alias to
:data:`ALIASES` if wanted).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Callable

import numpy as np

from genanalysis.config import Config
from genanalysis.errors import ConfigError, GenAnalysisError, InputError, WorkspaceError
from genanalysis.evaluation.chamfer import (FAR_FACTOR, NUM_POINTS, chamfer_l2, far_from_input, sample_mesh_points,
                                           subsample_points)
from genanalysis.evaluation.coseg_stage import coseg_daenet_protocol, coseg_vote_protocol
from genanalysis.evaluation.procedural import procedural_gt_protocol
from genanalysis.evaluation.transfer_stage import label_transfer_protocol, pck_protocol, region_protocol
from genanalysis.io.mesh import MESH_SUFFIXES, SCENE_SUFFIXES, read_triangles
from genanalysis.progress import tqdm
from genanalysis.sdf.normalize import to_frame
from genanalysis.stage_report import StageReport
from genanalysis.workspace import Workspace, atomic_write_text

def ground_truth_points(ws: Workspace, record: dict[str, Any], gt: str | Path | None = None,
                        count: int = NUM_POINTS, seed: int = 0) -> tuple[np.ndarray, str]:
    """Points on a shape's true surface in the normalised frame, and where they came from.

    In order: a mesh ``<gt>/<id>.<ext>`` (input coordinates) when ``gt`` is given;
    the source mesh of a ``kind: "mesh"`` record; else the ``surface_points`` of its
    samples (point clouds, procedural shapes). Meshes are normalised with the stored
    ``center``/``scale`` (``x_norm = (x - center) * scale``) and sampled by area.
    """
    shape_id = str(record["id"])
    mesh_path = None
    if gt is not None:
        hits = [Path(gt) / f"{shape_id}{s}" for s in MESH_SUFFIXES + SCENE_SUFFIXES
                if (Path(gt) / f"{shape_id}{s}").exists()]
        if not hits:
            raise InputError(f"no ground-truth mesh for shape {shape_id!r} ({shape_id}.off/.obj/.ply/...)", gt)
        mesh_path = hits[0]
    elif record.get("kind") == "mesh":
        source = Path(record.get("source_path") or record.get("source") or "")
        if source.suffix.lower() in MESH_SUFFIXES + SCENE_SUFFIXES and source.is_file():
            mesh_path = source
    if mesh_path is not None:
        v, f = read_triangles(mesh_path)
        v = to_frame(record, v)
        return sample_mesh_points(v, f, count, seed), str(mesh_path)
    path = ws.samples(shape_id)
    if not path.exists():
        raise WorkspaceError("no samples, so no ground-truth surface points", path)
    with np.load(path) as data:
        if "surface_points" not in data.files or len(data["surface_points"]) == 0:
            raise WorkspaceError("samples hold no surface_points", path)
        surface = data["surface_points"]
    return subsample_points(surface, count, seed), str(path)


def chamfer_protocol(ws: Workspace, cfg: Config, gt: str | Path | None = None) -> dict[str, Any]:
    """``chamfer-l2`` of every reconstruction in WS/reconstructions against its ground truth.

    Writes WS/eval/chamfer.csv (id, split, chamfer_l2, gt source) and returns the
    metrics entry ``{"protocol", "mean", "median", "per_shape", "by_split", "far", "points", "frame",
    "failed"}``; ``far``: the shapes more than ``FAR_FACTOR`` times the median from their inputs
    (:func:`~genanalysis.evaluation.chamfer.far_from_input`), which the run's summary names.
    """
    records = ws.records_by_id()
    ids = [i for i in records if ws.reconstruction(i).exists()]
    if not ids:
        raise WorkspaceError("no reconstructions to evaluate (run `genanalysis reconstruct` first)",
                             ws.reconstructions_dir)
    rows, per_shape, failed = [], {}, {}
    for shape_id in tqdm(ids, desc="chamfer"):
        try:
            v, f = read_triangles(ws.reconstruction(shape_id))
            pred = sample_mesh_points(v, f, NUM_POINTS, seed=0)
            true, origin = ground_truth_points(ws, records[shape_id], gt, NUM_POINTS, seed=1)
        except GenAnalysisError as err:
            failed[shape_id] = str(err)
            tqdm.write(f"genanalysis: skipped {shape_id}: {err}")
            continue
        cd = chamfer_l2(pred, true)
        per_shape[shape_id] = cd
        rows.append({"id": shape_id, "split": records[shape_id].get("split"), "chamfer_l2": cd, "gt": origin})
    if not per_shape:
        raise WorkspaceError(f"no reconstruction could be evaluated ({next(iter(failed.values()))})",
                             ws.reconstructions_dir)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=["id", "split", "chamfer_l2", "gt"])
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(ws.root / "eval" / "chamfer.csv", buf.getvalue())
    by_split: dict[str, float] = {}
    for split in sorted({str(r["split"]) for r in rows}):
        vals = [r["chamfer_l2"] for r in rows if str(r["split"]) == split]
        by_split[split] = float(np.mean(vals))
    far = far_from_input(per_shape)
    for shape_id, cd in far.items():
        tqdm.write(f"genanalysis: {shape_id}: its reconstruction is far from its input (Chamfer-L2 {cd:.3g}, more "
                   f"than {FAR_FACTOR:g} times the median): surface was lost")
    return {"protocol": "chamfer-l2", "mean": float(np.mean(list(per_shape.values()))),
            "median": float(np.median(list(per_shape.values()))), "per_shape": per_shape, "by_split": by_split,
            "far": far, "points": NUM_POINTS, "frame": "normalised", "failed": failed}


PROTOCOLS: dict[str, Callable[[Workspace, Config, Any], dict[str, Any]]] = {
    "chamfer-l2": chamfer_protocol,
    "procedural-gt": procedural_gt_protocol,
    "coseg-vote": coseg_vote_protocol,
    "coseg-daenet": coseg_daenet_protocol,
    "label-transfer-pdc": label_transfer_protocol,
    "pck-keypointnet": pck_protocol,
    "region-transfer-bsrc": region_protocol,
}
"""Protocol name -> function(ws, cfg, gt) returning the entry stored under that name in metrics.json."""

ALIASES = {"chamfer": "chamfer-l2"}


def evaluate_stage(ws: Workspace | str | Path, cfg: Config, protocol: str = "chamfer-l2",
                   gt: str | Path | None = None) -> StageReport:
    """Run ``protocol`` on the workspace and merge its entry into WS/metrics.json.

    Raises ConfigError for an unknown protocol (listing the known ones). Returns a StageReport
    whose ``details`` are the entry (``report["mean"]``, ...); the shapes or pairs a protocol could
    not evaluate are its ``failed``.
    """
    ws = Workspace(ws)
    name = ALIASES.get(protocol, protocol)
    if name not in PROTOCOLS:
        known = ", ".join(sorted(PROTOCOLS) + [f"{a} (= {t})" for a, t in ALIASES.items()])
        raise ConfigError(f"unknown protocol {protocol!r} (known: {known})")
    entry = PROTOCOLS[name](ws, cfg, gt)
    ws.update_metrics({name: entry})
    failed = entry.get("failed") if isinstance(entry.get("failed"), dict) else {}
    return StageReport(f"evaluate {name}", done=[name], failed={str(k): str(v) for k, v in failed.items()},
                       details=entry)
