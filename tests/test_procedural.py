"""Procedural families: watertight meshes, exact labels, variants, keypoints, ground truth."""

from __future__ import annotations

import igl
import numpy as np
import pytest
import trimesh

from genanalysis.errors import InputError
from genanalysis.io.shapenetpart_parts import PART_NAMES
from genanalysis.procedural import FAMILIES, FAMILY_NAMES, generate, sample_surface, true_correspondence
from genanalysis.procedural.correspondence import local_coordinates
from genanalysis.procedural.generate import shape_rng
from genanalysis.procedural.parts import apply_taper, remove_taper, to_local, to_world

N_VARIANT_DRAWS = 40


def _distance(points, vertices, faces):
    d2, _, _ = igl.point_mesh_squared_distance(np.asarray(points, dtype=np.float64), vertices, faces)
    return np.sqrt(d2)


@pytest.fixture(scope="module")
def shapes():
    """Four shapes of each of two seeds per family."""
    return {fam: [generate(fam, seed, i) for seed in (0, 7) for i in range(4)] for fam in FAMILY_NAMES}


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_meshes_are_watertight_single_bodies(shapes, family):
    for s in shapes[family]:
        mesh = trimesh.Trimesh(s.vertices, s.faces, process=False)
        assert mesh.is_watertight, s.id
        assert mesh.is_winding_consistent, s.id
        assert mesh.volume > 0, s.id
        assert len(trimesh.graph.connected_components(mesh.face_adjacency, min_len=1)) == 1, s.id
        assert s.vertices.dtype == np.float64 and s.faces.dtype == np.int64
        extent = s.vertices.max(0) - s.vertices.min(0)
        assert 0.3 < extent.max() < 1.3, (s.id, extent)  # about unit size
        np.testing.assert_allclose(s.vertices.max(0) + s.vertices.min(0), 0, atol=1e-9)  # bbox centred


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_every_face_has_a_valid_label_and_instance(shapes, family):
    names = FAMILIES[family].part_names
    assert list(names) == PART_NAMES[FAMILIES[family].category]
    for s in shapes[family]:
        assert s.face_labels.shape == s.face_instances.shape == (len(s.faces),)
        assert s.face_instances.min() >= 0 and s.face_instances.max() < len(s.instances)
        inst_labels = np.array([inst.label for inst in s.instances])
        np.testing.assert_array_equal(s.face_labels, inst_labels[s.face_instances])
        assert s.face_labels.min() >= 0 and s.face_labels.max() < len(names)
        keys = s.instance_keys
        assert len(set(keys)) == len(keys), "instance keys must be unique within a shape"
        # every added part leaves faces on the surface (cavities may be empty only if unused)
        assert set(np.unique(s.face_instances)) == set(range(len(s.instances))), s.id


def test_mug_cavity_faces_come_from_the_subtracted_part(shapes):
    for s in shapes["mug"]:
        j = s.instance_index("body_inner")
        inner = s.faces[s.face_instances == j]
        normals = trimesh.Trimesh(s.vertices, s.faces, process=False).face_normals[s.face_instances == j]
        centres = s.vertices[inner].mean(axis=1)
        # the inner wall's outward normals point to the mug's axis (into the cavity)
        radial = centres[:, [0, 2]] - s.instances[j].matrix[[0, 2], 3]
        side = np.abs(normals[:, 1]) < 0.5
        assert np.all(np.sum(normals[side][:, [0, 2]] * radial[side], axis=1) < 0)


def _draft_params(family):
    return [FAMILIES[family].sample(shape_rng(0, i)) for i in range(N_VARIANT_DRAWS)]


def _keys(draft):
    return {p.key for p in draft.parts}


def test_chair_variants_occur_and_match_the_parts():
    drafts = _draft_params("chair")
    assert {d.params["base"] for d in drafts} == {"four_legs", "swivel"}
    assert {d.params["arms"] for d in drafts} == {True, False}
    assert {d.params.get("stretchers") for d in drafts} >= {True, False}
    assert {d.params["back_style"] for d in drafts} == {"solid", "slats"}
    assert len({d.params.get("back_slats") for d in drafts} - {None}) >= 2
    for d in drafts:
        keys = _keys(d)
        assert ("back" in keys) == (d.params["back_style"] == "solid")
        assert sum(k.startswith("back_slat_") for k in keys) == d.params.get("back_slats", 0)
        assert ("leg_front_left" in keys) == (d.params["base"] == "four_legs")
        assert ({f"foot_{k}" for k in range(5)} <= keys) == (d.params["base"] == "swivel")
        assert ("arm_left_rest" in keys and "arm_right_support" in keys) == d.params["arms"]


def test_table_variants_occur_and_match_the_parts():
    drafts = _draft_params("table")
    assert {d.params["base"] for d in drafts} == {"four_legs", "pedestal"}
    assert {d.params["top_shape"] for d in drafts} == {"rect", "round"}
    assert {d.params.get("support") for d in drafts} >= {"none", "apron", "stretchers"}
    for d in drafts:
        keys = _keys(d)
        assert ("pedestal_base" in keys) == (d.params["base"] == "pedestal")
        has_bars = d.params.get("support") in ("apron", "stretchers")
        assert ("support_front" in keys) == has_bars


def test_airplane_variants_occur_and_match_the_parts():
    drafts = _draft_params("airplane")
    assert {d.params["engines"] for d in drafts} == {0, 2, 4}
    assert {d.params["tail"] for d in drafts} == {"conventional", "t_tail", "twin_fin"}
    for d in drafts:
        keys = _keys(d)
        assert sum(p.label == "engine" for p in d.parts) == d.params["engines"]
        assert ("engine_left_outer" in keys) == (d.params["engines"] == 4)
        assert ("tail_fin" in keys) == (d.params["tail"] != "twin_fin")
        assert ("tail_fin_left" in keys) == (d.params["tail"] == "twin_fin")


def test_lamp_variants_occur_and_match_the_parts():
    drafts = _draft_params("lamp")
    assert {d.params["mount"] for d in drafts} == {"stand", "arm", "hanging"}
    assert {d.params["shade_shape"] for d in drafts} == {"cone", "cylinder", "dome"}
    assert {d.params.get("base_shape") for d in drafts} >= {"disk", "box", "cone"}
    for d in drafts:
        keys = _keys(d)
        assert ("arm" in keys) == (d.params["mount"] == "arm")
        assert ("canopy" in keys) == (d.params["mount"] == "hanging")
        assert ("base" in keys) == (d.params["mount"] != "hanging")
        assert ("lampshade_dome_cut" in keys) == (d.params["shade_shape"] == "dome")
        assert ("lampshade" in keys) == (d.params["shade_shape"] != "dome")


def test_mug_variants_occur_and_match_the_parts():
    drafts = _draft_params("mug")
    assert {d.params["handle"] for d in drafts} == {"ring", "square"}
    assert len({round(d.params["taper"], 6) for d in drafts}) == N_VARIANT_DRAWS
    for d in drafts:
        assert ("handle" in _keys(d)) == (d.params["handle"] == "ring")
        assert ("handle_side" in _keys(d)) == (d.params["handle"] == "square")


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_generation_is_deterministic(family):
    a, b, c = generate(family, 3, 5), generate(family, 3, 5), generate(family, 3, 6)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.face_labels, b.face_labels)
    np.testing.assert_array_equal(a.face_instances, b.face_instances)
    assert a.params == b.params and a.instance_keys == b.instance_keys
    assert a.params != c.params
    assert a.id == f"{family}_0005"


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_keypoints_lie_on_the_surface_and_correspond(shapes, family):
    names = FAMILIES[family].keypoint_names
    seen = set()
    for s in shapes[family]:
        assert set(s.keypoints) <= set(names)
        seen |= set(s.keypoints)
        pts = np.array(list(s.keypoints.values()))
        diag = np.linalg.norm(s.vertices.max(0) - s.vertices.min(0))
        dist = _distance(pts, s.vertices, s.faces)
        # Keypoints are snapped onto the tessellated primitive, so they lie on the mesh to
        # rounding whatever the mesh library's vertex placement; the one stated exception is
        # the dome lamp's rim, where the box cut's polygon lies inside the sphere's
        # tessellation by up to its sagitta (1.6e-3 of the diagonal at 24 segments).
        tol = np.array([2e-3 if s.keypoint_keys[n] == "lampshade_dome" else 1e-12 for n in s.keypoints]) * diag
        assert (dist < tol).all(), dict(zip(s.keypoints, dist))
    assert len(seen) >= len(names) // 2
    # the ground-truth map takes a keypoint of A to the keypoint of the same name on B
    a = shapes[family][0]
    checked = 0
    for b in shapes[family][1:]:
        for name, xyz in a.keypoints.items():
            key = a.keypoint_keys[name]
            if name not in b.keypoints or b.keypoint_keys[name] != key:
                continue
            face = np.flatnonzero(a.face_instances == a.instance_index(key))[:1]
            got = true_correspondence(a, xyz[None], face, b)
            assert got.present[0]
            np.testing.assert_allclose(got.points[0], b.keypoints[name], atol=1e-9, err_msg=f"{name} {a.id}->{b.id}")
            checked += 1
    assert checked > 0


def test_self_correspondence_is_the_identity(shapes):
    rng = np.random.default_rng(0)
    for fam in FAMILY_NAMES:
        s = shapes[fam][1]
        smp = sample_surface(s, 400, rng)
        got = true_correspondence(s, smp.points, smp.face_index, s)
        assert got.present.all()
        np.testing.assert_allclose(got.points, smp.points, atol=1e-10)


def test_box_part_maps_to_the_same_relative_location():
    a, b = generate("chair", 0, 0), generate("chair", 0, 1)
    rng = np.random.default_rng(1)
    smp = sample_surface(a, 2000, rng)
    on_seat = smp.instance_keys_index == a.instance_index("seat")
    pa, fa = smp.points[on_seat], smp.face_index[on_seat]
    got = true_correspondence(a, pa, fa, b)
    assert got.present.all()

    def seat_box(s):
        v = s.vertices[np.unique(s.faces[s.face_instances == s.instance_index("seat")])]
        return v.min(0), v.max(0)

    lo_a, hi_a = seat_box(a)
    lo_b, hi_b = seat_box(b)
    for s, (lo, hi) in ((a, (lo_a, hi_a)), (b, (lo_b, hi_b))):  # the seat is the box of its parameters
        np.testing.assert_allclose(hi - lo, [s.params["seat_width"], s.params["seat_thickness"],
                                             s.params["seat_depth"]], atol=1e-9)
    np.testing.assert_allclose((got.points - lo_b) / (hi_b - lo_b), (pa - lo_a) / (hi_a - lo_a), atol=1e-9)
    # and the match lies on B's seat surface (box faces are exact)
    seat_b = b.faces[b.face_instances == b.instance_index("seat")]
    box = trimesh.creation.box(extents=hi_b - lo_b)
    box.apply_translation((hi_b + lo_b) / 2)
    assert np.abs(trimesh.proximity.signed_distance(box, got.points)).max() < 1e-9
    assert len(seat_b) > 0


def test_taper_round_trip_and_tapered_leg_mapping():
    rng = np.random.default_rng(2)
    u = rng.uniform(-0.5, 0.5, (50, 3))
    np.testing.assert_allclose(remove_taper(apply_taper(u, 0.4), 0.4), u, atol=1e-12)
    m = np.array([[0.2, 0.1, 0, 1], [0, 0.5, 0.3, 2], [0.1, 0, 0.4, 3], [0, 0, 0, 1]])
    np.testing.assert_allclose(to_local(m, 1.7, to_world(m, 1.7, u)), u, atol=1e-12)
    # points on A's tapered leg map onto B's (differently tapered, round or square) leg
    legs = {}
    for i in range(40):
        p = FAMILIES["chair"].sample(shape_rng(5, i)).params
        if p["base"] == "four_legs" and not p["stretchers"]:  # stretchers hide parts of the legs
            legs.setdefault(p["leg_shape"], []).append(i)
    pairs = [(legs["cylinder"][0], legs["cylinder"][1]), (legs["box"][0], legs["cylinder"][0]),
             (legs["cylinder"][1], legs["box"][1])]
    for ia, ib in pairs:
        a, b = generate("chair", 5, ia), generate("chair", 5, ib)
        assert a.params["leg_taper"] != b.params["leg_taper"]
        smp = sample_surface(a, 4000, rng)
        # well below both seats (the leg tops are hidden inside the seat)
        sel = (smp.instance_keys_index == a.instance_index("leg_back_right")) & (smp.local_coords[:, 1] < 0.0)
        assert sel.sum() > 10
        got = true_correspondence(a, smp.points[sel], smp.face_index[sel], b)
        j = b.instance_index("leg_back_right")
        d = _distance(got.points, b.vertices, b.faces[b.face_instances == j])
        width = b.params["leg_width"] * b.params["leg_taper"]
        assert np.median(d) < 0.01 * width and d.max() < 0.05 * width, (a.params["leg_shape"], b.params["leg_shape"])


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_cross_shape_correspondence_lands_on_the_target(shapes, family):
    rng = np.random.default_rng(3)
    a, b = shapes[family][2], shapes[family][3]
    smp = sample_surface(a, 1500, rng)
    got = true_correspondence(a, smp.points, smp.face_index, b)
    keys_b = set(b.instance_keys)
    expect = np.array([a.instances[k].key in keys_b for k in smp.instance_keys_index])
    np.testing.assert_array_equal(got.present, expect)
    assert np.isnan(got.points[~got.present]).all() and np.isfinite(got.points[got.present]).all()
    diag = np.linalg.norm(b.vertices.max(0) - b.vertices.min(0))
    d = _distance(got.points[got.present], b.vertices, b.faces)
    assert np.mean(d < 5e-3 * diag) > 0.7  # most matches are on B's surface; hidden regions map inside
    proj = true_correspondence(a, smp.points, smp.face_index, b, project=True)
    np.testing.assert_array_equal(proj.present, got.present)
    # projected matches lie on B's faces of the same part instance
    for k in np.unique(smp.instance_keys_index[proj.present]):
        sel = proj.present & (smp.instance_keys_index == k)
        j = b.instance_index(a.instances[k].key)
        assert _distance(proj.points[sel], b.vertices, b.faces[b.face_instances == j]).max() < 1e-9
        moved = np.linalg.norm(proj.points[sel] - got.points[sel], axis=1)
        assert np.median(moved) < 5e-3 * diag  # projection only moves the hidden ones much


def test_absent_parts_are_reported():
    arms = [generate("chair", 0, i) for i in range(12)]
    with_arms = next(s for s in arms if s.params["arms"])
    without = next(s for s in arms if not s.params["arms"])
    smp = sample_surface(with_arms, 1000, np.random.default_rng(4))
    got = true_correspondence(with_arms, smp.points, smp.face_index, without)
    on_arm = smp.labels == FAMILIES["chair"].part_names.index("arm")
    assert on_arm.any()
    assert not got.present[on_arm].any() and np.isnan(got.points[on_arm]).all()
    assert got.present[smp.labels == FAMILIES["chair"].part_names.index("seat")].all()


def test_sample_surface_records(shapes):
    s = shapes["airplane"][0]
    smp = sample_surface(s, 800, np.random.default_rng(5))
    assert smp.points.shape == smp.normals.shape == smp.local_coords.shape == (800, 3)
    assert np.abs(_distance(smp.points, s.vertices, s.faces)).max() < 1e-9
    np.testing.assert_allclose(np.linalg.norm(smp.normals, axis=1), 1, atol=1e-9)
    np.testing.assert_array_equal(smp.labels, s.face_labels[smp.face_index])
    np.testing.assert_array_equal(smp.instance_keys_index, s.face_instances[smp.face_index])
    assert np.abs(smp.local_coords).max() <= 0.5 + 1e-6  # canonical parts live in the unit cube
    np.testing.assert_allclose(local_coordinates(s, smp.points, smp.face_index), smp.local_coords)
    again = sample_surface(s, 800, np.random.default_rng(5))
    np.testing.assert_array_equal(again.points, smp.points)


@pytest.mark.parametrize("call, message", [
    (lambda: generate("sofa", 0, 0), "unknown procedural family 'sofa'"),
    (lambda: generate("chair", -1, 0), "seed must be a non-negative integer"),
    (lambda: generate("chair", 0, 1.5), "index must be a non-negative integer"),
    (lambda: sample_surface(generate("mug", 0, 0), 0, np.random.default_rng()), "positive integer"),
    (lambda: sample_surface(generate("mug", 0, 0), 5, 3), "numpy.random.Generator"),
    (lambda: true_correspondence(generate("mug", 0, 0), np.zeros((1, 3)), np.zeros(1, int), generate("lamp", 0, 0)),
     "cannot match a mug"),
    (lambda: true_correspondence(generate("mug", 0, 0), np.zeros((2, 2)), np.zeros(2, int), generate("mug", 0, 1)),
     r"points must have shape \(n, 3\)"),
    (lambda: true_correspondence(generate("mug", 0, 0), np.zeros((1, 3)), np.array([10 ** 7]), generate("mug", 0, 1)),
     "face_index out of range"),
    (lambda: true_correspondence(generate("mug", 0, 0), np.zeros((1, 3)), np.zeros(1), generate("mug", 0, 1)),
     "integer array"),
])
def test_bad_inputs_raise_input_errors(call, message):
    with pytest.raises(InputError, match=message) as err:
        call()
    assert "\n" not in str(err.value)
