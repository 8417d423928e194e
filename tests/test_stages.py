"""Stages II-IV on a workspace: analyze, match, segment, export-labels, procedural-gt / coseg protocols."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch
import igl
import trimesh
from scipy.spatial import cKDTree

from genanalysis.analysis.stage import analyze_stage, read_analysis
from genanalysis.model.checkpoint import load_stage_model
from genanalysis.cli import main
from genanalysis.config import Config, MatchConfig, apply_overrides, preset
from genanalysis.errors import ConfigError, WorkspaceError
from genanalysis.evaluation.procedural import true_matches
from genanalysis.evaluation.stage import evaluate_stage
from genanalysis.matching.stage import latent_neighbour_pairs, match_purpose, match_stage, parse_pairs, read_match
from genanalysis.model.fit import fit_stage
from genanalysis.model.reconstruct import reconstruct_stage
from genanalysis.model.train import train_stage
from genanalysis.procedural.folder import read_procedural
from genanalysis.sdf.prepare import prepare_stage
from genanalysis.segmentation.stage import segment_stage
from genanalysis.model.data import load_samples
from genanalysis.model.reconstruct import read_latent
from genanalysis.workspace import Workspace, is_readable


def _cfg():
    cfg = preset("tiny")
    cfg.train.steps = 30
    cfg.train.checkpoint_every = 30
    return cfg


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """A tiny workspace of 3 procedural chairs, trained and reconstructed, with Stages II-IV run."""
    root = tmp_path_factory.mktemp("stages") / "ws"
    cfg = _cfg()
    prepare_stage("builtin:chair:3", root, cfg)
    train_stage(root, cfg)
    fit_stage(root, cfg)
    reconstruct_stage(root, cfg)
    analyze_stage(root, cfg)
    match_stage(root, cfg)
    segment_stage(root, cfg)
    return Workspace(root)


def _copy(ws: Workspace, tmp_path) -> Workspace:
    dst = tmp_path / "copy"
    shutil.copytree(ws.root, dst)
    # records point at the builtin folder inside the original workspace; that is fine (read-only)
    return Workspace(dst)


# ------------------------------------------------------------------ pure helpers
def test_latent_neighbour_pairs_match_brute_force():
    rng = np.random.default_rng(0)
    codes = rng.normal(size=(7, 4))
    ids = [f"s{i}" for i in range(7)]
    d = np.linalg.norm(codes[:, None] - codes[None], axis=-1)
    for k in (1, 2, 6, 10):
        pairs = set(latent_neighbour_pairs(ids, codes, k, connect=False))
        expect = set()
        for a in range(7):
            for b in np.argsort(d[a])[1:min(k, 6) + 1]:
                expect |= {(ids[a], ids[b]), (ids[b], ids[a])}
        assert pairs == expect
        assert expect <= set(latent_neighbour_pairs(ids, codes, k))
    assert latent_neighbour_pairs(["a"], codes[:1], 3) == []


def test_latent_pairs_connect_two_far_clusters():
    # two tight clusters far apart: nearest neighbours stay inside each, the spanning tree adds one bridge
    codes = np.array([[0.0, 0], [0.1, 0], [0.0, 0.1], [10.0, 0], [10.1, 0], [10.0, 0.1]])
    ids = list("abcdef")
    plain = set(latent_neighbour_pairs(ids, codes, 2, connect=False))
    assert not any((a in "abc") != (b in "abc") for a, b in plain)
    joined = set(latent_neighbour_pairs(ids, codes, 2))
    bridges = {(a, b) for a, b in joined - plain}
    assert len(bridges) == 2 and all((a in "abc") != (b in "abc") for a, b in bridges)
    # the bridge is the closest cross pair: (b, d) at distance 9.9
    assert bridges == {("b", "d"), ("d", "b")}


def test_parse_pairs_and_bad_items():
    assert parse_pairs("a:b,c:d") == [("a", "b"), ("c", "d")]
    for bad in ("a", "a:a", "a:b:c", ":b"):
        with pytest.raises(WorkspaceError, match="source:target"):
            parse_pairs(bad)


def test_config_overrides():
    cfg = apply_overrides(preset("tiny"), ["segment.tangent_cue=false", "analysis.num_points=50",
                                           "regularizer.enabled=false", "tto.weighting=false",
                                           "segment.num_parts=null"])
    assert cfg.segment.tangent_cue is False and cfg.analysis.num_points == 50
    assert cfg.regularizer.enabled is False and cfg.tto.weighting is False and cfg.segment.num_parts is None
    assert cfg.preset == "tiny" and cfg.train.steps == preset("tiny").train.steps
    with pytest.raises(ConfigError, match="unknown key"):
        apply_overrides(preset("tiny"), ["segment.nope=1"])
    with pytest.raises(ConfigError, match="key=value"):
        apply_overrides(preset("tiny"), ["segment.tangent_cue"])
    with pytest.raises(ConfigError, match="true or false"):
        apply_overrides(preset("tiny"), ["segment.tangent_cue=3"])


# ------------------------------------------------------------------- Stage II
def test_analysis_outputs(ws):
    cfg = _cfg()
    model = load_stage_model(ws, cfg)
    ids = [r["id"] for r in ws.read_shapes()]
    for shape_id in ids:
        a = read_analysis(ws, shape_id)
        n = cfg.analysis.num_points
        assert a["points"].shape == (n, 3) and a["points"].dtype == np.float32
        assert a["fields"].shape == (cfg.analysis.num_fields, n, 3)
        assert np.all(np.diff(a["eigenvalues"]) >= -1e-9)
        D = a["D"]
        assert D.shape == (n, n) and D.dtype == np.float32
        np.testing.assert_allclose(D, D.T, atol=1e-6)
        assert np.all(np.diag(D) == 0) and np.all(D >= 0)
        nb = a["neighbors"]
        assert nb.shape == (n, cfg.analysis.k) and nb.max() < n and nb.min() >= -1
        assert not np.any(nb == np.arange(n)[:, None])
        np.testing.assert_allclose(np.linalg.norm(a["normals"], axis=1), 1.0, atol=1e-5)
        # the samples lie on the zero level set of the stage's decoder
        z = torch.from_numpy(np.load(ws.latent(shape_id)))
        g = model.decoder(torch.from_numpy(a["points"]).float(), z).detach().abs().max().item()
        assert g < 1e-3 and float(a["max_residual"]) < 1e-3
    again = analyze_stage(ws, cfg)
    assert again["done"] == [] and sorted(again["skipped"]) == sorted(ids)



def test_analysis_is_redone_after_a_new_reconstruction_or_setting_and_not_after_a_copy(ws, tmp_path):
    # a copy that keeps no modification times keeps its state: the inputs' content is the same
    plain = tmp_path / "plain"
    shutil.copytree(ws.root, plain, copy_function=shutil.copyfile)
    ids = [r["id"] for r in Workspace(plain).read_shapes()]
    assert analyze_stage(plain, _cfg())["done"] == []
    cws = _copy(ws, tmp_path)
    path = cws.reconstruction(ids[0])
    path.write_bytes(path.read_bytes())  # newer, but the same: nothing to redo
    assert analyze_stage(cws, _cfg())["done"] == []
    mesh = trimesh.load(path, force="mesh")
    mesh.apply_translation((1e-3, 0.0, 0.0))
    mesh.export(path, file_type="ply")  # another reconstruction
    report = analyze_stage(cws, _cfg())
    assert report["done"] == [ids[0]] and sorted(report["skipped"]) == sorted(ids[1:])
    # a changed analysis setting redoes every analysis, and the new setting is what they hold
    report = analyze_stage(cws, apply_overrides(_cfg(), ["analysis.num_points=60"]))
    assert sorted(report["done"]) == sorted(ids)
    assert all(len(np.load(cws.analysis(i))["points"]) == 60 for i in ids)


def test_stage_model_folds_weight_norm_exactly(ws):
    from genanalysis.model.checkpoint import load_trained

    folded = load_stage_model(ws, _cfg()).decoder
    plain = load_trained(ws, _cfg()).decoder
    assert not any(hasattr(m, "parametrizations") for m in folded.modules())
    x = torch.rand(64, 3) - 0.5
    z = torch.from_numpy(np.load(ws.latent(ws.read_shapes()[0]["id"])))
    torch.testing.assert_close(folded(x, z), plain(x, z), rtol=1e-6, atol=1e-7)


def _two_component_mesh():
    a = trimesh.creation.box((0.3, 0.3, 0.3))
    b = trimesh.creation.box((0.3, 0.3, 0.3))
    b.apply_translation((0.6, 0, 0))
    return trimesh.util.concatenate([a, b])


def test_analyze_skips_empty_and_disconnected_reconstructions(ws, tmp_path):
    cws = _copy(ws, tmp_path)
    ids = [r["id"] for r in cws.read_shapes()]
    before = {i: cws.analysis(i).read_bytes() for i in ids}
    trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int)).export(cws.reconstruction(ids[1]), file_type="ply")
    _two_component_mesh().export(cws.reconstruction(ids[2]), file_type="ply")
    report = analyze_stage(cws, apply_overrides(_cfg(), ["analysis.max_components=1"]), force=True)
    assert report["done"] == [ids[0]]
    assert set(report["failed"]) == {ids[1], ids[2]}
    assert str(cws.reconstruction(ids[1])) in report["failed"][ids[1]] and "empty" in report["failed"][ids[1]]
    assert "2 connected components" in report["failed"][ids[2]]
    assert all("\n" not in m for m in report["failed"].values())
    # their analyses were made from the earlier reconstructions: removed, not left to be read as current
    for i in ids[1:]:
        assert not cws.analysis(i).exists()
    assert cws.analysis(ids[0]).read_bytes() != before[ids[0]]
    # allowing two components analyses it
    cfg2 = apply_overrides(_cfg(), ["analysis.max_components=2"])
    assert analyze_stage(cws, cfg2, shape_ids=[ids[2]], force=True)["done"] == [ids[2]]


def test_analyze_cli_bad_workspace(tmp_path, capsys):
    assert main(["analyze", "--workspace", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("genanalysis: error: ") and "shapes.json" in err and len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------- Stage III
def test_match_outputs(ws):
    cfg = _cfg()
    ids = [r["id"] for r in ws.read_shapes()]
    files = sorted(ws.matches_dir.glob("*.npz"))
    assert files
    for f in files:
        a, b = f.stem.split("__")
        m = read_match(ws, a, b)
        src, tgt = read_analysis(ws, a), read_analysis(ws, b)
        n = len(src["points"])
        np.testing.assert_array_equal(m["source_points"], src["points"])
        assert m["target_points"].shape == (n, 3) and m["weight"].shape == (n,)
        assert m["nearest"].min() >= 0 and m["nearest"].max() < len(tgt["points"])
        assert np.all((m["weight"] >= 0) & (m["weight"] <= 1))
        assert float(m["max_residual"]) <= cfg.match.max_residual
        # nearest is the nearest target sample (brute force)
        d = np.linalg.norm(m["target_points"][:, None].astype(np.float64) - tgt["points"][None], axis=-1)
        np.testing.assert_array_equal(d.argmin(1), m["nearest"])
        assert (b, a) in {tuple(g.stem.split("__")) for g in files}  # both directions
    assert set(i for f in files for i in f.stem.split("__")) == set(ids)
    again = match_stage(ws, cfg)
    assert again["done"] == [] and len(again["skipped"]) == len(files)
    assert again["max_residual"] == pytest.approx(max(float(read_match(ws, *f.stem.split("__"))["max_residual"])
                                                      for f in files))


def test_match_pair_without_overlap_is_skipped(ws, tmp_path):
    cws = _copy(ws, tmp_path)
    ids = [r["id"] for r in cws.read_shapes()]
    # a code far outside the trained ones: its level set is elsewhere or empty
    np.save(cws.latent(ids[2]), np.full(_cfg().model.latent_size, 50.0, dtype=np.float32))
    # a file for the pair made from other inputs (here another pair's): it must not outlive the failed redo
    other = sorted(cws.matches_dir.glob("*.npz"))[0]
    if other != cws.match(ids[0], ids[2]):
        shutil.copyfile(other, cws.match(ids[0], ids[2]))
    cws.match(ids[0], ids[1]).unlink(missing_ok=True)
    report = match_stage(cws, _cfg(), pairs=[(ids[0], ids[2]), (ids[0], ids[1])])
    assert report["done"] == [f"{ids[0]}:{ids[1]}"]
    message = report["failed"][f"{ids[0]}:{ids[2]}"]
    assert str(cws.match(ids[0], ids[2])) in message and "\n" not in message
    assert not cws.match(ids[0], ids[2]).exists() and cws.match(ids[0], ids[1]).exists()
    assert report["max_residual"] is not None


# -------------------------------------------------------------------- Stage IV
def test_segment_outputs_and_export(ws, tmp_path):
    summary = json.loads(ws.segmentation_summary.read_text())
    records = ws.read_shapes()
    K = summary["num_parts"]
    assert 1 <= K <= _cfg().segment.max_parts and summary["ids"] == [r["id"] for r in records]
    for rec in records:
        labels = np.load(ws.segmentation_labels(rec["id"]))
        assert labels.shape == (_cfg().analysis.num_points,) and labels.max() < K
        assert sum(summary["label_counts"][rec["id"]].values()) == labels.size
        per_face = np.load(ws.segmentation_input_labels(rec["id"]))
        assert per_face.shape == (rec["num_faces"],)
        ply = trimesh.load(ws.segmentation_ply(rec["id"]), process=False)
        assert len(ply.faces) == rec["num_faces"]
    out = tmp_path / "labels"
    assert main(["export-labels", "--workspace", str(ws.root), "--out", str(out)]) == 0
    for rec in records:
        lines = (out / f"{rec['id']}.txt").read_text().split()
        np.testing.assert_array_equal(np.array(lines, int), np.load(ws.segmentation_input_labels(rec["id"])))
    # up to date: a second call skips
    assert segment_stage(ws, _cfg()).worked is False


def test_segment_removes_the_outputs_of_a_shape_no_longer_analysed(ws, tmp_path):
    cws = _copy(ws, tmp_path)
    ids = [r["id"] for r in cws.read_shapes()]
    cws.analysis(ids[0]).unlink()  # e.g. its new reconstruction could not be analysed
    report = segment_stage(cws, _cfg())
    assert report["done"] == ids[1:] and json.loads(cws.segmentation_summary.read_text())["ids"] == ids[1:]
    gone = (cws.segmentation_labels, cws.segmentation_overseg, cws.segmentation_input_labels, cws.segmentation_ply)
    assert not any(path(ids[0]).exists() for path in gone)
    assert all(path(i).exists() for path in gone for i in ids[1:])


def test_segment_too_many_parts_writes_nothing(ws, capsys):
    before = ws.segmentation_summary.read_bytes()
    with pytest.raises(ConfigError, match="larger than possible"):
        segment_stage(ws, _cfg(), num_parts=10_000)
    assert main(["segment", "--workspace", str(ws.root), "--parts", "10000"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(ws.segmentation_dir) in err
    assert ws.segmentation_summary.read_bytes() == before


def test_segment_given_parts_and_no_tanal(ws, tmp_path):
    cws = _copy(ws, tmp_path)
    cfg = apply_overrides(_cfg(), ["segment.tangent_cue=false"])
    report = segment_stage(cws, cfg, num_parts=3, force=True)
    assert report.worked and report["num_parts"] <= 3
    labels = [np.load(cws.segmentation_labels(i)) for i in report["ids"]]
    assert max(int(l.max()) for l in labels) < 3
    assert json.loads(cws.segmentation_summary.read_text())["settings"]["tangent_cue"] is False
    # the angle cue made new over-segments; back to D without --force redoes them again
    angle_segs = {i: np.load(cws.segmentation_overseg(i)) for i in report["ids"]}
    back = segment_stage(cws, _cfg(), num_parts=3)
    assert back.worked
    d_segs = {i: np.load(ws.segmentation_overseg(i)) for i in report["ids"]}
    for i in report["ids"]:
        np.testing.assert_array_equal(np.load(cws.segmentation_overseg(i)), d_segs[i])
    assert any(not np.array_equal(angle_segs[i], d_segs[i]) for i in report["ids"])
    # an analysis redone to the same content leaves the segmentation current; a changed one does not
    first = report["ids"][0]
    assert segment_stage(cws, _cfg(), num_parts=3).worked is False
    analyze_stage(cws, _cfg(), shape_ids=[first], force=True)
    assert segment_stage(cws, _cfg(), num_parts=3).worked is False
    arrays = dict(np.load(cws.analysis(first)))
    np.savez(cws.analysis(first), **(arrays | {"D": arrays["D"] * 1.01}))
    assert segment_stage(cws, _cfg(), num_parts=3).worked
    # ... and its matches: they are redone, the others kept
    redo = match_stage(cws, _cfg())
    assert redo["done"] and all(first in p.split(":") for p in redo["done"])
    assert all(first not in p.split(":") for p in redo["skipped"])


def test_matches_made_for_a_transfer_do_not_change_the_segmentation(ws, tmp_path):
    from genanalysis.matching.stage import match_purpose
    from genanalysis.transfer.stage import ensure_matches

    cws = _copy(ws, tmp_path)
    a, b = match_stage(cws, _cfg())["pairs"][0].split(":")
    cws.match(a, b).unlink()
    before = segment_stage(cws, _cfg())
    assert before.worked
    assert f"{a}__{b}" not in json.loads(cws.segmentation_summary.read_text())["matches"]
    assert ensure_matches(cws, _cfg(), [(a, b)]) == {}
    assert match_purpose(cws.match(a, b)) == "transfer"
    assert segment_stage(cws, _cfg()).worked is False  # the transfer's match is not a Stage IV link
    # Stage III adopts it as one of its pairs without recomputing it; then Stage IV uses it
    report = match_stage(cws, _cfg())
    assert f"{a}:{b}" in report["skipped"] and match_purpose(cws.match(a, b)) == "match"
    assert segment_stage(cws, _cfg()).worked
    assert f"{a}__{b}" in json.loads(cws.segmentation_summary.read_text())["matches"]


# ------------------------------------------------------------------ evaluation
def test_true_matches_identity_and_exact_labels(ws, tmp_path):
    records = ws.read_shapes()
    rec = records[0]
    shape = read_procedural(rec["files"]["folder"], rec["key"])
    pts, _ = trimesh.sample.sample_surface(trimesh.Trimesh(shape.vertices, shape.faces), 200, seed=1)
    norm = (pts - np.asarray(rec["center"])) * rec["scale"]
    same = true_matches(shape, rec, shape, rec, norm)
    np.testing.assert_allclose(same, norm, atol=1e-6)
    # exported labels equal to the exact face labels score 1 with every protocol
    cws = _copy(ws, tmp_path)
    for r in records:
        exact = read_procedural(r["files"]["folder"], r["key"]).face_labels
        np.save(cws.segmentation_input_labels(r["id"]), np.asarray(exact, np.int64))
    entry = evaluate_stage(cws, _cfg(), protocol="procedural-gt")
    assert entry["coseg_vote"] == pytest.approx(1.0) and entry["coseg_daenet"] == pytest.approx(1.0)
    assert entry["pairs"] == len(list(cws.matches_dir.glob("*.npz")))
    assert 0 <= entry["mean_error"] < 1 and 0 <= entry["confident_shared"] <= 1
    for name in ("coseg-vote", "coseg-daenet"):
        assert evaluate_stage(cws, _cfg(), protocol=name)["mean"] == pytest.approx(1.0)
    metrics = json.loads(cws.metrics_json.read_text())
    assert {"procedural-gt", "coseg-vote", "coseg-daenet"} <= set(metrics)


def test_procedural_gt_scores_frame_nn_beside_ours(ws, tmp_path):
    cws = _copy(ws, tmp_path)
    names = sorted(p.stem for p in cws.matches_dir.glob("*.npz"))
    (a, b), (c, d) = names[0].split("__"), names[1].split("__")
    # pair 1: our points are frame-nn's (the nearest target sample); pair 2: thrown far off
    for (src, tgt), how in (((a, b), "nearest"), ((c, d), "far")):
        with np.load(cws.match(src, tgt)) as f:
            data = {k: f[k] for k in f.files}
        samples = read_analysis(cws, tgt)["points"]
        if how == "nearest":
            data["target_points"] = samples[cKDTree(samples).query(data["source_points"])[1]]
        else:
            data["target_points"] = data["target_points"] + 10.0
        np.savez(cws.match(src, tgt), **data)
    # the protocol scores the matches as read: here Stage III's points as they are
    entry = evaluate_stage(cws, apply_overrides(_cfg(), ["match.correspondence=paper"]), protocol="procedural-gt")
    same, far = entry["per_pair"][f"{a}:{b}"], entry["per_pair"][f"{c}:{d}"]
    assert same["mean_error"] == pytest.approx(same["frame_nn_error"], rel=1e-12)
    assert f"{a}:{b}" not in entry["worse_than_frame_nn"] and f"{c}:{d}" in entry["worse_than_frame_nn"]
    assert far["mean_error"] > 1.0 > far["frame_nn_error"]
    assert set(entry["worse_than_frame_nn"]) == {k for k, v in entry["per_pair"].items()
                                                 if v["mean_error"] > v["frame_nn_error"]}
    assert 0 <= entry["closer_fraction"] < 1 and np.isfinite(entry["frame_nn_error"])


def test_round_trip_tol_swaps_in_frame_nn_where_the_match_back_misses(ws):
    from genanalysis.matching.stage import read_correspondence

    names = {p.stem for p in ws.matches_dir.glob("*.npz")}
    a, b = next(n.split("__") for n in sorted(names) if "__".join(n.split("__")[::-1]) in names)
    plain, raw = read_correspondence(ws, a, b, MatchConfig(correspondence="paper")), read_match(ws, a, b)
    np.testing.assert_array_equal(plain["nearest"], raw["nearest"])
    assert not plain["replaced"].any()
    swapped = read_correspondence(ws, a, b, MatchConfig(correspondence="round-trip", round_trip_tol=0.0))
    samples_a, samples_b = read_analysis(ws, a)["points"], read_analysis(ws, b)["points"]
    back = read_match(ws, b, a)["nearest"][raw["nearest"]]
    np.testing.assert_array_equal(swapped["replaced"], back != np.arange(len(samples_a)))
    frame = cKDTree(samples_b).query(samples_a)[1]
    np.testing.assert_array_equal(swapped["nearest"][swapped["replaced"]], frame[swapped["replaced"]])
    np.testing.assert_array_equal(swapped["nearest"][~swapped["replaced"]], raw["nearest"][~swapped["replaced"]])
    # the protocol and Stage IV read matches through it
    cfg = apply_overrides(_cfg(), ["match.correspondence=round-trip", "match.round_trip_tol=0.0"])
    entry = evaluate_stage(ws, cfg, protocol="procedural-gt")
    assert np.isfinite(entry["mean_error"])


def test_consistent_correspondences_lie_on_the_reconstruction_with_the_frame_confidence(ws):
    from genanalysis.io.mesh import read_triangles
    from genanalysis.matching.stage import read_correspondence

    names = {p.stem for p in ws.matches_dir.glob("*.npz")}
    a, b = next(n.split("__") for n in sorted(names) if "__".join(n.split("__")[::-1]) in names)
    mc = MatchConfig(correspondence="consistent", smoothing_passes=1)
    out = read_correspondence(ws, a, b, mc)
    V, F = read_triangles(ws.reconstruction(b))
    samples_a = np.asarray(read_analysis(ws, a)["points"], np.float64)
    sq, _, closest = igl.point_mesh_squared_distance(out["target_points"], V, F)
    assert np.sqrt(sq).max() < 1e-6  # on the target's reconstruction
    samples_b = np.asarray(read_analysis(ws, b)["points"], np.float64)
    tree = cKDTree(samples_b)
    sq_a, _, on_b = igl.point_mesh_squared_distance(samples_a, V, F)
    # confidence: 1/2 at confidence_distance from the target surface (the nearest target sample
    # where the closest surface point is off the sampled surface)
    near = tree.query(on_b)[0] <= 3 * np.mean(tree.query(samples_b, 2)[0][:, 1])
    d = np.where(near, np.sqrt(sq_a), tree.query(samples_a)[0])
    np.testing.assert_allclose(out["weight"], 2.0 ** -((d / mc.confidence_distance) ** 2), atol=1e-6)
    np.testing.assert_array_equal(out["nearest"], cKDTree(samples_b).query(out["target_points"])[1])
    # the default config reads matches this way, everywhere
    assert Config().match.correspondence == "consistent"


def test_damaged_outputs_are_named_and_redone(ws, tmp_path):
    cws = _copy(ws, tmp_path)
    pair = sorted(cws.matches_dir.glob("*.npz"))[0]
    source, target = pair.stem.split("__")
    shape = next(r["id"] for r in cws.read_shapes() if r["id"] not in (source, target))
    damaged = {"analysis": cws.analysis(shape), "match": pair, "code": cws.latent(shape),
               "samples file": cws.samples(shape)}
    readers = {"analysis": lambda: read_analysis(cws, shape), "match": lambda: read_match(cws, source, target),
               "code": lambda: read_latent(cws, shape), "samples file": lambda: load_samples(cws.samples(shape))}

    def truncate(what):
        damaged[what].write_bytes(damaged[what].read_bytes()[:60])
        with pytest.raises(WorkspaceError, match=f"unreadable {what}") as err:  # named, in the project's words
            readers[what]()
        assert str(damaged[what]) in str(err.value)

    cfg = _cfg()
    for what in ("samples file", "code"):
        truncate(what)
    prepare_stage("builtin:chair:3", cws.root, cfg)
    fit_stage(cws.root, cfg)
    # the analysis and the match are now newer than their inputs: only the damage makes them stale
    for what in ("analysis", "match"):
        truncate(what)
    assert analyze_stage(cws.root, cfg)["done"] == [shape]
    done = match_stage(cws.root, cfg)["done"]
    assert f"{source}:{target}" in done
    assert all(is_readable(p) for p in damaged.values())
    for read in readers.values():
        read()
    # a damaged over-segmentation is made again, and a damaged match counts as a Stage III one
    overseg = cws.segmentation_overseg(shape)
    overseg.write_bytes(overseg.read_bytes()[:40])
    pair.write_bytes(pair.read_bytes()[:60])
    assert match_purpose(pair) == "match"
    match_stage(cws.root, cfg)
    segment_stage(cws.root, cfg)
    assert is_readable(overseg) and is_readable(pair)


def test_coseg_protocol_counts_a_wrong_labelling(ws, tmp_path):
    cws = _copy(ws, tmp_path)
    for r in cws.read_shapes():  # a single part everywhere
        np.save(cws.segmentation_input_labels(r["id"]), np.zeros(r["num_faces"], np.int64))
    entry = evaluate_stage(cws, _cfg(), protocol="coseg-vote")
    assert entry["mean"] < 0.9
    np.save(cws.segmentation_input_labels(cws.read_shapes()[0]["id"]), np.zeros(3, np.int64))
    entry = evaluate_stage(cws, _cfg(), protocol="coseg-vote")
    assert cws.read_shapes()[0]["id"] in entry["failed"]


def test_coseg_protocol_on_meshcnn_edge_labels(data_root, tmp_path):
    """COSEG MeshCNN labels edges; the reader's per-face labels are the ground truth of the exported faces."""
    from genanalysis.io import load, scan

    ds = scan(data_root / "coseg" / "meshcnn" / "coseg_vases")
    entries = ds.entries[:3]
    ws = Workspace(tmp_path / "ws")
    records = [{"id": e.id, "source": e.path, "source_path": e.path, "format": e.format, "category": e.category,
                "official_split": e.split, "files": e.files, "key": e.key, "center": [0.0, 0.0, 0.0], "scale": 1.0}
               for e in entries]
    ws.write_shapes(records)
    rng = np.random.default_rng(0)
    perm = rng.permutation(20)
    for e in entries:
        true = np.asarray(load(e).labels, np.int64)
        ws.segmentation_input_labels(e.id).parent.mkdir(parents=True, exist_ok=True)
        np.save(ws.segmentation_input_labels(e.id), perm[true])  # consistently renamed labels
    entry = evaluate_stage(ws, preset("tiny"), protocol="coseg-daenet")
    assert entry["mean"] == pytest.approx(1.0) and entry["elements"] == "face"
    assert entry["per_category"]["coseg_vases"]["shapes"] == 3
    # every face one label: the mIoU drops
    for e in entries:
        np.save(ws.segmentation_input_labels(e.id), np.zeros(len(load(e).faces), np.int64))
    assert evaluate_stage(ws, preset("tiny"), protocol="coseg-vote")["mean"] < 0.9


def test_stage_report_reads_fields_and_details_and_summarises():
    from genanalysis.stage_report import StageReport

    r = StageReport("match", done=["a:b"], skipped=["b:a", "a:c"], failed={"c:a": "x.npz: no overlap"},
                    details={"max_residual": 1e-5})
    assert r["done"] == ["a:b"] and r["max_residual"] == 1e-5 and r.get("pairs") is None and "max_residual" in r
    assert r.worked and r.summary() == "1 made, 2 already done, 1 failed"
    assert not StageReport("segment", skipped=["a"]).worked and StageReport("x").summary() == "nothing to do"
    with pytest.raises(KeyError):
        r["pairs"]


def test_reconstructions_are_redone_when_their_code_or_settings_change_only(ws, tmp_path):
    cws = _copy(ws, tmp_path)
    ids = [r["id"] for r in cws.read_shapes()]
    assert reconstruct_stage(cws, _cfg()).done == []  # made from the same code, decoder and settings
    again = reconstruct_stage(cws, apply_overrides(_cfg(), [f"reconstruct.resolution={_cfg().reconstruct.resolution + 8}"]))
    assert sorted(again.done) == sorted(ids)
    assert json.loads(cws.reconstruction_meta(ids[0]).read_text())["resolution"] == _cfg().reconstruct.resolution + 8


def test_collection_confidence_scale_uses_the_medians_over_stage3_pairs(ws, tmp_path):
    from genanalysis.matching.stage import collection_distances, read_correspondence

    names = {p.stem for p in ws.matches_dir.glob("*.npz")}
    a, b = next(n.split("__") for n in sorted(names) if "__".join(n.split("__")[::-1]) in names)
    absolute = MatchConfig(correspondence="consistent", agreement_distance=0.2)
    scaled = dataclasses.replace(absolute, confidence_scale="collection", confidence_distance=4.0, agreement_distance=3.0)
    reads = [read_correspondence(ws, *n.split("__"), absolute) for n in sorted(names)
             if match_purpose(ws.matches_dir / f"{n}.npz") == "match"]
    d = np.median(np.concatenate([r["frame_distance"] for r in reads]))
    e = np.median(np.concatenate([r["agreement"] for r in reads]))
    assert collection_distances(ws, scaled) == pytest.approx((d, e), rel=1e-12)
    one, other = read_correspondence(ws, a, b, absolute), read_correspondence(ws, a, b, scaled)
    np.testing.assert_allclose(one["weight"], 2.0 ** -((one["frame_distance"] / 0.1) ** 2 + (one["agreement"] / 0.2) ** 2))
    np.testing.assert_allclose(other["weight"],
                               2.0 ** -((one["frame_distance"] / (4 * d)) ** 2 + (one["agreement"] / (3 * e)) ** 2))
    np.testing.assert_array_equal(other["target_points"], one["target_points"])
    # a workspace without Stage III's pairs names what is missing
    cws = _copy(ws, tmp_path)
    for p in cws.matches_dir.glob("*.npz"):
        p.unlink()
    for pair in ((a, b), (b, a)):  # the pair itself kept, made for a transfer only
        np.savez(cws.match(*pair), **(dict(np.load(ws.match(*pair))) | {"purpose": np.array("transfer")}))
    with pytest.raises(WorkspaceError, match="no Stage III pair to scale the confidence by"):
        read_correspondence(cws, a, b, scaled)
