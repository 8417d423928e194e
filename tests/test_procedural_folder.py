"""Procedural shape folders: make-shapes writer, reader round trip, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from genanalysis.cli import main
from genanalysis.errors import InputError
from genanalysis.procedural import generate, sample_surface, true_correspondence
from genanalysis.procedural import make as make_mod
from genanalysis.procedural.folder import (is_procedural_folder, labels_path, list_ids, mesh_path, read_procedural,
                                           read_shape, write_shape_files)
from genanalysis.procedural.make import make_shapes


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("proc") / "chairs"
    data = make_shapes("chair", 3, 11, out, progress=False)
    return out, data


def _no_temp_files(path):
    return not [p for p in path.rglob("*") if p.name.startswith(".") or p.name.endswith(".tmp")]


def test_manifest_and_files(folder):
    out, data = folder
    on_disk = json.loads((out / "manifest.json").read_text())
    assert on_disk == json.loads(json.dumps(data))
    assert data["format"] == "genanalysis-procedural" and data["version"] == 1
    assert data["family"] == "chair" and data["seed"] == 11 and data["count"] == 3
    assert data["parts"] == {"0": "back", "1": "seat", "2": "leg", "3": "arm"}
    assert [s["id"] for s in data["shapes"]] == ["chair_0000", "chair_0001", "chair_0002"]
    for rec in data["shapes"]:
        assert {"id", "index", "params", "instances"} <= set(rec)
        assert all({"key", "label", "matrix"} <= set(i) for i in rec["instances"])
        for suffix in (".ply", ".labels.txt", ".instances.txt", ".keypoints.json"):
            assert (out / f"{rec['id']}{suffix}").is_file()
    assert _no_temp_files(out)
    assert is_procedural_folder(out) and list_ids(out) == ["chair_0000", "chair_0001", "chair_0002"]


def test_read_shape_round_trips(folder):
    out, _ = folder
    ref, ref2 = generate("chair", 11, 1), generate("chair", 11, 2)
    # the files of exactly these shapes (manifold3d's parallel union may triangulate a second
    # generation differently on a loaded machine, so the reference is what was written)
    write_shape_files(out, ref)
    write_shape_files(out, ref2)
    shape = read_shape(out, "chair_0001")
    assert shape.format == "procedural" and shape.category == "chair" and shape.id == "chair_0001"
    np.testing.assert_array_equal(shape.points, ref.vertices)  # float64 PLY: exact
    np.testing.assert_array_equal(shape.faces, ref.faces)
    np.testing.assert_array_equal(shape.labels, ref.face_labels)
    np.testing.assert_array_equal(shape.extra["instances"], ref.face_instances)
    assert shape.label_names == {0: "back", 1: "seat", 2: "leg", 3: "arm"}
    assert shape.extra["params"] == ref.params
    assert [r["key"] for r in shape.extra["instance_table"]] == ref.instance_keys
    assert set(shape.extra["keypoints"]) == set(ref.keypoints)
    for name, xyz in ref.keypoints.items():
        np.testing.assert_array_equal(shape.extra["keypoints"][name], xyz)
    ids = shape.extra["keypoint_ids"]
    assert ids["seat_front_left"] == 0 and ids["back_top_right"] == 3
    # the ground truth survives the round trip
    back = read_procedural(out, "chair_0001")
    other = read_procedural(out, "chair_0002")
    smp = sample_surface(ref, 300, np.random.default_rng(0))
    a = true_correspondence(ref, smp.points, smp.face_index, ref2)
    b = true_correspondence(back, smp.points, smp.face_index, other)
    np.testing.assert_array_equal(a.present, b.present)
    np.testing.assert_allclose(a.points[a.present], b.points[b.present], atol=1e-12)


def test_cli_make_shapes(tmp_path, capsys):
    out = tmp_path / "mugs"
    assert main(["make-shapes", "--family", "mug", "--count", "2", "--seed", "4", "--out", str(out)]) == 0
    assert "wrote 2 mug shapes" in capsys.readouterr().out
    assert list_ids(out) == ["mug_0000", "mug_0001"]
    np.testing.assert_array_equal(read_shape(out, "mug_0001").points, generate("mug", 4, 1).vertices)


def test_cli_refuses_a_bad_count_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "none"
    assert main(["make-shapes", "--family", "lamp", "--count", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("genanalysis: error: ") and "--count must be a positive integer" in err
    assert str(out) in err and "\n" not in err
    assert not out.exists()


@pytest.mark.parametrize("kwargs, message", [
    ({"family": "sofa", "count": 2, "seed": 0}, "unknown procedural family 'sofa'"),
    ({"family": "chair", "count": -3, "seed": 0}, "--count must be a positive integer"),
    ({"family": "chair", "count": 2, "seed": -1}, "--seed must be a non-negative integer"),
])
def test_make_shapes_bad_arguments(tmp_path, kwargs, message):
    out = tmp_path / "x"
    with pytest.raises(InputError, match=message):
        make_shapes(out=out, progress=False, **kwargs)
    assert not out.exists()


def test_refuses_a_foreign_folder_and_overwrites_its_own(tmp_path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not a procedural shape folder") as err:
        make_shapes("table", 1, 0, foreign, progress=False)
    assert str(foreign) in str(err.value)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    own = tmp_path / "own"
    make_shapes("table", 3, 0, own, progress=False)
    data = make_shapes("table", 2, 5, own, progress=False)
    assert data["count"] == 2 and list_ids(own) == ["table_0000", "table_0001"]
    np.testing.assert_array_equal(read_shape(own, "table_0001").points, generate("table", 5, 1).vertices)


def test_interrupted_run_leaves_no_manifest_and_no_partial_file(tmp_path, monkeypatch):
    out = tmp_path / "planes"
    make_shapes("airplane", 2, 0, out, progress=False)
    real = make_mod.generate

    def failing(family, seed, index):
        if index == 1:
            raise RuntimeError("boom")
        return real(family, seed, index)

    monkeypatch.setattr(make_mod, "generate", failing)
    with pytest.raises(RuntimeError):
        make_shapes("airplane", 3, 9, out, progress=False)
    assert not (out / "manifest.json").exists()  # no manifest naming files of another run
    assert not is_procedural_folder(out)
    assert _no_temp_files(out)


def _copy(folder, tmp_path):
    out, _ = folder
    dst = tmp_path / "copy"
    dst.mkdir()
    for p in out.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


def test_reader_bad_inputs(folder, tmp_path):
    dst = _copy(folder, tmp_path)
    with pytest.raises(InputError, match="no shape 'chair_0009'"):
        read_shape(dst, "chair_0009")
    labels = labels_path(dst, "chair_0000")
    lines = labels.read_text().splitlines()
    labels.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(InputError, match="labels for") as err:
        read_shape(dst, "chair_0000")
    assert str(labels) in str(err.value)
    labels.write_text("\n".join(["9"] * len(lines)) + "\n")
    with pytest.raises(InputError, match="must lie in 0..3"):
        read_shape(dst, "chair_0000")
    mesh_path(dst, "chair_0001").unlink()
    with pytest.raises(InputError, match="mesh file not found") as err:
        read_shape(dst, "chair_0001")
    assert "chair_0001.ply" in str(err.value)
    mesh_path(dst, "chair_0002").write_bytes(b"ply\nnot really\n")
    with pytest.raises(InputError, match="cannot parse PLY file"):
        read_shape(dst, "chair_0002")
    (dst / "manifest.json").write_text("{broken")
    assert not is_procedural_folder(dst)
    with pytest.raises(InputError, match="not valid JSON"):
        list_ids(dst)
    (dst / "manifest.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(InputError, match="not a procedural manifest"):
        list_ids(dst)
    assert not is_procedural_folder(tmp_path / "nowhere")
    with pytest.raises(InputError, match="missing"):
        list_ids(tmp_path / "nowhere")
