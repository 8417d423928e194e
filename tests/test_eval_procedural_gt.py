"""procedural-gt: normalised correspondence error and confident fractions, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from genanalysis.errors import InputError
from genanalysis.evaluation.procedural_gt import pool_procedural, procedural_gt

BOX = np.array([[0.0, 0, 0], [3, 4, 0], [3, 0, 0], [0, 4, 0]])  # bounding diagonal 5


def test_exact_matches_have_zero_error():
    true = np.array([[1.0, 1, 0], [2, 2, 0]])
    res = procedural_gt(true, true, np.array([0.9, 0.8]), BOX)
    assert res.mean_error == 0.0 and res.confident_shared == 1.0
    assert np.isnan(res.confident_absent) and res.n_absent == 0


def test_errors_are_normalised_by_the_target_diagonal():
    true = np.array([[1.0, 1, 0], [2, 2, 0], [np.nan] * 3, [np.nan] * 3, [0, 0, 0]])
    pred = true.copy()
    pred[0] += [0.5, 0, 0]          # 0.5 / 5 = 0.1
    pred[1] += [0, 0, 1.5]          # 1.5 / 5 = 0.3
    pred[2:4] = [[1, 1, 1], [2, 2, 2]]
    w = np.array([0.9, 0.5, 0.6, 0.1, 0.2])
    res = procedural_gt(pred, true, w, BOX)
    np.testing.assert_allclose(res.errors[[0, 1, 4]], [0.1, 0.3, 0.0])
    assert np.isnan(res.errors[2:4]).all()
    assert res.mean_error == pytest.approx(0.4 / 3)
    # shared: weights 0.9, 0.5, 0.2 -> only 0.9 is > 0.5; absent: 0.6, 0.1 -> one of two
    assert res.confident_shared == pytest.approx(1 / 3)
    assert res.confident_absent == pytest.approx(1 / 2)
    assert (res.n_shared, res.n_absent) == (3, 2)
    assert procedural_gt(pred, true, w, BOX, threshold=0.15).confident_shared == pytest.approx(1.0)


def test_pooling_weighs_pairs_by_their_samples():
    a = procedural_gt(np.array([[0.5, 0, 0]]), np.zeros((1, 3)), np.array([1.0]), BOX)           # error 0.1
    true = np.array([[0.0, 0, 0], [0, 0, 0], [0, 0, 0], [np.nan] * 3])
    b = procedural_gt(np.zeros((4, 3)), true, np.array([0.0, 0, 0, 1]), BOX)                      # error 0
    pooled = pool_procedural([a, b])
    assert pooled.mean_error == pytest.approx(0.1 / 4)
    assert pooled.confident_shared == pytest.approx(1 / 4)
    assert pooled.confident_absent == pytest.approx(1.0)
    assert (pooled.n_shared, pooled.n_absent) == (4, 1) and pooled.errors.shape == (5,)


@pytest.mark.parametrize("call, message", [
    (lambda: procedural_gt(np.zeros((2, 3)), np.zeros((3, 3)), np.ones(2), BOX), "has 3 rows but pred_points has 2"),
    (lambda: procedural_gt(np.zeros((2, 3)), np.zeros((2, 3)), np.ones(3), BOX), r"weights must have shape \(2,\)"),
    (lambda: procedural_gt(np.zeros((1, 3)), np.array([[np.nan, 0, 0]]), np.ones(1), BOX), "partly NaN"),
    (lambda: procedural_gt(np.full((1, 3), np.nan), np.zeros((1, 3)), np.ones(1), BOX), "non-finite"),
    (lambda: procedural_gt(np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1), np.ones((4, 3))), "zero bounding box"),
    (lambda: procedural_gt(np.zeros((1, 3)), np.zeros((1, 3)), -np.ones(1), BOX), "non-negative"),
    (lambda: pool_procedural([]), "nothing to pool"),
])
def test_bad_input_raises_one_line_error(call, message):
    with pytest.raises(InputError, match=message) as err:
        call()
    assert "\n" not in str(err.value)
