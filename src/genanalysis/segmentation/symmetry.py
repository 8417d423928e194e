"""Mirror symmetry of one shape's samples, for Stage IV's within-shape links.

Man-made shapes are mostly symmetric about a plane (a chair's left and right legs, an
airplane's two wings). The Stage II distance D does not know it: a field that widens the
shape moves the two sides apart, so the two legs of a chair are far in D and the normalised
cut may part them before it isolates a small part. Linking each sample to its mirror image
tells Stage IV that both sides are one part.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.errors import ConfigError, InputError


def mirror_partners(points: np.ndarray, tol: float = 1.0) -> list[np.ndarray]:
    """The sample nearest each sample's mirror image, for every symmetry plane of the samples.

    The planes tried are x = 0, y = 0 and z = 0 of the normalised frame (its origin is the
    bounding-box centre, which a mirror-symmetric shape's plane passes through). A plane counts
    when the mirrored samples lie on average within ``tol`` times the mean sample spacing (the
    distance from a sample to its nearest other sample) of the samples.

    Parameters
    ----------
    points : (n, 3) float array, n >= 2, normalised frame.
    tol : float > 0.

    Returns
    -------
    list of (n,) int64 arrays, one per symmetry plane found (0 to 3), in x, y, z order.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2 or not np.all(np.isfinite(P)):
        raise InputError(f"points must be a finite (n, 3) array with n >= 2, got shape {P.shape}")
    if not tol > 0:
        raise ConfigError(f"tol = {tol} must be > 0")
    tree = cKDTree(P)
    spacing = float(np.mean(tree.query(P, 2)[0][:, 1]))
    partners = []
    for axis in range(3):
        mirrored = P.copy()
        mirrored[:, axis] *= -1.0
        dist, index = tree.query(mirrored)
        if float(np.mean(dist)) <= tol * spacing:
            partners.append(index.astype(np.int64))
    return partners


def mirror_block(partners: list[np.ndarray], segments: np.ndarray, num_segments: int) -> np.ndarray:
    """Links between the segments of one shape through mirror partners.

    B(s, s') = Σ_planes |{i ∈ s : partner(i) ∈ s'}| / max(|s|, |s'|), symmetrised, zero diagonal:
    the form of Stage IV's cross-shape blocks, with the mirror image as the other shape.

    Parameters
    ----------
    partners : ``mirror_partners`` of the shape's samples; segments : (n,) int in [0, m);
    num_segments : m.

    Returns
    -------
    (m, m) float64.
    """
    seg = np.asarray(segments, np.int64)
    m = int(num_segments)
    count = np.zeros((m, m))
    for index in partners:
        np.add.at(count, (seg, seg[index]), 1.0)
    count = 0.5 * (count + count.T)
    size = np.bincount(seg, minlength=m).astype(np.float64)
    block = count / np.maximum(np.maximum.outer(size, size), 1.0)
    np.fill_diagonal(block, 0.0)
    return block
