"""SDF samples of a workspace as tensors, and the random batches training draws from them."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from genanalysis.errors import WorkspaceError
from genanalysis.workspace import Workspace, load_arrays


class ShapeSamples(NamedTuple):
    """The SDF samples of one shape in the normalised frame (DESIGN §4.1).

    points : (N, 3) float32 tensor; sdf : (N,) float32 tensor;
    surface : (S, 3) float32 tensor of surface points (S may be 0).
    """

    points: Tensor
    sdf: Tensor
    surface: Tensor


def load_samples(path: str | Path) -> ShapeSamples:
    """Read and check ``WS/samples/<id>.npz``.

    Raises WorkspaceError naming the file when it is missing, unreadable, lacks
    ``points``/``sdf``, has mismatched or empty arrays, or non-finite values.
    """
    path = Path(path)
    if not path.exists():
        raise WorkspaceError("no SDF samples for this shape (run `genanalysis prepare` first)", path)
    arrays = load_arrays(path, "samples file")
    for key in ("points", "sdf"):
        if key not in arrays:
            raise WorkspaceError(f"samples file has no {key!r} array", path)
    points = np.asarray(arrays["points"], dtype=np.float32)
    sdf = np.asarray(arrays["sdf"], dtype=np.float32).reshape(-1)
    if points.ndim != 2 or points.shape[1] != 3:
        raise WorkspaceError(f"'points' must have shape (N, 3), got {points.shape}", path)
    if len(points) == 0:
        raise WorkspaceError("samples file holds no SDF samples (empty arrays)", path)
    if len(sdf) != len(points):
        raise WorkspaceError(f"{len(points)} points but {len(sdf)} sdf values", path)
    if not (np.isfinite(points).all() and np.isfinite(sdf).all()):
        raise WorkspaceError("samples hold NaN or infinite values", path)
    surface = np.asarray(arrays.get("surface_points", np.zeros((0, 3))), dtype=np.float32).reshape(-1, 3)
    return ShapeSamples(torch.from_numpy(points), torch.from_numpy(sdf), torch.from_numpy(surface))


def select_shapes(ws: Workspace, split: str | None = None, ids: list[str] | None = None) -> list[dict]:
    """Shape records of ``WS/shapes.json``: those of ``split``, or those named in ``ids`` (in that order).

    Raises WorkspaceError when shapes.json is missing or an id is unknown, and when
    the selection is empty.
    """
    records = ws.read_shapes()
    by_id = {}
    for i, rec in enumerate(records):
        if not isinstance(rec, dict) or "id" not in rec:
            raise WorkspaceError(f"shape record {i} has no 'id'", ws.shapes_json)
        by_id[str(rec["id"])] = rec
    if ids is not None:
        unknown = [i for i in ids if i not in by_id]
        if unknown:
            raise WorkspaceError(f"unknown shape id(s): {', '.join(unknown)}", ws.shapes_json)
        chosen = [by_id[i] for i in ids]
    else:
        chosen = [r for r in records if split is None or r.get("split", "train") == split]
    if not chosen:
        what = f"no shapes of split {split!r}" if split else "no shapes"
        raise WorkspaceError(what, ws.shapes_json)
    return chosen


def draw_batch(samples: list[ShapeSamples], shape_index: Tensor, count: int,
               generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """``count`` random SDF samples (with replacement) of each chosen shape.

    Parameters
    ----------
    samples : list of ShapeSamples
    shape_index : (B,) int64 tensor of indices into ``samples``.
    count : samples per shape.
    generator : CPU torch.Generator; its state fully determines the draw.

    Returns
    -------
    points (B, count, 3) and sdf (B, count), on the CPU.
    """
    pts, vals = [], []
    for i in shape_index.tolist():
        s = samples[i]
        idx = torch.randint(len(s.sdf), (count,), generator=generator)
        pts.append(s.points[idx])
        vals.append(s.sdf[idx])
    return torch.stack(pts), torch.stack(vals)
