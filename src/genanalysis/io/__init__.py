"""Readers and writers of shape collections (DESIGN §2 ``io/``).

``scan(path) -> Dataset`` detects the format of a file or folder and lists its
shapes; ``load(entry) -> Shape`` reads one. Per-format readers live in
:mod:`~genanalysis.io.mesh`, :mod:`~genanalysis.io.pointcloud`,
:mod:`~genanalysis.io.shapenetpart`, :mod:`~genanalysis.io.psb`,
:mod:`~genanalysis.io.keypointnet`, :mod:`~genanalysis.io.bsrc` and
:mod:`~genanalysis.io.coseg`; writers in :mod:`~genanalysis.io.writers`.
"""

from genanalysis.io.dataset import Dataset, Entry, load, scan
from genanalysis.io.shape import Shape

__all__ = ["Dataset", "Entry", "Shape", "load", "scan"]
