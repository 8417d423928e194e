"""The ``analyze`` stage: Stage II for every shape with a code (DESIGN §6).

For each shape: n samples on its reconstruction (area samples, farthest-point
subsampling, Newton projection onto g(., z) = 0; marching cubes of g when no
reconstruction exists), the AAAP operator M and energy L at them, the smallest
eigen-fields of H = Mᵀ L M and the affine-fit distance D. Written to
``WS/analysis/<id>.npz``:

    points (n, 3) float32       samples, normalised frame
    normals (n, 3) float32      unit ∇_x g at the samples
    fields (l, n, 3) float32    u_l = M v_l
    eigenvalues (l,) float64
    D (n, n) float32            affine-fit distance
    neighbors (n, k) int64      AAAP neighbourhoods without the sample itself; -1 = dropped
    max_residual ()             max |g| at the samples
"""

from __future__ import annotations

import dataclasses
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse.csgraph
import torch
import trimesh

from genanalysis import provenance
from genanalysis.aaap.neighbors import knn_graph
from genanalysis.aaap.operator import aaap_operator
from genanalysis.aaap.surface import farthest_point_sampling, marching_cubes_points, newton_project, sdf_gradients
from genanalysis.analysis.shape_analysis import analyze_shape
from genanalysis.config import Config
from genanalysis.errors import GenAnalysisError, InputError, WorkspaceError
from genanalysis.model.checkpoint import load_stage_model, stage_checkpoint
from genanalysis.model.device import resolve_device
from genanalysis.model.reconstruct import read_latent
from genanalysis.progress import tqdm
from genanalysis.stage_report import StageReport
from genanalysis.workspace import Workspace, atomic_save_npz, load_arrays, shard_items


def shape_seed(shape_id: str, seed: int = 0) -> int:
    """A deterministic per-shape seed (CRC32 of the id mixed with ``seed``)."""
    return (zlib.crc32(shape_id.encode()) ^ (seed * 0x9E3779B1)) & 0x7FFFFFFF


def read_reconstruction(path: Path, max_components: int = 1) -> trimesh.Trimesh:
    """The reconstruction mesh; InputError naming the file when it is empty or has more than
    ``max_components`` connected components."""
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except (OSError, ValueError, KeyError, IndexError) as err:
        raise InputError(f"cannot read reconstruction ({err})", path) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or mesh.area <= 0:
        raise InputError("empty reconstruction (no triangles): the level set g(., z) = 0 is empty", path)
    count = len(trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces))))
    if count > max_components:
        raise InputError(_components_message(count, max_components), path)
    return mesh


def _components_message(count: int, allowed: int) -> str:
    return (f"the level set has {count} connected components (expected at most {allowed}; "
            f"raise analysis.max_components to analyse it)")


def surface_samples(sdf, z: torch.Tensor, mesh: trimesh.Trimesh | None, n: int, *, seed: int = 0,
                    oversample: int = 10, newton_steps: int = 3, resolution: int = 64) -> np.ndarray:
    """n samples on g(., z) = 0: area samples of ``mesh`` + FPS + Newton, or marching cubes without one.

    Parameters
    ----------
    sdf : callable (x (n, 3), z) -> (n,) torch SDF.
    z : (q,) code.
    mesh : reconstruction in the normalised frame, or None.
    n : number of samples.

    Returns
    -------
    (n, 3) float64 array.
    """
    if mesh is None:
        p = marching_cubes_points(sdf, z, n, resolution=resolution, newton_steps=newton_steps, seed=seed)
        return p.detach().cpu().double().numpy()
    dense, _ = trimesh.sample.sample_surface(mesh, max(n * oversample, n), seed=seed)
    idx = farthest_point_sampling(dense, n)
    p = torch.as_tensor(dense[idx], dtype=z.dtype, device=z.device)
    spacing = float(np.sqrt(mesh.area / max(n, 1)))
    p = newton_project(sdf, p, z, steps=newton_steps, max_step=spacing)
    return p.detach().cpu().double().numpy()


def analysis_arrays(sdf, z: torch.Tensor, points: np.ndarray, cfg: Config) -> dict[str, np.ndarray]:
    """Stage II of one shape of the generator at given samples: the AAAP operator of g(., z),
    then :func:`~genanalysis.analysis.shape_analysis.analyze_shape`; the arrays saved in
    WS/analysis/<id>.npz.

    Parameters
    ----------
    sdf : callable torch SDF family; z : (q,) code; points : (n, 3) samples on g(., z) = 0.
    cfg : config (``analysis`` section; AAAP settings from ``regularizer``).
    """
    ac, rc = cfg.analysis, cfg.regularizer
    op = aaap_operator(sdf, z, points, k=ac.k, mu_r=rc.mu_r, mu_s=rc.mu_s, model=rc.model, penalty=rc.penalty,
                       max_angle=rc.max_angle)
    nb = op.solver.neighborhoods
    neighbors = np.where(nb.mask[:, 1:], nb.index[:, 1:], -1).astype(np.int64)
    result = analyze_shape(points, op.M, op.solver.L, neighbors, num_fields=ac.num_fields,
                           generalized=ac.generalized, fit_penalty=ac.fit_penalty)
    normals = op.normals / np.linalg.norm(op.normals, axis=1, keepdims=True)
    g = sdf_gradients(sdf, torch.as_tensor(points, dtype=z.dtype, device=z.device), z, with_grad_z=False).values
    return {"points": result.points, "normals": normals.astype(np.float32), "fields": result.fields,
            "eigenvalues": result.eigenvalues.astype(np.float64), "D": result.distance.astype(np.float32),
            "neighbors": neighbors, "max_residual": np.float64(g.abs().max().item())}


def read_analysis(ws: Workspace, shape_id: str) -> dict[str, np.ndarray]:
    """The arrays of WS/analysis/<id>.npz (WorkspaceError when missing or incomplete)."""
    path = ws.require(ws.analysis(shape_id), f"analysis of shape {shape_id!r}", "genanalysis analyze")
    out = load_arrays(path, "analysis")
    missing = [k for k in ("points", "normals", "D", "neighbors") if k not in out]
    if missing:
        raise WorkspaceError(f"analysis lacks {', '.join(missing)}", path)
    return out


def analyze_stage(ws: Workspace | str | Path, cfg: Config, shape_ids: list[str] | None = None,
                  shard: tuple[int, int] = (0, 1), force: bool = False) -> StageReport:
    """Write WS/analysis/<id>.npz for every shape with a code (default) or ``shape_ids``.

    An existing output is kept when it loads and was made from the same code, reconstruction,
    decoder and settings (its stored :func:`analysis_record`), unless ``force``. A shape that fails (no code, empty
    reconstruction, several components, degenerate operator) is reported and skipped; an output it
    had from other inputs is removed, so that later stages do not read it as current.

    Returns
    -------
    StageReport with ``done``, ``skipped`` (ids) and ``failed`` (id -> one-line message).
    """
    ws = Workspace(ws)
    todo = shard_items(ws.coded_ids(shape_ids, "analyse"), shard)
    report = StageReport("analyze")
    records = {i: analysis_record(ws, cfg, i) for i in todo}
    pending = [i for i in todo if force or provenance.stored_in_npz(ws.analysis(i)) != records[i]]
    report.skipped = [i for i in todo if i not in pending]
    if not pending:
        return report
    device = resolve_device(cfg.device)
    model = load_stage_model(ws, cfg, device)
    ac = cfg.analysis
    for shape_id in tqdm(pending, desc="analyze"):
        try:
            z = torch.from_numpy(read_latent(ws, shape_id)).to(device)
            recon = ws.reconstruction(shape_id)
            mesh = read_reconstruction(recon, ac.max_components) if recon.exists() else None
            points = surface_samples(model.decoder, z, mesh, ac.num_points, seed=shape_seed(shape_id),
                                     resolution=cfg.reconstruct.resolution)
            if mesh is None:
                _check_connected(points, ac.k, ac.max_components, ws.analysis(shape_id))
            arrays = analysis_arrays(model.decoder, z, points, cfg)
        except GenAnalysisError as err:
            message = f"{ws.analysis(shape_id)}: {err.problem}" if err.path is None else str(err)
            report.failed[shape_id] = message
            tqdm.write(f"genanalysis: skipped {shape_id}: {message}")
            if provenance.stored_in_npz(ws.analysis(shape_id)) != records[shape_id]:
                ws.analysis(shape_id).unlink(missing_ok=True)  # made from other inputs: not to be read as current
            continue
        atomic_save_npz(ws.analysis(shape_id), **arrays, provenance=provenance.as_array(records[shape_id]))
        report.done.append(shape_id)
    return report


def analysis_record(ws: Workspace, cfg: Config, shape_id: str) -> str:
    """What WS/analysis/<id>.npz is made from: the shape's code and reconstruction, the decoder
    used (tto.pt when there is one) and the analysis settings (:mod:`genanalysis.provenance`)."""
    return provenance.record("analysis/1", {"code": ws.latent(shape_id), "reconstruction": ws.reconstruction(shape_id),
                                            "model": stage_checkpoint(ws)},
                             {"analysis": dataclasses.asdict(cfg.analysis), "resolution": cfg.reconstruct.resolution})


def _check_connected(points: np.ndarray, k: int, allowed: int, path: Path) -> None:
    count, _ = scipy.sparse.csgraph.connected_components(knn_graph(points, k), directed=False)
    if count > allowed:
        raise InputError(_components_message(count, allowed), path)
