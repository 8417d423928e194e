"""The ``match`` stage: Stage III for pairs of analysed shapes (DESIGN §7).

For a pair (source, target) the source's analysis samples are carried through
the intermediate codes onto g(., z_target) = 0 (:func:`match_shapes`); each
carried point gets the index of the nearest target analysis sample. Written to
``WS/matches/<src>__<tgt>.npz``:

    source_points (n, 3) float32   the source's analysis samples
    target_points (n, 3) float32   where they land on the target (normalised frame)
    nearest (n,) int64             nearest target analysis sample
    weight (n,) float32            confidence w in [0, 1]; 0 where the point landed off the target
    distortion (n,) float32        accumulated distortion e_i
    max_residual ()                max |g(., z_target)| over the landed points
    landed_fraction ()             fraction of the points with |g| <= match.max_residual

The files hold Stage III's output as the paper makes it; :func:`read_correspondence` is how
every later stage reads one (``match.correspondence``, :mod:`genanalysis.matching.consistency`).
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Any

import igl
import numpy as np
import scipy.sparse.csgraph
import torch
from scipy.spatial import cKDTree

from genanalysis import provenance
from genanalysis.aaap.neighbors import mean_spacing
from genanalysis.analysis.stage import read_analysis
from genanalysis.config import Config, MatchConfig
from genanalysis.errors import GenAnalysisError, InputError, WorkspaceError
from genanalysis.io.mesh import read_triangles
from genanalysis.matching.consistency import consistent_correspondence, frame_confidence, round_trip_fallback
from genanalysis.matching.propagate import match_shapes
from genanalysis.model.checkpoint import load_stage_model, stage_checkpoint
from genanalysis.model.device import resolve_device
from genanalysis.model.reconstruct import read_latent
from genanalysis.progress import tqdm
from genanalysis.stage_report import StageReport
from genanalysis.workspace import Workspace, atomic_save_npz, load_arrays, shard_items


def latent_neighbour_pairs(ids: list[str], codes: np.ndarray, neighbours: int,
                           connect: bool = True) -> list[tuple[str, str]]:
    """Ordered pairs: each shape with its ``neighbours`` nearest shapes in latent space, both directions.

    With ``connect``, the edges of a minimum spanning tree of the latent distances are
    added, so the pair graph is connected: Stage IV's affinity then links every shape
    to the others (a collection split into cliques of near codes would otherwise be
    co-segmented per clique, the spectral embedding separating the cliques first).

    Parameters
    ----------
    ids : S shape ids; codes : (S, q) float array, row s the code of ids[s];
    neighbours : nearest shapes per shape (clipped to S - 1); connect : add the MST edges.

    Returns
    -------
    Sorted list of distinct (source, target) id pairs, source != target.
    """
    codes = np.asarray(codes, dtype=np.float64)
    if codes.ndim != 2 or len(codes) != len(ids):
        raise InputError(f"codes must have shape ({len(ids)}, q), got {codes.shape}")
    k = min(int(neighbours), len(ids) - 1)
    if len(ids) < 2 or (k < 1 and not connect):
        return []
    edges = set()
    if k >= 1:
        _, idx = cKDTree(codes).query(codes, k + 1)
        edges |= {(a, int(b)) for a, row in enumerate(np.atleast_2d(idx)) for b in row if int(b) != a}
    if connect:
        dist = np.linalg.norm(codes[:, None] - codes[None], axis=-1)
        tree = scipy.sparse.csgraph.minimum_spanning_tree(dist + 1e-300 * (dist == 0)).tocoo()
        edges |= set(zip(tree.row.tolist(), tree.col.tolist()))
    pairs = set()
    for a, b in edges:
        pairs.add((ids[a], ids[b]))
        pairs.add((ids[b], ids[a]))
    return sorted(pairs)


def parse_pairs(text: str) -> list[tuple[str, str]]:
    """``"a:b,c:d"`` -> [("a", "b"), ("c", "d")] (WorkspaceError on a malformed item)."""
    pairs = []
    for item in (s for s in text.split(",") if s):
        parts = item.split(":")
        if len(parts) != 2 or not all(parts) or parts[0] == parts[1]:
            raise WorkspaceError(f"--pairs items must look like source:target with two different ids, got {item!r}")
        pairs.append((parts[0], parts[1]))
    return pairs


def landed_points(points: np.ndarray, weight: np.ndarray, landed: np.ndarray, source_samples: np.ndarray,
                  target_samples: np.ndarray, factor: float = 3.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage III's projected points, with the ones that are no correspondence replaced.

    A point is lost when its projection did not reach the level set (``landed`` False) or
    ended farther than ``factor`` times the mean nearest-neighbour spacing from every target
    sample (e.g. on a spurious level set outside the unit ball). A lost point gets weight 0
    and frame-nn's point: the target sample nearest its source sample in the common frame.

    Returns
    -------
    points (n, 3), nearest target sample (n,) int64, weights (n,) float64.
    """
    tree = cKDTree(target_samples)
    dist, nearest = tree.query(points)
    spacing = mean_spacing(tree)
    lost = ~np.asarray(landed, bool) | (dist > factor * spacing)
    points = np.array(points, np.float64)
    nearest = nearest.astype(np.int64)
    if lost.any():
        fallback = tree.query(np.asarray(source_samples, np.float64)[lost])[1]
        points[lost], nearest[lost] = target_samples[fallback], fallback
    return points, nearest, np.where(lost, 0.0, weight)


def match_pair(sdf, z_source: torch.Tensor, z_target: torch.Tensor, source: dict, target: dict, cfg: Config,
               path: Path) -> dict[str, np.ndarray]:
    """Match the analysis samples of ``source`` onto ``target`` (dicts of :func:`read_analysis`).

    Raises InputError naming ``path`` when the projection does not reach the target
    level set for at least ``match.min_landed`` of the points (|g| <= ``match.max_residual``) or
    no point lands on it with weight. Points that do not land (or land far from every target
    sample) get weight 0 and frame-nn's point.
    """
    rc, mc = cfg.regularizer, cfg.match
    result = match_shapes(sdf, z_source, z_target, source["points"].astype(np.float64), num_steps=mc.num_steps,
                          k=cfg.analysis.k, mu_r=rc.mu_r, mu_s=rc.mu_s, model=rc.model, penalty=rc.penalty,
                          tol=mc.projection_tol, max_projection_iterations=mc.projection_iterations,
                          refresh_energy=mc.refresh_energy)
    if not np.isfinite(result.points).all() or not np.isfinite(result.max_residual):
        raise InputError("projection onto the target diverged (non-finite points)", path)
    landed = result.residuals <= mc.max_residual
    if landed.mean() < mc.min_landed:
        raise InputError(f"projection failed: only {landed.mean():.0%} of the points reach the target level set "
                         f"(|g| <= {mc.max_residual:g}; max |g| = {result.max_residual:.3g}; no overlap)", path)
    points, nearest, weight = landed_points(result.points, result.weight, landed, source["points"],
                                            target["points"].astype(np.float64))
    if float(np.mean(weight)) < mc.min_weight:
        raise InputError(f"no overlap: mean weight {float(np.mean(weight)):.3g} < {mc.min_weight:g}", path)
    return {"source_points": source["points"].astype(np.float32),
            "target_points": points.astype(np.float32), "nearest": nearest,
            "weight": weight.astype(np.float32), "distortion": result.distortion.astype(np.float32),
            "max_residual": np.float64(result.residuals[landed].max()),
            "landed_fraction": np.float64(landed.mean())}


READ_TIME_SETTINGS = ("neighbours", "correspondence", "round_trip_tol", "smoothing", "smoothing_neighbours",
                      "smoothing_passes", "confidence_distance", "agreement_distance", "confidence_scale")
"""``match.*`` settings that do not change a match file: which pairs, and how a match is read."""


def match_record(ws: Workspace, cfg: Config, source: str, target: str) -> str:
    """What WS/matches/<source>__<target>.npz is made from: both analyses and codes, the decoder
    and the settings that change a match (not :data:`READ_TIME_SETTINGS`)."""
    settings = {k: v for k, v in dataclasses.asdict(cfg.match).items() if k not in READ_TIME_SETTINGS}
    return provenance.record("match/3", {"source analysis": ws.analysis(source), "target analysis": ws.analysis(target),
                                         "source code": ws.latent(source), "target code": ws.latent(target),
                                         "model": stage_checkpoint(ws)}, settings)


def match_stale(ws: Workspace, cfg: Config, source: str, target: str) -> bool:
    """No readable match file yet, or one made from other inputs or settings."""
    return provenance.stored_in_npz(ws.match(source, target)) != match_record(ws, cfg, source, target)


def _stored_residual(path: Path) -> float | None:
    try:
        data = load_arrays(path, "match")
    except WorkspaceError:
        return None
    return float(data["max_residual"]) if "max_residual" in data else None


def match_purpose(path: Path) -> str:
    """``"match"`` (Stage III's pairs, used by Stage IV) or ``"transfer"`` (made only to carry data)."""
    try:
        data = load_arrays(path, "match")
    except WorkspaceError:
        return "match"
    return str(data["purpose"]) if "purpose" in data else "match"


def read_match(ws: Workspace, source: str, target: str) -> dict[str, np.ndarray]:
    path = ws.require(ws.match(source, target), f"match {source} -> {target}", "genanalysis match")
    return load_arrays(path, "match")


def _surface_projector(ws: Workspace, shape_id: str):
    """Closest point of the shape's reconstruction (normalised frame), read once per file version."""
    path = ws.require(ws.reconstruction(shape_id), f"reconstruction of {shape_id!r}", "genanalysis reconstruct")
    vertices, faces, tree = _reconstruction_tree(str(path), path.stat().st_mtime_ns)
    return lambda x: tree.squared_distance(vertices, faces, np.asarray(x, np.float64))[2]


@functools.lru_cache(maxsize=64)
def _reconstruction_tree(path: str, mtime_ns: int) -> tuple[np.ndarray, np.ndarray, Any]:
    """The mesh at ``path`` and its AABB tree (built once per file version)."""
    vertices, faces = read_triangles(path)
    tree = igl.AABB()
    tree.init(vertices, faces)
    return vertices, faces, tree


def read_correspondence(ws: Workspace, source: str, target: str, match: MatchConfig | None = None
                        ) -> dict[str, np.ndarray]:
    """``source_points``, ``target_points``, ``nearest``, ``weight`` and ``replaced`` of the match source -> target.

    ``match.correspondence`` (:mod:`genanalysis.matching.consistency`): ``"paper"`` (or no
    ``match``) gives Stage III's match as it is (``replaced`` all False); ``"round-trip"``
    swaps frame-nn in where the round trip through the match back misses; ``"consistent"``
    (default) also smooths the match over the source, onto the target's reconstruction, and
    gives each point the frame confidence. Without a match back both skip the round trip.
    """
    forward = read_match(ws, source, target)
    mode = "paper" if match is None else match.correspondence
    backward = None
    if mode != "paper" and ws.match(target, source).exists():
        backward = read_match(ws, target, source)
    if mode == "paper" or (mode == "round-trip" and backward is None):
        return {"source_points": np.asarray(forward["source_points"], np.float64),
                "target_points": np.asarray(forward["target_points"], np.float64),
                "nearest": np.asarray(forward["nearest"], np.int64),
                "weight": np.asarray(forward["weight"], np.float64),
                "replaced": np.zeros(len(forward["nearest"]), bool)}
    A, B = read_analysis(ws, source)["points"], read_analysis(ws, target)["points"]
    try:
        if mode == "round-trip":
            return round_trip_fallback(A, B, forward, backward, match.round_trip_tol)
        read = consistent_correspondence(A, B, forward, backward, _surface_projector(ws, target),
                                         tol=match.round_trip_tol, neighbours=match.smoothing_neighbours,
                                         passes=match.smoothing_passes, smoother=match.smoothing,
                                         confidence_distance=match.confidence_distance,
                                         agreement_distance=match.agreement_distance)
    except InputError as err:
        raise WorkspaceError(f"{err.problem} (rerun `genanalysis match --force`)", ws.match(source, target)) from None
    if match.confidence_scale == "collection":
        d, e = collection_distances(ws, match)
        read["weight"] = frame_confidence(read["frame_distance"], read["agreement"], match.confidence_distance * d,
                                          match.agreement_distance * e)
    return read


_DISTANCES: dict[tuple, tuple[float, float]] = {}


def collection_distances(ws: Workspace, match: MatchConfig) -> tuple[float, float]:
    """Medians of the frame distance d and the agreement distance e (``consistent_correspondence``)
    over every Stage III pair of the collection, read with ``match``'s settings; kept per process
    until a match file changes. Raises WorkspaceError when the collection has no Stage III pair."""
    ids = list(ws.records_by_id())
    pairs = [(a, b) for a in ids for b in ids
             if a != b and ws.match(a, b).exists() and match_purpose(ws.match(a, b)) == "match"]
    if not pairs:
        raise WorkspaceError("no Stage III pair to scale the confidence by (run `genanalysis match`)", ws.matches_dir)
    # d and e do not depend on the confidence settings: one entry for every value of them
    absolute = dataclasses.replace(match, confidence_scale="absolute", confidence_distance=1.0, agreement_distance=0.0)
    key = (str(ws.root.resolve()), repr(absolute), tuple(ws.match(a, b).stat().st_mtime_ns for a, b in pairs))
    if key not in _DISTANCES:
        reads = [read_correspondence(ws, a, b, absolute) for a, b in pairs]
        d, e = (float(np.median(np.concatenate([r[k] for r in reads]))) for k in ("frame_distance", "agreement"))
        _DISTANCES[key] = max(d, 1e-9), max(e, 1e-9)
    return _DISTANCES[key]


def match_stage(ws: Workspace | str | Path, cfg: Config, pairs: list[tuple[str, str]] | None = None,
                shard: tuple[int, int] = (0, 1), force: bool = False, purpose: str = "match") -> StageReport:
    """Write WS/matches/<src>__<tgt>.npz for ``pairs`` (default: latent-space neighbours of analysed shapes).

    A pair is redone when its file is missing or made from other inputs or settings (its stored
    :func:`match_record`), or with ``force``; a pair that fails is reported and skipped, and a file
    it had from other inputs is removed, so that later stages do not read it as current.
    ``purpose`` is stored in the file: Stage IV links only ``"match"`` pairs, so the pairs a
    transfer command or protocol adds (``"transfer"``) do not change the segmentation; a
    Stage III run adopts an up-to-date ``"transfer"`` file of one of its pairs.

    Returns
    -------
    StageReport with ``done``, ``skipped`` (pairs as "src:tgt"), ``failed`` ("src:tgt" -> message),
    ``pairs`` (all pairs considered) and ``max_residual`` (largest max |g| over every pair with a
    match file, computed now or before; None when there is none).
    """
    ws = Workspace(ws)
    records = ws.records_by_id()
    analysed = [i for i in records if ws.analysis(i).exists()]
    if pairs is None:
        if len(analysed) < 2:
            raise WorkspaceError("fewer than two analysed shapes to match (run `genanalysis analyze` first)",
                                 ws.analysis_dir)
        codes = np.stack([read_latent(ws, i) for i in analysed])
        pairs = latent_neighbour_pairs(analysed, codes, cfg.match.neighbours)
    else:
        unknown = sorted({i for p in pairs for i in p if i not in records})
        if unknown:
            raise WorkspaceError(f"unknown shape id(s): {', '.join(unknown)}", ws.shapes_json)
    todo = shard_items(list(pairs), shard)
    report = StageReport("match", details={"pairs": [f"{a}:{b}" for a, b in pairs], "max_residual": None})
    pending = [p for p in todo if force or match_stale(ws, cfg, *p)]
    if purpose == "match":
        for a, b in todo:
            if (a, b) not in pending and match_purpose(ws.match(a, b)) != "match":
                arrays = read_match(ws, a, b)
                atomic_save_npz(ws.match(a, b), **(arrays | {"purpose": np.array("match")}))
    report.skipped = [f"{a}:{b}" for a, b in todo if (a, b) not in pending]
    residuals = [_stored_residual(ws.match(a, b)) for a, b in todo if (a, b) not in pending]
    residuals = [r for r in residuals if r is not None]
    report.details["max_residual"] = max(residuals) if residuals else None
    if not pending:
        return report
    device = resolve_device(cfg.device)
    model = load_stage_model(ws, cfg, device)
    cache: dict[str, dict] = {}
    for a, b in tqdm(pending, desc="match"):
        name, path = f"{a}:{b}", ws.match(a, b)
        try:
            for i in (a, b):
                if i not in cache:
                    cache[i] = read_analysis(ws, i)
            za = torch.from_numpy(read_latent(ws, a)).to(device)
            zb = torch.from_numpy(read_latent(ws, b)).to(device)
            arrays = match_pair(model.decoder, za, zb, cache[a], cache[b], cfg, path) | {"purpose": np.array(purpose)}
        except GenAnalysisError as err:
            message = f"{path}: {err.problem}" if err.path is None else str(err)
            report.failed[name] = message
            tqdm.write(f"genanalysis: skipped pair {name}: {message}")
            if match_stale(ws, cfg, a, b):
                path.unlink(missing_ok=True)  # made from other inputs: not to be read as current
            continue
        atomic_save_npz(path, **arrays, provenance=provenance.as_array(match_record(ws, cfg, a, b)))
        residuals.append(float(arrays["max_residual"]))
        report.done.append(name)
    report.details["max_residual"] = max(residuals) if residuals else None
    return report
