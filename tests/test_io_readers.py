"""Readers on the real benchmark files (counts from the data README's authoritative table)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from genanalysis.io import bsrc, coseg, keypointnet, psb, shapenetpart
from genanalysis.io import shapenetpart_parts as parts
from genanalysis.io.mesh import read_mesh
from genanalysis.io.pointcloud import read_pcd

SNP = "shapenetpart/shapenetcore_partanno_segmentation_benchmark_v0"
SNP_N = "shapenetpart/shapenetcore_partanno_segmentation_benchmark_v0_normal"

# README 1a table: category -> (synset, model, points, labels, split)
SNP_TABLE = {
    "Airplane": ("02691156", "1021a0914a7207aff927ed529ad90a11", 2488, {1, 2, 3, 4}, "train"),
    "Bag": ("02773838", "10a885f5971d9d4ce858db1dc3499392", 2712, {1, 2}, "train"),
    "Cap": ("02954340", "13295f09e0e9e5d4a6e67635b9d1cee5", 2621, {1, 2}, "train"),
    "Car": ("02958343", "10247b51a42b41603ffe0e5069bf1eb5", 2802, {1, 2, 3, 4}, "train"),
    "Chair": ("03001627", "1015e71a0d21b127de03ab2a27ba7531", 2750, {1, 2, 3}, "train"),
    "Earphone": ("03261776", "1757fe64e76a9630fc176230c2f2d294", 2724, {1, 2, 3}, "test"),
    "Guitar": ("03467517", "10158b6f14c2700871e863c034067817", 2365, {1, 2, 3}, "train"),
    "Knife": ("03624134", "102982a2159226c2cc34b900bb2492e", 2209, {1, 2}, "train"),
    "Lamp": ("03636649", "101d0e7dbd07d8247dfd6bf7196ba84d", 2473, {1, 2, 4}, "train"),
    "Laptop": ("03642806", "10f18b49ae496b0109eaabd919821b8", 2718, {1, 2}, "train"),
    "Motorbike": ("03790512", "103e3c517cd759657395d58407f193ba", 2834, {1, 2, 3, 4, 5, 6}, "train"),
    "Mug": ("03797390", "10c2b3eac377b9084b3c42e318f3affc", 2735, {1, 2}, "train"),
    "Pistol": ("03948459", "10640377f4eb9ecdadceecd3bc8bde14", 2517, {1, 2, 3}, "train"),
    "Rocket": ("04099429", "15474cf9caa757a528eba1f0b7744e9", 2317, {1, 2, 3}, "test"),
    "Skateboard": ("04225987", "10b81426bea7f98b5e38a8a610bb08f5", 2617, {1, 2, 3}, "train"),
    "Table": ("04379243", "1011e1c9812b84d2a9ed7bb5b55809f8", 2786, {1, 2, 3}, "test"),
}


# ------------------------------------------------------------------ ShapeNetPart
def test_shapenetpart_v0_every_shape(data_root):
    root = data_root / SNP
    cats = shapenetpart.read_categories(root / "synsetoffset2category.txt")
    assert len(cats) == 16 and cats["03001627"] == "Chair"
    for cat, (synset, model, n, labels, _) in SNP_TABLE.items():
        shape = shapenetpart.read_pts_seg(root / synset / "points" / f"{model}.pts",
                                          root / synset / "points_label" / f"{model}.seg", synset, cats[synset])
        assert shape.category == cat and shape.points.shape == (n, 3) and shape.points.dtype == np.float64
        assert set(np.unique(shape.labels)) == labels and shape.label_base == 1
        ref = np.loadtxt(root / synset / "points" / f"{model}.pts")
        np.testing.assert_array_equal(shape.points, ref)
        np.testing.assert_array_equal(shape.labels, np.loadtxt(root / synset / "points_label" / f"{model}.seg"))
        assert shape.label_names == {i + 1: name for i, name in enumerate(parts.PART_NAMES[cat])}
        np.testing.assert_array_equal(shape.extra["local_labels"], shape.labels - 1)
        np.testing.assert_array_equal(shape.extra["global_labels"], shape.labels - 1 + parts.OFFSETS[cat])
        assert shape.id == f"{synset}_{model}"


def test_shapenetpart_split_lists(data_root):
    splits, dups = shapenetpart.read_split_lists(data_root / SNP / "train_test_split")
    total = sum(len(json.loads((data_root / SNP / "train_test_split" / f"shuffled_{s}_file_list.json").read_text()))
                for s in ("train", "val", "test"))
    assert total == 16881
    assert len(splits) == 16846 and len(dups) == 35        # README: 35 ids in two lists
    pairs = Counter(tuple(v) for v in dups.values())
    assert pairs == {("train", "test"): 23, ("train", "val"): 9, ("val", "test"): 3}
    assert all(splits[k] == ("test" if "test" in v else "val") for k, v in dups.items())
    models = Counter(k.split("/")[1] for k in splits)
    assert sum(1 for c in models.values() if c > 1) == 2     # README: 2 model ids under two synsets
    for synset, model, *_, split in SNP_TABLE.values():
        assert splits[f"{synset}/{model}"] == split
    # the normal layout carries the same official lists
    assert shapenetpart.read_split_lists(data_root / SNP_N / "train_test_split")[0] == splits


@pytest.mark.parametrize("synset,model,n,labels,split", [
    ("04225987", "1ad8d7573dc57ebc247a956ed3779e34", 2598, {45}, "train"),
    ("04225987", "1c8d5e05c3faa05861be5ced44bc18ac", 2475, {45}, "train"),
    ("04379243", "1a00aa6b75362cc5b324368d54a7416f", 2751, {47, 48}, "test"),
    ("04379243", "1a2abbc9712e2fffc3bd24f986301745", 2794, {47, 48, 49}, "train"),
])
def test_shapenetpart_normal_layout(data_root, synset, model, n, labels, split):
    path = data_root / SNP_N / synset / f"{model}.txt"
    shape = shapenetpart.read_normal_txt(path, synset)
    assert shape.points.shape == (n, 3) and shape.normals.shape == (n, 3)
    assert set(np.unique(shape.labels)) == labels and shape.label_base == 0
    assert np.abs(np.linalg.norm(shape.normals, axis=1) - 1).max() < 1e-3
    ref = np.loadtxt(path)
    np.testing.assert_array_equal(shape.points, ref[:, :3])
    cat = parts.CATEGORY_OF_SYNSET[synset]
    np.testing.assert_array_equal(shape.extra["local_labels"], ref[:, 6].astype(int) - parts.OFFSETS[cat])
    assert shape.label_names[47 if cat == "Table" else 45] == ("desktop" if cat == "Table" else "deck")
    assert shapenetpart.read_split_lists(data_root / SNP_N / "train_test_split")[0][f"{synset}/{model}"] == split


# ------------------------------------------------------------------------- PSB
PSB_COUNTS = {"Cup": 2, "Glasses": 4, "Airplane": 3, "Chair": 2, "Table": 2, "Plier": 3, "Mech": 2,
              "Bearing": 4, "Vase": 2}


def test_psb_categories_and_all_segmentations(data_root):
    root = data_root / "psb" / "data"
    offs = sorted((root / "off").glob("*.off"))
    assert len(offs) == 24
    cats = Counter(psb.category_of(int(p.stem)) for p in offs)
    assert cats == PSB_COUNTS
    n_seg = 0
    for off in offs:
        shape = psb.read_psb(off)
        segs = shape.extra["segmentations"]
        files = sorted((root / "seg" / "Benchmark" / off.stem).glob("*.seg"))
        assert len(segs) == len(files) >= 7
        n_seg += len(segs)
        first = np.loadtxt(root / "seg" / "Benchmark" / off.stem / f"{off.stem}_0.seg", dtype=int)
        np.testing.assert_array_equal(shape.labels, first)
        for s in segs:
            assert len(s) == len(shape.faces)
            assert np.array_equal(np.unique(s), np.arange(s.max() + 1))     # contiguous 0..s-1
        assert shape.category == psb.category_of(int(off.stem)) and shape.label_base == 0
    assert n_seg == 260


def test_psb_category_ranges():
    assert psb.category_of(1) == "Human" and psb.category_of(20) == "Human"
    assert psb.category_of(21) == "Cup" and psb.category_of(281) == "Armadillo"
    assert psb.category_of(341) == "Bearing" and psb.category_of(400) == "Fourleg"
    assert psb.category_of(270) is None and psb.category_of(401) is None


def test_psb_mesh_order_kept(data_root):
    """Vertices and faces exactly as in the OFF text (process=False)."""
    off = data_root / "psb" / "data" / "off" / "341.off"
    lines = off.read_text().split("\n")
    nv, nf, _ = map(int, lines[1].split())
    verts = np.array([list(map(float, ln.split())) for ln in lines[2:2 + nv]])
    faces = np.array([list(map(int, ln.split()))[1:] for ln in lines[2 + nv:2 + nv + nf]])
    shape = read_mesh(off)
    np.testing.assert_array_equal(shape.points, verts)
    np.testing.assert_array_equal(shape.faces, faces)


# ----------------------------------------------------------------- KeypointNet
KP_MODEL = "88382b877be91b2a572f8e1c1caad99e"


def test_keypointnet_annotations(data_root):
    anns = keypointnet.read_annotations(data_root / "keypointnet" / "annotations" / "chair.json")
    assert len(anns) == 999
    assert sum(len(a["keypoints"]) for a in anns) == 12060
    assert {a["class_id"] for a in anns} == {"03001627"}
    per = Counter(len(a["keypoints"]) for a in anns)
    assert per[10] == 517 and per[14] == 383 and per[8] == 1
    splits = keypointnet.read_splits(data_root / "keypointnet" / "splits")
    assert Counter(splits.get(f"03001627-{a['model_id']}") for a in anns) == {"train": 699, "val": 100, "test": 200}


def test_keypointnet_pcd_keypoints_exact(data_root):
    root = data_root / "keypointnet"
    pcd = read_pcd(root / "pcds" / "03001627" / f"{KP_MODEL}.pcd")
    assert pcd.points.shape == (2048, 3) and pcd.colors.shape == (2048, 3)
    first = (root / "pcds" / "03001627" / f"{KP_MODEL}.pcd").read_text().splitlines()[10].split()
    packed = int(first[3])
    assert tuple(pcd.colors[0]) == (packed >> 16 & 255, packed >> 8 & 255, packed & 255)
    shape = keypointnet.read_keypointnet(root / "annotations" / "chair.json", root, model_id=KP_MODEL)
    kp = shape.extra["keypoints"]
    assert shape.extra["geometry"] == "pcd" and len(kp["semantic_id"]) == 10
    np.testing.assert_array_equal(kp["xyz"], pcd.points[kp["point_index"]])
    # the .pcd prints 6 decimals: the annotated xyz rounded to 6 decimals is the pcd point exactly
    np.testing.assert_array_equal(np.round(kp["xyz_annotated"], 6), kp["xyz"])
    assert np.abs(kp["xyz"] - kp["xyz_annotated"]).max() <= 5e-7 + 1e-12
    assert shape.extra["symmetries"]["reflection"][0] == {"kp_indexes": [0, 1]}
    assert shape.category == "Chair" and shape.labels is None


def test_keypointnet_mesh_keypoints(data_root):
    root = data_root / "keypointnet"
    shape = keypointnet.read_keypointnet(root / "annotations" / "chair.json", root, model_id=KP_MODEL,
                                         geometry="mesh")
    assert shape.points.shape == (814, 3) and shape.faces.shape == (3304, 3) and shape.normals is not None
    kp = shape.extra["keypoints"]
    # barycentric positions on model_normalized.ply land on the annotated xyz
    assert np.abs(kp["xyz"] - kp["xyz_annotated"]).max() < 1e-5
    np.testing.assert_allclose(kp["face_uv"].sum(axis=1), 1.0, atol=1e-6)


def test_keypoints_on_mesh_analytic():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]], dtype=float)
    f = np.array([[0, 1, 2], [0, 1, 3]])
    out = keypointnet.keypoints_on_mesh(v, f, np.array([0, 1, 1]), np.array([[1, 0, 0], [0, .5, .5], [.2, .3, .5]]))
    np.testing.assert_allclose(out, [[0, 0, 0], [.5, 0, 1.5], [.3, 0, 1.5]])


# ------------------------------------------------------------------------ BSRC
def test_bsrc_objects(data_root):
    root = data_root / "bsrc" / "dataset"
    objs = sorted(root.glob("*/*/obj_pcd.ply"))
    assert Counter(p.parent.parent.name for p in objs) == {"Car": 2, "Chair": 2, "plane": 2}
    names = {"Car": ["1", "2", "3", "4b", "4r", "6b", "6r", "7"], "Chair": ["1", "2b", "2f", "3", "5b", "5r", "7b", "7r"],
             "plane": ["1", "2", "3", "4", "5rb", "5rt", "6bb", "6bt"]}
    overlap_seen = False
    for obj in objs:
        shape = bsrc.read_bsrc(obj.parent)
        assert shape.points.shape == (8192, 3) and shape.faces is None
        assert shape.extra["region_names"] == names[shape.category]
        assert shape.extra["unmatched"].tolist() == [0] * 8                 # all within 1e-3 (README: 4.9e-4)
        member = shape.extra["regions"]
        assert member.shape == (8192, 8)
        overlap_seen |= bool((member.sum(axis=1) > 1).any())
        assert np.array_equal(shape.labels == -1, ~member.any(axis=1))
        lab = shape.labels[shape.labels >= 0]
        assert member[np.flatnonzero(shape.labels >= 0), lab].all()       # the label is one of its regions
    assert overlap_seen                                                      # regions do overlap


def test_bsrc_membership_brute_force(data_root):
    obj = data_root / "bsrc" / "dataset" / "plane" / "plane1"
    points = read_mesh(obj / "obj_pcd.ply").points
    regions = [read_mesh(f).points for f in bsrc.region_files(obj)[:3]]
    member = bsrc.region_membership(points, regions)
    for r, region in enumerate(regions):
        d2 = ((region[:, None, :] - points[None, :, :]) ** 2).sum(-1)       # float64 brute force
        nn = d2.argmin(axis=1)
        ok = np.sqrt(d2[np.arange(len(region)), nn]) <= bsrc.TOLERANCE
        ref = np.zeros(len(points), bool)
        ref[nn[ok]] = True
        np.testing.assert_array_equal(member[:, r], ref)


def test_bsrc_labels_smallest_region():
    member = np.array([[1, 1, 0], [0, 1, 1], [0, 0, 0], [1, 0, 1], [0, 0, 1]], dtype=bool)
    # region sizes 2, 2, 3: ties go to the lower index, the smaller region wins
    np.testing.assert_array_equal(bsrc.labels_from_membership(member), [0, 1, -1, 0, 2])


# ----------------------------------------------------------------------- COSEG
COSEG_FACES = {("Large-Chairs", "0"): (858, 1712, {2: 756, 3: 956}),
               ("Large-Chairs", "1"): (1278, 2560, {1: 736, 2: 932, 3: 892}),
               ("Tele-aliens", "1"): (2522, 5038, {1: 1401, 2: 1188, 3: 1681, 4: 768})}


def test_coseg_original(data_root):
    root = data_root / "coseg" / "original"
    offs = sorted(root.glob("*/shapes/*.off"))
    assert Counter(p.parent.parent.name for p in offs) == {"Large-Chairs": 7, "Tele-aliens": 3}
    for off in offs:
        shape = coseg.read_coseg(off)
        assert len(shape.labels) == len(shape.faces) and shape.label_base == 1
        assert shape.category == off.parent.parent.name
        key = (shape.category, off.stem)
        if key in COSEG_FACES:
            nv, nf, counts = COSEG_FACES[key]
            assert shape.points.shape == (nv, 3) and shape.faces.shape == (nf, 3)
            assert dict(Counter(shape.labels.tolist())) == counts


def _reference_edges(faces):
    """MeshCNN's build_gemm numbering, written as the plain loop."""
    key, edges, face_edges = {}, [], []
    for face in faces.tolist():
        row = []
        for i in range(3):
            e = tuple(sorted((face[i], face[(i + 1) % 3])))
            if e not in key:
                key[e] = len(edges)
                edges.append(e)
            row.append(key[e])
        face_edges.append(row)
    return np.array(edges), np.array(face_edges)


def _obj_text(path: Path):
    v, f = [], []
    for line in path.read_text().splitlines():
        tok = line.split()
        if tok and tok[0] == "v":
            v.append([float(t) for t in tok[1:4]])
        elif tok and tok[0] == "f":
            f.append([int(t.split("/")[0]) - 1 for t in tok[1:]])
    return np.array(v), np.array(f)


def test_meshcnn_every_file_edge_count(data_root):
    root = data_root / "coseg" / "meshcnn"
    objs = sorted(root.glob("coseg_*/*/*.obj"))
    counts = Counter((p.parent.parent.name, p.parent.name) for p in objs)
    assert sum(v for (s, _), v in counts.items() if s == "coseg_aliens") == 40
    assert sum(v for (s, _), v in counts.items() if s == "coseg_chairs") == 53
    assert sum(v for (s, _), v in counts.items() if s == "coseg_vases") == 53
    for obj in objs:
        shape = coseg.read_meshcnn(obj)        # raises if the edge count differs from the .eseg lines
        eseg = obj.parent.parent / "seg" / f"{obj.stem}.eseg"
        assert len(shape.extra["edges"]) == len(eseg.read_text().split()) == len(shape.extra["edge_labels"])
        assert shape.extra["soft_edge_labels"].shape == (len(shape.extra["edges"]), 4)
        assert shape.extra["split"] == obj.parent.name


def test_meshcnn_order_matches_reference_loop(data_root):
    root = data_root / "coseg" / "meshcnn"
    for obj in sorted(root.glob("coseg_*/train/*.obj"))[::9]:
        v, f = _obj_text(obj)
        shape = read_mesh(obj)
        np.testing.assert_array_equal(shape.points, v)           # OBJ order kept
        np.testing.assert_array_equal(shape.faces, f)
        edges = coseg.meshcnn_edges(v, f)
        ref_e, ref_fe = _reference_edges(f)
        np.testing.assert_array_equal(edges.edges, ref_e)
        np.testing.assert_array_equal(edges.face_edges, ref_fe)
        assert edges.kept.all()


def test_meshcnn_edge_order_is_the_labelled_one(data_root):
    """With the derived order, a face's 3 edge labels agree almost always and every
    edge between differently labelled faces has a fractional soft label; a shuffled
    order gives neither."""
    rng = np.random.default_rng(0)
    for obj in sorted((data_root / "coseg" / "meshcnn").glob("coseg_*/test/*.obj"))[::12]:
        shape = coseg.read_meshcnn(obj)
        fe, el = shape.extra["face_edges"], shape.extra["edge_labels"]
        lab = el[fe]
        agree = np.mean((lab[:, 0] == lab[:, 1]) & (lab[:, 1] == lab[:, 2]))
        lab_s = el[rng.permutation(len(el))][fe]
        agree_s = np.mean((lab_s[:, 0] == lab_s[:, 1]) & (lab_s[:, 1] == lab_s[:, 2]))
        assert agree > 0.9 and agree > agree_s + 0.4
        boundary = np.zeros(len(el), bool)
        first = coseg.face_to_edge_labels(fe, shape.labels, len(el))
        boundary[fe[shape.labels[:, None] != first[fe]]] = True
        soft = shape.extra["soft_edge_labels"]
        assert (soft[boundary].max(axis=1) < 1).all()


def test_meshcnn_edges_drops_like_meshcnn():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 2, 0]], dtype=float)
    faces = np.array([[0, 1, 2],      # edges (0,1) (1,2) (0,2)
                      [1, 3, 2],      # (1,3) (2,3) ; (1,2) reused
                      [0, 1, 3],      # repeats directed (0,1): dropped
                      [0, 3, 4]])     # collinear, zero area: dropped
    out = coseg.meshcnn_edges(v, faces)
    np.testing.assert_array_equal(out.kept, [True, True, False, False])
    np.testing.assert_array_equal(out.edges, [[0, 1], [1, 2], [0, 2], [1, 3], [2, 3]])
    np.testing.assert_array_equal(out.face_edges, [[0, 1, 2], [3, 4, 1], [-1, -1, -1], [-1, -1, -1]])


def test_edge_face_label_conversions():
    face_edges = np.array([[0, 1, 2], [3, 4, 1], [5, 6, 7], [-1, -1, -1]])
    edge_labels = np.array([1, 2, 2, 3, 3, 4, 5, 6])
    # face 0: (1,2,2) -> 2 by majority; face 1: (3,3,2) -> 3; face 2: all differ -> first edge's 4
    np.testing.assert_array_equal(coseg.edge_to_face_labels(face_edges, edge_labels), [2, 3, 4, -1])
    face_labels = np.array([7, 8, 9, 0])
    # edge 1 is shared by faces 0 and 1: the first face wins; no face uses edge 8
    np.testing.assert_array_equal(coseg.face_to_edge_labels(face_edges, face_labels, 9),
                                  [7, 7, 7, 8, 8, 9, 9, 9, -1])
    # face -> edge -> face is the identity when faces never share a label boundary edge
    fl = np.array([5, 5, 6, 0])
    back = coseg.edge_to_face_labels(face_edges, coseg.face_to_edge_labels(face_edges, fl, 8))
    np.testing.assert_array_equal(back[:3], fl[:3])


# ------------------------------------------------------------------ ShapeNetPart parts
def test_part_tables_follow_pointnet2_convention():
    assert parts.NUM_PARTS == 50 and len(parts.PART_NAMES) == 16
    expected = {"Airplane": 0, "Bag": 4, "Cap": 6, "Car": 8, "Chair": 12, "Earphone": 16, "Guitar": 19,
                "Knife": 22, "Lamp": 24, "Laptop": 28, "Motorbike": 30, "Mug": 36, "Pistol": 38, "Rocket": 41,
                "Skateboard": 44, "Table": 47}
    assert parts.OFFSETS == expected
    assert parts.PART_NAMES["Chair"] == ["back", "seat", "leg", "arm"]
    assert parts.PART_NAMES["Airplane"] == ["body", "wing", "tail", "engine"]
    assert parts.PART_NAMES["Mug"] == ["handle", "body"]
    assert parts.PART_NAMES["Table"] == ["desktop", "leg", "support"]
    for g in range(50):
        cat = parts.category_of_global(g)
        assert parts.local_to_global(cat, parts.global_to_local(cat, g)) == g
    np.testing.assert_array_equal(parts.global_to_local("Table", np.array([47, 49])), [0, 2])
    with pytest.raises(ValueError):
        parts.global_to_local("Table", 46)
    with pytest.raises(ValueError):
        parts.category_of_global(50)
    with pytest.raises(KeyError):
        parts.global_part_ids("Sofa")
    assert set(parts.SYNSETS) == set(parts.PART_NAMES)
