"""Datasets: detect the format of a file or folder, list its shapes, load one shape.

:func:`scan` recognises these layouts (by their folder structure, looking up to
three folder levels down, so a folder holding several of them is scanned as one
merged dataset) and, failing those, any folder of mesh / point files:

=====================  ==========================================================
entry format           layout
=====================  ==========================================================
``shapenetpart-v0``    ``synsetoffset2category.txt`` + ``<synset>/points/*.pts``
``shapenetpart-normal`` ``synsetoffset2category.txt`` + ``<synset>/*.txt``
``psb``                ``off/*.off`` + ``seg/Benchmark/``
``keypointnet``        ``annotations/*.json`` (+ ``pcds/``, ``models/``)
``bsrc``               ``<Category>/<object>/obj_pcd.ply``
``coseg``              ``shapes/*.off`` + ``gt/*.seg`` (one COSEG set)
``coseg-meshcnn``      ``{train,test}/*.obj`` + ``seg/*.eseg`` (one MeshCNN set)
``procedural``         ``manifest.json`` with ``"format": "genanalysis-procedural"``
``mesh``/``pcd``/``xyz`` any ``.obj .off .stl .ply`` / ``.pcd`` / ``.pts .xyz`` files
=====================  ==========================================================

Scanning lists files and reads only label files (for the label sets); a bad
file is recorded in ``Dataset.problems`` and the scan goes on. :func:`load`
reads one entry and raises :class:`InputError` naming the file on any problem.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from genanalysis.errors import GenAnalysisError, InputError
from genanalysis.io import bsrc, coseg, keypointnet, procedural, psb, shapenetpart
from genanalysis.io import shapenetpart_parts as parts
from genanalysis.io._parse import read_int_column, read_table, to_int_labels
from genanalysis.io.mesh import MESH_SUFFIXES, read_mesh
from genanalysis.io.pointcloud import read_pcd_shape, read_xyz
from genanalysis.io.shape import Shape

PROCEDURAL_FORMAT = procedural.FORMAT
POINT_SUFFIXES = {".pcd": "pcd", ".pts": "xyz", ".xyz": "xyz"}
_SEARCH_DEPTH = 3


@dataclass
class Entry:
    """One shape of a dataset, before loading."""

    id: str
    """Unique in its dataset, safe as a file name."""
    path: str
    """Main file of the shape (mesh, point file, object's point cloud ...)."""
    category: str | None
    split: str | None
    """``train``/``val``/``test`` (ShapeNetPart official lists), ``train``/``test`` (MeshCNN folders), else None."""
    format: str
    """Reader name (see the module docstring)."""
    files: dict[str, str] = field(default_factory=dict)
    """Other files or folders the reader needs, by role (``labels``, ``seg_dir``, ``annotations`` ...)."""
    key: str | None = None
    """The shape's own id inside its source where it differs from the file (KeypointNet model, procedural id)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class Dataset:
    """A scanned collection."""

    format: str
    """Layout family: shapenetpart, psb, keypointnet, bsrc, coseg, procedural, mesh, or mixed."""
    root: str
    entries: list[Entry]
    labels: dict[str, list[int]] = field(default_factory=dict)
    """Category -> sorted label values found in its label files (as stored; empty if unlabelled or not read)."""
    problems: list[str] = field(default_factory=list)
    """One ``"path: problem"`` line per file that could not be listed or read while scanning."""
    parts: list["Dataset"] = field(default_factory=list)
    """The layouts a merged dataset was made of (empty otherwise)."""
    notes: dict[str, Any] = field(default_factory=dict)
    """Layout facts worth reporting (e.g. split-list duplicates, annotated models without geometry)."""

    @property
    def categories(self) -> dict[str, int]:
        """Category -> number of shapes (sorted by name; None counted as ``"unknown"``)."""
        counts = Counter(e.category if e.category is not None else "unknown" for e in self.entries)
        return dict(sorted(counts.items()))

    @property
    def splits(self) -> dict[str, int]:
        counts = Counter(e.split for e in self.entries if e.split is not None)
        return dict(sorted(counts.items()))

    def ids(self) -> list[str]:
        return [e.id for e in self.entries]

    def get(self, shape_id: str) -> Entry:
        for e in self.entries:
            if e.id == shape_id:
                return e
        raise KeyError(shape_id)

    def __len__(self) -> int:
        return len(self.entries)

    def __iter__(self) -> Iterator[Entry]:
        return iter(self.entries)


def safe_id(text: str) -> str:
    """``text`` with every run of characters other than ``A-Za-z0-9._-`` replaced by ``_``."""
    out = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_")
    out = out.lstrip(".")
    return out or "shape"


def _num_key(path: Path) -> tuple:
    stem = path.stem
    return (0, int(stem), stem) if stem.isdigit() else (1, 0, stem)


# ------------------------------------------------------------------ public API
def scan(path: str | Path, labels: bool = True) -> Dataset:
    """Detect the format of a file or folder and list its shapes.

    Parameters
    ----------
    path : a dataset folder (or a folder holding several), or one shape file.
    labels : also read the label files to fill ``Dataset.labels``.

    Returns
    -------
    Dataset
        For a single file: a dataset of that one entry, in the layout it belongs
        to when it sits inside one (e.g. a PSB ``off/<i>.off`` brings its
        segmentations).

    Raises
    ------
    InputError
        ``path`` is missing, of an unknown format, or a folder without shapes.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file or folder", path)
    ds = _scan_file(path) if path.is_file() else _scan_folder(path)
    _check_unique(ds)
    if labels:
        _fill_labels(ds)
    return ds


def load(entry: Entry) -> Shape:
    """Read one entry of :func:`scan` as a :class:`Shape` (``id``, ``category`` from the entry).

    Raises
    ------
    InputError
        Naming the file, for a missing, empty or malformed file, NaN
        coordinates, or labels that do not match the points / faces / edges.
    """
    try:
        shape = _READERS[entry.format](entry)
    except KeyError as err:
        if entry.format not in _READERS:
            raise InputError(f"unknown entry format {entry.format!r}", entry.path) from None
        raise InputError(f"cannot read: missing {err}", entry.path) from None
    except GenAnalysisError:
        raise
    except (OSError, ValueError, IndexError, TypeError) as err:
        raise InputError(f"cannot read: {' '.join(str(err).split())[:160]}", entry.path) from None
    shape.id = entry.id
    if shape.category is None:
        shape.category = entry.category
    if entry.split is not None:
        shape.extra.setdefault("split", entry.split)
    _check_shape(shape, entry)
    return shape


def _check_shape(shape: Shape, entry: Entry) -> None:
    points = np.asarray(shape.points)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise InputError(f"shape has points of shape {points.shape}", entry.path)
    if not np.all(np.isfinite(points)):
        raise InputError("NaN or infinite coordinates", entry.path)
    if shape.labels is not None:
        n = len(shape.faces) if shape.faces is not None and shape.extra.get("label_on") != "vertex" else len(points)
        if len(shape.labels) != n:
            raise InputError(f"{len(shape.labels)} labels for {n} {'faces' if shape.faces is not None else 'points'}",
                             entry.path)


# ------------------------------------------------------------------- readers
def _load_procedural(entry: Entry) -> Shape:
    folder = entry.files.get("folder", entry.path)
    return procedural.read_shape(Path(folder), entry.key)


def _load_keypointnet(entry: Entry) -> Shape:
    return keypointnet.read_keypointnet(entry.files["annotations"], entry.files["root"], model_id=entry.key,
                                        shape_id=entry.id)


def _load_generic(entry: Entry) -> Shape:
    reader = {"mesh": read_mesh, "pcd": read_pcd_shape, "xyz": read_xyz}[entry.format]
    return reader(entry.path, entry.id)


_READERS = {
    "shapenetpart-v0": lambda e: shapenetpart.read_pts_seg(e.path, e.files.get("labels"), Path(e.path).parent.parent.name,
                                                           e.category, e.id),
    "shapenetpart-normal": lambda e: shapenetpart.read_normal_txt(e.path, Path(e.path).parent.name, e.category, e.id),
    "psb": lambda e: psb.read_psb(e.path, e.files.get("seg_dir"), e.id),
    "keypointnet": _load_keypointnet,
    "bsrc": lambda e: bsrc.read_bsrc(Path(e.path).parent, e.category, e.id),
    "coseg": lambda e: coseg.read_coseg(e.path, e.files["labels"], e.category, e.id),
    "coseg-meshcnn": lambda e: coseg.read_meshcnn(e.path, e.files["labels"], e.files.get("soft_labels"),
                                                  e.category, e.id),
    "procedural": _load_procedural,
    "mesh": _load_generic,
    "pcd": _load_generic,
    "xyz": _load_generic,
}


# ----------------------------------------------------------------- detection
def _scan_folder(folder: Path) -> Dataset:
    found = _detect(folder, _SEARCH_DEPTH)
    if not found:
        ds = _list_generic(folder)
        if not ds.entries:
            raise InputError("no shapes of a known format (ShapeNetPart, PSB, KeypointNet, BSRC, COSEG, "
                             "procedural, or .obj/.off/.stl/.ply/.pcd/.pts/.xyz files)", folder)
        return ds
    if len(found) == 1:
        return found[0]
    return _merge(folder, found)


def _detect(folder: Path, depth: int) -> list[Dataset]:
    ds = _detect_here(folder)
    if ds is not None:
        return [ds]
    if depth == 0:
        return []
    out: list[Dataset] = []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        out += _detect(sub, depth - 1)
    return out


def _detect_here(folder: Path) -> Dataset | None:
    """The dataset whose root is ``folder``, or None if ``folder`` is no known layout's root."""
    manifest = folder / "manifest.json"
    if manifest.is_file() and _manifest_format(manifest) == PROCEDURAL_FORMAT:
        return _list_procedural(folder)
    layout = shapenetpart.detect_layout(folder)
    if layout is not None:
        return _list_shapenetpart(folder, layout)
    if (folder / "off").is_dir() and (folder / "seg" / "Benchmark").is_dir():
        return _list_psb(folder)
    if (folder / "annotations").is_dir() and next((folder / "annotations").glob("*.json"), None) is not None:
        return _list_keypointnet(folder)
    if next(folder.glob(f"*/*/{bsrc.OBJECT_FILE}"), None) is not None:
        return _list_bsrc(folder)
    if (folder / "shapes").is_dir() and (folder / "gt").is_dir():
        return _list_coseg(folder)
    if (folder / "seg").is_dir() and ((folder / "train").is_dir() or (folder / "test").is_dir()):
        return _list_meshcnn(folder)
    return None


def _manifest_format(path: Path) -> str | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data.get("format") if isinstance(data, dict) else None


def _list_shapenetpart(root: Path, layout: str) -> Dataset:
    problems: list[str] = []
    try:
        names = shapenetpart.read_categories(root / "synsetoffset2category.txt")
    except InputError as err:
        problems.append(str(err))
        names = {}
    try:
        splits, dups = shapenetpart.read_split_lists(root / "train_test_split")
    except InputError as err:
        problems.append(str(err))
        splits, dups = {}, {}
    entries = []
    for sdir in sorted(d for d in root.iterdir() if d.is_dir() and d.name.isdigit()):
        synset = sdir.name
        cat = names.get(synset) or parts.CATEGORY_OF_SYNSET.get(synset) or synset
        if layout == "v0":
            for pts in sorted((sdir / "points").glob("*.pts")):
                seg = sdir / "points_label" / f"{pts.stem}.seg"
                files = {"labels": str(seg)} if seg.is_file() else {}
                if not files:
                    problems.append(f"{seg}: label file not found (shape listed without labels)")
                entries.append(Entry(f"{synset}_{safe_id(pts.stem)}", str(pts), cat, splits.get(f"{synset}/{pts.stem}"),
                                     "shapenetpart-v0", files, f"{synset}/{pts.stem}"))
        else:
            for txt in sorted(sdir.glob("*.txt")):
                entries.append(Entry(f"{synset}_{safe_id(txt.stem)}", str(txt), cat, splits.get(f"{synset}/{txt.stem}"),
                                     "shapenetpart-normal", {}, f"{synset}/{txt.stem}"))
    present = {e.key for e in entries}
    notes = {"layout": "benchmark_v0" if layout == "v0" else "benchmark_v0_normal",
             "split_list_entries": len(splits),
             "listed_shapes_missing": sum(1 for k in splits if k not in present),
             "listed_in_several_splits": len(dups),
             "present_listed_in_several_splits": sorted(k for k in dups if k in present)}
    return Dataset("shapenetpart", str(root), entries, problems=problems, notes=notes)


def _list_psb(root: Path) -> Dataset:
    entries = []
    for off in sorted((root / "off").glob("*.off"), key=_num_key):
        cat = psb.category_of(int(off.stem)) if off.stem.isdigit() else None
        entries.append(Entry(safe_id(off.stem), str(off), cat, None, "psb",
                             {"seg_dir": str(root / "seg" / "Benchmark" / off.stem)}))
    return Dataset("psb", str(root), entries)


def _list_keypointnet(root: Path) -> Dataset:
    entries, problems = [], []
    annotated = keypoints = 0
    for ann_file in sorted((root / "annotations").glob("*.json")):
        try:
            anns = keypointnet.read_annotations(ann_file)
        except InputError as err:
            problems.append(str(err))
            continue
        annotated += len(anns)
        for a in anns:
            keypoints += len(a["keypoints"])
            cls, model = str(a["class_id"]), str(a["model_id"])
            pcd, mesh = keypointnet.pcd_path(root, cls, model), keypointnet.mesh_path(root, cls, model)
            if not (pcd.is_file() or mesh.is_file()):
                continue
            entries.append(Entry(f"{safe_id(cls)}_{safe_id(model)}", str(pcd if pcd.is_file() else mesh),
                                 parts.CATEGORY_OF_SYNSET.get(cls, cls), None, "keypointnet",
                                 {"annotations": str(ann_file), "root": str(root)}, model))
    notes = {"annotated_models": annotated, "keypoints": keypoints,
             "annotated_models_without_geometry": annotated - len(entries)}
    return Dataset("keypointnet", str(root), entries, problems=problems, notes=notes)


def _list_bsrc(root: Path) -> Dataset:
    entries = []
    for cat_dir in sorted(d for d in root.iterdir() if d.is_dir()):
        for obj_dir in sorted((d for d in cat_dir.iterdir() if d.is_dir()), key=_num_key_name):
            obj = obj_dir / bsrc.OBJECT_FILE
            if obj.is_file():
                entries.append(Entry(safe_id(obj_dir.name), str(obj), cat_dir.name, None, "bsrc"))
    return Dataset("bsrc", str(root), entries)


def _num_key_name(path: Path) -> tuple:
    m = re.match(r"^(.*?)(\d+)$", path.name)
    return (m.group(1), int(m.group(2)), "") if m else (path.name, -1, path.name)


def _list_coseg(set_dir: Path) -> Dataset:
    entries = []
    for off in sorted((set_dir / "shapes").glob("*.off"), key=_num_key):
        seg = set_dir / "gt" / f"{off.stem}.seg"
        entries.append(Entry(safe_id(f"{set_dir.name}_{off.stem}"), str(off), set_dir.name, None, "coseg",
                             {"labels": str(seg)}, off.stem))
    return Dataset("coseg", str(set_dir), entries)


def _list_meshcnn(set_dir: Path) -> Dataset:
    entries = []
    for split in ("train", "test"):
        for obj in sorted((set_dir / split).glob("*.obj"), key=_num_key):
            files = {"labels": str(set_dir / "seg" / f"{obj.stem}.eseg")}
            soft = set_dir / "sseg" / f"{obj.stem}.seseg"
            if soft.is_file():
                files["soft_labels"] = str(soft)
            entries.append(Entry(safe_id(f"{set_dir.name}_{obj.stem}"), str(obj), set_dir.name, split,
                                 "coseg-meshcnn", files, obj.stem))
    return Dataset("coseg", str(set_dir), entries)


def _list_procedural(folder: Path) -> Dataset:
    manifest = procedural.read_manifest(folder)
    info = {}
    for item in manifest.get("shapes", []) if isinstance(manifest.get("shapes"), list) else []:
        if isinstance(item, dict) and "id" in item:
            info[str(item["id"])] = item
    family = manifest.get("family") or manifest.get("category")
    entries = []
    for sid in procedural.list_ids(folder):
        item = info.get(str(sid), {})
        cat = item.get("category") or item.get("family") or family
        files = {"folder": str(folder), "labels": str(procedural.labels_path(folder, sid))}
        entries.append(Entry(safe_id(str(sid)), str(procedural.mesh_path(folder, sid)), cat, item.get("split"),
                             "procedural", files, str(sid)))
    return Dataset("procedural", str(folder), entries)


def _list_generic(root: Path) -> Dataset:
    entries = []
    suffixes = {s: "mesh" for s in MESH_SUFFIXES} | POINT_SUFFIXES
    for f in sorted(root.rglob("*")):
        rel = f.relative_to(root)
        if not f.is_file() or any(part.startswith(".") for part in rel.parts):
            continue
        fmt = suffixes.get(f.suffix.lower())
        if fmt is None:
            continue
        cat = str(rel.parent) if rel.parent != Path(".") else None
        entries.append(Entry(safe_id(str(rel.with_suffix(""))), str(f), cat, None, fmt))
    return Dataset("mesh", str(root), _dedupe(entries, root))


def _dedupe(entries: list[Entry], root: Path) -> list[Entry]:
    """Make ids unique: colliding ids keep their suffix (``a.obj``, ``a.off``), then get ``_2``, ``_3`` ..."""
    counts = Counter(e.id for e in entries)
    out, used = [], set()
    for e in entries:
        new = e.id if counts[e.id] == 1 else safe_id(str(Path(e.path).relative_to(root)))
        base, k = new, 2
        while new in used:
            new, k = f"{base}_{k}", k + 1
        used.add(new)
        out.append(replace(e, id=new) if new != e.id else e)
    return out


def _scan_file(path: Path) -> Dataset:
    target = path.resolve()
    for anc in list(path.resolve().parents)[:4]:
        try:
            ds = _detect_here(anc)
        except (OSError, GenAnalysisError):
            ds = None
        if ds is None:
            continue
        hits = [e for e in ds.entries if target in {Path(p).resolve() for p in (e.path, *e.files.values())}]
        if hits:
            return Dataset(ds.format, ds.root, hits, problems=[], notes=ds.notes)
    fmt = {s: "mesh" for s in MESH_SUFFIXES}.get(path.suffix.lower()) or POINT_SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise InputError(f"unknown format {path.suffix or '(no suffix)'!r} (known: dataset folders, "
                         ".obj .off .stl .ply .pcd .pts .xyz files)", path)
    return Dataset("mesh", str(path.parent), [Entry(safe_id(path.stem), str(path), None, None, fmt)])


def _merge(root: Path, found: list[Dataset]) -> Dataset:
    counts = Counter(e.id for ds in found for e in ds.entries)
    merged_parts = []
    for ds in found:
        if any(counts[e.id] > 1 for e in ds.entries):
            prefix = safe_id(str(Path(ds.root).relative_to(root)))
            ds = replace(ds, entries=[replace(e, id=f"{prefix}_{e.id}") for e in ds.entries])
        merged_parts.append(ds)
    formats = {ds.format for ds in merged_parts}
    return Dataset(formats.pop() if len(formats) == 1 else "mixed", str(root),
                   [e for ds in merged_parts for e in ds.entries],
                   problems=[p for ds in merged_parts for p in ds.problems], parts=merged_parts)


def _check_unique(ds: Dataset) -> None:
    dup = [i for i, c in Counter(ds.ids()).items() if c > 1]
    if dup:
        raise InputError(f"shape ids are not unique: {', '.join(sorted(dup)[:5])}", ds.root)


# -------------------------------------------------------------------- labels
def _fill_labels(ds: Dataset) -> None:
    if ds.parts:
        for part in ds.parts:
            _fill_labels(part)
        merged: dict[str, set[int]] = {}
        for part in ds.parts:
            for cat, vals in part.labels.items():
                merged.setdefault(cat, set()).update(vals)
        ds.labels = {c: sorted(v) for c, v in sorted(merged.items())}
        ds.problems = [p for part in ds.parts for p in part.problems]
        return
    cache: dict[str, Any] = {}
    per_cat: dict[str, set[int]] = {}
    for entry in ds.entries:
        try:
            values = _label_values(entry, cache)
        except GenAnalysisError as err:
            ds.problems.append(str(err))
            continue
        except (OSError, ValueError, IndexError, KeyError, TypeError) as err:
            ds.problems.append(f"{entry.path}: cannot read labels: {' '.join(str(err).split())[:120]}")
            continue
        if values is not None:
            cat = entry.category if entry.category is not None else "unknown"
            per_cat.setdefault(cat, set()).update(int(v) for v in values)
    ds.labels = {c: sorted(v) for c, v in sorted(per_cat.items())}


def _label_values(entry: Entry, cache: dict[str, Any]) -> np.ndarray | None:
    """Distinct label values of one entry, reading label files only (None: unlabelled format)."""
    fmt = entry.format
    if fmt in ("shapenetpart-v0", "coseg", "coseg-meshcnn"):
        return np.unique(read_int_column(entry.files["labels"])) if "labels" in entry.files else None
    if fmt == "shapenetpart-normal":
        return np.unique(to_int_labels(read_table(entry.path, 7, "point file")[:, 6], entry.path))
    if fmt == "psb":
        return psb.label_values(entry.files["seg_dir"], Path(entry.path).stem)
    if fmt == "bsrc":
        return np.arange(len(bsrc.region_files(Path(entry.path).parent)))
    if fmt == "keypointnet":
        ann_file = entry.files["annotations"]
        if ann_file not in cache:
            cache[ann_file] = {str(a["model_id"]): a for a in keypointnet.read_annotations(ann_file)}
        return np.unique([k["semantic_id"] for k in cache[ann_file][entry.key]["keypoints"]])
    if fmt == "procedural":
        return np.unique(read_int_column(entry.files["labels"]))
    return None
