"""Sample labels to the shape's own points and faces."""

import numpy as np
import pytest

from genanalysis.errors import ConfigError, InputError
from genanalysis.segmentation import transfer_face_labels, transfer_point_labels


def test_points_take_the_nearest_sample_label():
    samples = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.0, 1, 0]])
    labels = np.array([3, 1, 2])
    q = np.array([[0.1, 0.1, 0], [0.9, -0.2, 0.1], [0.2, 0.7, 0], [5.0, 0, 0]])
    np.testing.assert_array_equal(transfer_point_labels(samples, labels, q), [3, 1, 2, 1])
    assert transfer_point_labels(samples, labels, np.zeros((0, 3))).shape == (0,)


def test_brute_force_agreement():
    rng = np.random.default_rng(0)
    S, q = rng.random((50, 3)), rng.random((200, 3))
    lab = rng.integers(0, 5, 50)
    ref = lab[np.argmin(((q[:, None] - S[None]) ** 2).sum(-1), axis=1)]
    np.testing.assert_array_equal(transfer_point_labels(S, lab, q), ref)


def test_faces_by_centroid_and_by_majority():
    samples = np.array([[0.0, 0, 0], [10.0, 0, 0]])
    labels = np.array([0, 1])
    V = np.array([[0.0, 0, 0], [1.0, 0, 0], [9.0, 0, 0], [10.0, 1, 0], [0.0, 1, 0]])
    F = np.array([[0, 1, 4], [1, 2, 3], [0, 2, 3]])
    # centroids: x = 1/3, 20/3, 19/3
    np.testing.assert_array_equal(transfer_face_labels(samples, labels, V, F), [0, 1, 1])
    # vertex labels: [0,0,0], [0,1,1], [0,1,1]
    np.testing.assert_array_equal(transfer_face_labels(samples, labels, V, F, mode="majority"), [0, 1, 1])
    # three different vertex labels: the smallest wins
    samples3 = np.array([[0.0, 0, 0], [10.0, 0, 0], [0.0, 10, 0]])
    V3 = np.array([[0.0, 0, 0], [10.0, 0, 0], [0.0, 10, 0]])
    out = transfer_face_labels(samples3, np.array([4, 2, 7]), V3, np.array([[0, 1, 2]]), mode="majority")
    np.testing.assert_array_equal(out, [2])


def test_bad_inputs():
    S = np.zeros((3, 3))
    with pytest.raises(InputError, match="sample_labels"):
        transfer_point_labels(S, np.zeros(3), S)
    with pytest.raises(InputError, match="sample_points"):
        transfer_point_labels(np.zeros((3, 2)), np.zeros(3, int), S)
    with pytest.raises(InputError, match="points"):
        transfer_point_labels(S, np.zeros(3, int), np.full((2, 3), np.nan))
    with pytest.raises(InputError, match="faces index vertices"):
        transfer_face_labels(S, np.zeros(3, int), S, np.array([[0, 1, 3]]))
    with pytest.raises(ConfigError, match="mode"):
        transfer_face_labels(S, np.zeros(3, int), S, np.array([[0, 1, 2]]), mode="vote")


def _folded_strip():
    """Three unit squares along x in z = 0, then one standing at x = 3 (z in [0, 1]): 8 triangles."""
    V = np.array([[x, y, 0.0] for x in range(4) for y in (0, 1)] + [[3.0, y, 1.0] for y in (0, 1)])
    quads = [(0, 2, 3, 1), (2, 4, 5, 3), (4, 6, 7, 5), (6, 8, 9, 7)]
    F = np.array([f for a, b, c, d in quads for f in ([a, b, c], [a, c, d])])
    return V, F


def test_surface_labels_vote_on_the_face_and_fill_along_the_mesh():
    from genanalysis.segmentation.transfer import surface_face_labels

    V, F = _folded_strip()
    # part 0 on the first flat square (two votes for 0, one stray 1 on face 0), part 1 on the standing square
    S = np.array([[0.2, 0.1, 0.0], [0.3, 0.2, 0.0], [0.25, 0.15, 0.01], [0.2, 0.8, 0.0], [3.0, 0.5, 0.6]])
    L = np.array([0, 0, 1, 0, 1])
    plain = surface_face_labels(S, L, V, F, crease_cost=0.0)
    # face 0 by majority (2:1), face 1 by its vote; the standing square's two faces are nearer part 1
    # along the mesh than part 0 is, and so is the last flat square (centroids 1 apart, 2 from part 0)
    np.testing.assert_array_equal(plain, [0, 0, 0, 0, 1, 1, 1, 1])
    # a costly crease keeps part 1 on the standing square: the flat squares all go to part 0
    np.testing.assert_array_equal(surface_face_labels(S, L, V, F, crease_cost=100.0), [0, 0, 0, 0, 0, 0, 1, 1])


def test_surface_labels_without_shared_vertices_fall_back_to_the_nearest_sample():
    from genanalysis.segmentation.transfer import surface_face_labels

    V, F = _folded_strip()
    soup_V, soup_F = V[F].reshape(-1, 3), np.arange(3 * len(F)).reshape(-1, 3)  # no face shares a vertex
    S = np.array([[0.2, 0.1, 0.0], [3.0, 0.5, 0.6]])
    got = surface_face_labels(S, np.array([0, 1]), soup_V, soup_F)
    # the two voted faces keep their votes, every other face its centroid's nearest sample
    np.testing.assert_array_equal(got, transfer_face_labels(S, np.array([0, 1]), soup_V, soup_F))
    assert got[0] == 0 and got[-1] == 1
    with pytest.raises(InputError):
        surface_face_labels(S, np.array([0, -1]), V, F)
    with pytest.raises(ConfigError):
        surface_face_labels(S, np.array([0, 1]), V, F, crease_cost=-1)
