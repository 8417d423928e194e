"""Stage II on the real AAAP operator of the analytic two-box family (DESIGN §9 check)."""

import numpy as np
import pytest
import torch

from genanalysis.aaap import aaap_operator, marching_cubes_points
from genanalysis.aaap.analytic import rounded_box_sdf, two_box_family
from genanalysis.analysis import affine_fit_distance, analyze_shape, variation_fields


@pytest.fixture(scope="module")
def two_box_operator():
    fam = two_box_family()
    z = torch.tensor([0.1, 0.2, -0.1], dtype=torch.float64)
    p = marching_cubes_points(fam.sdf, z, 400, resolution=40)
    u1, u2 = fam._local(p, z)
    on_second = rounded_box_sdf(u1, fam.halves[0], fam.radius) > rounded_box_sdf(u2, fam.halves[1], fam.radius)
    op = aaap_operator(fam.sdf, z, p, k=10, mu_r=0.01, mu_s=0.01)
    nbh = op.solver.neighborhoods
    return p.numpy(), on_second.numpy().astype(int), op, np.where(nbh.mask, nbh.index, -1)


@pytest.mark.parametrize("generalized", [False, True])
def test_distance_separates_the_two_boxes(two_box_operator, generalized):
    P, lab, op, nb = two_box_operator
    vf = variation_fields(op.M, op.solver.L, num_fields=3, generalized=generalized)
    assert np.all(vf.eigenvalues > -1e-9) and np.all(np.diff(vf.eigenvalues) >= 0)
    D = affine_fit_distance(P, vf.fields, vf.eigenvalues, nb)
    same = lab[:, None] == lab[None, :]
    assert D[~same].mean() > 4.0 * D[same].mean()


def test_all_fields_make_the_distance_basis_independent(two_box_operator):
    # with l = q and w_l ∝ 1/λ_l, Σ_l w_l ε_l² = λ_1 tr(H⁻¹ Q) for both eigenproblems
    P, lab, op, nb = two_box_operator
    a = variation_fields(op.M, op.solver.L, num_fields=3)
    b = variation_fields(op.M, op.solver.L, num_fields=3, generalized=True, ridge=0.0)
    Da = affine_fit_distance(P, a.fields, a.eigenvalues, nb).astype(np.float64)
    Db = affine_fit_distance(P, b.fields, b.eigenvalues, nb).astype(np.float64)
    Da, Db = Da / np.sqrt(a.eigenvalues[0]), Db / np.sqrt(b.eigenvalues[0])
    np.testing.assert_allclose(Da, Db, rtol=1e-3, atol=1e-4 * Da.max())


def test_analyze_shape_chains_the_two_steps(two_box_operator):
    P, lab, op, nb = two_box_operator
    res = analyze_shape(P, op.M, op.solver.L, nb, num_fields=20)  # clipped to q = 3
    vf = variation_fields(op.M, op.solver.L, num_fields=3, generalized=True)  # the default, as in the analyze stage
    np.testing.assert_allclose(res.eigenvalues, vf.eigenvalues)
    assert res.fields.shape == (3, len(P), 3) and res.fields.dtype == np.float32
    assert res.distance.dtype == np.float32 and res.points.dtype == np.float32
    np.testing.assert_allclose(res.distance, affine_fit_distance(P, vf.fields, vf.eigenvalues, nb, sym_penalty=1e-3))
