"""Analytic workspaces for the Stage I tests: spheres and boxes with exact SDFs.

``make_workspace`` writes WS/shapes.json and WS/samples/<id>.npz as ``prepare``
does (normalised frame, center 0, scale 1). The tests below check the analytic
SDFs themselves against brute-force references.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from genanalysis.workspace import Workspace, atomic_save_npz


def sphere_sdf(x: np.ndarray, radius: float) -> np.ndarray:
    return np.linalg.norm(x, axis=-1) - radius


def box_sdf(x: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(x) - half
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


def sphere_surface(n: int, radius: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * radius, d


def box_surface(n: int, half: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]]).repeat(2)
    face = rng.choice(6, size=n, p=areas / areas.sum())
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    pts = rng.uniform(-1, 1, size=(n, 3)) * half
    pts[np.arange(n), axis] = sign * half[axis]
    normals = np.zeros((n, 3))
    normals[np.arange(n), axis] = sign
    return pts, normals


def shape_sdf(kind: str, param) -> callable:
    if kind == "sphere":
        return lambda x: sphere_sdf(x, float(param))
    return lambda x: box_sdf(x, np.asarray(param, dtype=np.float64))


def shape_surface(kind: str, param, n: int, rng: np.random.Generator):
    if kind == "sphere":
        return sphere_surface(n, float(param), rng)
    return box_surface(n, np.asarray(param, dtype=np.float64), rng)


def make_samples(kind: str, param, num_samples: int, num_surface: int, seed: int) -> dict[str, np.ndarray]:
    """DESIGN §4.1 sampling on an analytic shape: 47/50 near the surface, 3/50 uniform."""
    rng = np.random.default_rng(seed)
    n_near = int(num_samples * 47 / 50)
    base, _ = shape_surface(kind, param, n_near, rng)
    sig = np.sqrt(np.where(np.arange(n_near) % 2 == 0, 0.005, 0.0005))[:, None]
    near = base + rng.normal(size=base.shape) * sig
    uniform = rng.uniform(-1, 1, size=(num_samples - n_near, 3))
    points = np.concatenate([near, uniform])
    surface, normals = shape_surface(kind, param, num_surface, rng)
    return {"points": points.astype(np.float32), "sdf": shape_sdf(kind, param)(points).astype(np.float32),
            "surface_points": surface.astype(np.float32), "surface_normals": normals.astype(np.float32),
            "center": np.zeros(3, np.float32), "scale": np.float32(1.0)}


DEFAULT_SHAPES = [
    ("sphere_a", "sphere", 0.45, "train"),
    ("sphere_b", "sphere", 0.7, "train"),
    ("box_a", "box", (0.5, 0.35, 0.4), "train"),
    ("box_b", "box", (0.3, 0.6, 0.3), "train"),
    ("sphere_t", "sphere", 0.58, "test"),
]


def make_workspace(root: str | Path, shapes=DEFAULT_SHAPES, num_samples: int = 4000, num_surface: int = 600,
                   seed: int = 0) -> Workspace:
    """Write shapes.json and samples/<id>.npz for (id, kind, param, split) analytic shapes."""
    ws = Workspace(root)
    records = []
    for i, (sid, kind, param, split) in enumerate(shapes):
        atomic_save_npz(ws.samples(sid), **make_samples(kind, param, num_samples, num_surface, seed + i))
        records.append({"id": sid, "split": split, "source": f"analytic:{kind}", "format": "analytic",
                        "kind": "analytic", "category": kind, "center": [0.0, 0.0, 0.0], "scale": 1.0,
                        "param": param})
    ws.write_shapes(records)
    return ws


def test_box_sdf_matches_brute_force_distance():
    rng = np.random.default_rng(1)
    half = np.array([0.5, 0.3, 0.2])
    surface, _ = box_surface(200_000, half, rng)
    x = rng.uniform(-0.9, 0.9, size=(50, 3))
    brute = np.min(np.linalg.norm(x[:, None] - surface[None], axis=-1), axis=1)
    inside = np.all(np.abs(x) < half, axis=1)
    expected = np.where(inside, -brute, brute)
    assert np.allclose(box_sdf(x, half), expected, atol=0.01)


def test_surface_samples_lie_on_the_level_set(tmp_path):
    ws = make_workspace(tmp_path / "ws")
    for sid, kind, param, _ in DEFAULT_SHAPES:
        with np.load(ws.samples(sid)) as d:
            assert np.abs(shape_sdf(kind, param)(d["surface_points"].astype(np.float64))).max() < 1e-5
            assert d["points"].shape == (4000, 3) and d["sdf"].shape == (4000,)
    assert [r["id"] for r in ws.read_shapes()] == [s[0] for s in DEFAULT_SHAPES]
