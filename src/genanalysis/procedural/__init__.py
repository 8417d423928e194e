"""Procedural shape families with exact ground truth (DESIGN §2, §9 procedural-gt).

Families chair, table, airplane, lamp and mug are assemblies of parametric parts
united by manifold3d into watertight meshes, with per-face ShapeNetPart part labels,
per-face part instances with stable keys, semantic keypoints and exact
correspondences between shapes (through each instance's affine part frame).
"""

from genanalysis.procedural.correspondence import Correspondence, local_coordinates, true_correspondence
from genanalysis.procedural.families import FAMILIES, FAMILY_NAMES
from genanalysis.procedural.generate import PartInstance, ProceduralShape, generate
from genanalysis.procedural.sampling import SurfaceSamples, sample_surface

__all__ = [
    "Correspondence", "FAMILIES", "FAMILY_NAMES", "PartInstance", "ProceduralShape", "SurfaceSamples", "generate",
    "local_coordinates", "sample_surface", "true_correspondence",
]
