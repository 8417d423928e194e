"""Bad input: one InputError line naming the file and the problem; `genanalysis info` exits 2."""

from __future__ import annotations

import json
import shutil

import pytest

from genanalysis.cli import main
from genanalysis.errors import InputError
from genanalysis.io import coseg, keypointnet, load, scan, shapenetpart
from genanalysis.io.bsrc import read_bsrc
from genanalysis.io.mesh import read_mesh

SYN = "03001627"


def _info_error(capsys, path) -> str:
    before = sorted(p.name for p in path.parent.iterdir()) if path.parent.exists() else None
    rc = main(["info", str(path)])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("genanalysis: error: ")
    if before is not None:
        assert sorted(p.name for p in path.parent.iterdir()) == before      # nothing written
    return lines[0]


@pytest.mark.parametrize("name,content,problem", [
    ("empty.off", "", "empty mesh file"),
    ("blank.obj", "\n\n", "empty OBJ file"),
    ("words.off", "hello world\n", "cannot parse OFF file"),
    ("words.obj", "v a b c\nf 1 2 3\n", "not a number"),
    ("noface.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
    ("range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "face index out of range"),
    ("nan.off", "OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n", "NaN or infinite vertex coordinates"),
    ("inf.obj", "v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or infinite"),
    ("junk.ply", "ply\nformat nonsense\n", "cannot parse PLY file"),
    ("shape.abc", "1 2 3\n", "unknown format '.abc'"),
    ("cloud.xyz", "0 0 0\n1 1\n", "expected 3 numbers per line, line 2 has 2"),
    ("cloud.pcd", "FIELDS x y z\nDATA binary\n", "only ascii"),
])
def test_bad_single_files(tmp_path, capsys, name, content, problem):
    path = tmp_path / name
    path.write_text(content)
    line = _info_error(capsys, path)
    assert f"{path}: " in line and problem in line
    with pytest.raises(InputError) as info:
        load(scan(path).entries[0]) if name != "shape.abc" else scan(path)
    assert str(info.value).startswith(str(path)) and problem in str(info.value)


def test_missing_path_and_empty_folder(tmp_path, capsys):
    line = _info_error(capsys, tmp_path / "nothing_here")
    assert line.endswith("nothing_here: no such file or folder")
    (tmp_path / "empty").mkdir()
    assert "no shapes of a known format" in _info_error(capsys, tmp_path / "empty")
    with pytest.raises(InputError, match="mesh file not found"):
        read_mesh(tmp_path / "gone.off")


def _snp(tmp_path, n_points=4, labels="1\n2\n1\n2\n", cats="Chair\t03001627\n"):
    root = tmp_path / "shapenetcore_partanno_segmentation_benchmark_v0"
    (root / SYN / "points").mkdir(parents=True)
    (root / SYN / "points_label").mkdir()
    (root / "synsetoffset2category.txt").write_text(cats)
    (root / SYN / "points" / "m1.pts").write_text("".join(f"{i} 0 0\n" for i in range(n_points)))
    (root / SYN / "points_label" / "m1.seg").write_text(labels)
    return root


def test_shapenetpart_label_count_mismatch(tmp_path, capsys):
    root = _snp(tmp_path, labels="1\n2\n1\n")
    line = _info_error(capsys, root / SYN / "points" / "m1.pts")
    assert line.endswith("m1.seg: 3 labels for 4 points")
    ds = scan(root)                                   # the folder scan still lists the shape
    assert len(ds) == 1
    with pytest.raises(InputError, match="3 labels for 4 points"):
        load(ds.entries[0])


def test_shapenetpart_labels_out_of_range_and_nan(tmp_path):
    root = _snp(tmp_path, labels="1\n2\n5\n2\n")
    with pytest.raises(InputError, match=r"m1\.seg: labels outside 1\.\.4"):
        load(scan(root).entries[0])
    (root / SYN / "points_label" / "m1.seg").write_text("1\n2\n1.5\n2\n")
    with pytest.raises(InputError, match="not integers"):
        load(scan(root).entries[0])
    (root / SYN / "points" / "m1.pts").write_text("0 0 0\n1 0 0\nnan 0 0\n3 0 0\n")
    with pytest.raises(InputError, match=r"m1\.pts: NaN or infinite coordinates \(first at row 2\)"):
        load(scan(root, labels=False).entries[0])


def test_shapenetpart_normal_and_split_errors(tmp_path):
    path = tmp_path / "x.txt"
    path.write_text("0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="expected 7 numbers per line, line 1 has 6"):
        shapenetpart.read_normal_txt(path, "04379243")
    path.write_text("0 0 0 0 0 1 12.0\n")
    with pytest.raises(InputError, match="global part ids of Table"):
        shapenetpart.read_normal_txt(path, "04379243")
    (tmp_path / "shuffled_train_file_list.json").write_text("[\"shape_data/1/2\",")
    with pytest.raises(InputError, match="shuffled_train_file_list.json: invalid JSON"):
        shapenetpart.read_split_lists(tmp_path)


def test_psb_segmentation_count_mismatch(data_root, tmp_path, capsys):
    root = tmp_path / "data"
    (root / "off").mkdir(parents=True)
    shutil.copy(data_root / "psb/data/off/341.off", root / "off")
    seg = root / "seg" / "Benchmark" / "341"
    shutil.copytree(data_root / "psb/data/seg/Benchmark/341", seg)
    (seg / "341_3.seg").write_text("0\n1\n")
    line = _info_error(capsys, root / "off" / "341.off")
    assert line.endswith("341_3.seg: 2 labels for 3322 faces")
    ds = scan(root)
    assert len(ds) == 1 and ds.labels["Bearing"]           # the other files still give label values


def test_meshcnn_edge_count_mismatch(data_root, tmp_path):
    dst = tmp_path / "coseg_aliens"
    (dst / "train").mkdir(parents=True)
    (dst / "seg").mkdir()
    shutil.copy(data_root / "coseg/meshcnn/coseg_aliens/train/1.obj", dst / "train")
    labels = (data_root / "coseg/meshcnn/coseg_aliens/seg/1.eseg").read_text().splitlines()
    (dst / "seg" / "1.eseg").write_text("\n".join(labels[:-1]) + "\n")
    with pytest.raises(InputError, match=r"1\.eseg: 2249 labels for 2250 edges"):
        coseg.read_meshcnn(dst / "train" / "1.obj")
    (dst / "seg" / "1.eseg").unlink()
    with pytest.raises(InputError, match=r"1\.eseg: edge label file not found"):
        load(scan(dst).entries[0])


def test_keypointnet_errors(data_root, tmp_path):
    bad = tmp_path / "chair.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match=r"chair\.json: invalid JSON"):
        keypointnet.read_annotations(bad)
    bad.write_text(json.dumps([{"class_id": SYN}]))
    with pytest.raises(InputError, match="entry 0 lacks"):
        keypointnet.read_annotations(bad)
    root = data_root / "keypointnet"
    ann = {"class_id": SYN, "model_id": "88382b877be91b2a572f8e1c1caad99e",
           "keypoints": [{"xyz": [0, 0, 0], "semantic_id": 0, "pcd_info": {"point_index": 4096}}]}
    with pytest.raises(InputError, match=r"\.pcd: keypoint point_index outside 0\.\.2047"):
        keypointnet.read_keypointnet(ann, root)


def test_bsrc_without_regions(data_root, tmp_path):
    obj = tmp_path / "Car" / "car9"
    obj.mkdir(parents=True)
    shutil.copy(data_root / "bsrc/dataset/Car/car1/obj_pcd.ply", obj)
    with pytest.raises(InputError, match="no cropped_<region>.ply region files"):
        read_bsrc(obj)
