"""Princeton Segmentation Benchmark (Chen et al. 2009), ``MeshsegBenchmark-1.0/data``.

Layout: ``off/<i>.off`` meshes and ``seg/Benchmark/<i>/<i>_<k>.seg`` human
segmentations (one 0-based segment number per face, in face order; several
per mesh, segment numbers arbitrary per annotator).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from genanalysis.errors import InputError
from genanalysis.io._parse import check_count, read_int_column
from genanalysis.io.mesh import read_mesh
from genanalysis.io.shape import Shape

#: (first id, last id, category), from the benchmark's README.txt (261-280, Spring, is not in it).
CATEGORY_RANGES: tuple[tuple[int, int, str], ...] = (
    (1, 20, "Human"), (21, 40, "Cup"), (41, 60, "Glasses"), (61, 80, "Airplane"), (81, 100, "Ant"),
    (101, 120, "Chair"), (121, 140, "Octopus"), (141, 160, "Table"), (161, 180, "Teddy"),
    (181, 200, "Hand"), (201, 220, "Plier"), (221, 240, "Fish"), (241, 260, "Bird"),
    (281, 300, "Armadillo"), (301, 320, "Bust"), (321, 340, "Mech"), (341, 360, "Bearing"),
    (361, 380, "Vase"), (381, 400, "Fourleg"),
)


def category_of(mesh_id: int) -> str | None:
    """PSB category of mesh number ``mesh_id`` (None outside the benchmark's ranges)."""
    for lo, hi, name in CATEGORY_RANGES:
        if lo <= mesh_id <= hi:
            return name
    return None


def segmentation_files(seg_dir: str | Path, mesh_id: int | str) -> list[Path]:
    """``<seg_dir>/<i>_<k>.seg`` sorted by k (empty list if the folder is missing)."""
    seg_dir = Path(seg_dir)
    pattern = re.compile(rf"^{re.escape(str(mesh_id))}_(\d+)\.seg$")
    found = [(int(m.group(1)), p) for p in seg_dir.glob("*.seg") if (m := pattern.match(p.name))]
    return [p for _, p in sorted(found)]


def read_psb(off_path: str | Path, seg_dir: str | Path | None = None, shape_id: str | None = None) -> Shape:
    """One PSB mesh with all its human segmentations.

    Parameters
    ----------
    off_path : ``.../off/<i>.off``.
    seg_dir : folder of its ``<i>_<k>.seg`` files (default ``../seg/Benchmark/<i>``).

    Returns
    -------
    Shape
        ``labels`` (m,) int64: the first segmentation (k = 0), 0-based per face;
        ``extra["segmentations"]``: list of all of them, in k order;
        ``extra["segmentation_files"]``: their paths.
    """
    off_path = Path(off_path)
    stem = off_path.stem
    shape = read_mesh(off_path, shape_id or stem)
    if seg_dir is None:
        seg_dir = off_path.parent.parent / "seg" / "Benchmark" / stem
    files = segmentation_files(seg_dir, stem)
    segs = [check_count(read_int_column(f, "segmentation file"), len(shape.faces), f, "faces") for f in files]
    for f, s in zip(files, segs):
        if s.min() < 0:
            raise InputError("negative segment number", f)
    shape.format = "psb"
    shape.category = category_of(int(stem)) if stem.isdigit() else None
    shape.labels = segs[0] if segs else None
    shape.label_base = 0 if segs else None
    shape.extra.update(segmentations=segs, segmentation_files=[str(f) for f in files])
    return shape


def label_values(seg_dir: str | Path, mesh_id: str) -> np.ndarray:
    """Sorted distinct segment numbers over all segmentations of one mesh."""
    files = segmentation_files(seg_dir, mesh_id)
    if not files:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.concatenate([read_int_column(f, "segmentation file") for f in files]))
