"""TTO on a tiny analytic workspace: trained with the AAAP regulariser, fitted, fine-tuned."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest
import torch

from genanalysis.model.tto import ball_radius, tto_stage
from genanalysis.config import preset
from genanalysis.errors import GenAnalysisError, WorkspaceError
from genanalysis.workspace import Workspace, atomic_save_npz


def _ellipsoid_samples(axes, rng, n=3000, m=600):
    """SDF samples of an ellipsoid (distance approximated by the radial scaling)."""
    axes = np.asarray(axes)
    u = rng.normal(size=(m, 3))
    surface = u / np.linalg.norm(u, axis=1, keepdims=True) * axes
    normals = surface / axes ** 2
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pts = np.concatenate([surface[rng.integers(m, size=n)] + rng.normal(scale=0.05, size=(n, 3)),
                          rng.uniform(-1, 1, size=(n // 4, 3))])
    sdf = (np.linalg.norm(pts / axes, axis=1) - 1.0) * axes.min()
    return dict(points=pts.astype(np.float32), sdf=sdf.astype(np.float32),
                surface_points=surface.astype(np.float32), surface_normals=normals.astype(np.float32))


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    from genanalysis.model.fit import fit_stage
    from genanalysis.model.train import train_stage

    root = tmp_path_factory.mktemp("ws")
    ws = Workspace(root)
    rng = np.random.default_rng(0)
    shapes = [("a", (0.5, 0.3, 0.3), "train"), ("b", (0.3, 0.5, 0.3), "train"), ("c", (0.4, 0.4, 0.25), "train"),
              ("d", (0.45, 0.35, 0.3), "test"), ("e", (0.35, 0.45, 0.3), "test")]
    for sid, axes, split in shapes:
        atomic_save_npz(ws.samples(sid), **_ellipsoid_samples(axes, rng))
    ws.write_shapes([{"id": sid, "split": split, "format": "analytic", "category": "ellipsoid"}
                     for sid, _, split in shapes])
    cfg = preset("tiny")
    cfg.train.steps = 12
    cfg.train.checkpoint_every = 12
    cfg.regularizer.every = 4
    cfg.regularizer.num_points = 60
    cfg.fit.steps = 10
    cfg.tto.steps = 3
    cfg.tto.shapes_per_step = 2
    cfg.regularizer.projection_tol = 0.05
    ws.write_config(cfg)
    train_stage(ws, cfg)
    fit_stage(ws, cfg)
    return ws, cfg


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_tto_writes_separate_checkpoint(workspace):
    from genanalysis.model.checkpoint import load_trained

    ws, cfg = workspace
    log = (ws.logs_dir / "train.csv").read_text().splitlines()
    reg = [float(r.split(",")[3]) for r in log[1:] if int(r.split(",")[0]) % 4 == 0]
    assert reg and all(v > 0 for v in reg)  # the training hook ran and gave a positive r
    before = _digest(ws.last_checkpoint)
    report = tto_stage(ws, cfg)
    assert report["shapes"] == ["d", "e"] and report["c1"] > 0
    assert report["c2"] == pytest.approx(report["c1"] / 3)
    assert ws.tto_checkpoint.exists() and _digest(ws.last_checkpoint) == before
    trained = load_trained(ws, cfg)
    tuned = load_trained(ws, cfg, path=ws.tto_checkpoint)
    diffs = [float((a - b).abs().max()) for a, b in zip(trained.decoder.state_dict().values(),
                                                        tuned.decoder.state_dict().values())]
    assert max(diffs) > 0
    rows = (ws.logs_dir / "tto.csv").read_text().splitlines()
    assert len(rows) == cfg.tto.steps + 1
    assert all(float(r.split(",")[2]) > 0 for r in rows[1:])  # r was evaluated every step


def test_tto_switches_and_errors(workspace, tmp_path):
    ws, cfg = workspace
    off = preset("tiny")
    off.tto.enabled = False
    assert tto_stage(ws, off)["checkpoint"] is None
    unweighted = dataclasses.replace(cfg, tto=dataclasses.replace(cfg.tto, steps=1, weighting=False))
    assert tto_stage(ws, unweighted, shape_ids=["d"])["shapes"] == ["d"]
    with pytest.raises(WorkspaceError, match="unknown"):
        tto_stage(ws, cfg, shape_ids=["nope"])
    # a test shape without a fitted code: clear message naming the file
    empty = Workspace(tmp_path / "ws2")
    for name in ("shapes.json", "config.json"):
        (empty.root / name).parent.mkdir(parents=True, exist_ok=True)
        (empty.root / name).write_bytes((ws.root / name).read_bytes())
    empty.checkpoints_dir.mkdir()
    empty.last_checkpoint.write_bytes(ws.last_checkpoint.read_bytes())
    with pytest.raises(GenAnalysisError, match="fit") as err:
        tto_stage(empty, cfg)
    assert "latents" in str(err.value) and not empty.tto_checkpoint.exists()


def test_ball_radius_is_median_nearest_distance():
    train = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    codes = torch.tensor([[0.0, 0.1], [1.0, 0.3], [0.5, 0.0]])
    assert ball_radius(codes, train) == pytest.approx(0.3)


def test_cli_tto(workspace, tmp_path, capsys):
    from genanalysis.cli import main

    ws, cfg = workspace
    assert main(["tto", "--workspace", str(ws.root), "--no-weighting"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert main(["tto", "--workspace", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("genanalysis: error: ")


def test_reconstruction_uses_the_tto_decoder(workspace):
    """The meshes (and so their Chamfer distance) come from the decoder Stages II-III read."""
    from genanalysis.io.mesh import read_triangles
    from genanalysis.model.checkpoint import load_stage_model, load_trained
    from genanalysis.model.reconstruct import extract_mesh, reconstruct_stage

    ws, cfg = workspace
    cfg = dataclasses.replace(cfg, reconstruct=dataclasses.replace(cfg.reconstruct, resolution=24))
    ws.tto_checkpoint.unlink(missing_ok=True)
    assert reconstruct_stage(ws, cfg, shape_ids=["d"])["done"] == ["d"]
    z = torch.from_numpy(np.load(ws.latent("d")))
    rc = cfg.reconstruct
    untuned = extract_mesh(load_trained(ws, cfg).decoder, z, 24, rc.chunk, rc.coarse_to_fine,
                           min_component_fraction=rc.min_component_fraction)
    assert np.allclose(read_triangles(ws.reconstruction("d"))[0], untuned.vertices, atol=1e-6)

    tto_stage(ws, dataclasses.replace(cfg, tto=dataclasses.replace(cfg.tto, steps=5, lr=1e-2)))
    assert reconstruct_stage(ws, cfg, shape_ids=["d"])["done"] == ["d"]  # a new decoder: the mesh is redone
    tuned = extract_mesh(load_stage_model(ws, cfg).decoder, z, 24, rc.chunk, rc.coarse_to_fine,
                         min_component_fraction=rc.min_component_fraction)
    vertices = read_triangles(ws.reconstruction("d"))[0]
    assert vertices.shape == tuned.vertices.shape and np.allclose(vertices, tuned.vertices, atol=1e-5)
    assert vertices.shape != untuned.vertices.shape or not np.allclose(vertices, untuned.vertices, atol=1e-5)
    assert reconstruct_stage(ws, cfg, shape_ids=["d"])["skipped"] == ["d"]


def test_tto_on_all_shapes_keeps_the_training_shapes(workspace):
    """tto.shapes = "all": the training shapes' data term holds the decoder on them, which the
    test shapes' alone (the paper's form) lets drift at a high learning rate."""
    from genanalysis.model.checkpoint import load_trained
    from genanalysis.model.data import load_samples
    from genanalysis.model.losses import data_loss

    ws, cfg = workspace
    model = load_trained(ws, cfg)
    train = [load_samples(ws.samples(i)) for i in model.train_ids]

    def train_loss(mode):
        run = dataclasses.replace(cfg, tto=dataclasses.replace(cfg.tto, steps=30, lr=3e-3, shapes=mode))
        tto_stage(ws, run)
        tuned = load_trained(ws, cfg, path=ws.tto_checkpoint).decoder
        with torch.no_grad():
            return np.mean([float(data_loss(tuned(s.points, z), s.sdf, cfg.train.loss, cfg.train.clamp))
                            for s, z in zip(train, model.latents)])

    with torch.no_grad():
        before = np.mean([float(data_loss(model.decoder(s.points, z), s.sdf, cfg.train.loss, cfg.train.clamp))
                          for s, z in zip(train, model.latents)])
    drifted, kept = train_loss("test"), train_loss("all")
    assert kept < before < drifted, (kept, before, drifted)


@pytest.mark.parametrize("schedule", ["constant", "cosine"])
def test_tto_learning_rate_schedule(workspace, schedule):
    """Step t of T runs at lr (constant) or lr (1 + cos(pi (t - 1) / T)) / 2 (cosine)."""
    from genanalysis.model.checkpoint import load_trained
    from genanalysis.model.data import load_samples
    from genanalysis.model.reconstruct import read_latent
    from genanalysis.model.tto import test_time_optimize

    ws, cfg = workspace
    model = load_trained(ws, cfg)
    test = ["d", "e"]
    codes = torch.as_tensor(np.stack([read_latent(ws, i) for i in test]))
    run = dataclasses.replace(cfg, tto=dataclasses.replace(cfg.tto, steps=6, lr=2e-4, schedule=schedule))
    result = test_time_optimize(model.decoder, codes, [load_samples(ws.samples(i)) for i in test], model.latents,
                                run, torch.Generator().manual_seed(0), progress=False)
    t = np.arange(6)
    expected = np.full(6, 2e-4) if schedule == "constant" else 2e-4 * (1 + np.cos(np.pi * t / 6)) / 2
    np.testing.assert_allclose([row["lr"] for row in result.log], expected, rtol=1e-9)
