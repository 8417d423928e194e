"""Sample labels → labels of a shape's own points or faces (DESIGN §8.4)."""

from __future__ import annotations

import igl
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import trimesh
from scipy.spatial import cKDTree

from genanalysis.errors import ConfigError, InputError
from genanalysis.segmentation.graphcut import potts_alpha_expansion


def _check(sample_points: np.ndarray, sample_labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    S = np.asarray(sample_points, dtype=np.float64)
    lab = np.asarray(sample_labels)
    if S.ndim != 2 or S.shape[1] != 3 or S.shape[0] == 0:
        raise InputError(f"sample_points must have shape (n, 3), got {S.shape}")
    if lab.shape != (S.shape[0],) or not np.issubdtype(lab.dtype, np.integer):
        raise InputError(f"sample_labels must be {S.shape[0]} integers, got {lab.dtype} {lab.shape}")
    if not np.all(np.isfinite(S)):
        raise InputError("sample_points hold non-finite values")
    return S, lab


def transfer_point_labels(sample_points: np.ndarray, sample_labels: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Label of the nearest sample for every query point.

    Parameters
    ----------
    sample_points : (n, 3) float, samples in the normalised frame.
    sample_labels : (n,) int.
    points : (P, 3) float, the shape's own points in the same frame.

    Returns
    -------
    (P,) int64.
    """
    S, lab = _check(sample_points, sample_labels)
    X = np.asarray(points, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise InputError(f"points must have shape (P, 3), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise InputError("points hold non-finite values")
    if X.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    _, idx = cKDTree(S).query(X)
    return lab[idx].astype(np.int64)


def transfer_face_labels(
    sample_points: np.ndarray,
    sample_labels: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    mode: str = "centroid",
) -> np.ndarray:
    """Label per face: of the sample nearest its centroid, or the majority of its vertices.

    Parameters
    ----------
    sample_points : (n, 3) float;  sample_labels : (n,) int.
    vertices : (V, 3) float, in the samples' frame;  faces : (F, 3) int.
    mode : {"centroid", "majority"}; "majority" breaks ties by the smallest label.

    Returns
    -------
    (F,) int64.
    """
    if mode not in ("centroid", "majority"):
        raise ConfigError(f"mode must be 'centroid' or 'majority', got {mode!r}")
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(f"vertices must have shape (V, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise InputError(f"faces must be an integer array of shape (F, 3), got {F.dtype} {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
        raise InputError(f"faces index vertices outside [0, {V.shape[0]})")
    if mode == "centroid":
        return transfer_point_labels(sample_points, sample_labels, V[F].mean(axis=1) if F.size else np.zeros((0, 3)))
    vl = transfer_point_labels(sample_points, sample_labels, V)[F]  # (F, 3)
    a, b, c = vl[:, 0], vl[:, 1], vl[:, 2]
    # majority of three: a label shared by two vertices wins; all distinct: the smallest
    return np.where((a == b) | (a == c), a, np.where(b == c, b, np.minimum(np.minimum(a, b), c))).astype(np.int64)


def surface_face_labels(
    sample_points: np.ndarray,
    sample_labels: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    crease_cost: float = 4.0,
    max_distance: float | None = None,
    smoothness: float = 0.0,
    crease_angle: float = np.pi / 6,
) -> np.ndarray:
    """Label per face from the samples lying on it, filled across the mesh where none do.

    Each sample within ``max_distance`` of the input surface votes for the input face nearest
    to it (point-to-triangle distance); a face with votes takes its majority (ties: the
    smaller label). Faces without a vote take the
    label of the nearest voted face along the mesh's face adjacency, an edge between two
    faces costing the distance of their centroids times ``1 + crease_cost * angle / pi``
    (angle between the face normals at a concave edge, 0 at a convex one), so labels spread
    within a part and stop at the concave creases where parts meet;
    faces that no voted face reaches (another component, unshared vertices) take the label
    of the sample nearest their centroid.

    Parameters
    ----------
    sample_points : (n, 3) float;  sample_labels : (n,) int >= 0.
    vertices : (V, 3) float, in the samples' frame;  faces : (F, 3) int.
    crease_cost : extra cost per radian/pi of normal change across an edge, >= 0.
    max_distance : farthest a voting sample may lie from the surface (samples of a reconstruction
        that misses the input vote nowhere); default twice the median spacing of the samples.
    smoothness : > 0 refines the result by a Potts graph cut on the face adjacency
        (``potts_alpha_expansion``): a face pays (area / h²) · min(e/h, 3)² for a label whose
        nearest sample lies e farther than its nearest sample overall (h: the sample spacing),
        an edge pays ``smoothness`` · (length / h) · exp(−(θ / crease_angle)²) for a label
        change, θ its concave dihedral angle (0 at convex edges): boundaries move onto the
        concave creases within a few sample spacings of where the samples put them.

    Returns
    -------
    (F,) int64.
    """
    S, lab = _check(sample_points, sample_labels)
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(f"vertices must have shape (V, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or (F.size and (F.min() < 0 or F.max() >= V.shape[0])):
        raise InputError(f"faces must be (F, 3) indices into the {V.shape[0]} vertices")
    if lab.size and lab.min() < 0:
        raise InputError("sample_labels must be >= 0")
    if not crease_cost >= 0:
        raise ConfigError(f"crease_cost must be >= 0, got {crease_cost}")
    nF = F.shape[0]
    if nF == 0:
        return np.zeros(0, dtype=np.int64)
    spacing = float(np.median(cKDTree(S).query(S, 2)[0][:, 1])) if len(S) > 1 else None
    if max_distance is None:
        max_distance = 2.0 * spacing if spacing is not None else np.inf
    sq, near, _ = igl.point_mesh_squared_distance(S, V, F)
    close = np.asarray(sq) <= max_distance**2
    votes = np.zeros((nF, int(lab.max()) + 1), np.int64)
    np.add.at(votes, (np.asarray(near, np.int64)[close], lab[close]), 1)
    voted = votes.sum(axis=1) > 0
    out = votes.argmax(axis=1)
    mesh = trimesh.Trimesh(V, F, process=False, validate=False)
    adj = mesh.face_adjacency
    centroids = V[F].mean(axis=1)
    # dihedral angle at concave edges, 0 at convex ones: where parts meet
    concave_angle = np.where(~np.asarray(mesh.face_adjacency_convex, bool),
                             np.nan_to_num(mesh.face_adjacency_angles), 0.0) if len(adj) else np.zeros(0)
    if (~voted).any() and len(adj):
        length = np.linalg.norm(centroids[adj[:, 0]] - centroids[adj[:, 1]], axis=1)
        cost = length * (1.0 + crease_cost * concave_angle / np.pi) + 1e-12
        graph = scipy.sparse.coo_matrix((cost, (adj[:, 0], adj[:, 1])), shape=(nF, nF)).tocsr()
        sources = np.flatnonzero(voted)
        dist, _, origin = scipy.sparse.csgraph.dijkstra(graph, directed=False, indices=sources,
                                                        return_predecessors=True, min_only=True)
        reach = ~voted & np.isfinite(dist) & (origin >= 0)
        out[reach] = out[origin[reach]]
        voted = voted | reach
    if (~voted).any():
        out[~voted] = transfer_point_labels(S, lab, centroids[~voted])
    if smoothness > 0 and len(adj) and lab.max() > 0:
        h = spacing if spacing else 1.0
        out = _graph_cut_refine(S, lab, centroids, mesh, concave_angle, out, h, smoothness, crease_angle)
    return out.astype(np.int64)


def _graph_cut_refine(S, lab, centroids, mesh, concave_angle, init, h, smoothness, crease_angle) -> np.ndarray:
    """The Potts refinement of ``surface_face_labels`` (its ``smoothness``); h: the sample spacing."""
    L = int(lab.max()) + 1
    dist = np.full((len(centroids), L), np.inf)
    for part in np.unique(lab):
        dist[:, part] = cKDTree(S[lab == part]).query(centroids)[0]
    excess = np.minimum((dist - dist.min(axis=1, keepdims=True)) / h, 3.0)
    unary = excess**2 * (np.asarray(mesh.area_faces) / h**2)[:, None]
    edge = mesh.vertices[mesh.face_adjacency_edges]
    length = np.linalg.norm(edge[:, 0] - edge[:, 1], axis=1)
    weight = smoothness * (length / h) * np.exp(-((concave_angle / crease_angle) ** 2))
    return potts_alpha_expansion(unary, mesh.face_adjacency, weight, init=np.minimum(init, L - 1))
