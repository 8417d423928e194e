"""Stage II: variation fields of the generator and distances between samples (DESIGN §6)."""

from genanalysis.analysis.angle_distance import normal_angle_distance
from genanalysis.analysis.distance import affine_fit_distance, field_weights, local_affine_fits
from genanalysis.analysis.shape_analysis import ShapeAnalysis, analyze_shape
from genanalysis.analysis.variation import VariationFields, variation_fields

__all__ = [
    "ShapeAnalysis",
    "analyze_shape",
    "VariationFields",
    "affine_fit_distance",
    "field_weights",
    "local_affine_fits",
    "normal_angle_distance",
    "variation_fields",
]
