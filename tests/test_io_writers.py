"""PLY / NPZ writers: round trips, palette, atomicity."""

from __future__ import annotations

import numpy as np
import pytest

from genanalysis.io.mesh import read_mesh
from genanalysis.io.shape import Shape
from genanalysis.io.writers import PALETTE, UNLABELLED, label_colors, write_ply, write_shape_ply

RNG = np.random.default_rng(0)
P = RNG.normal(size=(6, 3))
F = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 0], [1, 3, 5]])


def test_label_colors():
    cols = label_colors(np.array([0, 1, -1, len(PALETTE)]))
    assert cols.dtype == np.uint8
    assert cols[0].tolist() == list(PALETTE[0]) and cols[1].tolist() == list(PALETTE[1])
    assert cols[2].tolist() == list(UNLABELLED) and cols[3].tolist() == list(PALETTE[0])
    assert len(set(PALETTE)) == len(PALETTE)


@pytest.mark.parametrize("binary", [True, False])
def test_ply_vertex_labels_round_trip(tmp_path, binary):
    labels = np.array([0, 1, 1, 2, -1, 3])
    normals = P / np.linalg.norm(P, axis=1, keepdims=True)
    write_ply(tmp_path / "a.ply", P, F, normals=normals, labels=labels, binary=binary)
    s = read_mesh(tmp_path / "a.ply")
    np.testing.assert_array_equal(s.points, P)               # written as double: exact
    np.testing.assert_array_equal(s.faces, F)
    np.testing.assert_array_equal(s.normals, normals)
    np.testing.assert_array_equal(s.labels, labels)
    np.testing.assert_array_equal(s.extra["colors"], label_colors(labels))
    assert s.extra["label_on"] == "vertex"


def test_ply_face_labels_round_trip(tmp_path):
    labels = np.array([3, 0, 0, 7])
    write_ply(tmp_path / "f.ply", P, F, labels=labels, label_on="face")
    s = read_mesh(tmp_path / "f.ply")
    np.testing.assert_array_equal(s.labels, labels)
    assert s.extra["label_on"] == "face" and "colors" not in s.extra


def test_point_cloud_and_shape_writer(tmp_path):
    write_ply(tmp_path / "p.ply", P, labels=np.arange(6))
    s = read_mesh(tmp_path / "p.ply")
    assert s.faces is None and s.labels.tolist() == list(range(6))
    shape = Shape(id="x", points=P, faces=F, labels=np.array([1, 2, 3, 4]))
    write_shape_ply(tmp_path / "s.ply", shape)
    assert read_mesh(tmp_path / "s.ply").extra["label_on"] == "face"


def test_ply_bad_arguments_write_nothing(tmp_path):
    with pytest.raises(ValueError, match="labels"):
        write_ply(tmp_path / "bad.ply", P, F, labels=np.arange(5))
    with pytest.raises(ValueError, match="faces"):
        write_ply(tmp_path / "bad.ply", P, F + 10)
    with pytest.raises(ValueError, match="needs faces"):
        write_ply(tmp_path / "bad.ply", P, labels=np.arange(6), label_on="face")
    assert list(tmp_path.iterdir()) == []
