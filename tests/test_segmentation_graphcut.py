"""Alpha-expansion against brute force on small graphs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from genanalysis.errors import InputError
from genanalysis.segmentation.graphcut import _expansion, potts_alpha_expansion, potts_energy


def _random_problem(rng, n=7, L=3):
    edges = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.5] or [(0, 1)])
    return rng.random((n, L)) * 2.0, edges, rng.random(len(edges))


def test_each_expansion_move_is_the_best_one_by_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(20):
        U, e, w = _random_problem(rng)
        lab = rng.integers(0, U.shape[1], U.shape[0])
        for alpha in range(U.shape[1]):
            got = potts_energy(U, e, w, np.where(_expansion(U, e[:, 0], e[:, 1], w, lab, alpha), alpha, lab))
            best = min(potts_energy(U, e, w, np.where(np.array(m, bool), alpha, lab))
                       for m in itertools.product((0, 1), repeat=U.shape[0]))
            assert got == pytest.approx(best, abs=1e-9)


def test_expansion_is_within_twice_the_global_minimum_and_never_worse_than_its_start():
    rng = np.random.default_rng(1)
    for _ in range(10):
        U, e, w = _random_problem(rng, n=6)
        optimum = min(potts_energy(U, e, w, np.array(l)) for l in itertools.product(range(3), repeat=6))
        start = rng.integers(0, 3, 6)
        lab = potts_alpha_expansion(U, e, w, init=start)
        assert optimum - 1e-9 <= potts_energy(U, e, w, lab) <= 2 * optimum + 1e-9
        assert potts_energy(U, e, w, lab) <= potts_energy(U, e, w, start) + 1e-12


def test_a_chain_cuts_once_where_the_edge_is_cheap():
    # 6 nodes in a line; the first two prefer label 0, the last two label 1, the middle is indifferent;
    # the cheap edge (2, 3) is where the labelling changes
    U = np.array([[0, 1], [0, 1], [0, 0], [0, 0], [1, 0], [1, 0]], float)
    e = np.array([(i, i + 1) for i in range(5)])
    w = np.array([0.8, 0.8, 0.1, 0.8, 0.8])
    np.testing.assert_array_equal(potts_alpha_expansion(U, e, w), [0, 0, 0, 1, 1, 1])
    assert potts_energy(U, e, w, [0, 0, 0, 1, 1, 1]) == pytest.approx(0.1)


def test_bad_inputs():
    with pytest.raises(InputError):
        potts_alpha_expansion(np.full((2, 2), np.nan), np.array([(0, 1)]), np.ones(1))
    with pytest.raises(InputError):
        potts_alpha_expansion(np.zeros((2, 2)), np.array([(0, 2)]), np.ones(1))
    with pytest.raises(InputError):
        potts_alpha_expansion(np.zeros((2, 2)), np.array([(0, 1)]), -np.ones(1))
    with pytest.raises(InputError):
        potts_alpha_expansion(np.zeros((2, 2)), np.array([(0, 1)]), np.ones(1), init=np.array([0, 2]))
