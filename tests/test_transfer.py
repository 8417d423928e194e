"""transfer-labels / transfer-keypoints / transfer-attribute and the transfer protocols on tiny workspaces."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from genanalysis.cli import main
from genanalysis.errors import ConfigError, InputError, WorkspaceError
from genanalysis.evaluation.stage import evaluate_stage
from genanalysis.segmentation.stage import read_input_shape
from genanalysis.transfer.carry import carry_keypoints, carry_labels, carry_values, uncovered, values_at_samples
from genanalysis.transfer.stage import transfer_attribute, transfer_keypoints, transfer_labels
from genanalysis.workspace import Workspace
from test_stages import _cfg, ws  # noqa: F401  (the 3-chair procedural workspace fixture)


def _tcfg():
    cfg = _cfg()
    cfg.match.max_residual = 1.0  # a 30-step generator: accept rough projections
    return cfg


def _copy(ws: Workspace, tmp_path) -> Workspace:
    dst = tmp_path / "copy"
    shutil.copytree(ws.root, dst)
    return Workspace(dst)


def _one_line_error(capsys, *needles):
    lines = [l for l in capsys.readouterr().err.replace("\r", "\n").splitlines() if "error" in l]
    assert len(lines) == 1 and lines[0].startswith("genanalysis: error: "), lines  # progress bars aside
    err = lines[0]
    for n in needles:
        assert str(n) in err, (n, err)


# ------------------------------------------------------------------ pure functions
def test_carry_labels_identity_and_weights():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (300, 3))
    labels = (pts[:, 0] > 0).astype(np.int64) + 2 * (pts[:, 1] > 0)
    np.testing.assert_array_equal(carry_labels(pts, labels, pts, k=1), labels)
    # far from the boundaries a 10-NN vote keeps the label
    inner = np.all(np.abs(pts[:, :2]) > 0.4, axis=1)
    np.testing.assert_array_equal(carry_labels(pts, labels, pts, np.ones(300))[inner], labels[inner])
    # samples of weight 0 and unlabelled samples (-1) do not vote
    w = np.where(labels == 0, 0.0, 1.0)
    assert 0 not in carry_labels(pts, labels, pts, w)
    assert -1 not in carry_labels(pts, np.where(labels == 1, -1, labels), pts)
    with pytest.raises(InputError, match="nothing votes"):
        carry_labels(pts, labels, pts, np.zeros(300))


def test_uncovered_counts_sample_spacings():
    h = 0.1
    grid = np.stack(np.meshgrid(np.arange(6) * h, np.arange(6) * h, [0.0]), -1).reshape(-1, 3)  # spacing h
    points = np.array([[0.25, 0.25, 1.5 * h], [0.25, 0.25, 2.5 * h], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(uncovered(points, grid, 2.0), [False, True, False])
    np.testing.assert_array_equal(uncovered(points, grid, 1.0), [True, True, False])
    with pytest.raises(InputError, match="at least 2 samples"):
        uncovered(points, grid[:1])


def test_carry_values_constant_and_linear():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, (2000, 3))
    q = rng.uniform(-0.5, 0.5, (50, 3))
    const = np.tile([0.2, 0.4, 0.6], (2000, 1))
    np.testing.assert_allclose(carry_values(pts, const, q, rng.uniform(0.1, 1, 2000)), const[:50], atol=1e-12)
    # a linear field is reproduced up to the neighbourhood's spread (brute-force check of the weights)
    f = pts @ np.array([1.0, -2.0, 0.5])
    out = carry_values(pts, f, q, k=10, tau=3.0)
    d = np.linalg.norm(q[:, None] - pts[None], axis=-1)
    idx = np.argsort(d, axis=1)[:, :10]
    dd = np.take_along_axis(d, idx, 1)
    ww = np.exp(-3 * dd)
    ww /= ww.sum(1, keepdims=True)
    np.testing.assert_allclose(out, (ww * f[idx]).sum(1), rtol=1e-10, atol=1e-12)


def test_carry_keypoints_follow_a_translation():
    rng = np.random.default_rng(2)
    samples = rng.uniform(-1, 1, (400, 3))
    shift = np.array([0.3, -0.1, 0.2])
    kp = samples[[3, 10, 50]]
    out = carry_keypoints(kp, samples, samples + shift, np.ones(400))
    np.testing.assert_allclose(out.points, kp + shift, atol=1e-9)
    np.testing.assert_allclose(out.confidence, 1.0)
    # confidence is the weight of the carried samples
    w = np.full(400, 0.25)
    assert np.allclose(carry_keypoints(kp, samples, samples + shift, w).confidence, 0.25)


def test_values_at_samples_on_faces_and_points():
    import trimesh

    box = trimesh.creation.box((1.0, 1.0, 1.0))
    values = np.arange(len(box.faces))
    centroids = box.triangles_center
    np.testing.assert_array_equal(values_at_samples(box.vertices, box.faces, values, centroids, "faces"), values)
    vals = np.arange(8) * 10
    np.testing.assert_array_equal(values_at_samples(box.vertices, None, vals, box.vertices * 1.01, "points"), vals)
    with pytest.raises(InputError, match="faces"):
        values_at_samples(box.vertices, box.faces, values[:-1], centroids, "faces")


# ------------------------------------------------------------------ transfer-labels
def _exported(ws: Workspace, tmp_path):
    out = tmp_path / "labels"
    assert main(["export-labels", "--workspace", str(ws.root), "--out", str(out)]) == 0
    return out


def test_transfer_labels_command(ws, tmp_path):
    ids = [r["id"] for r in ws.read_shapes()]
    cws = _copy(ws, tmp_path)
    cws.write_config(_tcfg())
    labels = _exported(cws, tmp_path)
    assert main(["transfer-labels", "--workspace", str(cws.root), "--source", ids[0], "--labels", str(labels)]) == 0
    records = {r["id"]: r for r in cws.read_shapes()}
    for t in ids[1:]:
        out = np.array(cws.transfer_labels(t).read_text().split(), dtype=np.int64)
        assert out.shape == (records[t]["num_faces"],)  # one per input face, input order
        assert set(out.tolist()) <= set(np.loadtxt(labels / f"{ids[0]}.txt", dtype=np.int64).tolist())
    assert not cws.transfer_labels(ids[0]).exists()  # sources are not targets
    # two sources pool their votes
    report = transfer_labels(cws, _tcfg(), f"{ids[0]},{ids[1]}", labels)
    assert report.done == [ids[2]] and report["sources"] == ids[:2]


def test_transfer_labels_to_itself_gives_the_source_labels(ws, tmp_path):
    ids = [r["id"] for r in ws.read_shapes()]
    cws = _copy(ws, tmp_path)
    labels = tmp_path / "labels"  # the chair's exact part labels, one per face
    labels.mkdir()
    truth = read_input_shape(cws.read_shapes()[0]).labels
    (labels / f"{ids[0]}.txt").write_text("".join(f"{v}\n" for v in truth))
    cfg = _tcfg()
    cfg.transfer.k = 1
    cfg.transfer.frame_fallback = 0.0  # the carried samples decide everywhere
    transfer_labels(cws, cfg, ids[0], labels, targets=[ids[0]])
    got = np.array(cws.transfer_labels(ids[0]).read_text().split(), dtype=np.int64)
    want = np.loadtxt(labels / f"{ids[0]}.txt", dtype=np.int64)
    # with k = 1 the identity gives exactly faces -> samples (closest face) -> faces (nearest sample)
    from genanalysis.analysis.stage import read_analysis
    from genanalysis.segmentation.stage import input_labels
    from genanalysis.transfer.stage import element_points, source_sample_labels

    shape = read_input_shape(cws.read_shapes()[0])
    samples = read_analysis(cws, ids[0])["points"]
    np.testing.assert_array_equal(got, input_labels(shape, samples, source_sample_labels(cws, ids[0], shape, want)))
    assert np.mean(got == want) > 0.8  # 200 samples: a band of faces at each part boundary changes
    # with the fallback, the faces the samples do not reach take the frame vote: the chair's own labels
    cfg.transfer.frame_fallback = 1.0
    transfer_labels(cws, cfg, ids[0], labels, targets=[ids[0]])
    mixed = np.array(cws.transfer_labels(ids[0]).read_text().split(), dtype=np.int64)
    far = uncovered(element_points(shape), samples, 1.0)
    assert 0 < far.mean() < 1
    np.testing.assert_array_equal(mixed[far], want[far])
    np.testing.assert_array_equal(mixed[~far], got[~far])
    cfg.transfer.frame_fallback = 2.0
    cfg.transfer.k = 10
    transfer_labels(cws, cfg, ids[0], labels, targets=[ids[0]])
    got = np.array(cws.transfer_labels(ids[0]).read_text().split(), dtype=np.int64)
    assert np.mean(got == want) > 0.8


def test_transfer_labels_bad_input(ws, tmp_path, capsys):
    ids = [r["id"] for r in ws.read_shapes()]
    cws = _copy(ws, tmp_path)
    labels = _exported(cws, tmp_path)
    capsys.readouterr()
    base = ["transfer-labels", "--workspace", str(cws.root), "--labels", str(labels), "--preset", "tiny"]
    assert main(base + ["--source", "nope"]) == 2
    _one_line_error(capsys, cws.shapes_json, "nope")
    bad = labels / f"{ids[0]}.txt"
    bad.write_text("0\n1\n2\n")
    assert main(base + ["--source", ids[0]]) == 2
    _one_line_error(capsys, bad, "3 labels")
    bad.write_text("a b c\n")
    assert main(base + ["--source", ids[0]]) == 2
    _one_line_error(capsys, bad, "integers")
    assert main(base + ["--source", f"{ids[1]},{ids[0]}"]) == 2  # the second source's file is checked too
    _one_line_error(capsys, bad)
    assert not cws.transfer_dir.exists()  # nothing half-written
    # missing matches, not to be run: every target fails, the message names the match file
    labels2 = _exported(cws, tmp_path / "second")
    for f in cws.matches_dir.glob(f"{ids[1]}__*.npz"):
        f.unlink()
    capsys.readouterr()
    assert main(base[:3] + ["--labels", str(labels2), "--preset", "tiny", "--source", ids[1], "--no-match"]) == 2
    _one_line_error(capsys, cws.match(ids[1], ids[0]))
    assert not cws.transfer_dir.exists()


def test_missing_matches_are_run(ws, tmp_path):
    ids = [r["id"] for r in ws.read_shapes()]
    cws = _copy(ws, tmp_path)
    labels = _exported(cws, tmp_path)
    cws.match(ids[0], ids[1]).unlink()
    report = transfer_labels(cws, _tcfg(), ids[0], labels, targets=[ids[1]])
    assert report.done == [ids[1]] and cws.match(ids[0], ids[1]).exists()


def test_out_of_date_matches_are_redone_keeping_their_purpose(ws, tmp_path):
    """A match made from another decoder, analysis or setting is not read as if it were current."""
    from genanalysis.matching.stage import match_purpose, match_stale
    from genanalysis.transfer.stage import ensure_matches

    ids = [r["id"] for r in ws.read_shapes()]
    cws = _copy(ws, tmp_path)
    cfg = _tcfg()
    pair = (ids[0], ids[1])
    assert ensure_matches(cws, cfg, [pair]) == {}  # made current once (the fixture's max_residual differs)
    before = cws.match(*pair).read_bytes()
    assert ensure_matches(cws, cfg, [pair]) == {} and cws.match(*pair).read_bytes() == before  # current: kept
    changed = _tcfg()
    changed.match.projection_tol = cfg.match.projection_tol / 2  # changes what a match is made from
    assert match_stale(cws, changed, *pair)
    offline = _tcfg()
    offline.match.projection_tol = changed.match.projection_tol
    offline.transfer.run_missing = False
    failed = ensure_matches(cws, offline, [pair])
    assert "out of date" in failed[pair] and str(cws.match(*pair)) in failed[pair]
    assert ensure_matches(cws, changed, [pair]) == {} and not match_stale(cws, changed, *pair)
    assert match_purpose(cws.match(*pair)) == "match"  # a Stage III pair stays one


# ------------------------------------------------------------------ keypoints and attributes
def test_transfer_keypoints_command(ws, tmp_path, capsys):
    ids = [r["id"] for r in ws.read_shapes()]
    cws = _copy(ws, tmp_path)
    cws.write_config(_tcfg())
    src = read_input_shape(cws.read_shapes()[0])
    rec = cws.read_shapes()[0]
    raw = src.points / rec["scale"] + np.asarray(rec["center"])  # input frame
    picks = [int(np.argmax(raw[:, 1])), int(np.argmin(raw[:, 1])), int(np.argmax(raw[:, 0]))]
    kp_file = tmp_path / "kp.json"
    kp_file.write_text(json.dumps({"keypoints": [{"name": f"k{j}", "xyz": raw[i].tolist()}
                                                 for j, i in enumerate(picks)]}))
    assert main(["transfer-keypoints", "--workspace", str(cws.root), "--source", ids[0],
                 "--keypoints", str(kp_file)]) == 0
    records = {r["id"]: r for r in cws.read_shapes()}
    for t in ids[1:]:
        out = json.loads(cws.transfer_keypoints(t).read_text())
        assert out["source"] == ids[0] and [k["name"] for k in out["keypoints"]] == ["k0", "k1", "k2"]
        tgt = read_input_shape(records[t])
        for k in out["keypoints"]:
            assert 0 <= k["nearest"] < len(tgt.points) and 0 <= k["confidence"] <= 1
            xyz_norm = (np.asarray(k["xyz"]) - np.asarray(records[t]["center"])) * records[t]["scale"]
            d = np.linalg.norm(tgt.points - xyz_norm, axis=1)
            assert k["nearest"] == int(np.argmin(d))
    # the top keypoint stays above the bottom one on every target (chairs keep their orientation)
    out = json.loads(cws.transfer_keypoints(ids[1]).read_text())["keypoints"]
    assert out[0]["xyz"][1] > out[1]["xyz"][1]
    # to itself (identity correspondence): the keypoints come back exactly; KeypointNet's annotation format
    ann = tmp_path / "ann.json"
    ann.write_text(json.dumps([{"class_id": "x", "model_id": ids[0], "keypoints": [
        {"xyz": raw[i].tolist(), "semantic_id": j, "pcd_info": {"point_index": i}} for j, i in enumerate(picks)]}]))
    transfer_keypoints(cws, _tcfg(), ids[0], ann, targets=[ids[0]])
    back = json.loads(cws.transfer_keypoints(ids[0]).read_text())["keypoints"]
    diag = np.linalg.norm(raw.max(0) - raw.min(0))
    assert [k["name"] for k in back] == ["semantic_0", "semantic_1", "semantic_2"]
    np.testing.assert_allclose([k["xyz"] for k in back], raw[picks], atol=1e-9 * diag)
    assert [k["nearest"] for k in back] == picks and all(k["confidence"] == pytest.approx(1.0) for k in back)
    # bad files
    kp_file.write_text("{not json")
    assert main(["transfer-keypoints", "--workspace", str(cws.root), "--source", ids[0],
                 "--keypoints", str(kp_file)]) == 2
    _one_line_error(capsys, kp_file, "invalid JSON")
    kp_file.write_text(json.dumps({"keypoints": [{"name": "a", "xyz": [1, 2]}]}))
    with pytest.raises(InputError, match="3 finite numbers"):
        transfer_keypoints(cws, _tcfg(), ids[0], kp_file)
    with pytest.raises(InputError, match="no annotation entry"):
        transfer_keypoints(cws, _tcfg(), ids[1], ann)


def test_transfer_attribute_command(ws, tmp_path, capsys):
    ids = [r["id"] for r in ws.read_shapes()]
    cws = _copy(ws, tmp_path)
    cws.write_config(_tcfg())
    records = {r["id"]: r for r in cws.read_shapes()}
    src = read_input_shape(records[ids[0]])
    n = len(src.points)
    colours = np.tile(np.array([[10, 200, 30]], np.uint8), (n, 1))
    colours[src.points[:, 1] > np.median(src.points[:, 1])] = [250, 0, 0]
    f = tmp_path / "colour.npy"
    np.save(f, colours)
    assert main(["transfer-attribute", "--workspace", str(cws.root), "--source", ids[0], "--values", str(f)]) == 0
    for t in ids[1:]:
        out = np.load(cws.transfer_attribute("colour", t))
        tgt = read_input_shape(records[t])
        assert out.shape == (len(tgt.points), 3) and out.dtype == np.uint8
        assert np.all(out <= 250) and np.all(out[:, 2] <= 30)
    # a constant comes back exactly; per-face values onto the target's faces
    np.save(tmp_path / "const.npy", np.full(n, 0.75))
    transfer_attribute(cws, _tcfg(), ids[0], tmp_path / "const.npy", on="vertices")
    np.testing.assert_allclose(np.load(cws.transfer_attribute("const", ids[1])), 0.75)
    np.save(tmp_path / "face.npy", np.arange(len(src.faces), dtype=np.float32))
    rep = transfer_attribute(cws, _tcfg(), ids[0], tmp_path / "face.npy", on="faces")
    assert rep["on"] == "faces"
    assert np.load(cws.transfer_attribute("face", ids[2])).shape == (records[ids[2]]["num_faces"],)
    # wrong row count names the file; nothing is written for it
    np.save(tmp_path / "short.npy", np.zeros(n - 1))
    assert main(["transfer-attribute", "--workspace", str(cws.root), "--source", ids[0],
                 "--values", str(tmp_path / "short.npy")]) == 2
    _one_line_error(capsys, tmp_path / "short.npy", f"{n - 1} rows")
    assert not (cws.transfer_dir / "attributes" / "short").exists()


# ------------------------------------------------------------------ protocols
def test_label_transfer_protocol(ws, tmp_path, capsys):
    cws = _copy(ws, tmp_path)
    cws.write_config(_tcfg())
    entry = evaluate_stage(cws, _tcfg(), protocol="label-transfer-pdc")
    (cat, res), = entry["per_category"].items()
    assert 0 <= entry["mean"] <= 1 and 0 <= entry["baseline"] <= 1
    assert len(res["sources"]) == 2 and len(res["targets"]) == 1  # 3 shapes: at most n - 1 sources
    assert set(entry["per_shape"]) == set(res["targets"])
    assert "label-transfer-pdc" in json.loads(cws.metrics_json.read_text())
    cfg = _tcfg()
    cfg.transfer.sources = cws.read_shapes()[0]["id"]
    again = evaluate_stage(cws, cfg, protocol="label-transfer-pdc")
    assert again["per_category"][cat]["sources"] == [cfg.transfer.sources]
    assert len(again["per_shape"]) == 2
    capsys.readouterr()
    assert main(["evaluate", "--workspace", str(cws.root), "--protocol", "label-transfer-pdc"]) == 0
    out = capsys.readouterr().out
    assert "mIoU" in out and "frame-nn" in out and "tiny" in out


def test_pck_protocol(ws, tmp_path, capsys):
    cws = _copy(ws, tmp_path)
    cws.write_config(_tcfg())
    anns = []
    for rec in cws.read_shapes():
        shape = read_input_shape(rec)
        raw = shape.points / rec["scale"] + np.asarray(rec["center"])
        picks = [int(np.argmax(raw[:, 1])), int(np.argmin(raw[:, 1])), int(np.argmax(raw[:, 0]))]
        anns.append({"class_id": "c", "model_id": rec["id"], "keypoints": [
            {"xyz": raw[i].tolist(), "semantic_id": j, "pcd_info": {"point_index": i}} for j, i in enumerate(picks)]})
    gt = tmp_path / "chair.json"
    gt.write_text(json.dumps(anns))
    entry = evaluate_stage(cws, _tcfg(), protocol="pck-keypointnet", gt=gt)
    assert 0 <= entry["pck_01"] <= entry["pck_02"] <= 1 and len(entry["curve"]) == 11
    assert np.all(np.diff(entry["curve"]) >= 0) and entry["semantic_ids"] == [0, 1, 2]
    assert len(entry["sources"]) == 2 and len(entry["per_shape"]) == 1
    with pytest.raises(ConfigError, match="--gt"):
        evaluate_stage(cws, _tcfg(), protocol="pck-keypointnet")
    gt.write_text("[]")
    with pytest.raises(WorkspaceError, match="annotations"):
        evaluate_stage(cws, _tcfg(), protocol="pck-keypointnet", gt=gt)


@pytest.fixture(scope="module")
def bsrc_ws(tmp_path_factory, data_root):
    """2 BSRC chairs and 2 cars (symlinked subset), tiny generator, analysed and matched."""
    from genanalysis.analysis.stage import analyze_stage
    from genanalysis.matching.stage import match_stage
    from genanalysis.model.fit import fit_stage
    from genanalysis.model.reconstruct import reconstruct_stage
    from genanalysis.model.train import train_stage
    from genanalysis.sdf.prepare import prepare_stage

    base = tmp_path_factory.mktemp("bsrc")
    for cat, names in (("Chair", ("chair1", "chair2")), ("Car", ("car1", "car2"))):
        (base / "data" / cat).mkdir(parents=True)
        for name in names:
            (base / "data" / cat / name).symlink_to(data_root / "bsrc" / "dataset" / cat / name)
    cfg = _tcfg()
    cfg.analysis.max_components = 20
    root = base / "ws"
    prepare_stage(str(base / "data"), root, cfg, progress=False)
    for stage in (train_stage, fit_stage, reconstruct_stage, analyze_stage, match_stage):
        stage(root, cfg)
    return Workspace(root), cfg


def test_region_transfer_protocol(bsrc_ws, capsys):
    ws, cfg = bsrc_ws
    entry = evaluate_stage(ws, cfg, protocol="region-transfer-bsrc")
    assert set(entry["per_category"]) == {"Chair", "Car"}
    for res in entry["per_category"].values():
        assert 0 <= res["miou"] <= 1 and 0 <= res["baseline"] <= 1 and len(res["region_iou"]) == 8
    assert set(entry["per_pair"]) == {"chair1:chair2", "chair2:chair1", "car1:car2", "car2:car1"}
    assert entry["mean"] == pytest.approx(np.mean([r["miou"] for r in entry["per_category"].values()]))
    assert "region-transfer-bsrc" in json.loads(ws.metrics_json.read_text())
    # region labels of a source onto a point-cloud target: one label per input point
    labels = ws.root.parent / "bsrc_labels"
    labels.mkdir(exist_ok=True)
    rec = {r["id"]: r for r in ws.read_shapes()}
    src = read_input_shape(rec["chair1"])
    (labels / "chair1.txt").write_text("".join(f"{v}\n" for v in src.labels))
    report = transfer_labels(ws, cfg, "chair1", labels, targets=["chair2"])
    out = np.array(ws.transfer_labels("chair2").read_text().split(), dtype=np.int64)
    assert report.done == ["chair2"] and out.shape == (8192,) and out.min() >= 0
    # per-face values of a point cloud are refused, naming the file
    np.save(ws.root.parent / "f.npy", np.zeros(8192))
    with pytest.raises(InputError, match="point cloud") as info:
        transfer_attribute(ws, cfg, "chair1", ws.root.parent / "f.npy", on="faces")
    assert str(ws.root.parent / "f.npy") in str(info.value)


def test_read_keypoint_file_on_keypointnet_annotations(data_root):
    from genanalysis.transfer.stage import read_keypoint_file

    path = data_root / "keypointnet" / "annotations" / "chair.json"
    model = "88382b877be91b2a572f8e1c1caad99e"
    kps = read_keypoint_file(path, f"03001627_{model}", {"key": model})
    raw = next(e for e in json.loads(path.read_text()) if e["model_id"] == model)
    assert len(kps) == len(raw["keypoints"]) == 10
    assert [k["semantic_id"] for k in kps] == [k["semantic_id"] for k in raw["keypoints"]]
    np.testing.assert_array_equal(np.stack([k["xyz"] for k in kps]), [k["xyz"] for k in raw["keypoints"]])
    with pytest.raises(InputError, match="no annotation entry") as info:
        read_keypoint_file(path, "not_a_model")
    assert str(path) in str(info.value)


def test_transfer_commands_on_a_fresh_coseg_workspace(data_root, tmp_path):
    """COSEG (MeshCNN copy, per-edge labels): Stages I-III by the CLI, then the three transfer commands."""
    from genanalysis.io import load, scan

    src = data_root / "coseg" / "meshcnn" / "coseg_chairs"
    data = tmp_path / "coseg_chairs"
    meshes = sorted((src / "train").glob("*.obj"))[:3]
    for m in meshes:
        (data / "train").mkdir(parents=True, exist_ok=True)
        (data / "train" / m.name).symlink_to(m)
    for folder in ("seg", "sseg"):
        (data / folder).symlink_to(src / folder)
    root = tmp_path / "ws"
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"preset": "tiny", "match": {"max_residual": 1.0}, "analysis": {"max_components": 20}}))
    assert main(["prepare", str(data), "--workspace", str(root), "--config", str(cfg)]) == 0
    for cmd in ("train", "fit", "reconstruct", "analyze", "match"):
        assert main([cmd, "--workspace", str(root)]) == 0, cmd
    ws = Workspace(root)
    records = {r["id"]: r for r in ws.read_shapes()}
    ids = sorted(records)
    entries = {e.id: e for e in scan(data).entries}
    # the source's ground truth, per face (the reader converts MeshCNN's edge labels)
    labels = tmp_path / "labels"
    labels.mkdir()
    truth = np.asarray(load(entries[ids[0]]).labels, np.int64)
    (labels / f"{ids[0]}.txt").write_text("".join(f"{v}\n" for v in truth))
    assert main(["transfer-labels", "--workspace", str(root), "--source", ids[0], "--labels", str(labels)]) == 0
    for t in ids[1:]:
        out = np.array(ws.transfer_labels(t).read_text().split(), dtype=np.int64)
        assert out.shape == (records[t]["num_faces"],)
        assert set(out.tolist()) <= set(truth[truth >= 0].tolist())
    # keypoints at the source's highest and lowest vertices; a per-vertex attribute
    rec = records[ids[0]]
    raw = read_input_shape(rec).points / rec["scale"] + np.asarray(rec["center"])
    kp = tmp_path / "kp.json"
    kp.write_text(json.dumps({"keypoints": [{"name": "top", "xyz": raw[np.argmax(raw[:, 1])].tolist()},
                                            {"name": "bottom", "xyz": raw[np.argmin(raw[:, 1])].tolist()}]}))
    assert main(["transfer-keypoints", "--workspace", str(root), "--source", ids[0], "--keypoints", str(kp)]) == 0
    height = tmp_path / "height.npy"
    np.save(height, raw[:, 1])
    assert main(["transfer-attribute", "--workspace", str(root), "--source", ids[0], "--values", str(height)]) == 0
    for t in ids[1:]:
        out = json.loads(ws.transfer_keypoints(t).read_text())["keypoints"]
        assert [k["name"] for k in out] == ["top", "bottom"] and out[0]["xyz"][1] > out[1]["xyz"][1]
        vals = np.load(ws.transfer_attribute("height", t))
        assert vals.shape == (len(read_input_shape(records[t]).points),)
        assert raw[:, 1].min() - 1e-9 <= vals.min() and vals.max() <= raw[:, 1].max() + 1e-9
