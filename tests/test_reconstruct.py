"""Marching-cubes reconstruction, latent fitting, reconstruct / interpolate stages."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from genanalysis.cli import main
from genanalysis.config import preset
from genanalysis.errors import WorkspaceError
from genanalysis.model.checkpoint import load_trained
from genanalysis.model.data import load_samples
from genanalysis.model.fit import fit_latent, fit_stage
from genanalysis.model.reconstruct import (EmptyLevelSetError, extract_mesh, interpolate_stage,
                                           reconstruct_stage, sdf_grid)
from genanalysis.model.train import train_stage

from test_model_workspace import box_sdf, make_workspace


def sphere(r, center=(0.0, 0.0, 0.0)):
    c = torch.tensor(center)
    return lambda x, z: (x - c.to(x.dtype)).norm(dim=-1) - r


def test_sphere_mesh_is_accurate_and_outward():
    mesh = extract_mesh(sphere(0.5), torch.zeros(4), resolution=48)
    radii = np.linalg.norm(mesh.vertices, axis=1)
    assert np.abs(radii - 0.5).max() < 2e-3
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces)
    assert tm.is_watertight
    assert tm.volume == pytest.approx(4 / 3 * np.pi * 0.125, rel=0.02)  # positive: outward faces
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64


def test_coarse_to_fine_equals_the_full_grid():
    half = torch.tensor([0.5, 0.3, 0.6], dtype=torch.float64)

    def box(x, z):
        return torch.from_numpy(box_sdf(x.numpy(), half.numpy()))

    z = torch.zeros(2, dtype=torch.float64)
    full = sdf_grid(box, z, 40, coarse_to_fine=False)
    fast = sdf_grid(box, z, 40, coarse_to_fine=True)
    assert np.array_equal(np.sign(full), np.sign(fast))
    near = np.abs(full) < 2 * (2 / 39)
    assert np.array_equal(full[near], fast[near])
    a = extract_mesh(box, z, 40, coarse_to_fine=False)
    b = extract_mesh(box, z, 40, coarse_to_fine=True)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)


def test_chunking_does_not_change_the_grid():
    f = sphere(0.4, (0.1, 0.0, -0.1))
    z = torch.zeros(1)
    assert np.array_equal(sdf_grid(f, z, 20, chunk=7, coarse_to_fine=False),
                          sdf_grid(f, z, 20, chunk=100_000, coarse_to_fine=False))


def test_largest_component_keeps_the_bigger_sphere():
    big, small = sphere(0.4, (-0.45, 0, 0)), sphere(0.2, (0.6, 0, 0))

    def two(x, z):
        return torch.minimum(big(x, z), small(x, z))

    both = extract_mesh(two, torch.zeros(1), 40, largest_component=False)
    one = extract_mesh(two, torch.zeros(1), 40, largest_component=True)
    assert len(trimesh.Trimesh(*both).split(only_watertight=False)) == 2
    assert len(one.faces) < len(both.faces)
    assert np.all(one.vertices[:, 0] < 0.0)  # only the big sphere, centred at x = -0.45


def test_small_floaters_are_dropped_detached_parts_kept():
    parts = [sphere(0.4, (-0.45, 0, 0)), sphere(0.2, (0.6, 0, 0)), sphere(0.06, (0.0, 0.8, 0.0))]

    def three(x, z):
        return torch.stack([p(x, z) for p in parts]).min(0).values

    every = extract_mesh(three, torch.zeros(1), 48)
    kept = extract_mesh(three, torch.zeros(1), 48, min_component_fraction=0.02)
    assert len(trimesh.Trimesh(*every).split(only_watertight=False)) == 3
    split = trimesh.Trimesh(*kept).split(only_watertight=False)
    assert len(split) == 2  # the floater of radius 0.06 (< 2% of the faces) went, the detached sphere stayed
    assert all(np.linalg.norm(p.vertices - [0, 0.8, 0], axis=1).min() > 0.3 for p in split)


def test_empty_level_set_is_a_clear_error():
    with pytest.raises(EmptyLevelSetError, match="empty level set"):
        extract_mesh(lambda x, z: x.norm(dim=-1) + 1.0, torch.zeros(1), 16)
    with pytest.raises(EmptyLevelSetError):
        extract_mesh(lambda x, z: -x.norm(dim=-1) - 0.1, torch.zeros(1), 16)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    ws = make_workspace(tmp_path_factory.mktemp("rec") / "ws")
    cfg = preset("tiny")
    cfg.regularizer.enabled = False
    cfg.train.steps = 80
    cfg.train.checkpoint_every = 80
    train_stage(ws, cfg)
    return ws, cfg


def test_fit_latent_lowers_the_loss_and_leaves_weights(trained):
    ws, cfg = trained
    model = load_trained(ws, cfg)
    before = [p.clone() for p in model.decoder.parameters()]
    samples = load_samples(ws.samples("sphere_t"))
    gen = torch.Generator().manual_seed(0)
    z0 = torch.zeros(cfg.model.latent_size)
    with torch.no_grad():
        loss0 = float((model.decoder(samples.points, z0) - samples.sdf).square().mean())
    res = fit_latent(model.decoder, samples, steps=60, lr=1e-2, samples_per_step=1024, prior_weight=1e-5,
                     generator=gen)
    with torch.no_grad():
        loss1 = float((model.decoder(samples.points, res.latent) - samples.sdf).square().mean())
    assert loss1 < 0.5 * loss0
    assert res.latent.shape == (cfg.model.latent_size,)
    assert all(torch.equal(a, b) for a, b in zip(before, model.decoder.parameters()))


def test_fit_stage_exports_fits_skips_and_shards(trained, tmp_path):
    ws, cfg = trained
    ws.latent("box_a").unlink()  # train wrote the trained codes; fit exports a missing one again
    report = fit_stage(ws, cfg)
    assert report["fitted"] == ["sphere_t"] and report["exported"] == ["box_a"]
    model = load_trained(ws, cfg)
    for i, sid in enumerate(model.train_ids):
        assert np.array_equal(np.load(ws.latent(sid)), model.latents[i].numpy())
    z = np.load(ws.latent("sphere_t"))
    assert z.shape == (cfg.model.latent_size,) and z.dtype == np.float32
    again = fit_stage(ws, cfg)
    assert again["skipped"] == ["sphere_t"] and again["fitted"] == [] and again["exported"] == []
    forced = fit_stage(ws, cfg, shape_ids=["sphere_t"], force=True)
    assert np.array_equal(np.load(ws.latent("sphere_t")), z)  # seeded by id: same result
    assert forced["fitted"] == ["sphere_t"]
    assert fit_stage(ws, cfg, shard=(1, 2), force=True)["fitted"] == []  # the one test shape is in shard 0
    with pytest.raises(WorkspaceError, match="unknown shape id"):
        fit_stage(ws, cfg, shape_ids=["nope"])


def test_fit_stage_reports_a_shape_without_samples(trained, tmp_path):
    ws, cfg = trained
    other = make_workspace(tmp_path / "ws", shapes=[("s", "sphere", 0.5, "train"), ("t", "sphere", 0.6, "test")])
    for p in ws.checkpoints_dir.glob("last.pt"):
        other.checkpoints_dir.mkdir(parents=True, exist_ok=True)
        (other.checkpoints_dir / "last.pt").write_bytes(p.read_bytes())
    other.samples("t").unlink()
    report = fit_stage(other, cfg)
    assert "t" in report["failed"] and "t.npz: no SDF samples" in report["failed"]["t"]
    assert not other.latent("t").exists()


def test_reconstruct_and_interpolate_stages(trained, tmp_path):
    ws, cfg = trained
    fit_stage(ws, cfg)
    report = reconstruct_stage(ws, cfg)
    assert sorted(report["done"]) == ["box_a", "box_b", "sphere_a", "sphere_b", "sphere_t"]
    mesh = trimesh.load(ws.reconstruction("sphere_b"), force="mesh")
    meta = json.loads(ws.reconstruction_meta("sphere_b").read_text())
    assert meta["center"] == [0.0, 0.0, 0.0] and meta["scale"] == 1.0 and meta["frame"] == "normalised"
    radii = np.linalg.norm(mesh.vertices, axis=1)
    assert 0.55 < np.median(radii) < 0.85  # trained on a sphere of radius 0.7
    assert reconstruct_stage(ws, cfg, shape_ids=["sphere_b"])["skipped"] == ["sphere_b"]
    paths = interpolate_stage(ws, cfg, "sphere_a", "sphere_b", steps=3, out=tmp_path / "interp")
    assert [p.split("/")[-1] for p in paths] == ["t_000.ply", "t_001.ply", "t_002.ply"]
    r = [np.median(np.linalg.norm(trimesh.load(p, force="mesh").vertices, axis=1)) for p in paths]
    assert r[0] < r[1] < r[2]  # radius 0.45 -> 0.7
    with pytest.raises(WorkspaceError, match="no code for shape 'box_x'|unknown shape"):
        reconstruct_stage(ws, cfg, shape_ids=["box_x"])


def test_reconstruct_reports_an_empty_level_set(trained, monkeypatch):
    ws, cfg = trained
    import genanalysis.model.reconstruct as rec

    def empty(*args, **kwargs):  # a code that decodes to nothing
        return extract_mesh(lambda x, z: x.norm(dim=-1) + 1.0, torch.zeros(1), 16)

    monkeypatch.setattr(rec, "extract_mesh", empty)
    np.save(ws.latent("sphere_a"), np.zeros(cfg.model.latent_size, np.float32))
    read = lambda i: ws.reconstruction(i).read_bytes() if ws.reconstruction(i).exists() else None  # noqa: E731
    before = read("sphere_b")
    report = reconstruct_stage(ws, cfg, shape_ids=["sphere_a", "sphere_b"], force=True)
    assert report["done"] == [] and set(report["failed"]) == {"sphere_a", "sphere_b"}
    assert "sphere_a.ply: empty level set" in report["failed"]["sphere_a"]
    # sphere_a's code changed: a mesh of the old code is not left to be read as current
    assert not ws.reconstruction("sphere_a").exists() and not ws.reconstruction_meta("sphere_a").exists()
    assert read("sphere_b") == before  # same inputs, forced: nothing half-written, nothing removed


def test_cli_fit_and_reconstruct(trained, capsys):
    ws, _ = trained
    assert main(["fit", "--workspace", str(ws.root), "--force"]) == 0
    assert main(["reconstruct", "--workspace", str(ws.root), "--shapes", "sphere_t", "--resolution", "24",
                 "--force"]) == 0
    assert json.loads(ws.reconstruction_meta("sphere_t").read_text())["resolution"] == 24
    assert main(["reconstruct", "--workspace", str(ws.root / "missing")]) == 2
    assert "no shape list" in capsys.readouterr().err
