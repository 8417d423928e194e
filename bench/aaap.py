"""Time and memory of the AAAP operator, the regulariser, and regularised training steps.

    python bench/aaap.py                 # everything (a few minutes on 2 cores)
    python bench/aaap.py --skip-train    # operator and regulariser only
    OMP_WAIT_POLICY=PASSIVE python bench/aaap.py   # see below

On a 2-core machine, OpenMP threads that spin after each torch op fight the
NumPy/SciPy/CHOLMOD work of the regulariser (and of data loading) for the cores:
measured here, OMP_WAIT_POLICY=PASSIVE made one regulariser call (500 points, 4
directions) ~20x faster and an unregularised cpu-preset step ~5x faster.

Prints four tables:
0. the two-box check of DESIGN §9 (operator error against the exact velocity) over mu, k, model;
1. displacement_operator split into SDF gradients, neighbourhoods, assembly of L/B,
   factorisation of the 2n x 2n null-space system and the q solves, for (n, q) =
   (1000, 64) and (2000, 256) on the decoder of the cpu / paper preset at that q (random
   weights, random code), with cholespy (CHOLMOD) and SciPy's SuperLU;
2. one regulariser forward + backward per latent on the cpu-preset decoder;
3. seconds per training step of the cpu preset with and without the regulariser
   (analytic ellipsoid samples in a temporary workspace).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import tracemalloc
from pathlib import Path


import numpy as np
import torch

from genanalysis.aaap.energy import aaap_matrices
from genanalysis.aaap.neighbors import knn_neighborhoods
from genanalysis.aaap.operator import AAAPSolver
from genanalysis.aaap.regularizer import regularizer_value, unit_ball
from genanalysis.aaap.surface import newton_project, sdf_gradients
from genanalysis.config import preset
from genanalysis.model.decoder import Decoder


def _timed(fn, repeats: int = 3):
    """(result, best wall time of ``repeats`` runs in s, peak traced memory of one more run in MiB)."""
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return out, best, peak / 2 ** 20


def _surface(decoder, z, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 3, generator=g)
    x = 0.5 * x / x.norm(dim=1, keepdim=True)
    p = newton_project(decoder, x, z, steps=8, max_step=0.1)
    return p[decoder(p, z).abs() < 1e-3]


def operator_table(mu: float, k: int) -> None:
    print("\n1. displacement_operator (float64 after the gradients), seconds [peak numpy MiB]")
    print(f"{'n':>5} {'q':>4} {'backend':>8} {'grads':>12} {'kNN':>12} {'assembly':>12} {'sys+factor':>12} "
          f"{'solves':>12} {'total':>7} {'assembly %':>10}")
    for n, q, name in [(1000, 64, "cpu"), (2000, 256, "paper")]:
        cfg = preset(name)
        cfg.model.latent_size = q
        torch.manual_seed(0)
        decoder = Decoder.from_config(cfg.model).requires_grad_(False)
        z = 0.01 * torch.randn(q)
        p = _surface(decoder, z, int(n * 1.1))[:n]
        grads, t_g, m_g = _timed(lambda: sdf_gradients(decoder, p, z))
        pts = p.double().numpy()
        normals = grads.grad_x.double().numpy()
        F = grads.grad_z.double().numpy()
        nb, t_n, m_n = _timed(lambda: knn_neighborhoods(pts, normals, k))
        mats, t_a, m_a = _timed(lambda: aaap_matrices(pts, nb, mu, mu))
        for backend in ("cholespy", "splu"):
            solver, t_f, m_f = _timed(lambda: AAAPSolver.from_matrices(pts, normals, mats, backend=backend))
            M, t_s, m_s = _timed(lambda: solver.solve(F))
            total = t_g + t_n + t_a + t_f + t_s
            cells = [f"{t:.3f} [{m:4.0f}]" for t, m in [(t_g, m_g), (t_n, m_n), (t_a, m_a), (t_f, m_f), (t_s, m_s)]]
            print(f"{len(pts):>5} {q:>4} {backend:>8} " + " ".join(f"{c:>12}" for c in cells)
                  + f" {total:7.3f} {100 * t_a / total:9.1f}%")
        nnz = solver.system.nnz
        print(f"      2n x 2n system: {solver.system.shape[0]} rows, {nnz} nonzeros ({nnz / solver.system.shape[0]:.0f}/row)")


def two_box_table(n: int) -> None:
    from genanalysis.aaap.analytic import two_box_family
    from genanalysis.aaap.operator import displacement_operator
    from genanalysis.aaap.surface import marching_cubes_points

    fam = two_box_family()
    z = torch.tensor([0.1, 0.2, -0.1], dtype=torch.float64)
    p = marching_cubes_points(fam.sdf, z, n, resolution=64)
    V = fam.velocity(p, z).numpy()
    mus = [1.0, 0.1, 0.01, 0.001]
    print(f"\n0. two-box family, |M - M_true|_F / |M_true|_F at n = {len(p)} (z = {z.tolist()})")
    print(f"{'model':>5} {'penalty':>8} {'k':>3} " + " ".join(f"{'mu=' + str(m):>9}" for m in mus))
    for model, penalty, k in [("aaap", "relative", 10), ("aaap", "relative", 16), ("aaap", "absolute", 10),
                              ("acap", "relative", 10), ("acap", "relative", 16)]:
        errs = [np.linalg.norm(displacement_operator(fam.sdf, z, p, k=k, mu_r=m, mu_s=m, model=model,
                                                     penalty=penalty) - V) / np.linalg.norm(V) for m in mus]
        print(f"{model:>5} {penalty:>8} {k:>3} " + " ".join(f"{e:9.3f}" for e in errs))


def regularizer_table(mu: float, k: int) -> None:
    print("\n2. regulariser forward + backward per latent (cpu-preset decoder, float32 network)")
    cfg = preset("cpu")
    torch.manual_seed(0)
    decoder = Decoder.from_config(cfg.model)
    z = 0.01 * torch.randn(cfg.model.latent_size)
    print(f"{'points':>6} {'dirs':>4} {'forward':>8} {'backward':>8} {'total':>7}")
    for n, r in [(250, 4), (500, 4), (500, 8), (1000, 4), (2000, 4)]:
        p = _surface(decoder, z, int(n * 1.1))[:n]
        v = unit_ball(r, cfg.model.latent_size, torch.Generator().manual_seed(0)).float()
        times = []
        for _ in range(5):
            decoder.zero_grad()
            t0 = time.perf_counter()
            value = regularizer_value(decoder, z, p, v, k, mu, mu)
            t1 = time.perf_counter()
            value.backward()
            t2 = time.perf_counter()
            times.append((t1 - t0, t2 - t1))
        f, b = min(times, key=sum)
        print(f"{len(p):>6} {r:>4} {f:8.3f} {b:8.3f} {f + b:7.3f}")


def _ellipsoid_workspace(root: Path, count: int, rng) -> None:
    from genanalysis.workspace import Workspace, atomic_save_npz

    ws = Workspace(root)
    records = []
    for i in range(count):
        axes = rng.uniform(0.25, 0.55, size=3)
        u = rng.normal(size=(4000, 3))
        surface = u / np.linalg.norm(u, axis=1, keepdims=True) * axes
        pts = np.concatenate([surface[rng.integers(4000, size=20000)] + rng.normal(scale=0.05, size=(20000, 3)),
                              rng.uniform(-1, 1, size=(2000, 3))])
        sdf = (np.linalg.norm(pts / axes, axis=1) - 1.0) * axes.min()
        atomic_save_npz(ws.samples(f"s{i}"), points=pts.astype(np.float32), sdf=sdf.astype(np.float32),
                        surface_points=surface.astype(np.float32), surface_normals=surface.astype(np.float32))
        records.append({"id": f"s{i}", "split": "train"})
    ws.write_shapes(records)


def training_table(steps: int, settings: list[tuple[int, int, int]], repeats: int) -> None:
    from genanalysis.model.train import train_stage

    tc, mc = preset("cpu").train, preset("cpu").model
    print(f"\n3. cpu-preset training ({mc.depth}x{mc.width}, q={mc.latent_size}, {tc.shapes_per_batch} shapes x "
          f"{tc.samples_per_shape} samples per step), seconds per step over {steps} steps, "
          f"best of {repeats} interleaved runs")
    print(f"{'regulariser':>28} {'s/step':>7} {'ratio':>6}")
    runs = [("off", 0, 0, 0)] + [(f"{p} pts, {d} dirs, every {e}", p, d, e) for p, d, e in settings]
    best = {label: float("inf") for label, *_ in runs}
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        _ellipsoid_workspace(data, 16, np.random.default_rng(0))
        for rep in range(repeats):
            for i, (label, points, dirs, every) in enumerate(runs):
                cfg = preset("cpu")
                cfg.train.checkpoint_every = 10 ** 9
                cfg.regularizer.enabled = label != "off"
                if cfg.regularizer.enabled:
                    cfg.regularizer.num_points, cfg.regularizer.num_directions = points, dirs
                    cfg.regularizer.every = every
                ws = Path(tmp) / f"run_{rep}_{i}"
                ws.mkdir()
                (ws / "samples").symlink_to(data / "samples")
                (ws / "shapes.json").write_bytes((data / "shapes.json").read_bytes())
                report = train_stage(ws, cfg, max_steps=steps)
                best[label] = min(best[label], report["seconds"] / steps)
    for label, *_ in runs:
        print(f"{label:>28} {best[label]:7.3f} {best[label] / best['off']:6.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mu", type=float, default=0.01)
    parser.add_argument("--k", type=int, default=10)
    parser.add_argument("--steps", type=int, default=20, help="training steps per setting")
    parser.add_argument("--repeats", type=int, default=2, help="interleaved repetitions of each training run")
    parser.add_argument("--skip-train", action="store_true")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, mu = {args.mu}, k = {args.k}")
    two_box_table(1500)
    operator_table(args.mu, args.k)
    regularizer_table(args.mu, args.k)
    if not args.skip_train:
        training_table(args.steps, [(500, 4, 1), (250, 4, 1), (500, 4, 2), (500, 4, 4)], args.repeats)


if __name__ == "__main__":
    main()
