"""Point-cloud files: ASCII PCD (x y z [rgb]) and plain ``x y z [nx ny nz]`` text."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from genanalysis.errors import InputError
from genanalysis.io._parse import check_points, read_table, read_text
from genanalysis.io.shape import Shape


class PCD(NamedTuple):
    """Content of a PCD file."""

    points: np.ndarray
    """(n, 3) float64."""
    colors: np.ndarray | None
    """(n, 3) uint8 RGB unpacked from the ``rgb``/``rgba`` field, or None."""


def read_pcd(path: str | Path) -> PCD:
    """Read an ASCII PCD point cloud (``FIELDS x y z [rgb]``).

    ``rgb`` is unpacked as 0xRRGGBB, stored either as an unsigned integer
    (``TYPE U``) or as the bits of a float (``TYPE F``, PCL's convention).
    """
    text = read_text(path, "PCD file")
    lines = text.splitlines()
    header: dict[str, list[str]] = {}
    start = None
    for i, line in enumerate(lines):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        header[parts[0].upper()] = parts[1:]
        if parts[0].upper() == "DATA":
            start = i + 1
            break
    if start is None or "FIELDS" not in header:
        raise InputError("not a PCD file (no FIELDS / DATA header lines)", path)
    if header["DATA"][:1] != ["ascii"]:
        raise InputError(f"PCD DATA {' '.join(header['DATA'])} is not supported (only ascii)", path)
    fields = header["FIELDS"]
    types = header.get("TYPE", ["F"] * len(fields))
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
    if any(c != 1 for c in counts):
        raise InputError("PCD fields with COUNT > 1 are not supported", path)
    if not {"x", "y", "z"} <= set(fields):
        raise InputError("PCD file lacks x y z fields", path)
    body = [ln for ln in lines[start:] if ln.strip()]
    if not body:
        raise InputError("PCD file has no points", path)
    tokens = " ".join(body).split()
    if len(tokens) != len(fields) * len(body):
        raise InputError(f"expected {len(fields)} values per point line", path)
    try:
        table = np.array(tokens, dtype=np.float64).reshape(len(body), len(fields))
    except ValueError:
        raise InputError("PCD point line holds a non-number", path) from None
    if "POINTS" in header and int(header["POINTS"][0]) != len(body):
        raise InputError(f"header says {header['POINTS'][0]} points, file has {len(body)}", path)
    col = {f: i for i, f in enumerate(fields)}
    points = check_points(table[:, [col["x"], col["y"], col["z"]]], path)
    colors = None
    for name in ("rgb", "rgba"):
        if name in col:
            raw = table[:, col[name]]
            if types[col[name]].upper() == "F":
                packed = raw.astype(np.float32).view(np.uint32)
            else:
                packed = raw.astype(np.uint64).astype(np.uint32)
            colors = np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], axis=1).astype(np.uint8)
            break
    return PCD(points, colors)


def read_pcd_shape(path: str | Path, shape_id: str | None = None) -> Shape:
    """A PCD file as a point-cloud :class:`Shape` (colours in ``extra["colors"]``)."""
    pcd = read_pcd(path)
    extra = {} if pcd.colors is None else {"colors": pcd.colors}
    return Shape(id=shape_id or Path(path).stem, points=pcd.points, source=str(path), format="pointcloud", extra=extra)


def read_xyz(path: str | Path, shape_id: str | None = None) -> Shape:
    """Plain text point cloud: ``x y z`` or ``x y z nx ny nz`` per line (``.pts``, ``.xyz``)."""
    table = read_table(path, None, "point file", min_cols=3)
    if table.shape[1] not in (3, 6):
        raise InputError(f"expected 3 or 6 numbers per line, found {table.shape[1]}", path)
    points = check_points(table[:, :3], path)
    normals = check_points(table[:, 3:6], path, "normals") if table.shape[1] == 6 else None
    return Shape(id=shape_id or Path(path).stem, points=points, normals=normals, source=str(path),
                 format="pointcloud")
