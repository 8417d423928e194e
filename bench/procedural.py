"""Procedural shapes: generation and folder-write time per shape, per family.

    python bench/procedural.py [--count 20] [--seed 0]

Prints one row per family: mean/max generation time (manifold3d union included),
mean write time (PLY + labels + instances + keypoints), mean faces, and the time of
``true_correspondence`` for 10k surface samples between two shapes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from genanalysis.procedural import FAMILY_NAMES, generate, sample_surface, true_correspondence
from genanalysis.procedural.folder import write_shape_files


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{'family':10s} {'gen ms':>8s} {'gen max':>8s} {'write ms':>9s} {'faces':>7s} {'corr10k ms':>11s}")
    with tempfile.TemporaryDirectory() as tmp:
        for family in FAMILY_NAMES:
            gen, write, faces = [], [], []
            shapes = []
            for i in range(args.count):
                t0 = time.perf_counter()
                shape = generate(family, args.seed, i)
                t1 = time.perf_counter()
                write_shape_files(Path(tmp), shape)
                t2 = time.perf_counter()
                gen.append(t1 - t0)
                write.append(t2 - t1)
                faces.append(len(shape.faces))
                shapes.append(shape)
            smp = sample_surface(shapes[0], 10_000, np.random.default_rng(0))
            t0 = time.perf_counter()
            true_correspondence(shapes[0], smp.points, smp.face_index, shapes[1])
            corr = time.perf_counter() - t0
            print(f"{family:10s} {1e3 * np.mean(gen):8.1f} {1e3 * np.max(gen):8.1f} {1e3 * np.mean(write):9.1f} "
                  f"{np.mean(faces):7.0f} {1e3 * corr:11.1f}")


if __name__ == "__main__":
    main()
