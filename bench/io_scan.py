"""Scan and load time of every benchmark source (prints one line per source).

Usage: python bench/io_scan.py [DATA_ROOT]   (default ../shared/data)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from genanalysis.io import load, scan

SOURCES = ["shapenetpart", "psb", "keypointnet", "bsrc", "coseg/original", "coseg/meshcnn"]


def main() -> None:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1].parent / "shared" / "data"
    load(scan(root / "coseg/original/Tele-aliens/shapes/1.off").entries[0])   # warm imports
    print(f"{'source':<16} {'shapes':>6} {'scan s':>8} {'load s':>8} {'ms/shape':>9} {'points':>9} {'faces':>9}")
    for rel in SOURCES:
        t0 = time.perf_counter()
        ds = scan(root / rel)
        t1 = time.perf_counter()
        n_pts = n_faces = 0
        for entry in ds:
            shape = load(entry)
            n_pts += len(shape.points)
            n_faces += 0 if shape.faces is None else len(shape.faces)
        t2 = time.perf_counter()
        print(f"{rel:<16} {len(ds):>6} {t1 - t0:>8.2f} {t2 - t1:>8.2f} {1000 * (t2 - t1) / len(ds):>9.1f} "
              f"{n_pts:>9} {n_faces:>9}")


if __name__ == "__main__":
    main()
