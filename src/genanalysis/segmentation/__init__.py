"""Stage IV: over-segmentation, block affinity, spectral co-segmentation, label transfer (DESIGN §8)."""

from genanalysis.segmentation.affinity import BlockAffinity, Correspondence, block_affinity, segment_mean_distance
from genanalysis.segmentation.cosegment import CoSegmentation, cluster_segments, cosegment
from genanalysis.segmentation.graph import segment_adjacency
from genanalysis.segmentation.overseg import oversegment
from genanalysis.segmentation.spectral import (
    choose_num_parts,
    farthest_point_centres,
    fps_radii,
    soft_kmeans,
    spectral_embedding,
)
from genanalysis.segmentation.transfer import transfer_face_labels, transfer_point_labels

__all__ = [
    "BlockAffinity",
    "CoSegmentation",
    "Correspondence",
    "block_affinity",
    "choose_num_parts",
    "cluster_segments",
    "cosegment",
    "farthest_point_centres",
    "fps_radii",
    "oversegment",
    "segment_adjacency",
    "segment_mean_distance",
    "soft_kmeans",
    "spectral_embedding",
    "transfer_face_labels",
    "transfer_point_labels",
]
