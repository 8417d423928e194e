"""SDF sampling from meshes and oriented point clouds, and the ``prepare`` stage (DESIGN §4.1)."""

from genanalysis.sdf.mesh import mesh_signed_distance, sample_sdf_mesh, surface_samples
from genanalysis.sdf.normalize import Normalization, denormalize, normalization, normalize
from genanalysis.sdf.normals import estimate_normals
from genanalysis.sdf.pointcloud import pointcloud_signed_distance, sample_sdf_pointcloud
from genanalysis.sdf.repair import RepairedMesh, repair_mesh
from genanalysis.sdf.sampling import SdfSamples, sample_counts

__all__ = [
    "Normalization", "RepairedMesh", "SdfSamples", "denormalize", "estimate_normals", "mesh_signed_distance",
    "normalization", "normalize", "pointcloud_signed_distance", "repair_mesh", "sample_counts",
    "sample_sdf_mesh", "sample_sdf_pointcloud", "surface_samples",
]
