"""Colourings, renders and training curves of genanalysis.viz (analytic and brute-force checks)."""

from __future__ import annotations

import numpy as np
import pytest

from genanalysis.errors import InputError, WorkspaceError
from genanalysis.viz.colors import MISSING, PALETTE, carry_colors, label_colors, scalar_colors, xyz_colors
from genanalysis.viz.curves import read_train_log, render_curves
from genanalysis.viz.render import (View, collection_view, decimate_for_display, eye_direction, render_mesh,
                                    render_points, render_vectors, save_png, to_display, view_for)


def _close(img: np.ndarray, rgb, tol: float = 12) -> np.ndarray:
    """Mask of pixels within tol (0..255) of a colour."""
    return (np.abs(img.astype(float) - 255 * np.asarray(rgb)).max(axis=2) <= tol)


# ------------------------------------------------------------------ colours
def test_label_colors_are_fixed_per_label():
    c = label_colors(np.array([0, 3, 0, -1, 3 + len(PALETTE)])).rgb
    np.testing.assert_array_equal(c[0], c[2])
    np.testing.assert_array_equal(c[1], PALETTE[3])
    np.testing.assert_array_equal(c[4], PALETTE[3])  # the palette wraps
    np.testing.assert_array_equal(c[3], MISSING)
    assert len({tuple(p) for p in PALETTE}) == len(PALETTE)
    with pytest.raises(InputError, match="integer"):
        label_colors(np.array([0.5, 1.0]))


def test_scalar_colors_range_nan_and_constant():
    import matplotlib

    v = np.array([2.0, 4.0, np.nan, 3.0])
    col = scalar_colors(v, label="w")
    vir = matplotlib.colormaps["viridis"]
    np.testing.assert_allclose(col.rgb[0], vir(0.0)[:3])
    np.testing.assert_allclose(col.rgb[1], vir(1.0)[:3])
    np.testing.assert_allclose(col.rgb[3], vir(0.5)[:3])
    np.testing.assert_array_equal(col.rgb[2], MISSING)
    assert col.scalar_bar.vmin == 2.0 and col.scalar_bar.vmax == 4.0 and col.scalar_bar.label == "w"
    # given range clips; a constant input does not divide by zero
    np.testing.assert_allclose(scalar_colors(np.array([5.0]), 0.0, 1.0).rgb[0], vir(1.0)[:3])
    assert np.isfinite(scalar_colors(np.full(3, 7.0)).rgb).all()


def test_xyz_colors_map_box_corners_to_cube_corners():
    lo, hi = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 4.0, 3.0])
    c = xyz_colors(np.array([lo, hi, (lo + hi) / 2, [5.0, -5.0, 2.5]]), lo, hi).rgb
    np.testing.assert_allclose(c, [[0, 0, 0], [1, 1, 1], [0.5, 0.5, 0.5], [1, 0, 0.5]])


def test_carry_colors_identity_and_bruteforce():
    rng = np.random.default_rng(1)
    rgb = rng.random((50, 3))
    pts = rng.normal(size=(50, 3))
    out, covered = carry_colors(rgb, pts, pts)
    np.testing.assert_allclose(out.rgb, rgb)
    assert covered.all()
    carried = rng.uniform(-1, 0, (50, 3))  # everything lands in one corner of the target
    target = rng.uniform(-1, 1, (80, 3))
    out, covered = carry_colors(rgb, carried, target, max_distance=0.3)
    for j in range(80):  # float64 loop reference
        d = np.sqrt(((carried - target[j]) ** 2).sum(axis=1))
        if d.min() > 0.3:
            assert not covered[j]
            np.testing.assert_array_equal(out.rgb[j], MISSING)
        else:
            assert covered[j]
            np.testing.assert_array_equal(out.rgb[j], rgb[np.argmin(d)])
    assert 0 < covered.sum() < 80
    assert (target[covered] < 0.31).all()
    with pytest.raises(InputError, match=r"carried points must be \(50, 3\)"):
        carry_colors(rgb, carried[:5], target)


# ------------------------------------------------------------------- views
def test_view_for_union_and_collection_view():
    a = np.array([[0.0, 0, 0], [2, 0, 0]])
    b = np.array([[0.0, 4, 0]])
    v = view_for([a, b], margin=1.0)
    np.testing.assert_allclose(v.center, [1, 2, 0])
    assert v.radius == pytest.approx(np.sqrt(5))
    assert collection_view([a * 0.4, b * 0.2]) == View()
    assert collection_view([a, b], size=100).size == 100 and collection_view([a, b]).radius > 1
    np.testing.assert_allclose(np.linalg.norm(eye_direction(View(elev=33, azim=71))), 1.0)
    # y up: the data's y axis becomes the display's vertical z, handedness kept
    d = to_display(np.eye(3), View(up="y"))
    assert np.allclose(d[1], [0, 0, 1]) and np.linalg.det(d) == pytest.approx(1.0)


# ----------------------------------------------------------------- renders
@pytest.mark.parametrize("up,elev,azim", [("y", 20, -60), ("z", 60, 30), ("x", -10, 150)])
def test_render_points_draws_the_nearer_point_on_top(up, elev, azim):
    view = View(up=up, elev=elev, azim=azim, size=128)
    eye = eye_direction(view)  # display coordinates
    inv = np.argsort(np.array({"z": (0, 1, 2), "y": (2, 0, 1), "x": (1, 2, 0)}[up]))
    near, far = (0.5 * eye)[inv], (-0.5 * eye)[inv]  # back to data coordinates
    red, blue = [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]
    for order in (0, 1):
        pts = np.array([near, far]) if order == 0 else np.array([far, near])
        cols = np.array([red, blue]) if order == 0 else np.array([blue, red])
        img = render_points(pts, view, cols, marker_size=400)
        assert img.shape == (128, 128, 3) and img.dtype == np.uint8
        assert _close(img, red).sum() > 50, "the nearer (red) point must show"
        assert _close(img, blue).sum() < 5, "the farther point lies exactly behind it"


def test_render_points_colours_and_highlight():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(300, 3)) * 0.3
    labels = (pts[:, 0] > 0).astype(int)
    img = render_points(pts, View(size=160), label_colors(labels), title="parts")
    for k in (0, 1):
        assert _close(img, PALETTE[k], 8).sum() > 30
    img2 = render_points(pts, View(size=160), scalar_colors(pts[:, 1]), highlight=[5])
    assert _close(img2, [1, 0, 0], 30).sum() > 10  # the red star
    with pytest.raises(InputError, match=r"\(300, 3\)"):
        render_points(pts, View(), np.zeros((10, 3)))
    with pytest.raises(InputError, match="points must be"):
        render_points(pts[:, :2], View())
    with pytest.raises(InputError, match="highlight"):
        render_points(pts, View(), highlight=[300])


def test_render_mesh_shading_faces_and_decimation():
    import trimesh

    view = View(size=128)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.8)
    f = np.asarray(sphere.faces)
    up = sphere.vertices[f].mean(axis=1)[:, 1] > 0
    col = np.where(up[:, None], [1.0, 0.5, 0.0], [0.0, 0.6, 0.2])
    img = render_mesh(sphere.vertices, f, view, col, max_faces=100000)
    # shaded: the brightest orange equals the face colour at most, darker ones exist
    orange = (img[..., 0] > 80) & (img[..., 2] < 40) & (img[..., 1] < img[..., 0])
    green = (img[..., 1] > 60) & (img[..., 0] < 40)
    assert orange.sum() > 500 and green.sum() > 500
    assert np.argwhere(orange)[:, 0].mean() < np.argwhere(green)[:, 0].mean()  # y up: orange on top
    v2, f2, birth = decimate_for_display(sphere.vertices, f, 500)
    assert 100 < len(f2) <= 550 and birth.shape == (len(f2),) and len(np.unique(birth)) == len(birth)
    assert f2.max() < len(v2) and (np.sort(f2, axis=1)[:, :2] != np.sort(f2, axis=1)[:, 1:]).all()
    np.testing.assert_allclose(np.linalg.norm(v2, axis=1), 0.8, atol=0.05)  # still the sphere
    # the birth face of each output face lies where the output face is
    d = np.linalg.norm(v2[f2].mean(axis=1) - sphere.vertices[f[birth]].mean(axis=1), axis=1)
    assert d.max() < 0.2
    small = render_mesh(sphere.vertices, f, view, col, max_faces=500)
    assert ((small[..., 0] > 80) & (small[..., 2] < 40)).sum() > 500
    tri_v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 0.0]])
    tri_f = np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4]])
    assert decimate_for_display(tri_v, tri_f, 3)[1].shape == (3, 3)  # small meshes are kept
    with pytest.raises(InputError, match="face indices"):
        render_mesh(tri_v, tri_f + 10, view)


def test_render_vectors_arrows_and_errors(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.5, 0.5, (200, 3))
    vec = np.cross(pts, [0.0, 1.0, 0.0])
    grey = np.full((200, 3), 0.8)
    img = render_vectors(pts, vec, View(size=160), grey, max_arrows=40)
    blank = render_vectors(pts, vec * 0, View(size=160), grey, max_arrows=40)
    assert (blank.max(axis=2) < 150).sum() == 0
    assert (img.max(axis=2) < 150).sum() > 100  # black arrows
    img = render_vectors(pts, vec, View(size=160))  # default: |u| colours with a bar
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50
    with pytest.raises(InputError, match="vectors must have the shape"):
        render_vectors(pts, vec[:10], View())
    p = save_png(img, tmp_path / "sub" / "v.png")
    from PIL import Image

    np.testing.assert_array_equal(np.asarray(Image.open(p)), img)
    assert [q.name for q in p.parent.iterdir()] == ["v.png"]
    with pytest.raises(InputError, match="uint8"):
        save_png(img.astype(float), tmp_path / "x.png")


# ------------------------------------------------------------------ curves
def test_train_log_reading_and_curves(tmp_path):
    path = tmp_path / "train.csv"
    path.write_text("step,data,kl,reg,total,lr\n0,1.0,,0.5,1.5,0.1\n10,0.5,,0.25,0.75,0.1\n\n20,0.25,,,0.3,0.1\n")
    log = read_train_log(path)
    np.testing.assert_array_equal(log["step"], [0, 10, 20])
    assert np.isnan(log["kl"]).all() and np.isnan(log["reg"][2])
    img = render_curves(log, width=600, height=200)
    assert img.shape == (200, 600, 3) and len(np.unique(img.reshape(-1, 3), axis=0)) > 10
    assert render_curves({"step": log["step"], "kl": log["kl"]}) is None
    path.write_text("step,data\n0,abc\n")
    with pytest.raises(WorkspaceError, match=r"train.csv: line 2: column 'data' is not a number"):
        read_train_log(path)
    path.write_text("data,kl\n1,2\n")
    with pytest.raises(WorkspaceError, match="'step' column"):
        read_train_log(path)
