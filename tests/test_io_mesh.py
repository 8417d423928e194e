"""Generic mesh / point-cloud readers: order kept, formats, PLY properties."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from genanalysis.io.mesh import read_mesh
from genanalysis.io.pointcloud import read_pcd, read_xyz

V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=float)
F = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 4], [3, 1, 4], [0, 3, 2]])


@pytest.mark.parametrize("suffix", [".obj", ".off", ".ply"])
def test_order_kept_through_trimesh_export(tmp_path, suffix):
    path = tmp_path / f"m{suffix}"
    trimesh.Trimesh(V, F, process=False).export(path)
    shape = read_mesh(path)
    np.testing.assert_allclose(shape.points, V)
    np.testing.assert_array_equal(shape.faces, F)
    assert shape.id == "m" and shape.format == "mesh" and shape.faces.dtype == np.int64


def test_stl_is_a_triangle_soup(tmp_path):
    trimesh.Trimesh(V, F, process=False).export(tmp_path / "m.stl")
    shape = read_mesh(tmp_path / "m.stl")
    assert shape.faces.shape == (5, 3)
    np.testing.assert_allclose(shape.points[shape.faces], V[F], atol=1e-6)


def test_obj_with_texture_indices_keeps_v_lines(data_root, tmp_path):
    obj = data_root / "keypointnet/models/03001627/88382b877be91b2a572f8e1c1caad99e/models/model_normalized.obj"
    shape = read_mesh(obj)
    lines = obj.read_text().splitlines()
    assert len(shape.points) == sum(ln.startswith("v ") for ln in lines) == 814
    assert len(shape.faces) == sum(ln.startswith("f ") for ln in lines) == 3304
    # quads, negative indices and v/vt/vn tokens
    (tmp_path / "q.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1 4/1\nf -4 -3 -1\n")
    q = read_mesh(tmp_path / "q.obj")
    np.testing.assert_array_equal(q.faces, [[0, 1, 2], [0, 2, 3], [0, 1, 3]])
    np.testing.assert_array_equal(q.extra["polygon_of_face"], [0, 0, 1])


def test_ply_mesh_with_normals_and_colours(data_root):
    ply = data_root / "keypointnet/models/03001627/88382b877be91b2a572f8e1c1caad99e/models/model_normalized.ply"
    shape = read_mesh(ply)
    assert shape.points.shape == (814, 3) and shape.faces.shape == (3304, 3)
    assert shape.normals.shape == (814, 3) and shape.extra["colors"].dtype == np.uint8
    first = ply.read_text().splitlines()[15].split()
    np.testing.assert_allclose(shape.points[0], [float(t) for t in first[:3]], rtol=1e-7)
    assert shape.extra["colors"][0].tolist() == [int(t) for t in first[6:9]]


def test_bsrc_ply_point_cloud(data_root):
    shape = read_mesh(data_root / "bsrc/dataset/Car/car1/obj_pcd.ply")
    assert shape.faces is None and shape.points.shape == (8192, 3) and shape.format == "pointcloud"


def test_pcd_and_xyz(tmp_path):
    (tmp_path / "a.pcd").write_text("VERSION .7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n"
                                    "WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n0 0 1 16711680\n1 2 3 65535\n")
    pcd = read_pcd(tmp_path / "a.pcd")
    np.testing.assert_array_equal(pcd.points, [[0, 0, 1], [1, 2, 3]])
    np.testing.assert_array_equal(pcd.colors, [[255, 0, 0], [0, 255, 255]])
    # PCL's float-packed rgb
    packed = np.array([0x102030], dtype=np.uint32).view(np.float32)[0]
    (tmp_path / "b.pcd").write_text(f"FIELDS x y z rgb\nTYPE F F F F\nPOINTS 1\nDATA ascii\n0 0 0 {float(packed)!r}\n")
    assert read_pcd(tmp_path / "b.pcd").colors.tolist() == [[16, 32, 48]]
    (tmp_path / "c.xyz").write_text("0 0 0 0 0 1\n1 1 1 1 0 0\n")
    s = read_xyz(tmp_path / "c.xyz")
    np.testing.assert_array_equal(s.normals, [[0, 0, 1], [1, 0, 0]])


def test_off_fast_and_general_paths_agree(tmp_path):
    body = "".join(f"{x} {y} {z}\n" for x, y, z in V) + "".join(f"3 {a} {b} {c}\n" for a, b, c in F)
    (tmp_path / "plain.off").write_text(f"OFF\n{len(V)} {len(F)} 0\n" + body)
    (tmp_path / "comment.off").write_text(f"OFF\n# a comment\n{len(V)} {len(F)} 0\n" + body)
    a, b = read_mesh(tmp_path / "plain.off"), read_mesh(tmp_path / "comment.off")
    np.testing.assert_array_equal(a.points, V)
    np.testing.assert_array_equal(a.faces, F)
    np.testing.assert_array_equal(b.points, a.points)
    np.testing.assert_array_equal(b.faces, a.faces)
