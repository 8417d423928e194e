"""The ``transfer-labels``, ``transfer-keypoints`` and ``transfer-attribute`` stages.

Direction: data goes through the matches **source -> target** (``WS/matches/<src>__<tgt>.npz``).
Those carry every analysis sample of the source onto the target with a confidence,
so the source's data (known at its samples) arrives on the target with the weight of
the very point that carried it, and samples landing off the target (weight 0) drop
out; several sources pool their carried samples into one vote (PDC's 5-shot
protocol). A missing pair is matched on the spot (``match_stage(..., pairs=...)``)
unless ``transfer.run_missing`` is False.

Outputs (input order of each target):

    WS/transfer/labels/<id>.txt             one integer per input point or face
    WS/transfer/keypoints/<id>.json         {"source", "target", "keypoints": [{name, semantic_id, xyz,
                                            nearest, confidence}]}, xyz in the target's input frame
    WS/transfer/attributes/<name>/<id>.npy  one row per input point / vertex (or face)
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.analysis.stage import read_analysis
from genanalysis.config import Config, MatchConfig
from genanalysis.errors import ConfigError, GenAnalysisError, InputError, WorkspaceError
from genanalysis.matching.stage import match_purpose, match_stage, match_stale, read_correspondence
from genanalysis.progress import tqdm
from genanalysis.sdf.normalize import from_frame, to_frame
from genanalysis.segmentation.stage import input_labels, read_input_shape
from genanalysis.transfer.carry import carry_keypoints, carry_labels, carry_values, uncovered, values_at_samples
from genanalysis.stage_report import StageReport
from genanalysis.workspace import Workspace, atomic_save_npy, atomic_write_json, atomic_write_text


class Carried(NamedTuple):
    """A source's analysis samples as they landed on one target (normalised frame)."""

    source: str
    points: np.ndarray   # (n, 3) float64
    weight: np.ndarray   # (n,) float64


def shape_records(ws: Workspace, ids: list[str] | None = None) -> dict[str, dict[str, Any]]:
    """Records of shapes.json by id; WorkspaceError naming shapes.json for unknown ``ids``."""
    records = ws.records_by_id()
    unknown = [i for i in (ids or []) if i not in records]
    if unknown:
        raise WorkspaceError(f"unknown shape id(s): {', '.join(unknown)}", ws.shapes_json)
    return records


def parse_ids(text: str | list[str] | None) -> list[str]:
    """``"a,b"`` -> ["a", "b"] (a list is returned as it is)."""
    if text is None:
        return []
    if isinstance(text, (list, tuple)):
        return [str(t) for t in text]
    return [s for s in str(text).split(",") if s]


def is_mesh(shape) -> bool:
    return shape.faces is not None and len(shape.faces) > 0


def element_count(shape) -> tuple[str, int]:
    """("faces", F) for meshes, else ("points", P): the elements labels are given on."""
    return ("faces", len(shape.faces)) if is_mesh(shape) else ("points", len(shape.points))


def element_points(shape) -> np.ndarray:
    """(E, 3) input points, or face centroids for meshes: where the elements labels are given on lie."""
    if is_mesh(shape):
        return np.asarray(shape.points, np.float64)[np.asarray(shape.faces, np.int64)].mean(axis=1)
    return np.asarray(shape.points, np.float64)


def frame_vote(cfg: Config, elements: list[tuple[np.ndarray, np.ndarray]], query: np.ndarray) -> np.ndarray:
    """(Q,) int labels of ``query`` (Q, 3) voted by labelled elements in the common frame, no
    correspondence: ``elements`` is a list of (points (E, 3), labels (E,) int, -1 unlabelled)."""
    return carry_labels(np.concatenate([p for p, _ in elements]), np.concatenate([lab for _, lab in elements]),
                        query, None, cfg.transfer.k, cfg.transfer.tau)


def read_label_file(path: Path, count: int, what: str) -> np.ndarray:
    """Integers of a ``<id>.txt`` label file, checked to be ``count`` of them (InputError naming it)."""
    if not path.is_file():
        raise InputError(f"no label file for {what}", path)
    try:
        labels = np.array(path.read_text(encoding="utf-8").split(), dtype=np.int64)
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise InputError(f"not a list of integers ({err})", path) from None
    if labels.size != count:
        raise InputError(f"{labels.size} labels but {what} has {count}", path)
    return labels


def _analysis(ws: Workspace, shape_id: str) -> dict[str, np.ndarray]:
    ws.require(ws.analysis(shape_id), f"analysis of {shape_id}", "genanalysis analyze")
    return read_analysis(ws, shape_id)


def ensure_matches(ws: Workspace, cfg: Config, pairs: list[tuple[str, str]]) -> dict[tuple[str, str], str]:
    """Make sure every pair (source != target) has an up-to-date match file; returns pair -> failure message.

    Missing pairs, and pairs whose match was made from other analyses, codes, decoder or settings
    (a rerun of an earlier stage), are matched now when ``cfg.transfer.run_missing``, else
    reported, with the match file's path in the message. A redone Stage III pair keeps its
    purpose. Unless ``match.correspondence`` is "paper", the matches back (target -> source) are
    made too, so the round trip can be checked.
    """
    wanted = list(pairs) + ([(b, a) for a, b in pairs] if cfg.match.correspondence != "paper" else [])
    missing = [p for p in dict.fromkeys(wanted) if p[0] != p[1] and match_stale(ws, cfg, *p)]
    failed: dict[tuple[str, str], str] = {}
    if not missing:
        return failed
    if not cfg.transfer.run_missing:
        for a, b in missing:
            state = "out of date" if ws.match(a, b).exists() else "missing"
            failed[(a, b)] = f"{ws.match(a, b)}: match {a} -> {b} {state} (run `genanalysis match --pairs {a}:{b}`)"
        return failed

    by_purpose: dict[str, list[tuple[str, str]]] = {}
    for pair in missing:
        purpose = match_purpose(ws.match(*pair)) if ws.match(*pair).exists() else "transfer"
        by_purpose.setdefault(purpose, []).append(pair)
    for purpose, todo in by_purpose.items():
        report = match_stage(ws, cfg, pairs=todo, purpose=purpose)
        failed |= {(a, b): report.failed[f"{a}:{b}"] for a, b in todo if f"{a}:{b}" in report.failed}
    return failed


def carried(ws: Workspace, source: str, target: str, source_analysis: dict | None = None,
            match: MatchConfig | None = None) -> Carried:
    """The source's samples on the target: from the match file, or themselves (weight 1) when source == target.

    ``match``: how the match is read (:func:`~genanalysis.matching.stage.read_correspondence`).
    """
    if source == target:
        a = source_analysis if source_analysis is not None else _analysis(ws, source)
        pts = np.asarray(a["points"], np.float64)
        return Carried(source, pts, np.ones(len(pts)))
    m = read_correspondence(ws, source, target, match)
    return Carried(source, np.asarray(m["target_points"], np.float64), np.asarray(m["weight"], np.float64))


def _source_samples(ws: Workspace, source: str, expected: int) -> np.ndarray:
    pts = np.asarray(_analysis(ws, source)["points"], np.float64)
    if len(pts) != expected:
        raise WorkspaceError(f"the analysis of {source} has {len(pts)} samples but its matches {expected}",
                             ws.analysis(source))
    return pts


def vote_target_labels(ws: Workspace, cfg: Config, target: str, target_shape, sample_labels: dict[str, np.ndarray],
                       failed_pairs: dict[tuple[str, str], str],
                       source_elements: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
                       ) -> tuple[np.ndarray, list[str]]:
    """Labels of the target's input elements from the pooled carried samples of every source.

    Parameters
    ----------
    target_shape : the target's input Shape in the normalised frame (``read_input_shape``).
    sample_labels : source id -> (n_s,) int label of each of its analysis samples.
    failed_pairs : from :func:`ensure_matches`; such sources are left out.
    source_elements : source id -> (its input elements' points (E_s, 3), normalised frame, and
        labels (E_s,) int, -1 unlabelled); with ``transfer.frame_fallback`` > 0, the target's
        elements that its analysis samples do not reach (:func:`~genanalysis.transfer.carry.uncovered`)
        take the vote of the used sources' elements in the common frame instead.

    Returns
    -------
    (labels per input face or point (E,) int64, sources used). Raises WorkspaceError when none is usable.
    """
    pts, labs, wts, used, problems = [], [], [], [], []
    for source, lab in sample_labels.items():
        if (source, target) in failed_pairs:
            problems.append(failed_pairs[(source, target)])
            continue
        c = carried(ws, source, target, match=cfg.match)
        if len(c.points) != len(lab):
            problems.append(f"{ws.match(source, target)}: {len(c.points)} carried samples but the source has "
                            f"{len(lab)} (rerun `genanalysis match --force`)")
            continue
        pts.append(c.points)
        labs.append(lab)
        wts.append(c.weight)
        used.append(source)
    if not used:
        raise WorkspaceError(f"no usable match onto {target}: {problems[0] if problems else 'no source'}")

    samples = np.asarray(_analysis(ws, target)["points"], np.float64)
    tc = cfg.transfer
    sample_out = carry_labels(np.concatenate(pts), np.concatenate(labs), samples, np.concatenate(wts), tc.k, tc.tau)
    out = np.asarray(input_labels(target_shape, samples, sample_out, cfg.segment.input_mapping,
                                  cfg.segment.input_smoothness), np.int64)
    if source_elements and tc.frame_fallback > 0:
        query = element_points(target_shape)
        far = uncovered(query, samples, tc.frame_fallback)
        if far.any():
            out[far] = frame_vote(cfg, [source_elements[s] for s in used], query[far])
    return out, used


def source_sample_labels(ws: Workspace, source: str, shape, labels: np.ndarray) -> np.ndarray:
    """Labels of a source's analysis samples from labels of its input faces (meshes) or points."""
    on, _ = element_count(shape)
    samples = np.asarray(_analysis(ws, source)["points"], np.float64)
    return np.asarray(values_at_samples(shape.points, shape.faces, labels, samples, on), np.int64)


def _targets(ws: Workspace, records: dict, sources: list[str], targets: list[str] | None) -> list[str]:
    if targets is not None:
        shape_records(ws, targets)
        return list(targets)
    return [i for i in records if i not in sources]


def _check_settings(cfg: Config) -> None:
    if cfg.transfer.k < 1 or not cfg.transfer.tau >= 0:
        raise ConfigError(f"transfer.k must be >= 1 and transfer.tau >= 0, got {cfg.transfer.k}, {cfg.transfer.tau}")


def transfer_labels(ws: Workspace | str | Path, cfg: Config, sources: str | list[str], labels_dir: str | Path,
                    targets: list[str] | None = None) -> StageReport:
    """``transfer-labels``: labels of the source shapes onto every other shape.

    Parameters
    ----------
    sources : ids (list or "a,b"); ``labels_dir/<id>.txt`` holds one integer per input point
        (point clouds) or face (meshes) of each, as ``export-labels`` writes (-1: unlabelled).
    targets : default every shape that is not a source.

    Returns
    -------
    StageReport with ``done`` (target ids), ``failed`` (id -> one-line message), ``details`` ``sources``, ``out`` (folder).
    Every source label file is checked before anything is written.
    """
    ws = Workspace(ws)
    _check_settings(cfg)
    sources = parse_ids(sources)
    if not sources:
        raise InputError("no source id given (--source ID[,ID...])")
    records = shape_records(ws, sources)
    labels_dir = Path(labels_dir)
    if not labels_dir.is_dir():
        raise InputError("is not a folder of <id>.txt label files", labels_dir)
    sample_labels, source_elements = {}, {}
    for s in sources:
        shape = read_input_shape(records[s])
        kind, count = element_count(shape)
        labels = read_label_file(labels_dir / f"{s}.txt", count, f"source {s} ({kind[:-1]} labels)")
        sample_labels[s] = source_sample_labels(ws, s, shape, labels)
        source_elements[s] = element_points(shape), labels
    tids = _targets(ws, records, sources, targets)
    failed_pairs = ensure_matches(ws, cfg, [(s, t) for t in tids for s in sources])
    report = StageReport("transfer-labels", details={"sources": sources, "out": str(ws.transfer_dir / "labels")})
    for t in tqdm(tids, desc="transfer labels"):
        try:
            shape = read_input_shape(records[t])
            out, used = vote_target_labels(ws, cfg, t, shape, sample_labels, failed_pairs, source_elements)
        except GenAnalysisError as err:
            report.failed[t] = str(err)
            tqdm.write(f"genanalysis: no labels for {t}: {err}")
            continue
        atomic_write_text(ws.transfer_labels(t), "".join(f"{int(v)}\n" for v in out))
        report.done.append(t)
    if not report.done and report.failed:
        raise WorkspaceError(f"no target got labels ({next(iter(report.failed.values()))})")
    return report


# ------------------------------------------------------------------ keypoints
def read_keypoint_file(path: str | Path, source_id: str, record: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Keypoints ``[{"name", "semantic_id", "xyz"}]`` of a source from a JSON file.

    Accepted: ``{"keypoints": [{"name" or "semantic_id", "xyz"}, ...]}``, one KeypointNet
    annotation entry, or a KeypointNet annotation list (the entry whose ``model_id`` is
    the source's id or key is used). InputError naming the file otherwise.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read keypoint file ({err})", path) from None
    except json.JSONDecodeError as err:
        raise InputError(f"invalid JSON: {err.msg} at line {err.lineno}", path) from None
    if isinstance(data, list):
        names = {source_id, str((record or {}).get("key") or source_id)}
        hits = [e for e in data if isinstance(e, dict) and str(e.get("model_id")) in names]
        if not hits:
            raise InputError(f"no annotation entry with model_id {source_id!r}", path)
        data = hits[0]
    if not isinstance(data, dict) or not isinstance(data.get("keypoints"), list) or not data["keypoints"]:
        raise InputError('expected {"keypoints": [{"name" or "semantic_id", "xyz": [x, y, z]}, ...]}', path)
    out = []
    for i, kp in enumerate(data["keypoints"]):
        try:
            xyz = np.asarray(kp["xyz"], dtype=np.float64)
        except (KeyError, TypeError, ValueError):
            raise InputError(f"keypoint {i} has no xyz list of 3 numbers", path) from None
        if xyz.shape != (3,) or not np.all(np.isfinite(xyz)):
            raise InputError(f"keypoint {i}: xyz must be 3 finite numbers", path)
        sem = kp.get("semantic_id")
        if sem is not None and (isinstance(sem, bool) or not isinstance(sem, int)):
            raise InputError(f"keypoint {i}: semantic_id must be an integer", path)
        name = kp.get("name")
        out.append({"name": str(name) if name is not None else (f"semantic_{sem}" if sem is not None else str(i)),
                    "semantic_id": sem, "xyz": xyz})
    return out


def carry_keypoints_to(ws: Workspace, source: str, target: str, keypoints_norm: np.ndarray):
    """Keypoints given in the source's normalised frame, carried onto ``target`` (normalised frame)."""
    c = carried(ws, source, target)
    samples = _source_samples(ws, source, len(c.points))
    return carry_keypoints(keypoints_norm, samples, c.points, c.weight)


def transfer_keypoints(ws: Workspace | str | Path, cfg: Config, source: str, keypoints_file: str | Path,
                       targets: list[str] | None = None) -> StageReport:
    """``transfer-keypoints``: keypoints of a source (its input frame) onto every other shape.

    Writes WS/transfer/keypoints/<id>.json per target: ``xyz`` in the target's input
    frame, ``nearest`` the index of the nearest target input point (vertex), ``confidence``
    the match weight of the carried samples. Returns a StageReport: ``done`` (target ids), ``failed``, ``details`` ``out``.
    """
    ws = Workspace(ws)
    records = shape_records(ws, [source])
    kps = read_keypoint_file(keypoints_file, source, records[source])
    _analysis(ws, source)
    xyz = to_frame(records[source], np.stack([k["xyz"] for k in kps]))
    tids = _targets(ws, records, [source], targets)
    failed_pairs = ensure_matches(ws, cfg, [(source, t) for t in tids])
    report = StageReport("transfer-keypoints", details={"out": str(ws.transfer_dir / "keypoints")})
    for t in tqdm(tids, desc="transfer keypoints"):
        try:
            if (source, t) in failed_pairs:
                raise WorkspaceError(failed_pairs[(source, t)])
            moved = carry_keypoints_to(ws, source, t, xyz)
            shape = read_input_shape(records[t])
            nearest = cKDTree(shape.points).query(moved.points)[1]
        except GenAnalysisError as err:
            report.failed[t] = str(err)
            tqdm.write(f"genanalysis: no keypoints for {t}: {err}")
            continue
        pos = from_frame(records[t], moved.points)
        atomic_write_json(ws.transfer_keypoints(t), {
            "source": source, "target": t, "frame": "target input",
            "keypoints": [{"name": k["name"], "semantic_id": k["semantic_id"], "xyz": p.tolist(),
                           "nearest": int(n), "confidence": float(c)}
                          for k, p, n, c in zip(kps, pos, nearest, moved.confidence)]})
        report.done.append(t)
    if not report.done and report.failed:
        raise WorkspaceError(f"no target got keypoints ({next(iter(report.failed.values()))})")
    return report


# ------------------------------------------------------------------ attributes
def _read_values(path: Path) -> np.ndarray:
    if not path.is_file():
        raise InputError("no such values file", path)
    try:
        values = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise InputError(f"not a .npy array ({err})", path) from None
    if not isinstance(values, np.ndarray) or values.ndim < 1 or values.dtype.kind not in "biuf":
        raise InputError(f"expected a numeric array with one row per element, got {getattr(values, 'dtype', '?')} "
                         f"{getattr(values, 'shape', '?')}", path)
    if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
        raise InputError("holds non-finite values", path)
    return values


def _resolve_on(shape, on: str | None, rows: int, path: Path) -> str:
    """"points" (points / vertices) or "faces", checked against the number of rows."""
    n_pts, n_faces = len(shape.points), (len(shape.faces) if is_mesh(shape) else 0)
    if on is None:
        on = "points" if rows == n_pts else "faces" if rows == n_faces else None
        if on is None:
            raise InputError(f"{rows} rows, but the source has {n_pts} points/vertices"
                             + (f" and {n_faces} faces" if n_faces else ""), path)
        return on
    on = "points" if on == "vertices" else on
    if on not in ("points", "faces"):
        raise InputError(f"--on must be points, vertices or faces, got {on!r}", path)
    if on == "faces" and not n_faces:
        raise InputError("values on faces, but the source is a point cloud", path)
    want = n_pts if on == "points" else n_faces
    if rows != want:
        raise InputError(f"{rows} rows but the source has {want} {on}", path)
    return on


def transfer_attribute(ws: Workspace | str | Path, cfg: Config, source: str, values_file: str | Path,
                       on: str | None = None, targets: list[str] | None = None,
                       name: str | None = None) -> StageReport:
    """``transfer-attribute``: a per-point / per-vertex (or per-face) array of a source onto every other shape.

    The array's rows are read at the source's samples (nearest input point, or the face
    of the closest surface point), carried with the matches and interpolated at each
    target's input points (or face centroids) by a weighted softmax k-NN average
    (integer 1-D arrays, e.g. ids: a weighted vote; other integer arrays, e.g. uint8
    colours: averaged and rounded). Written to WS/transfer/attributes/<name>/<id>.npy
    (``name``: the file's stem). Returns a StageReport: ``done`` (target ids), ``failed``, ``details`` ``out``, ``on``.
    """
    ws = Workspace(ws)
    _check_settings(cfg)
    values_file = Path(values_file)
    records = shape_records(ws, [source])
    values = _read_values(values_file)
    shape = read_input_shape(records[source])
    on = _resolve_on(shape, on, len(values), values_file)
    name = name or values_file.stem
    samples = np.asarray(_analysis(ws, source)["points"], np.float64)
    at_samples = values_at_samples(shape.points, shape.faces, values, samples, on)
    tids = _targets(ws, records, [source], targets)
    failed_pairs = ensure_matches(ws, cfg, [(source, t) for t in tids])
    tc = cfg.transfer
    report = StageReport("transfer-attribute", details={"on": on, "out": str(ws.transfer_dir / "attributes" / name)})
    for t in tqdm(tids, desc="transfer attribute"):
        try:
            if (source, t) in failed_pairs:
                raise WorkspaceError(failed_pairs[(source, t)])
            c = carried(ws, source, t, match=cfg.match)
            if len(c.points) != len(samples):
                raise WorkspaceError(f"{len(c.points)} carried samples but {source} has {len(samples)} "
                                     "(rerun `genanalysis match --force`)", ws.match(source, t))
            target = read_input_shape(records[t])
            if on == "faces":
                if not is_mesh(target):
                    raise InputError("per-face values need a mesh target; it is a point cloud", target.source)
                query = element_points(target)
            else:
                query = target.points
            if values.dtype.kind in "biu" and values.ndim == 1:
                out = carry_labels(c.points, at_samples.astype(np.int64), query, c.weight, tc.k, tc.tau)
                out = out.astype(values.dtype)
            else:
                out = carry_values(c.points, at_samples, query, c.weight, tc.k, tc.tau)
                if values.dtype.kind in "biu":
                    info = np.iinfo(values.dtype) if values.dtype.kind != "b" else None
                    out = np.rint(out)
                    out = np.clip(out, info.min, info.max) if info is not None else out > 0.5
                out = out.astype(values.dtype)
        except GenAnalysisError as err:
            report.failed[t] = str(err)
            tqdm.write(f"genanalysis: no {name} for {t}: {err}")
            continue
        atomic_save_npy(ws.transfer_attribute(name, t), out)
        report.done.append(t)
    if not report.done and report.failed:
        raise WorkspaceError(f"no target got {name} ({next(iter(report.failed.values()))})")
    return report
