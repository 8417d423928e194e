"""SDF sampling time per shape (DESIGN §4.1): surface sampling, signed distance, total.

Usage: python bench/sdf_sampling.py [--samples 250000] [--repeats 3] [--data /work/shared/data]

Shapes: the PSB chair 110.off (17k faces) and a procedural chair (a COSEG chair
when the procedural module is not available). "total" is repair + normalise +
``sample_sdf_mesh`` (which includes the surface sampling and signed distance).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from genanalysis.config import DataConfig
from genanalysis.io.mesh import read_mesh
from genanalysis.sdf.mesh import mesh_signed_distance, sample_sdf_mesh, surface_samples
from genanalysis.sdf.normalize import normalization, normalize
from genanalysis.sdf.repair import repair_mesh
from genanalysis.sdf.sampling import near_surface_count, query_points


def procedural_chair(tmp: Path) -> tuple[str, np.ndarray, np.ndarray]:
    from genanalysis.procedural.make import make_shapes

    make_shapes("chair", 1, 0, tmp)
    path = sorted(p for p in tmp.rglob("*") if p.suffix in (".obj", ".off", ".ply"))[0]
    shape = read_mesh(path)
    return f"procedural chair ({path.name})", shape.points, shape.faces


def time_shape(vertices: np.ndarray, faces: np.ndarray, cfg: DataConfig, repeats: int) -> dict[str, float]:
    times: dict[str, list[float]] = {"surface sampling": [], "signed distance": [], "total": []}
    for r in range(repeats):
        rng = np.random.default_rng(r)
        t0 = time.perf_counter()
        v = normalize(vertices, normalization(vertices, cfg.margin))
        fixed = repair_mesh(v, faces, repair=cfg.repair, rng=rng)
        sample_sdf_mesh(fixed.vertices, fixed.faces, cfg, rng)
        times["total"].append(time.perf_counter() - t0)
        # the same two steps, timed on their own
        t0 = time.perf_counter()
        surface_samples(fixed.vertices, fixed.faces, cfg.num_surface, rng)
        anchors, _ = surface_samples(fixed.vertices, fixed.faces, near_surface_count(cfg.num_samples, cfg.near_fraction),
                                     rng)
        times["surface sampling"].append(time.perf_counter() - t0)
        points = query_points(anchors, cfg.num_samples, cfg.near_fraction, cfg.noise_variances, rng)
        t0 = time.perf_counter()
        mesh_signed_distance(points, fixed.vertices, fixed.faces)
        times["signed distance"].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=250_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    args = parser.parse_args()
    cfg = DataConfig(num_samples=args.samples)
    data = Path(args.data)

    shapes = []
    psb = read_mesh(data / "psb" / "data" / "off" / "110.off")
    shapes.append(("PSB 110.off", psb.points, psb.faces))
    try:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            shapes.append(procedural_chair(Path(tmp)))
    except ImportError:
        coseg = read_mesh(data / "coseg" / "original" / "Large-Chairs" / "shapes" / "101.off")
        shapes.append(("COSEG Large-Chairs 101.off", coseg.points, coseg.faces))

    print(f"SDF sampling, {args.samples} samples + {cfg.num_surface} surface points per shape, "
          f"median of {args.repeats} runs (seconds)")
    header = f"{'shape':34s} {'faces':>7s} {'surface sampling':>17s} {'signed distance':>16s} {'total':>7s}"
    print(header)
    print("-" * len(header))
    for name, v, f in shapes:
        t = time_shape(v, f, cfg, args.repeats)
        print(f"{name:34s} {len(f):7d} {t['surface sampling']:17.3f} {t['signed distance']:16.3f} {t['total']:7.3f}")


if __name__ == "__main__":
    main()
