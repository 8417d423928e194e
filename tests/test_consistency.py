"""Correspondences made consistent (matching/consistency.py) on a plane, where every answer is known."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from genanalysis.errors import InputError
from genanalysis.matching.consistency import affine_smoothing, consistent_correspondence, round_trip_distance

H = 0.02                                  # the source plane's height above the target plane z = 0
T = np.array([0.03, 0.02, -H])            # the true motion: a translation onto the target plane


def _grid(lo, hi, step, z):
    u = np.arange(lo, hi + 1e-9, step)
    x, y = np.meshgrid(u, u, indexing="ij")
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1)


def _onto_plane(points):
    out = np.array(points, np.float64)
    out[:, 2] = 0.0
    return out


@pytest.fixture
def pair():
    A = _grid(0.0, 1.0, 0.1, H)                    # 121 source samples
    B = _grid(-0.2, 1.2, 0.05, 0.0)                # target samples cover A + T
    tb = cKDTree(B)
    forward = {"target_points": A + T, "nearest": tb.query(A + T)[1]}
    backward = {"nearest": cKDTree(A).query(B - T)[1]}
    return A, B, forward, backward


def test_a_translation_is_kept_exactly_and_an_outlier_is_mended(pair):
    A, B, forward, backward = pair
    forward["target_points"] = forward["target_points"].copy()
    forward["target_points"][60] += [0.3, 0.0, 0.0]       # one wrong point, still on the target
    out = consistent_correspondence(A, B, forward, backward, _onto_plane, tol=0.05, neighbours=9, passes=1,
                                    smoother="median")
    np.testing.assert_allclose(out["target_points"], A + T, atol=1e-12)   # median of the 3 x 3 block
    np.testing.assert_array_equal(out["nearest"], cKDTree(B).query(A + T)[1])
    assert not out["replaced"].any()
    # confidence: the source lies H above the target everywhere
    np.testing.assert_allclose(out["weight"], 2.0 ** -((H / 0.1) ** 2))
    far = consistent_correspondence(A, B, forward, backward, _onto_plane, confidence_distance=H)
    np.testing.assert_allclose(far["weight"], 0.5)
    # the agreement term: the mended point is 0.3 from Stage III's own, the rest agree with it
    agree = consistent_correspondence(A, B, forward, backward, _onto_plane, tol=0.05, neighbours=9, passes=1,
                                      confidence_distance=H, agreement_distance=0.3, smoother="median")
    expected = np.full(len(A), 0.5)
    expected[60] = 0.25
    np.testing.assert_allclose(agree["weight"], expected)
    np.testing.assert_allclose(agree["frame_distance"], H)           # the distances the weight is made of
    np.testing.assert_allclose(agree["agreement"], np.where(np.arange(len(A)) == 60, 0.3, 0.0), atol=1e-12)
    np.testing.assert_allclose(agree["target_points"], out["target_points"])


def test_a_missed_round_trip_takes_the_closest_target_point(pair):
    A, B, forward, backward = pair
    backward["nearest"] = backward["nearest"].copy()
    backward["nearest"][forward["nearest"][3]] = 120       # 3 -> b -> the far corner
    r = round_trip_distance(A, forward["nearest"], backward["nearest"])
    assert r[3] == pytest.approx(np.linalg.norm(A[3] - A[120])) and np.all(np.delete(r, 3) < 1e-12)
    out = consistent_correspondence(A, B, forward, backward, _onto_plane, tol=0.05, passes=0)
    np.testing.assert_array_equal(np.flatnonzero(out["replaced"]), [3])
    np.testing.assert_allclose(out["target_points"][3], _onto_plane(A[3:4])[0])  # frame point, not A + T
    np.testing.assert_allclose(np.delete(out["target_points"], 3, 0), np.delete(A + T, 3, 0))
    # the smoothing then brings it back to its neighbours' motion
    mended = consistent_correspondence(A, B, forward, backward, _onto_plane, tol=0.05, neighbours=9, passes=1,
                                       smoother="median")
    np.testing.assert_allclose(mended["target_points"][3], A[3] + T, atol=1e-12)
    # without the match back there is no round trip to check
    assert not consistent_correspondence(A, B, forward, None, _onto_plane, passes=0)["replaced"].any()


def test_a_move_off_the_sampled_target_keeps_the_checked_point(pair):
    A, B, forward, backward = pair

    def shifted(points):                                   # a projector that sends points far away
        return _onto_plane(points) + [5.0, 0.0, 0.0]

    out = consistent_correspondence(A, B, forward, backward, shifted, tol=0.05, passes=2)
    np.testing.assert_allclose(out["target_points"], A + T)
    # the frame point falls back to the nearest target sample: the confidence sees that distance
    d = cKDTree(B).query(A)[0]
    np.testing.assert_allclose(out["weight"], 2.0 ** -((d / 0.1) ** 2))


def test_matches_that_do_not_fit_the_samples_are_refused(pair):
    A, B, forward, backward = pair
    with pytest.raises(InputError, match="does not fit"):
        consistent_correspondence(A[:-1], B, forward, backward, _onto_plane)
    with pytest.raises(InputError, match="match back does not fit"):
        consistent_correspondence(A, B, forward, {"nearest": backward["nearest"][:-1]}, _onto_plane)


def _cloud(n=200, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 3))


def test_affine_smoothing_reproduces_an_affine_motion_exactly():
    X = _cloud()
    M = np.array([[1.2, 0.1, 0.0], [-0.2, 0.9, 0.3], [0.05, 0.0, 1.1]])
    Y = X @ M.T + [0.3, -0.1, 0.2]
    knn = cKDTree(X).query(X, 12)[1]
    np.testing.assert_allclose(affine_smoothing(X, Y, knn, ridge=0.0), Y, atol=1e-12)
    # a pure translation is kept with the ridge too (G = 0 fits it exactly)
    np.testing.assert_allclose(affine_smoothing(X, X + [0.1, 0.2, 0.3], knn), X + [0.1, 0.2, 0.3], atol=1e-12)


def test_affine_smoothing_equals_a_least_squares_fit_per_sample():
    X = _cloud(80, seed=1)
    Y = X + np.random.default_rng(2).normal(0, 0.05, X.shape)   # a noisy field
    knn = cKDTree(X).query(X, 10)[1]
    got = affine_smoothing(X, Y, knn, ridge=0.0)
    for i in range(len(X)):  # y_j - x_j = c + G^T x_j, solved with lstsq, read at x_i
        P = np.c_[X[knn[i]], np.ones(10)]
        coef = np.linalg.lstsq(P, Y[knn[i]] - X[knn[i]], rcond=None)[0]
        np.testing.assert_allclose(got[i], X[i] + np.r_[X[i], 1.0] @ coef, atol=1e-12)


def test_affine_smoothing_on_a_flat_or_degenerate_neighbourhood():
    A = _grid(0.0, 1.0, 0.1, 0.0)                              # a plane: the normal direction is unknown
    S = np.diag([1.1, 0.8, 1.0])
    Y = A @ S + [0.0, 0.0, 0.05]
    knn = cKDTree(A).query(A, 9)[1]
    out = affine_smoothing(A, Y, knn)                          # the ridge keeps it solvable
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out, Y, atol=1e-4)              # in-plane stretch kept, up to the ridge's pull
    same = np.zeros((5, 3))                                    # neighbours that coincide: a pure translation
    np.testing.assert_allclose(affine_smoothing(same, same + 0.5, np.tile(np.arange(5), (5, 1)), ridge=0.0), same + 0.5)


def test_the_affine_smoother_keeps_a_translation_and_mends_an_outlier(pair):
    A, B, forward, backward = pair
    forward["target_points"] = forward["target_points"].copy()
    forward["target_points"][60] += [0.3, 0.0, 0.0]
    one = consistent_correspondence(A, B, forward, backward, _onto_plane, tol=0.05, neighbours=9, passes=1,
                                    smoother="affine")
    assert np.abs(one["target_points"][60] - (A[60] + T)).max() < 0.3 / 9 + 1e-9  # a least-squares fit dilutes it
    out = consistent_correspondence(A, B, forward, backward, _onto_plane, tol=0.05, neighbours=25, passes=8,
                                    smoother="affine")
    np.testing.assert_allclose(out["target_points"], A + T, atol=0.01)  # and more passes spread it thin
    with pytest.raises(InputError, match="smoother must be"):
        consistent_correspondence(A, B, forward, backward, _onto_plane, smoother="mean")
