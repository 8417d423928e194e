"""Time the viz renders and the report (prints figures; not run by the tests).

    python bench/viz_render.py [--data ../shared/data] [--repeat 3]

Renders: points (2000 samples, labels), a real COSEG mesh (all faces, and
decimated to 6000), a marching-cubes-like mesh of ~80k faces (decimated),
vector field (2000 samples, 120 arrows); then a report of an 8-shape synthetic
workspace.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def _time(fn, repeat: int) -> float:
    fn()  # warm-up (imports, font cache)
    t = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return float(np.median(t))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    import trimesh

    from genanalysis.viz.colors import label_colors
    from genanalysis.viz.render import View, render_mesh, render_points, render_vectors
    from genanalysis.viz.report import report_stage
    from genanalysis.viz.synthetic import make_synthetic_workspace

    view = View(size=320)
    rng = np.random.default_rng(0)
    chair = trimesh.load(Path(args.data) / "coseg/original/Large-Chairs/shapes/0.off", force="mesh")
    v = chair.vertices - chair.bounds.mean(axis=0)
    v /= np.linalg.norm(v, axis=1).max() * 1.03
    pts, _ = trimesh.sample.sample_surface(trimesh.Trimesh(v, chair.faces), 2000, seed=0)
    labels = (pts[:, 1] > 0).astype(int)
    blob = trimesh.creation.icosphere(subdivisions=6, radius=0.9)  # 81,920 faces

    rows = [
        ("points, 2000, labels", lambda: render_points(pts, view, label_colors(labels))),
        (f"mesh COSEG chair 0, {len(chair.faces)} faces", lambda: render_mesh(v, chair.faces, view,
                                                                               max_faces=10 ** 9)),
        (f"mesh {len(blob.faces)} faces -> 6000 (decimated)", lambda: render_mesh(blob.vertices, blob.faces, view)),
        ("vectors, 2000 points, 120 arrows", lambda: render_vectors(pts, rng.normal(size=pts.shape), view)),
    ]
    for name, fn in rows:
        print(f"{name:48s} {_time(fn, args.repeat):6.3f} s")

    with tempfile.TemporaryDirectory() as tmp:
        ws = make_synthetic_workspace(Path(tmp) / "ws", count=8, n=1000, steps=5)
        t0 = time.perf_counter()
        r = report_stage(ws.root)
        dt = time.perf_counter() - t0
        size = r.index.stat().st_size / 2 ** 20
        print(f"{'report, 8 synthetic shapes, n=1000':48s} {dt:6.3f} s  ({r.images} embedded images, "
              f"{size:.1f} MiB page)")


if __name__ == "__main__":
    main()
