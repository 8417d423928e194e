"""SDF sampling time per shape (DESIGN §4.1): surface sampling, signed distance, total.

Usage: python bench/sdf_sampling.py [--samples 250000] [--repeats 3] [--data /work/shared/data]

Shapes: the PSB chair 110.off (17k faces) and a procedural chair (a COSEG chair
when the procedural module is not available). "total" is repair + normalise +
``sample_sdf_mesh`` (which includes the surface sampling and signed distance).
"""

from __future__ import annotations

import argparse
import os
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
    from genanalysis.io import load, scan
    from genanalysis.procedural.make import make_shapes

    make_shapes("chair", 1, 0, tmp, progress=False)
    shape = load(scan(tmp).entries[0])
    return f"procedural chair ({shape.id})", shape.points, shape.faces


class Clock:
    """Wall and CPU (all threads of this process) seconds of a block."""

    def __enter__(self) -> "Clock":
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall, self.cpu = time.perf_counter() - self.wall, time.process_time() - self.cpu


def time_shape(vertices: np.ndarray, faces: np.ndarray, cfg: DataConfig, repeats: int) -> dict[str, tuple[float, float]]:
    times: dict[str, list[tuple[float, float]]] = {"surface sampling": [], "signed distance": [], "total": []}
    for r in range(repeats):
        rng = np.random.default_rng(r)
        with Clock() as c:
            v = normalize(vertices, normalization(vertices, cfg.margin))
            fixed = repair_mesh(v, faces, repair=cfg.repair, rng=rng)
            sample_sdf_mesh(fixed.vertices, fixed.faces, cfg, rng)
        times["total"].append((c.wall, c.cpu))
        # the same two steps, timed on their own
        with Clock() as c:
            surface_samples(fixed.vertices, fixed.faces, cfg.num_surface, rng)
            anchors, _ = surface_samples(fixed.vertices, fixed.faces,
                                         near_surface_count(cfg.num_samples, cfg.near_fraction), rng)
        times["surface sampling"].append((c.wall, c.cpu))
        points = query_points(anchors, cfg.num_samples, cfg.near_fraction, cfg.noise_variances, rng)
        with Clock() as c:
            mesh_signed_distance(points, fixed.vertices, fixed.faces)
        times["signed distance"].append((c.wall, c.cpu))
    return {k: (float(np.median([w for w, _ in v])), float(np.median([u for _, u in v]))) for k, v in times.items()}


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
          f"median of {args.repeats} runs, seconds as wall / CPU (CPU: all threads; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    header = f"{'shape':32s} {'faces':>6s} {'surface sampling':>17s} {'signed distance':>16s} {'total':>13s}"
    print(header)
    print("-" * len(header))
    for name, v, f in shapes:
        t = time_shape(v, f, cfg, args.repeats)
        cells = [f"{t[k][0]:.2f} / {t[k][1]:.2f}" for k in ("surface sampling", "signed distance", "total")]
        print(f"{name:32s} {len(f):6d} {cells[0]:>17s} {cells[1]:>16s} {cells[2]:>13s}")


if __name__ == "__main__":
    main()
