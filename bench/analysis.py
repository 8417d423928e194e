"""Stage II figures: time/memory of the distance matrix, and the fit penalty on analytic cases.

    python bench/analysis.py

1. variation_fields (q = 256) and affine_fit_distance (l = 20) at n = 1000 / 2000
   samples, seconds and peak traced MiB, on an AAAP energy matrix L of a sphere;
2. across/within ratio of D on the AAAP two-box family (rounded boxes moved by a
   stretch / a shear and stretch, 600 samples) for AAAP mu = 0.01 and 1 and fit
   penalties 0 .. 1e-2;
3. D within one box for a similarity field sampled on flat faces (the fit cannot see
   A n there), relative to the field size, for the same penalties.
"""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import torch

from genanalysis.aaap import aaap_operator, knn_neighborhoods, marching_cubes_points
from genanalysis.aaap.analytic import rounded_box_sdf, two_box_family
from genanalysis.aaap.energy import aaap_matrices
from genanalysis.analysis import affine_fit_distance, variation_fields

PENALTIES = (0.0, 1e-4, 1e-3, 1e-2)


def _timed(fn):
    tracemalloc.start()
    t = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    return out, dt, peak


def timing_table() -> None:
    print("1. time [peak MiB]")
    print(f"{'n':>5} {'q':>4} {'l':>3} {'variation_fields':>18} {'affine_fit_distance':>20}")
    rng = np.random.default_rng(0)
    for n in (1000, 2000):
        P = rng.normal(size=(n, 3))
        P /= np.linalg.norm(P, axis=1, keepdims=True)
        nbh = knn_neighborhoods(P, P, 10)
        L = aaap_matrices(P, nbh, 0.01, 0.01).L
        M = rng.normal(size=(n, 3, 256))
        vf, t_v, m_v = _timed(lambda: variation_fields(M, L, num_fields=20))
        nb = np.where(nbh.mask, nbh.index, -1)
        _, t_d, m_d = _timed(lambda: affine_fit_distance(P, vf.fields, vf.eigenvalues, nb))
        print(f"{n:>5} {256:>4} {20:>3} {t_v:>9.2f} [{m_v:5.0f}] {t_d:>11.2f} [{m_d:5.0f}]")


def two_box_table() -> None:
    print("\n2. two-box family: mean / median of D across boxes over within a box")
    fam = two_box_family()
    z = torch.tensor([0.1, 0.2, -0.1], dtype=torch.float64)
    p = marching_cubes_points(fam.sdf, z, 600, resolution=48)
    u1, u2 = fam._local(p, z)
    lab = (rounded_box_sdf(u1, fam.halves[0], fam.radius) > rounded_box_sdf(u2, fam.halves[1], fam.radius)).numpy()
    same = lab[:, None] == lab[None, :]
    P = p.numpy()
    print(f"{'AAAP mu':>8} {'generalized':>11} " + " ".join(f"{'pen ' + str(m):>14}" for m in PENALTIES))
    for mu in (0.01, 1.0):
        op = aaap_operator(fam.sdf, z, p, k=10, mu_r=mu, mu_s=mu)
        nb = np.where(op.solver.neighborhoods.mask, op.solver.neighborhoods.index, -1)
        for gen in (False, True):
            vf = variation_fields(op.M, op.solver.L, num_fields=2, generalized=gen)
            cells = []
            for pen in PENALTIES:
                D = affine_fit_distance(P, vf.fields, vf.eigenvalues, nb, sym_penalty=pen)
                cells.append(f"{D[~same].mean() / D[same].mean():6.2f}/{np.median(D[~same]) / np.median(D[same]):6.2f}")
            print(f"{mu:>8} {str(gen):>11} " + " ".join(f"{c:>14}" for c in cells))
    print("   (num_fields = 2 of q = 3; with all q fields both eigenproblems give the same D up to scale)")


def flat_face_table() -> None:
    print("\n3. similarity field on a 2x2x2 box surface (600 samples): median D / max |u|")
    rng = np.random.default_rng(1)
    n = 600
    face = rng.integers(0, 6, n)
    P = rng.random((n, 3)) * 2
    P[np.arange(n), face // 2] = 2.0 * (face % 2)
    c = np.array([0.3, -1.0, 0.5])
    A = 0.4 * np.eye(3) + np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    U = (P @ A.T)[None]
    nbh = knn_neighborhoods(P, None, 10)
    nb = np.where(nbh.mask, nbh.index, -1)
    cells = [f"{np.median(affine_fit_distance(P, U, np.ones(1), nb, sym_penalty=pen)) / np.abs(U).max():.1e}" for pen in PENALTIES]
    print(" ".join(f"pen {m}: {c}" for m, c in zip(PENALTIES, cells)))


if __name__ == "__main__":
    torch.set_num_threads(1)
    timing_table()
    two_box_table()
    flat_face_table()
