"""``genanalysis make-shapes``: write a procedural collection as a shape folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from genanalysis.errors import InputError
from genanalysis.procedural.folder import (is_procedural_folder, manifest, manifest_path, shape_record,
                                           write_manifest, write_shape_files)
from genanalysis.procedural.generate import check_family, generate
from genanalysis.progress import tqdm


def make_shapes(family: str, count: int, seed: int, out: str | Path, progress: bool = True) -> dict[str, Any]:
    """Generate shapes ``0..count-1`` of ``family`` drawn with ``seed`` into folder ``out``.

    An existing procedural folder is overwritten (its manifest is removed first, so an
    interrupted run leaves a folder without a manifest, which readers refuse, never
    a manifest that names files of another run). A non-empty folder that is not a
    procedural folder is refused.

    Parameters
    ----------
    family : str
    count : int
        Number of shapes, >= 1.
    seed : int
        Non-negative.
    out : path
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        The manifest written to ``out/manifest.json``.
    """
    out = Path(out)
    check_family(family)
    if not isinstance(count, (int, np.integer)) or isinstance(count, bool) or count < 1:
        raise InputError(f"--count must be a positive integer, got {count!r}", out)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise InputError(f"--seed must be a non-negative integer, got {seed!r}", out)
    if out.exists():
        if not out.is_dir():
            raise InputError("exists and is not a folder", out)
        if any(out.iterdir()) and not is_procedural_folder(out):
            raise InputError("exists, is not empty and is not a procedural shape folder (refusing to write into it)",
                             out)
        manifest_path(out).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    records = []
    for index in tqdm(range(int(count)), desc=f"make-shapes {family}", unit="shape", disable=not progress):
        shape = generate(family, int(seed), index)
        write_shape_files(out, shape)
        records.append(shape_record(shape))
    data = manifest(family, int(seed), records)
    write_manifest(out, data)
    return data
