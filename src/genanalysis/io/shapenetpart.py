"""ShapeNetPart (Yi et al. 2016) in its two benchmark layouts.

``shapenetcore_partanno_segmentation_benchmark_v0``:
``<synset>/points/<id>.pts`` (x y z) + ``<synset>/points_label/<id>.seg``
(per-category part ids, 1-based).

``shapenetcore_partanno_segmentation_benchmark_v0_normal``:
``<synset>/<id>.txt`` (x y z nx ny nz label; label = global part id 0..49 written
as a float).

Both have ``synsetoffset2category.txt`` and the official split lists
``train_test_split/shuffled_{train,val,test}_file_list.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from genanalysis.errors import InputError
from genanalysis.io import shapenetpart_parts as parts
from genanalysis.io._parse import check_count, check_points, read_int_column, read_table, read_text, to_int_labels
from genanalysis.io.shape import Shape

SPLITS = ("train", "val", "test")
#: when a shape is listed in several official lists, the first of these wins
#: (so a shape that is also listed for testing is never used for training).
SPLIT_PRIORITY = ("test", "val", "train")


def read_categories(path: str | Path) -> dict[str, str]:
    """``synsetoffset2category.txt`` -> {synset: category name}."""
    text = read_text(path, "category file")
    out = {}
    for i, line in enumerate(text.splitlines()):
        if not line.strip():
            continue
        fields = line.split()
        if len(fields) != 2:
            raise InputError(f"line {i + 1}: expected '<Name> <synset>'", path)
        out[fields[1]] = fields[0]
    return out


def read_split_lists(folder: str | Path) -> tuple[dict[str, str], dict[str, list[str]]]:
    """Official splits of ``train_test_split/`` -> ({"<synset>/<id>": split}, duplicates).

    Missing list files are skipped. A key listed in several lists gets the first
    split of :data:`SPLIT_PRIORITY`; ``duplicates`` maps such keys to all their
    lists (the published lists hold 35 such ids).
    """
    folder = Path(folder)
    seen: dict[str, list[str]] = {}
    for split in SPLITS:
        path = folder / f"shuffled_{split}_file_list.json"
        if not path.is_file():
            continue
        try:
            items = json.loads(read_text(path, "split list"))
        except json.JSONDecodeError as err:
            raise InputError(f"invalid JSON: {err.msg} at line {err.lineno}", path) from None
        if not isinstance(items, list) or not all(isinstance(s, str) for s in items):
            raise InputError("expected a JSON list of 'shape_data/<synset>/<id>' strings", path)
        for item in items:
            key = "/".join(item.split("/")[-2:])
            lists = seen.setdefault(key, [])
            if split not in lists:
                lists.append(split)
    splits = {k: next(s for s in SPLIT_PRIORITY if s in v) for k, v in seen.items()}
    return splits, {k: v for k, v in seen.items() if len(v) > 1}


def _category(synset: str, category: str | None) -> str | None:
    return category or parts.CATEGORY_OF_SYNSET.get(synset)


def _label_fields(category: str | None, local0: np.ndarray | None) -> tuple[dict, dict]:
    """(label_names keyed by 0-based local id, extra with global/local labels)."""
    if category not in parts.PART_NAMES or local0 is None:
        return {}, {}
    return ({i: n for i, n in enumerate(parts.PART_NAMES[category])},
            {"local_labels": local0, "global_labels": parts.local_to_global(category, local0)})


def read_pts_seg(pts_path: str | Path, seg_path: str | Path | None, synset: str,
                 category: str | None = None, shape_id: str | None = None) -> Shape:
    """One shape of the ``benchmark_v0`` layout.

    Returns
    -------
    Shape
        ``labels`` (n,) int64 as in the ``.seg`` (1-based per-category part ids,
        ``label_base`` 1); ``label_names`` {1-based id: part name};
        ``extra["local_labels"]`` 0-based and ``extra["global_labels"]`` 0..49.
    """
    points = check_points(read_table(pts_path, 3, "point file"), pts_path)
    category = _category(synset, category)
    labels = None
    names, extra = {}, {}
    if seg_path is not None:
        labels = check_count(read_int_column(seg_path), len(points), seg_path, "points")
        if category in parts.PART_NAMES:
            k = len(parts.PART_NAMES[category])
            if labels.min() < 1 or labels.max() > k:
                raise InputError(f"labels outside 1..{k} ({category} has {k} parts)", seg_path)
            names0, extra = _label_fields(category, labels - 1)
            names = {i + 1: n for i, n in names0.items()}
    model = Path(pts_path).stem
    extra.update(synset=synset, model_id=model, layout="benchmark_v0")
    return Shape(id=shape_id or f"{synset}_{model}", points=points, labels=labels, label_names=names,
                 category=category, source=str(pts_path), format="shapenetpart", extra=extra,
                 label_base=1 if labels is not None else None)


def read_normal_txt(path: str | Path, synset: str, category: str | None = None,
                    shape_id: str | None = None) -> Shape:
    """One shape of the ``_normal`` layout (7 columns).

    Returns
    -------
    Shape
        ``normals`` (n, 3); ``labels`` (n,) int64 global part ids 0..49 as stored
        (``label_base`` 0, ``label_names`` keyed by global id);
        ``extra["local_labels"]`` / ``extra["global_labels"]``.
    """
    table = read_table(path, 7, "point file")
    points = check_points(table[:, :3], path)
    normals = check_points(table[:, 3:6], path, "normals")
    labels = to_int_labels(table[:, 6], path)
    category = _category(synset, category)
    names, extra = {}, {}
    if category in parts.PART_NAMES:
        ids = parts.global_part_ids(category)
        if labels.min() < ids.start or labels.max() >= ids.stop:
            raise InputError(f"labels outside {ids.start}..{ids.stop - 1}, the global part ids of {category}", path)
        names0, extra = _label_fields(category, parts.global_to_local(category, labels))
        names = {i + ids.start: n for i, n in names0.items()}
    model = Path(path).stem
    extra.update(synset=synset, model_id=model, layout="benchmark_v0_normal")
    return Shape(id=shape_id or f"{synset}_{model}", points=points, normals=normals, labels=labels,
                 label_names=names, category=category, source=str(path), format="shapenetpart",
                 extra=extra, label_base=0)


def detect_layout(folder: Path) -> str | None:
    """``"v0"``, ``"normal"`` or None for a ShapeNetPart root folder."""
    if not (folder / "synsetoffset2category.txt").is_file():
        return None
    synset_dirs = [d for d in folder.iterdir() if d.is_dir() and d.name.isdigit()]
    if any((d / "points").is_dir() for d in synset_dirs):
        return "v0"
    if any(next(d.glob("*.txt"), None) is not None for d in synset_dirs):
        return "normal"
    return None
