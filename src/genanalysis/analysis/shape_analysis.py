"""Stage II for one shape in one call: fields of H = MᵀLM, then the distance D (DESIGN §6).

The ``analyze`` stage runs it on the AAAP operator of each generated shape
(``genanalysis.analysis.stage.analysis_arrays``) and stores the samples, the
eigen-fields, their eigenvalues and D in WS/analysis/<id>.npz.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse

from genanalysis.analysis.distance import affine_fit_distance
from genanalysis.analysis.variation import variation_fields


class ShapeAnalysis(NamedTuple):
    """Stage II output of one shape."""

    points: np.ndarray
    """(n, 3) float32 samples."""
    fields: np.ndarray
    """(l, n, 3) float32 variation fields u_l."""
    eigenvalues: np.ndarray
    """(l,) float64 energies λ_l, ascending."""
    distance: np.ndarray
    """(n, n) float32 D."""


def analyze_shape(
    points: np.ndarray,
    M: np.ndarray,
    L: scipy.sparse.spmatrix,
    neighbors: np.ndarray,
    num_fields: int = 20,
    generalized: bool = True,
    fit_penalty: float = 1e-3,
    progress: bool = False,
) -> ShapeAnalysis:
    """Variation fields and affine-fit distance of one shape.

    Parameters
    ----------
    points : (n, 3) samples on the shape (normalised frame).
    M : (n, 3, q) displacement operator at ``points`` (``genanalysis.aaap.displacement_operator``).
    L : (3n, 3n) sparse AAAP energy matrix at ``points`` (``AAAPSolver.L``).
    neighbors : (n, k) int neighbourhoods, entries < 0 ignored; from the AAAP
        ``Neighborhoods`` as ``np.where(nb.mask, nb.index, -1)``.
    num_fields, generalized : see ``variation_fields`` (num_fields is clipped to q).
    fit_penalty : μ of ``affine_fit_distance``.
    progress : tqdm bar over the distance chunks.

    Returns
    -------
    ShapeAnalysis
    """
    M = np.asarray(M)
    q = M.shape[-1] if M.ndim == 3 else 1  # a malformed M is reported by variation_fields
    vf = variation_fields(M, L, num_fields=min(int(num_fields), max(q, 1)), generalized=generalized)
    D = affine_fit_distance(points, vf.fields, vf.eigenvalues, neighbors, sym_penalty=fit_penalty, progress=progress)
    return ShapeAnalysis(
        points=np.asarray(points, dtype=np.float32),
        fields=vf.fields.astype(np.float32),
        eigenvalues=vf.eigenvalues,
        distance=D,
    )
