"""BSRC, the Benchmark for Surface Region Correspondence (``aprath1/bsrc``).

Layout: ``<Category>/<name><n>/obj_pcd.ply`` (the object's point cloud) and
``cropped_<region>.ply`` (hand-cropped regions; region ``k`` of one object
corresponds to region ``k`` of every object of its category).

Region files are matched to ``obj_pcd`` by nearest neighbour within
:data:`TOLERANCE` (some region files are not exact subsets of ``obj_pcd``).
Regions overlap (up to 3 regions share a point in the test data), so the full
answer is ``extra["regions"]``, an (n, R) boolean membership. ``labels`` gives
each point one region: the smallest region containing it (the most specific;
ties to the earlier region), -1 for points in no region.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from genanalysis.errors import InputError
from genanalysis.io.mesh import read_mesh
from genanalysis.io.shape import Shape

TOLERANCE = 1e-3
OBJECT_FILE = "obj_pcd.ply"
REGION_PREFIX = "cropped_"


def region_files(object_dir: str | Path) -> list[Path]:
    """The ``cropped_<region>.ply`` files of one object, sorted by region name."""
    return sorted(Path(object_dir).glob(f"{REGION_PREFIX}*.ply"), key=lambda p: _region_key(region_name(p)))


def region_name(path: Path) -> str:
    """``cropped_4b.ply`` -> ``"4b"``."""
    return Path(path).stem[len(REGION_PREFIX):]


def _region_key(name: str) -> tuple:
    digits = "".join(ch for ch in name if ch.isdigit())
    return (int(digits) if digits else 1 << 30, name)


def region_membership(points: np.ndarray, regions: list[np.ndarray], tol: float = TOLERANCE) -> np.ndarray:
    """(n, R) bool: point i of ``points`` is the nearest neighbour of some point of region r, within ``tol``.

    Parameters
    ----------
    points : (n, 3) float
    regions : R arrays (k_r, 3) float
    tol : distance bound (input units)
    """
    return _match_regions(points, regions, tol)[0]


def _match_regions(points: np.ndarray, regions: list[np.ndarray], tol: float) -> tuple[np.ndarray, np.ndarray]:
    """(membership (n, R) bool, number of region points farther than ``tol`` per region (R,))."""
    from scipy.spatial import cKDTree

    tree = cKDTree(points)
    member = np.zeros((len(points), len(regions)), dtype=bool)
    unmatched = np.zeros(len(regions), dtype=np.int64)
    for r, region in enumerate(regions):
        if len(region) == 0:
            continue
        dist, idx = tree.query(region, k=1)
        member[idx[dist <= tol], r] = True
        unmatched[r] = int((dist > tol).sum())
    return member, unmatched


def labels_from_membership(member: np.ndarray) -> np.ndarray:
    """One label per point: the smallest region containing it (ties: lower index), -1 if none."""
    size = member.sum(axis=0)
    cost = np.where(member, size[None, :], np.iinfo(np.int64).max)
    labels = np.argmin(cost, axis=1).astype(np.int64)
    labels[~member.any(axis=1)] = -1
    return labels


def read_bsrc(object_dir: str | Path, category: str | None = None, shape_id: str | None = None,
              tol: float = TOLERANCE) -> Shape:
    """One BSRC object with its region labels.

    Returns
    -------
    Shape
        point cloud of ``obj_pcd.ply``; ``labels`` (n,) int64 region index or -1
        (``label_names`` index -> region name, ``label_base`` 0);
        ``extra["regions"]`` (n, R) bool, ``extra["region_names"]``,
        ``extra["unmatched"]`` (R,) number of region points farther than ``tol``.
    """
    object_dir = Path(object_dir)
    obj = object_dir / OBJECT_FILE
    shape = read_mesh(obj, shape_id or object_dir.name)
    files = region_files(object_dir)
    if not files:
        raise InputError("no cropped_<region>.ply region files beside obj_pcd.ply", object_dir)
    regions = [read_mesh(f).points for f in files]
    member, unmatched = _match_regions(shape.points, regions, tol)
    names = [region_name(f) for f in files]
    shape.labels = labels_from_membership(member)
    shape.label_names = dict(enumerate(names))
    shape.label_base = 0
    shape.category = category or object_dir.parent.name
    shape.format = "bsrc"
    shape.extra.update(regions=member, region_names=names, unmatched=unmatched,
                       region_files=[str(f) for f in files])
    return shape
