"""Chamfer distance (protocol chamfer-l2) and the evaluate stage."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch
import trimesh

from genanalysis.cli import main
from genanalysis.config import preset
from genanalysis.errors import ConfigError, InputError, WorkspaceError
from genanalysis.evaluation.chamfer import chamfer_l2, far_from_input, sample_mesh_points, subsample_points
from genanalysis.evaluation.stage import PROTOCOLS, evaluate_stage
from genanalysis.io.writers import write_ply
from genanalysis.model.reconstruct import extract_mesh

from test_model_workspace import make_workspace


def brute_chamfer(a, b):
    d = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    return d.min(1).mean() + d.min(0).mean()


def test_matches_brute_force_float64():
    rng = np.random.default_rng(0)
    for n, m in [(1, 1), (37, 200), (300, 41)]:
        a, b = rng.normal(size=(n, 3)), rng.normal(size=(m, 3))
        assert chamfer_l2(a, b) == pytest.approx(brute_chamfer(a, b), rel=1e-12)
        assert chamfer_l2(a, b) == pytest.approx(chamfer_l2(b, a), rel=1e-12)


def test_analytic_values():
    a = np.random.default_rng(1).normal(size=(50, 3))
    assert chamfer_l2(a, a) == 0.0
    t = np.array([[0.3, -0.4, 0.0]])
    assert chamfer_l2(t, np.zeros((1, 3))) == pytest.approx(2 * 0.25)  # squared, both directions
    # dense samples of concentric spheres: CD -> 2 (r1 - r2)^2
    d = np.random.default_rng(2).normal(size=(20_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    assert chamfer_l2(0.5 * d[:10_000], 0.6 * d[10_000:]) == pytest.approx(2 * 0.01, rel=0.05)


def test_bad_point_sets():
    with pytest.raises(InputError, match="points_a must be a non-empty"):
        chamfer_l2(np.zeros((0, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError, match="points_b must be a non-empty"):
        chamfer_l2(np.zeros((2, 3)), np.zeros((2, 2)))
    with pytest.raises(InputError, match="NaN"):
        chamfer_l2(np.full((2, 3), np.nan), np.zeros((2, 3)))


def test_area_weighted_mesh_sampling():
    box = trimesh.creation.box(extents=(2.0, 1.0, 0.5))
    pts = sample_mesh_points(box.vertices, box.faces, 10_000, seed=0)
    assert pts.shape == (10_000, 3)
    assert np.allclose(np.abs(pts).max(0), [1.0, 0.5, 0.25])
    # on the surface: some coordinate at its bound
    on = np.isclose(np.abs(pts), [1.0, 0.5, 0.25]).any(1)
    assert on.all()
    # the two 2x1 faces hold 2*2 / (2*(2 + 1 + 0.5)) = 4/7 of the area
    frac = np.isclose(np.abs(pts[:, 2]), 0.25).mean()
    assert frac == pytest.approx(4 / 7, abs=0.02)
    assert np.array_equal(pts, sample_mesh_points(box.vertices, box.faces, 10_000, seed=0))
    with pytest.raises(InputError, match="faces index"):
        sample_mesh_points(box.vertices, box.faces + 100)
    assert len(subsample_points(pts, 100)) == 100 and len(subsample_points(pts[:5], 100)) == 5


def _sphere_mesh(r, res=48):
    return extract_mesh(lambda x, z: x.norm(dim=-1) - r, torch.zeros(1), res)


def test_evaluate_stage_on_analytic_reconstructions(tmp_path):
    shapes = [("s1", "sphere", 0.5, "train"), ("s2", "sphere", 0.7, "test")]
    ws = make_workspace(tmp_path / "ws", shapes=shapes, num_surface=10_000)
    write_ply(ws.reconstruction("s1"), *_sphere_mesh(0.5))
    write_ply(ws.reconstruction("s2"), *_sphere_mesh(0.6))  # wrong radius
    entry = evaluate_stage(ws, preset("tiny"), "chamfer")
    assert entry["protocol"] == "chamfer-l2" and entry["points"] == 10_000 and entry["frame"] == "normalised"
    assert entry["per_shape"]["s1"] < 1e-3
    assert entry["per_shape"]["s2"] == pytest.approx(2 * 0.1 ** 2, rel=0.2)
    assert entry["mean"] == pytest.approx(np.mean(list(entry["per_shape"].values())))
    assert entry["by_split"] == {"test": entry["per_shape"]["s2"], "train": entry["per_shape"]["s1"]}
    metrics = json.loads(ws.metrics_json.read_text())
    assert metrics["chamfer-l2"]["per_shape"] == entry["per_shape"]
    with open(ws.root / "eval" / "chamfer.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["id"] for r in rows] == ["s1", "s2"] and rows[0]["gt"].endswith("s1.npz")


def test_far_from_input_by_hand():
    cds = {"a": 1.0, "b": 2.0, "c": 3.0, "d": 31.0, "e": 300.0}  # median 3
    assert far_from_input(cds) == {"e": 300.0, "d": 31.0}  # farthest first
    assert far_from_input(cds, factor=50) == {"e": 300.0}
    assert far_from_input({"a": 1.0, "b": 100.0}) == {}  # two shapes: no median to trust
    assert far_from_input({}) == {}
    with pytest.raises(InputError, match="factor"):
        far_from_input(cds, factor=1.0)


def test_a_reconstruction_that_lost_its_body_is_named_in_the_summary(tmp_path, capsys):
    from genanalysis.pipeline import summarize_metrics

    shapes = [(f"s{i}", "sphere", 0.5, "train") for i in range(4)]
    ws = make_workspace(tmp_path / "ws", shapes=shapes, num_surface=10_000)
    for i in range(3):
        write_ply(ws.reconstruction(f"s{i}"), *_sphere_mesh(0.5, 32))
    write_ply(ws.reconstruction("s3"), *_sphere_mesh(0.1, 32))  # only a small piece is left
    entry = evaluate_stage(ws, preset("tiny"), "chamfer-l2")
    assert list(entry["far"]) == ["s3"] and entry["far"]["s3"] == entry["per_shape"]["s3"]
    assert entry["median"] == pytest.approx(np.median(list(entry["per_shape"].values())))
    assert "s3: its reconstruction is far from its input" in capsys.readouterr().out
    summary = summarize_metrics(ws.root)
    assert "far from their inputs, surface lost: 1 of 4 shapes (s3 (" in summary
    assert "chamfer-l2 median" in summary


def test_ground_truth_from_the_source_mesh_in_input_coordinates(tmp_path):
    ws = make_workspace(tmp_path / "ws", shapes=[("m", "box", (0.5, 0.25, 0.125), "train")])
    center, scale = np.array([10.0, -3.0, 2.0]), 0.25
    source = trimesh.creation.box(extents=(4.0, 2.0, 1.0))  # input units: normalised extents / scale
    source.apply_translation(center)
    path = tmp_path / "m.ply"
    source.export(path)
    rec = ws.read_shapes()[0]
    rec.update(kind="mesh", source=str(path), source_path=str(path), center=center.tolist(), scale=scale)
    ws.write_shapes([rec])
    box = trimesh.creation.box(extents=(1.0, 0.5, 0.25))
    write_ply(ws.reconstruction("m"), box.vertices, box.faces)
    entry = evaluate_stage(ws, preset("tiny"), "chamfer-l2")
    assert entry["per_shape"]["m"] < 5e-4  # sampling noise only (a wrong frame gives > 1)
    with open(ws.root / "eval" / "chamfer.csv") as f:
        assert next(csv.DictReader(f))["gt"] == str(path)
    # --gt folder: meshes named <id>.<ext> in input coordinates
    gt = tmp_path / "gt"
    gt.mkdir()
    shifted = source.copy()
    shifted.apply_translation([0.4, 0, 0])  # 0.1 in the normalised frame
    shifted.export(gt / "m.off")
    assert evaluate_stage(ws, preset("tiny"), gt=gt)["per_shape"]["m"] > 1e-3
    with pytest.raises(WorkspaceError, match="no reconstruction could be evaluated"):
        evaluate_stage(ws, preset("tiny"), gt=tmp_path / "ws")  # holds no m.<mesh>


def test_unknown_protocol_and_empty_workspace(tmp_path, capsys):
    with pytest.raises(ConfigError, match="unknown protocol 'iou'.*chamfer-l2"):
        evaluate_stage(tmp_path, preset("tiny"), "iou")
    assert "chamfer-l2" in PROTOCOLS
    ws = make_workspace(tmp_path / "ws", shapes=[("s1", "sphere", 0.5, "train")])
    with pytest.raises(WorkspaceError, match="no reconstructions to evaluate"):
        evaluate_stage(ws, preset("tiny"))
    assert main(["evaluate", "--workspace", str(ws.root), "--protocol", "nope"]) == 2
    assert "unknown protocol 'nope'" in capsys.readouterr().err
    assert not ws.metrics_json.exists()


def test_cli_evaluate(tmp_path, capsys):
    ws = make_workspace(tmp_path / "ws", shapes=[("s1", "sphere", 0.5, "train")])
    write_ply(ws.reconstruction("s1"), *_sphere_mesh(0.5, 32))
    assert main(["evaluate", "--workspace", str(ws.root), "--preset", "tiny"]) == 0
    assert "chamfer-l2" in json.loads(ws.metrics_json.read_text())
