"""Meshes of the zero level set g(., z) = 0 (DESIGN §4.4): marching cubes on [-1, 1]^3."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable, NamedTuple

import numpy as np
import torch
import trimesh
from scipy.interpolate import RegularGridInterpolator
from torch import Tensor

from genanalysis import provenance
from genanalysis.aaap.surface import grid_mesh
from genanalysis.config import Config
from genanalysis.errors import GenAnalysisError, WorkspaceError
from genanalysis.io.writers import write_ply
from genanalysis.model.checkpoint import load_stage_model, stage_checkpoint
from genanalysis.model.device import resolve_device
from genanalysis.progress import tqdm
from genanalysis.stage_report import StageReport
from genanalysis.workspace import Workspace, atomic_write_json, load_arrays, read_json, shard_items

SdfFn = Callable[[Tensor, Tensor], Tensor]


class EmptyLevelSetError(GenAnalysisError):
    """g(., z) has no zero crossing on the grid (the code decodes to nothing, or to everything)."""


class Mesh(NamedTuple):
    """vertices: (V, 3) float64 in the normalised frame; faces: (F, 3) int64."""

    vertices: np.ndarray
    faces: np.ndarray


@torch.no_grad()
def evaluate_points(sdf_fn: SdfFn, z: Tensor, points: np.ndarray, chunk: int) -> np.ndarray:
    """``sdf_fn`` at ``points`` ((n, 3) array) in chunks; returns (n,) float64."""
    out = np.empty(len(points), dtype=np.float64)
    for start in range(0, len(points), chunk):
        x = torch.as_tensor(points[start:start + chunk], dtype=z.dtype, device=z.device)
        out[start:start + chunk] = sdf_fn(x, z).double().cpu().numpy()
    return out


def sdf_grid(sdf_fn: SdfFn, z: Tensor, resolution: int, chunk: int = 65_536, coarse_to_fine: bool = True,
             bound: float = 1.0, coarse_factor: int = 4) -> np.ndarray:
    """Values of ``sdf_fn(., z)`` on the ``resolution^3`` grid over [-bound, bound]^3.

    With ``coarse_to_fine``, a grid ``coarse_factor`` times coarser is evaluated
    first; fine points are evaluated only in coarse cells with a sign change or a
    corner within 1.5 cell diagonals of the surface (for a 1-Lipschitz SDF every
    cell the surface crosses has a corner within one diagonal), and elsewhere take the
    trilinear interpolation of the coarse values (same sign, so no crossing there).

    Returns
    -------
    (resolution, resolution, resolution) float64 array, axis order (x, y, z).
    """
    axis = np.linspace(-bound, bound, resolution)
    coarse_idx = np.unique(np.r_[np.arange(0, resolution, coarse_factor), resolution - 1])
    if not coarse_to_fine or len(coarse_idx) < 3 or resolution < 4 * coarse_factor:
        pts = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
        return evaluate_points(sdf_fn, z, pts, chunk).reshape(resolution, resolution, resolution)
    caxis = axis[coarse_idx]
    cpts = np.stack(np.meshgrid(caxis, caxis, caxis, indexing="ij"), axis=-1).reshape(-1, 3)
    m = len(caxis)
    coarse = evaluate_points(sdf_fn, z, cpts, chunk).reshape(m, m, m)
    fine_pts = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1)
    grid = RegularGridInterpolator((caxis, caxis, caxis), coarse)(fine_pts.reshape(-1, 3))
    grid = grid.reshape(resolution, resolution, resolution)
    corners = np.stack([coarse[a:m - 1 + a, b:m - 1 + b, c:m - 1 + c]
                        for a in (0, 1) for b in (0, 1) for c in (0, 1)])
    diag = np.sqrt(3.0) * (caxis[1] - caxis[0])
    near = (corners.min(0) <= 0) & (corners.max(0) >= 0) | (np.abs(corners).min(0) < 1.5 * diag)
    mask = np.zeros((resolution,) * 3, dtype=bool)
    for i, j, k in np.argwhere(near):
        mask[coarse_idx[i]:coarse_idx[i + 1] + 1, coarse_idx[j]:coarse_idx[j + 1] + 1,
             coarse_idx[k]:coarse_idx[k + 1] + 1] = True
    grid[mask] = evaluate_points(sdf_fn, z, fine_pts[mask], chunk)
    return grid


def extract_mesh(sdf_fn: SdfFn, z: Tensor, resolution: int = 128, chunk: int = 65_536,
                 coarse_to_fine: bool = True, largest_component: bool = False, bound: float = 1.0,
                 min_component_fraction: float = 0.0) -> Mesh:
    """Marching-cubes mesh of ``sdf_fn(., z) = 0`` over [-bound, bound]^3.

    Parameters
    ----------
    sdf_fn : callable ``(x: Tensor (n, 3), z: Tensor (q,)) -> Tensor (n,)``, e.g. a Decoder.
    z : (q,) code; its dtype and device are used for the queries.
    resolution : grid points per axis.
    chunk : points per ``sdf_fn`` call.
    coarse_to_fine : see :func:`sdf_grid`.
    largest_component : keep only the connected component with the most faces.
    min_component_fraction : drop components with fewer faces than this fraction of
        all faces (small floaters); the largest component is always kept.

    Returns
    -------
    Mesh (vertices (V, 3) float64, faces (F, 3) int64), outward-facing triangles.

    Raises
    ------
    EmptyLevelSetError when the grid values do not change sign.
    """
    grid = sdf_grid(sdf_fn, z, resolution, chunk, coarse_to_fine, bound)
    lo, hi = float(grid.min()), float(grid.max())
    if not (lo < 0.0 < hi):
        raise EmptyLevelSetError(f"empty level set: the SDF does not change sign on the {resolution}^3 grid "
                                 f"(min {lo:.3g}, max {hi:.3g})")
    verts, faces = grid_mesh(grid, bound)
    mesh = trimesh.Trimesh(verts, faces, process=True)
    if (largest_component or min_component_fraction > 0) and len(mesh.faces):
        parts = mesh.split(only_watertight=False)
        if len(parts) > 1:
            parts = sorted(parts, key=lambda p: len(p.faces), reverse=True)
            if largest_component:
                parts = parts[:1]
            else:
                total = sum(len(p.faces) for p in parts)
                parts = [parts[0]] + [p for p in parts[1:] if len(p.faces) >= min_component_fraction * total]
            mesh = trimesh.util.concatenate(parts)
    return Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64))


def read_latent(ws: Workspace, shape_id: str) -> np.ndarray:
    """WS/latents/<id>.npy as a (q,) float32 array (WorkspaceError when missing or malformed)."""
    path = ws.require(ws.latent(shape_id), f"code for shape {shape_id!r}", "genanalysis fit")
    z = load_arrays(path, "code")
    if z.ndim != 1 or not np.isfinite(z).all():
        raise WorkspaceError(f"a code must be a finite (q,) array, got shape {z.shape}", path)
    return z.astype(np.float32)


def reconstruct_stage(ws: Workspace | str | Path, cfg: Config, shape_ids: list[str] | None = None,
                      shard: tuple[int, int] = (0, 1), force: bool = False) -> StageReport:
    """Write WS/reconstructions/<id>.ply (normalised frame) and <id>.json for shapes with a code.

    The decoder is the one Stages II-III read (``tto.pt`` when TTO ran, else ``last.pt``), so the
    meshes, their Chamfer distance and the later stages see one generator. Default shapes: every
    id of shapes.json with a file in WS/latents. The JSON holds the shape's ``center`` and
    ``scale`` from shapes.json (to map back to input coordinates), ``resolution`` and
    ``frame: "normalised"``. Existing outputs are skipped unless ``force``. A shape that fails
    (no code, empty level set) is reported and skipped; a mesh it had from other inputs is removed.

    Returns
    -------
    StageReport with ``done``, ``skipped`` (lists of ids) and ``failed`` (id -> message).
    """
    ws = Workspace(ws)
    device = resolve_device(cfg.device)
    records = ws.records_by_id()
    todo = shard_items(ws.coded_ids(shape_ids, "reconstruct"), shard)
    model = load_stage_model(ws, cfg, device)
    rc = cfg.reconstruct
    report = StageReport("reconstruct")
    for shape_id in tqdm(todo, desc="reconstruct", disable=not todo):
        made_from = reconstruction_record(ws, cfg, shape_id)
        if not force and ws.reconstruction(shape_id).exists() and _stored_record(ws, shape_id) == made_from:
            report.skipped.append(shape_id)
            continue
        try:
            z = torch.from_numpy(read_latent(ws, shape_id)).to(device)
            mesh = extract_mesh(model.decoder, z, rc.resolution, rc.chunk, rc.coarse_to_fine, rc.largest_component,
                                min_component_fraction=rc.min_component_fraction)
        except GenAnalysisError as err:
            path = ws.reconstruction(shape_id)
            report.failed[shape_id] = f"{path}: {err.problem}" if err.path is None else str(err)
            tqdm.write(f"genanalysis: skipped {shape_id}: {report.failed[shape_id]}")
            if _stored_record(ws, shape_id) != made_from:  # made from other inputs: not to be read as current
                path.unlink(missing_ok=True)
                ws.reconstruction_meta(shape_id).unlink(missing_ok=True)
            continue
        rec = records[shape_id]
        write_ply(ws.reconstruction(shape_id), *mesh)
        # the JSON last: it seals the mesh with what it was made from
        atomic_write_json(ws.reconstruction_meta(shape_id), {
            "id": shape_id, "center": rec.get("center"), "scale": rec.get("scale"), "frame": "normalised",
            "resolution": rc.resolution, "checkpoint_step": model.step,
            "vertices": len(mesh.vertices), "faces": len(mesh.faces), "provenance": made_from})
        report.done.append(shape_id)
    return report


def reconstruction_record(ws: Workspace, cfg: Config, shape_id: str) -> str:
    """What WS/reconstructions/<id>.ply is made from: the code, the decoder Stages II-III use
    (``tto.pt`` when TTO ran, else ``last.pt``) and the marching-cubes settings that change the
    mesh (:mod:`genanalysis.provenance`)."""
    settings = {k: v for k, v in dataclasses.asdict(cfg.reconstruct).items() if k != "chunk"}
    return provenance.record("reconstruction/1", {"code": ws.latent(shape_id), "model": stage_checkpoint(ws)}, settings)


def _stored_record(ws: Workspace, shape_id: str) -> str | None:
    try:
        return read_json(ws.reconstruction_meta(shape_id)).get("provenance")
    except (WorkspaceError, AttributeError):
        return None


def interpolate_stage(ws: Workspace | str | Path, cfg: Config, source: str, target: str, steps: int = 5,
                      out: str | Path | None = None) -> list[str]:
    """Meshes of the codes ``(1 - t) z_source + t z_target`` for ``steps`` values of t in [0, 1].

    Written to ``out`` (default WS/interpolations/<source>__<target>/) as
    ``t_<k>.ply`` (k = 0 .. steps-1), in the normalised frame. Returns their paths.
    """
    ws = Workspace(ws)
    if steps < 2:
        raise WorkspaceError(f"--steps must be at least 2, got {steps}")
    device = resolve_device(cfg.device)
    za = torch.from_numpy(read_latent(ws, source))
    zb = torch.from_numpy(read_latent(ws, target))
    if za.shape != zb.shape:
        raise WorkspaceError(f"codes of {source!r} and {target!r} differ in size", ws.latent(target))
    model = load_stage_model(ws, cfg, device)
    folder = Path(out) if out is not None else ws.root / "interpolations" / f"{source}__{target}"
    rc = cfg.reconstruct
    paths = []
    for k, t in enumerate(tqdm(np.linspace(0.0, 1.0, steps), desc="interpolate")):
        z = ((1 - t) * za + t * zb).to(device)
        mesh = extract_mesh(model.decoder, z, rc.resolution, rc.chunk, rc.coarse_to_fine, rc.largest_component,
                                min_component_fraction=rc.min_component_fraction)
        path = folder / f"t_{k:03d}.ply"
        write_ply(path, *mesh)
        paths.append(str(path))
    atomic_write_json(folder / "interpolation.json", {"source": source, "target": target,
                                                      "t": np.linspace(0.0, 1.0, steps).tolist(),
                                                      "frame": "normalised"})
    return paths
