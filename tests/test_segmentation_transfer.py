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
