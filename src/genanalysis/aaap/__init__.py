"""AAAP deformation model (DESIGN §5): energy, displacement operator, regulariser (TTO, which uses it
on a trained decoder, is in genanalysis.model.tto)."""

from genanalysis.aaap.energy import AAAPMatrices, aaap_energy, aaap_matrices, affine_basis
from genanalysis.aaap.neighbors import Neighborhoods, knn_graph, knn_neighborhoods
from genanalysis.aaap.operator import AAAPSolver, DisplacementOperator, aaap_operator, displacement_operator
from genanalysis.aaap.surface import (farthest_point_sampling, marching_cubes_points, newton_project,
                                      sdf_gradients)

__all__ = [
    "AAAPMatrices", "AAAPSolver", "DisplacementOperator", "Neighborhoods", "aaap_energy", "aaap_matrices",
    "aaap_operator", "affine_basis", "displacement_operator", "farthest_point_sampling", "knn_graph", "knn_neighborhoods",
    "marching_cubes_points", "newton_project", "sdf_gradients",
]
