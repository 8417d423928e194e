"""scan/load: format detection, entries, splits, label sets, per-entry failures."""

from __future__ import annotations

import json
import re
import shutil
from collections import Counter

import numpy as np
import pytest
import trimesh

from genanalysis.errors import InputError
from genanalysis.io import Entry, load, scan

SAFE = re.compile(r"^[A-Za-z0-9._-]+$")


def _check_ids(ds):
    ids = ds.ids()
    assert len(set(ids)) == len(ids)
    assert all(SAFE.match(i) and not i.startswith(".") for i in ids)


def test_scan_shapenetpart_layouts(data_root):
    ds = scan(data_root / "shapenetpart" / "shapenetcore_partanno_segmentation_benchmark_v0")
    assert ds.format == "shapenetpart" and len(ds) == 16 and len(ds.categories) == 16
    assert set(ds.categories.values()) == {1}
    assert ds.splits == {"test": 3, "train": 13}
    assert ds.labels["Lamp"] == [1, 2, 4] and ds.labels["Motorbike"] == [1, 2, 3, 4, 5, 6]
    assert ds.notes["listed_shapes_missing"] == 16846 - 16 and ds.notes["listed_in_several_splits"] == 35
    _check_ids(ds)
    nds = scan(data_root / "shapenetpart" / "shapenetcore_partanno_segmentation_benchmark_v0_normal")
    assert len(nds) == 4 and nds.categories == {"Skateboard": 2, "Table": 2}
    assert nds.labels == {"Skateboard": [45], "Table": [47, 48, 49]}
    assert nds.splits == {"test": 1, "train": 3}
    shape = load(nds.get("04379243_1a00aa6b75362cc5b324368d54a7416f"))
    assert shape.extra["split"] == "test" and shape.category == "Table"


def test_scan_merged_shapenetpart_folder(data_root):
    ds = scan(data_root / "shapenetpart")
    assert ds.format == "shapenetpart" and len(ds) == 20 and len(ds.parts) == 2
    assert ds.categories["Table"] == 3 and ds.categories["Skateboard"] == 3
    assert {e.format for e in ds} == {"shapenetpart-v0", "shapenetpart-normal"}
    _check_ids(ds)


def test_scan_psb(data_root):
    ds = scan(data_root / "psb")
    assert ds.format == "psb" and len(ds) == 24
    assert ds.categories == {"Airplane": 3, "Bearing": 4, "Chair": 2, "Cup": 2, "Glasses": 4, "Mech": 2,
                             "Plier": 3, "Table": 2, "Vase": 2}
    assert all(e.split is None for e in ds)
    assert ds.labels["Bearing"] == list(range(39))            # bearing 341 has a 39-segment annotation
    shape = load(ds.get("212"))
    assert shape.category == "Plier" and max(s.max() for s in shape.extra["segmentations"]) == 29


def test_scan_keypointnet(data_root):
    ds = scan(data_root / "keypointnet")
    assert ds.format == "keypointnet" and len(ds) == 1 and ds.categories == {"Chair": 1}
    assert ds.notes["annotated_models"] == 999 and ds.notes["keypoints"] == 12060
    assert ds.labels["Chair"] == sorted({0, 1, 2, 3, 4, 5, 17, 18, 19, 20})
    shape = load(ds.entries[0])
    assert shape.extra["geometry"] == "pcd" and shape.points.shape == (2048, 3)


def test_scan_bsrc(data_root):
    ds = scan(data_root / "bsrc")
    assert ds.format == "bsrc" and ds.categories == {"Car": 2, "Chair": 2, "plane": 2}
    assert ds.labels == {c: list(range(8)) for c in ("Car", "Chair", "plane")}
    _check_ids(ds)


def test_scan_coseg(data_root):
    ds = scan(data_root / "coseg")
    assert ds.format == "coseg" and len(ds) == 10 + 40 + 53 + 53
    assert ds.categories == {"Large-Chairs": 7, "Tele-aliens": 3, "coseg_aliens": 40, "coseg_chairs": 53,
                             "coseg_vases": 53}
    assert ds.labels["Large-Chairs"] == [1, 2, 3] and ds.labels["Tele-aliens"] == [1, 2, 3, 4]
    assert ds.labels["coseg_chairs"] == [1, 2, 3] and ds.labels["coseg_vases"] == [1, 2, 3, 4]
    mc = [e for e in ds if e.format == "coseg-meshcnn"]
    assert Counter((e.category, e.split) for e in mc) == {("coseg_aliens", "train"): 31, ("coseg_aliens", "test"): 9,
                                                          ("coseg_chairs", "train"): 20, ("coseg_chairs", "test"): 33,
                                                          ("coseg_vases", "train"): 35, ("coseg_vases", "test"): 18}
    assert all(e.split is None for e in ds if e.format == "coseg")
    assert "coseg_chairs_0001" in ds.ids() and "Large-Chairs_0" in ds.ids()
    _check_ids(ds)


def test_scan_data_root_finds_every_source(data_root):
    ds = scan(data_root, labels=False)
    assert ds.format == "mixed"
    assert Counter(e.format for e in ds) == {"shapenetpart-v0": 16, "shapenetpart-normal": 4, "psb": 24,
                                             "keypointnet": 1, "bsrc": 6, "coseg": 10, "coseg-meshcnn": 146}
    _check_ids(ds)


@pytest.mark.parametrize("rel,fmt,shape_id", [
    ("psb/data/off/110.off", "psb", "110"),
    ("psb/data/seg/Benchmark/110", None, None),
    ("coseg/meshcnn/coseg_vases/test/0175.obj", "coseg-meshcnn", "coseg_vases_0175"),
    ("coseg/original/Tele-aliens/shapes/2.off", "coseg", "Tele-aliens_2"),
    ("shapenetpart/shapenetcore_partanno_segmentation_benchmark_v0/03001627/points/"
     "1015e71a0d21b127de03ab2a27ba7531.pts", "shapenetpart-v0", "03001627_1015e71a0d21b127de03ab2a27ba7531"),
    ("keypointnet/models/03001627/88382b877be91b2a572f8e1c1caad99e/models/model_normalized.obj", "mesh",
     "model_normalized"),
    ("bsrc/dataset/Chair/chair2/obj_pcd.ply", "bsrc", "chair2"),
])
def test_scan_single_file_in_its_layout(data_root, rel, fmt, shape_id):
    path = data_root / rel
    if path.is_dir():
        with pytest.raises(InputError, match="no shapes of a known format"):
            scan(path)                         # a folder of .seg files only
        return
    ds = scan(path)
    assert len(ds) == 1 and ds.entries[0].format == fmt and ds.entries[0].id == shape_id
    shape = load(ds.entries[0])
    assert np.isfinite(shape.points).all()


def test_generic_mesh_folder(tmp_path):
    (tmp_path / "chairs").mkdir()
    trimesh.creation.box().export(tmp_path / "chairs" / "a b.obj")
    trimesh.creation.icosphere(1).export(tmp_path / "ball.off")
    trimesh.creation.cylinder(0.5, 1.0).export(tmp_path / "chairs" / "c.stl")
    (tmp_path / "notes.txt").write_text("not a shape\n")
    ds = scan(tmp_path)
    assert ds.format == "mesh" and sorted(ds.ids()) == ["ball", "chairs_a_b", "chairs_c"]
    assert ds.categories == {"chairs": 2, "unknown": 1}
    _check_ids(ds)
    box = load(ds.get("chairs_a_b"))
    assert box.faces.shape == (12, 3) and box.category == "chairs"
    # the same stem twice (and a name that sanitises to the same id): ids stay unique
    trimesh.creation.box().export(tmp_path / "ball.obj")
    trimesh.creation.box().export(tmp_path / "chairs" / "a_b.obj")
    ds = scan(tmp_path)
    _check_ids(ds)
    assert {"ball.obj", "ball.off"} <= set(ds.ids()) and len(ds) == 5


def test_bad_file_in_folder_does_not_stop_scan(data_root, tmp_path):
    """A COSEG set with one truncated label file and one bad mesh: scan lists all, load fails per entry."""
    src = data_root / "coseg" / "original" / "Tele-aliens"
    dst = tmp_path / "Tele-aliens"
    shutil.copytree(src, dst)
    seg = (dst / "gt" / "2.seg").read_text().splitlines()
    (dst / "gt" / "2.seg").write_text("\n".join(seg[:-10]) + "\n")
    (dst / "shapes" / "3.off").write_text("OFF\n3 1 0\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n")
    (dst / "gt" / "1.seg").write_text("")
    ds = scan(dst)
    assert len(ds) == 3
    assert any("1.seg" in p and "empty" in p for p in ds.problems)
    assert ds.labels["Tele-aliens"] == [1, 2, 3, 4]
    with pytest.raises(InputError, match=r"2\.seg: 9910 labels for 9920 faces"):
        load(ds.get("Tele-aliens_2"))
    with pytest.raises(InputError, match=r"3\.off: .*NaN"):
        load(ds.get("Tele-aliens_3"))
    with pytest.raises(InputError, match=r"1\.seg: empty"):
        load(ds.get("Tele-aliens_1"))


def test_load_unknown_entry_format(tmp_path):
    with pytest.raises(InputError, match="unknown entry format"):
        load(Entry("x", str(tmp_path / "x.abc"), None, None, "abc"))


def test_procedural_folder_delegates(tmp_path):
    from genanalysis.procedural import folder as folder_mod
    make = pytest.importorskip("genanalysis.procedural.make")
    make.make_shapes("chair", 3, 0, tmp_path / "chairs")
    manifest = json.loads((tmp_path / "chairs" / "manifest.json").read_text())
    assert manifest["format"] == "genanalysis-procedural"
    ds = scan(tmp_path / "chairs")
    assert ds.format == "procedural" and len(ds) == 3
    assert sorted(e.key for e in ds) == sorted(folder_mod.list_ids(tmp_path / "chairs"))
    shape = load(ds.entries[0])
    ref = folder_mod.read_shape(tmp_path / "chairs", ds.entries[0].key)
    np.testing.assert_array_equal(shape.points, ref.points)
    np.testing.assert_array_equal(shape.labels, ref.labels)
    assert ds.labels[ds.entries[0].category] == sorted(set().union(*(set(load(e).labels.tolist()) for e in ds)))
    _check_ids(ds)
    single = scan(folder_mod.mesh_path(tmp_path / "chairs", ds.entries[1].key))   # one file of the folder
    assert single.format == "procedural" and single.ids() == [ds.entries[1].id]
