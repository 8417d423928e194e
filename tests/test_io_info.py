"""`genanalysis info` on every data source folder and on single files."""

from __future__ import annotations

import json

import pytest

from genanalysis.cli import main
from genanalysis.io.info import format_summary, summarize

CASES = {
    "shapenetpart/shapenetcore_partanno_segmentation_benchmark_v0": ("shapenetpart", 16, 16),
    "shapenetpart/shapenetcore_partanno_segmentation_benchmark_v0_normal": ("shapenetpart", 4, 2),
    "shapenetpart": ("shapenetpart", 20, 16),
    "psb": ("psb", 24, 9),
    "keypointnet": ("keypointnet", 1, 1),
    "bsrc": ("bsrc", 6, 3),
    "coseg": ("coseg", 156, 5),
    "coseg/original": ("coseg", 10, 2),
    "coseg/meshcnn": ("coseg", 146, 3),
}


def _info_json(capsys, path) -> dict:
    assert main(["info", str(path), "--json"]) == 0
    out, err = capsys.readouterr()
    return json.loads(out)


@pytest.mark.parametrize("rel", list(CASES))
def test_info_json_on_each_source(data_root, capsys, rel):
    fmt, n, ncat = CASES[rel]
    s = _info_json(capsys, data_root / rel)
    assert s["format"] == fmt and s["num_shapes"] == n and len(s["categories"]) == ncat
    assert sum(s["categories"].values()) == n
    assert set(s["labels"]) <= set(s["categories"]) and s["problems"] == []
    assert all(v == sorted(v) for v in s["labels"].values())


def test_info_psb_labels_and_text(data_root, capsys):
    s = _info_json(capsys, data_root / "psb")
    assert s["categories"]["Bearing"] == 4 and s["labels"]["Mech"] == list(range(7))
    assert main(["info", str(data_root / "psb")]) == 0
    text = capsys.readouterr().out
    assert "24 in 9 categories" in text and "Bearing" in text and "labels 0-38" in text


def test_info_merged_folder_lists_its_layouts(data_root):
    s = summarize(data_root / "shapenetpart")
    assert [d["num_shapes"] for d in s["datasets"]] == [16, 4]
    assert s["datasets"][1]["labels"] == {"Skateboard": [45], "Table": [47, 48, 49]}
    assert s["splits"] == {"test": 4, "train": 16}
    assert "part " in format_summary(s)


@pytest.mark.parametrize("rel,fmt,extra_key", [
    ("psb/data/off/46.off", "psb", "num_segmentations"),
    ("coseg/meshcnn/coseg_chairs/train/0001.obj", "coseg", "num_edges"),
    ("keypointnet/pcds/03001627/88382b877be91b2a572f8e1c1caad99e.pcd", "keypointnet", "num_keypoints"),
    ("bsrc/dataset/plane/plane1/obj_pcd.ply", "bsrc", "regions"),
    ("shapenetpart/shapenetcore_partanno_segmentation_benchmark_v0_normal/04379243/"
     "1a2abbc9712e2fffc3bd24f986301745.txt", "shapenetpart", None),
    ("coseg/original/Large-Chairs/shapes/0.off", "coseg", None),
])
def test_info_single_file(data_root, capsys, rel, fmt, extra_key):
    s = _info_json(capsys, data_root / rel)
    assert s["format"] == fmt and s["num_shapes"] == 1 and s["shape"]["num_points"] > 0
    if extra_key:
        assert extra_key in s["shape"]
    if rel.endswith("0.off"):
        assert s["labels"] == {"Large-Chairs": [2, 3]} and s["shape"]["num_faces"] == 1712


def test_info_generic_mesh_file(tmp_path, capsys):
    import trimesh

    trimesh.creation.box().export(tmp_path / "box.off")
    s = _info_json(capsys, tmp_path / "box.off")
    assert s["format"] == "mesh" and s["shape"]["num_faces"] == 12 and s["categories"] == {"unknown": 1}


def test_info_reads_every_shape_and_lists_the_ones_that_do_not_load(tmp_path, capsys):
    import trimesh

    trimesh.creation.box().export(tmp_path / "a_box.off")
    (tmp_path / "b_broken.off").write_text("OFF\n3 1 0\n0 0 0\nnot a number\n")
    s = _info_json(capsys, tmp_path)
    assert s["num_shapes"] == 2 and len(s["problems"]) == 1 and "b_broken.off" in s["problems"][0]
    assert "\n" not in s["problems"][0]
    assert main(["info", str(tmp_path), "--json", "--no-check"]) == 0
    assert json.loads(capsys.readouterr().out)["problems"] == []


def test_info_json_errors_are_json(tmp_path, capsys):
    assert main(["info", str(tmp_path / "nowhere"), "--json"]) == 2
    out = json.loads(capsys.readouterr().out)
    assert "nowhere" in out["error"] and out["path"].endswith("nowhere")
