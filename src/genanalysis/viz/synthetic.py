"""A small synthetic workspace with every stage output the report shows.

For the viz tests, benchmarks and the README picture, while the real stages are
elsewhere: "tables" made of a top box and four leg boxes with varying sizes, in
the normalised frame (bounding sphere radius 1/1.03). Every shape's n analysis
samples share one part-local parametrisation, so sample i of every shape lies at
the same place of the same part: the true match is the identity and the true
part label of sample i is known.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from genanalysis.io.writers import write_ply
from genanalysis.workspace import (Workspace, atomic_path, atomic_save_npy, atomic_save_npz, atomic_write_json,
    atomic_write_text)

PART_NAMES = ("top", "leg")


def _boxes(top_w: float, top_d: float, top_t: float, leg_h: float, leg_w: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(lo, hi) corners of the five boxes of a table (y up)."""
    boxes = [(np.array([-top_w, leg_h, -top_d]), np.array([top_w, leg_h + top_t, top_d]))]
    for sx in (-1, 1):
        for sz in (-1, 1):
            cx, cz = sx * (top_w - leg_w), sz * (top_d - leg_w)
            boxes.append((np.array([cx - leg_w, 0.0, cz - leg_w]), np.array([cx + leg_w, leg_h, cz + leg_w])))
    return boxes


def _normalise(boxes):
    pts = np.concatenate([np.stack([lo, hi]) for lo, hi in boxes])
    c = (pts.min(0) + pts.max(0)) / 2
    corners = np.concatenate([np.array(np.meshgrid(*zip(lo, hi))).reshape(3, -1).T for lo, hi in boxes])
    s = 1.0 / 1.03 / np.linalg.norm(corners - c, axis=1).max()
    return [((lo - c) * s, (hi - c) * s) for lo, hi in boxes], c, s


def _box_samples(lo, hi, uvw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points on the surface of a box from fixed (face, u, v) parameters, with normals."""
    face, u, v = uvw[:, 0].astype(int), uvw[:, 1], uvw[:, 2]
    axis, side = face // 2, face % 2
    p = np.empty((len(u), 3))
    n = np.zeros((len(u), 3))
    for a in range(3):
        o1, o2 = (a + 1) % 3, (a + 2) % 3
        m = axis == a
        p[m, a] = np.where(side[m] == 1, hi[a], lo[a])
        p[m, o1] = lo[o1] + u[m] * (hi[o1] - lo[o1])
        p[m, o2] = lo[o2] + v[m] * (hi[o2] - lo[o2])
        n[m, a] = np.where(side[m] == 1, 1.0, -1.0)
    return p, n


def _mesh(boxes):
    import trimesh

    parts = []
    for lo, hi in boxes:
        b = trimesh.creation.box(extents=hi - lo)
        b.apply_translation((lo + hi) / 2)
        parts.append(b)
    return trimesh.util.concatenate(parts)


def table_params(k: int, count: int) -> np.ndarray:
    """Parameters (top_w, top_d, top_t, leg_h, leg_w) of table k of count."""
    t = k / max(count - 1, 1)
    return np.array([0.9 + 0.4 * t, 0.6 + 0.2 * np.sin(3 * t), 0.08 + 0.04 * t, 0.7 - 0.3 * t, 0.05 + 0.03 * t])


def make_synthetic_workspace(root: str | Path, count: int = 4, n: int = 400, seed: int = 0,
                             stages: tuple[str, ...] = ("samples", "reconstructions", "analysis", "matches",
                                                        "segmentation", "interpolations", "train", "metrics"),
                             steps: int = 4) -> Workspace:
    """Write a synthetic workspace with the outputs named in ``stages``.

    Parameters
    ----------
    root : folder to write (created)
    count : number of shapes
    n : analysis samples per shape (40% on the top, 15% on each leg)
    seed : seed of the sample parametrisation
    stages : which outputs to write (names as in the default)
    steps : interpolation meshes per strip

    Returns
    -------
    The Workspace.
    """
    ws = Workspace(root)
    ws.root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    per_leg = max(n * 3 // 20, 1)  # 40% of the samples on the top, 15% on each leg
    counts = [max(n - 4 * per_leg, 1)] + [per_leg] * 4
    total = sum(counts)
    uvw = np.column_stack([rng.integers(0, 6, total), rng.random(total), rng.random(total)])
    part_of = np.repeat(np.arange(5), counts)
    labels = np.minimum(part_of, 1)
    ids = [f"table_{k:02d}" for k in range(count)]
    records, shapes = [], {}
    for k, sid in enumerate(ids):
        boxes, c, s = _normalise(_boxes(*table_params(k, count)))
        pts, nrm = [], []
        for b in range(5):
            p, q = _box_samples(*boxes[b], uvw[part_of == b])
            pts.append(p)
            nrm.append(q)
        shapes[sid] = (boxes, np.concatenate(pts), np.concatenate(nrm))
        records.append({"id": sid, "source": f"synthetic:{sid}", "format": "synthetic", "category": "table",
                        "split": "train" if k % 4 else "test", "center": c.tolist(), "scale": float(s)})
    ws.write_shapes(records)
    for sid, (boxes, pts, nrm) in shapes.items():
        if "samples" in stages:
            near = pts + rng.normal(scale=0.02, size=pts.shape)
            atomic_save_npz(ws.samples(sid), points=near.astype(np.float32), sdf=np.zeros(len(near), np.float32),
                            surface_points=pts.astype(np.float32), surface_normals=nrm.astype(np.float32),
                            center=np.zeros(3), scale=np.ones(1))
        if "reconstructions" in stages:
            mesh = _mesh(boxes)
            with atomic_path(ws.reconstruction(sid)) as tmp:
                mesh.export(tmp, file_type="ply")
            atomic_write_json(ws.reconstruction_meta(sid), {"center": [0, 0, 0], "scale": 1.0})
        if "analysis" in stages:
            # fields: per-part rigid/affine motions (l = 3), D = different part -> large
            up = np.zeros_like(pts)
            up[:, 1] = np.where(labels == 0, 1.0, pts[:, 1] - pts[:, 1].min())
            twist = np.cross(pts, [0.0, 1.0, 0.0]) * (labels == 0)[:, None]
            spread = np.column_stack([pts[:, 0], np.zeros(len(pts)), pts[:, 2]]) * (labels == 1)[:, None]
            fields = np.stack([up, twist, spread])
            dist = np.linalg.norm(pts[:, None] - pts[None], axis=2) * 0.2 + (part_of[:, None] != part_of[None])
            nb = np.argsort(np.linalg.norm(pts[:, None] - pts[None], axis=2), axis=1)[:, :8]
            atomic_save_npz(ws.analysis(sid), points=pts, fields=fields, eigenvalues=np.array([0.01, 0.05, 0.2]),
                            D=dist.astype(np.float32), neighbors=nb)
        if "segmentation" in stages:

            atomic_save_npy(ws.segmentation_labels(sid), labels.astype(np.int64))
            mesh = _mesh(boxes)  # 12 faces a box: the top, then the four legs
            face_labels = np.minimum(np.arange(len(mesh.faces)) // 12, 1)
            atomic_save_npy(ws.segmentation_input_labels(sid), face_labels)
            write_ply(ws.segmentation_ply(sid), mesh.vertices, mesh.faces, labels=face_labels, label_on="face")
    if "segmentation" in stages:
        atomic_write_json(ws.segmentation_summary, {"num_parts": 2, "iou": {sid: 0.9 - 0.05 * k
                                                                          for k, sid in enumerate(ids)}})
    if "matches" in stages:
        for a, sa in enumerate(ids):
            for b, sb in enumerate(ids):
                if a == b:
                    continue
                pa, pb = shapes[sa][1], shapes[sb][1]
                w = np.exp(-abs(a - b)) * np.where(part_of == 1, 0.8, 1.0)
                atomic_save_npz(ws.match(sa, sb), source_points=pa, target_points=pb,
                                nearest=np.arange(len(pa)), weight=w)
    if "interpolations" in stages and count >= 2:
        p0, p1 = table_params(0, count), table_params(count - 1, count)
        for nr, folder in ((False, ws.interpolation_dir(ids[0], ids[-1])),
                           (True, ws.interpolation_dir(ids[0], ids[-1], nr=True))):
            folder.mkdir(parents=True, exist_ok=True)
            for k in range(steps):
                t = k / max(steps - 1, 1)
                p = (1 - t) * p0 + t * p1
                if nr:  # without the regulariser: legs thin out in the middle of the path
                    p[4] *= 1 - 0.8 * np.sin(np.pi * t)
                boxes, _, _ = _normalise(_boxes(*p))
                # named as `genanalysis interpolate` names them (t_<k>.ply); the comparison as <k>.ply
                with atomic_path(folder / (f"{k}.ply" if nr else f"t_{k:03d}.ply")) as tmp:
                    _mesh(boxes).export(tmp, file_type="ply")
            if not nr:
                atomic_write_json(folder / "interpolation.json",
                                  {"source": ids[0], "target": ids[-1], "t": np.linspace(0, 1, steps).tolist()})
    if "train" in stages:
        lines = ["step,data,kl,reg,total,lr"]
        for step in range(0, 200, 10):
            data = 0.05 * np.exp(-step / 60) + 1e-3
            kl = "" if step % 40 == 10 else f"{0.5 / (1 + step):.6g}"
            reg = f"{0.02 * np.exp(-step / 100):.6g}" if step % 20 == 0 else ""  # computed every other row
            lines.append(f"{step},{data:.6g},{kl},{reg},{data + 1e-4:.6g},0.001")
        atomic_write_text(ws.train_log, "\n".join(lines) + "\n")
    if "metrics" in stages:
        ws.update_metrics({
            "chamfer-l2": {"protocol": "chamfer-l2", "mean": 0.00123, "per_shape": {s: 0.001 for s in ids}},
            "coseg-vote": {"protocol": "coseg-vote", "value": 0.85, "categories": {"table": 0.85}},
        })
    return ws
