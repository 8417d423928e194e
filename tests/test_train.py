"""Auto-decoder training: losses, checkpoints, exact resume, regulariser hook, NaN, DDP, bad input."""

from __future__ import annotations

import csv
import json
import socket

import numpy as np
import pytest
import torch

from genanalysis.cli import main
from genanalysis.config import preset
from genanalysis.errors import ConfigError, TrainingError, WorkspaceError
from genanalysis.model.checkpoint import load_checkpoint, load_trained
from genanalysis.model.losses import init_latents
from genanalysis.model.train import learning_rate, train_stage
from genanalysis.workspace import Workspace, atomic_save_npz

from test_model_workspace import make_workspace


def tiny(**train):
    cfg = preset("tiny")
    cfg.regularizer.enabled = False
    for k, v in train.items():
        setattr(cfg.train, k, v)
    return cfg


def read_log(ws):
    with open(ws.logs_dir / "train.csv") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    ws = make_workspace(tmp_path_factory.mktemp("trained") / "ws")
    cfg = tiny(steps=60)
    report = train_stage(ws, cfg)
    return ws, cfg, report


def test_training_lowers_the_data_loss_and_writes_everything(trained):
    ws, cfg, report = trained
    rows = read_log(ws)
    assert [int(r["step"]) for r in rows] == list(range(1, 61))
    assert list(rows[0]) == ["step", "data", "kl", "reg", "total", "lr"]
    first = np.mean([float(r["data"]) for r in rows[:5]])
    last = np.mean([float(r["data"]) for r in rows[-5:]])
    assert last < 0.5 * first
    # step decay: lr_decay_every = 50 in tiny
    assert float(rows[49]["lr"]) == pytest.approx(cfg.train.lr_net)
    assert float(rows[50]["lr"]) == pytest.approx(cfg.train.lr_net * cfg.train.lr_decay_factor)
    # total = data + kl_weight * kl (no regulariser)
    r = rows[10]
    assert float(r["total"]) == pytest.approx(float(r["data"]) + cfg.train.kl_weight * float(r["kl"]), rel=1e-5)
    assert sorted(p.name for p in ws.checkpoints_dir.glob("*.pt")) == [
        "last.pt", "step_20.pt", "step_40.pt", "step_60.pt"]
    state = load_checkpoint(ws.last_checkpoint, cfg)
    assert state["step"] == 60 and state["train_ids"] == ["sphere_a", "sphere_b", "box_a", "box_b"]
    assert state["latents"].shape == (4, cfg.model.latent_size)
    assert {"generator", "torch", "numpy", "python"} <= set(state["rng"][0])
    assert json.loads(ws.config_json.read_text())["train"]["steps"] == 60
    assert report["step"] == 60 and report["world_size"] == 1


def test_trained_model_separates_inside_from_outside(trained):
    ws, cfg, _ = trained
    model = load_trained(ws, cfg)
    z = model.latents[model.train_ids.index("sphere_b")]  # radius 0.7
    with torch.no_grad():
        assert model.decoder(torch.zeros(3), z) < 0
        assert model.decoder(torch.tensor([0.95, 0.0, 0.0]), z) > 0
    assert not any(p.requires_grad for p in model.decoder.parameters())


def test_learning_rate_step_decay():
    assert learning_rate(1.0, 1, 10, 0.5) == 1.0
    assert learning_rate(1.0, 10, 10, 0.5) == 1.0
    assert learning_rate(1.0, 11, 10, 0.5) == 0.5
    assert learning_rate(1.0, 25, 10, 0.5) == 0.25


def test_resume_reproduces_an_uninterrupted_run(tmp_path):
    cfg = tiny(steps=20, checkpoint_every=10)
    a = make_workspace(tmp_path / "a")
    b = make_workspace(tmp_path / "b")
    train_stage(a, cfg, max_steps=10)
    assert load_checkpoint(a.last_checkpoint)["step"] == 10
    train_stage(a, cfg, resume=True)
    train_stage(b, cfg)
    la, lb = read_log(a), read_log(b)
    assert len(la) == len(lb) == 20
    for ra, rb in zip(la, lb):
        for key in ("data", "kl", "total"):
            assert float(ra[key]) == pytest.approx(float(rb[key]), rel=1e-6, abs=1e-9)
    sa, sb = load_checkpoint(a.last_checkpoint), load_checkpoint(b.last_checkpoint)
    for key in sa["decoder"]:
        assert torch.allclose(sa["decoder"][key], sb["decoder"][key], atol=1e-6), key
    assert torch.allclose(sa["latents"], sb["latents"], atol=1e-6)
    # resuming a finished run does nothing
    assert train_stage(a, cfg, resume=True)["step"] == 20


class GradNormTerm:
    """A stand-in regulariser: mean |grad_x g|^2 at random points (double backward), counting calls."""

    def __init__(self, fail_at: int | None = None):
        self.calls = 0
        self.fail_at = fail_at

    def __call__(self, decoder, latents, generator):
        self.calls += 1
        assert latents.ndim == 2 and not latents.requires_grad
        x = (torch.rand(64, 3, generator=generator) * 2 - 1).requires_grad_(True)
        z = latents[torch.randint(len(latents), (1,), generator=generator)[0]]
        (gx,) = torch.autograd.grad(decoder(x, z).sum(), x, create_graph=True)
        value = gx.square().sum(dim=1).mean()
        if self.fail_at is not None and self.calls >= self.fail_at:
            return value * float("nan")
        return value


def test_regularizer_hook_weight_schedule_and_log(tmp_path):
    ws = make_workspace(tmp_path / "ws")
    cfg = tiny(steps=12, checkpoint_every=100)
    cfg.regularizer.every, cfg.regularizer.start_step, cfg.regularizer.weight = 3, 4, 0.5
    term = GradNormTerm()
    train_stage(ws, cfg, regularizer=term)
    rows = read_log(ws)
    applied = [int(r["step"]) for r in rows if r["reg"] != ""]  # empty where not computed
    assert applied == [4, 7, 10] and term.calls == 3
    r = rows[3]
    expected = float(r["data"]) + cfg.train.kl_weight * float(r["kl"]) + 0.5 * float(r["reg"])
    assert float(r["total"]) == pytest.approx(expected, rel=1e-5)


def test_regularizer_enabled_builds_the_aaap_term(tmp_path, monkeypatch):
    import genanalysis.model.train as train_module

    ws = make_workspace(tmp_path / "ws")
    cfg = tiny(steps=3)
    cfg.regularizer.enabled, cfg.regularizer.every = True, 1
    seen = {}

    def make_training_regularizer(c, surface):
        seen["surface"] = surface
        return GradNormTerm()

    monkeypatch.setattr(train_module, "make_training_regularizer", make_training_regularizer)
    train_stage(ws, cfg)
    assert seen["surface"].shape == (4, 600, 3)
    assert all(float(r["reg"]) > 0 for r in read_log(ws))


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path):
    ws = make_workspace(tmp_path / "ws")
    cfg = tiny(steps=20, checkpoint_every=5)
    cfg.regularizer.every = 1
    with pytest.raises(TrainingError, match="non-finite at step 7") as err:
        train_stage(ws, cfg, regularizer=GradNormTerm(fail_at=7))
    assert str(ws.last_checkpoint) in str(err.value)
    state = load_checkpoint(ws.last_checkpoint, cfg)
    assert state["step"] == 5
    assert all(torch.isfinite(v).all() for v in state["decoder"].values())
    assert [int(r["step"]) for r in read_log(ws)] == list(range(1, 7))
    assert not list(ws.checkpoints_dir.glob(".*"))  # no temporary files left


def test_huge_learning_rate_stops_with_a_training_error(tmp_path):
    ws = make_workspace(tmp_path / "ws")
    cfg = tiny(steps=30, checkpoint_every=10, lr_net=1e6, lr_latent=1e6)
    cfg.train.loss = "l2"  # the clamped L1's bounded values and gradients need far longer to diverge
    with pytest.raises(TrainingError, match="non-finite at step .*no checkpoint was written yet") as err:
        train_stage(ws, cfg)
    assert str(err.value).startswith(str(ws.checkpoints_dir))
    assert not ws.last_checkpoint.exists()


def test_checkpoint_from_another_config_is_refused(trained, tmp_path):
    ws, cfg, _ = trained
    other = tiny(steps=60)
    other.model.width = 48
    with pytest.raises(WorkspaceError, match="another model config") as err:
        load_trained(ws, other)
    assert "last.pt" in str(err.value) and "width=32" in str(err.value)
    with pytest.raises(WorkspaceError, match="another model config"):
        train_stage(ws, other, resume=True)


def test_bad_workspaces(tmp_path):
    cfg = tiny(steps=2)
    with pytest.raises(WorkspaceError, match="shapes.json: no shape list"):
        train_stage(tmp_path / "empty", cfg)
    ws = make_workspace(tmp_path / "ws")
    ws.samples("box_a").unlink()
    with pytest.raises(WorkspaceError, match="box_a.npz: no SDF samples"):
        train_stage(ws, cfg)
    atomic_save_npz(ws.samples("box_a"), points=np.zeros((0, 3), np.float32), sdf=np.zeros(0, np.float32))
    with pytest.raises(WorkspaceError, match="box_a.npz: samples file holds no SDF samples"):
        train_stage(ws, cfg)
    ws.write_shapes([{"id": "x", "split": "test"}])
    with pytest.raises(WorkspaceError, match="no shapes of split 'train'"):
        train_stage(ws, cfg)
    assert not ws.last_checkpoint.exists()
    with pytest.raises(WorkspaceError, match="last.pt: no checkpoint"):
        train_stage(make_workspace(tmp_path / "ws2"), cfg, resume=True)


def test_cuda_asked_without_cuda_is_a_config_error(tmp_path):
    if torch.cuda.is_available():
        pytest.skip("CUDA is present here")
    cfg = tiny(steps=2)
    cfg.device = "cuda"
    with pytest.raises(ConfigError, match="CUDA is not available"):
        train_stage(make_workspace(tmp_path / "ws"), cfg)


def test_cli_reports_bad_config_files(tmp_path, capsys):
    ws = make_workspace(tmp_path / "ws")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"preset": "tiny", "train": {"stepz": 3}}))
    assert main(["train", "--workspace", str(ws.root), "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"genanalysis: error: {bad}: unknown key 'train.stepz'"
    bad.write_text(json.dumps({"preset": "tiny", "train": {"steps": "many"}}))
    assert main(["train", "--workspace", str(ws.root), "--config", str(bad)]) == 2
    assert "'train.steps' must be an integer" in capsys.readouterr().err
    assert not ws.checkpoints_dir.exists()


def test_cli_train_runs(tmp_path, capsys):
    ws = make_workspace(tmp_path / "ws")
    good = tmp_path / "cfg.json"
    good.write_text(json.dumps({"preset": "tiny", "regularizer": {"enabled": False}}))
    assert main(["train", "--workspace", str(ws.root), "--config", str(good), "--max-steps", "3"]) == 0
    assert load_checkpoint(ws.last_checkpoint)["step"] == 3


# ------------------------------------------------------------------ DDP (2 CPU processes, gloo)
class DigestTerm:
    """Records a digest of the decoder weights every step (per rank), contributes 0."""

    def __init__(self, out):
        self.out = out
        self.digests = []

    def __call__(self, decoder, latents, generator):
        with torch.no_grad():
            self.digests.append([float(p.double().sum()) for p in decoder.parameters()])
        if len(self.digests) == 1:
            self.first_latents = latents.clone()
        torch.save({"digests": self.digests, "latents": self.first_latents}, self.out)
        return next(decoder.parameters()).sum() * 0.0


def _ddp_worker(rank, world, port, root, out_dir):
    import os

    torch.set_num_threads(1)
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    cfg = tiny(steps=6, checkpoint_every=3)
    cfg.regularizer.weight, cfg.regularizer.every = 1.0, 1
    train_stage(root, cfg, regularizer=DigestTerm(f"{out_dir}/rank{rank}.pt"))


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_two_cpu_processes_keep_identical_weights(tmp_path):
    import torch.multiprocessing as mp

    ws = make_workspace(tmp_path / "ws")
    mp.spawn(_ddp_worker, args=(2, _free_port(), str(ws.root), str(tmp_path)), nprocs=2, join=True)
    r0 = torch.load(tmp_path / "rank0.pt")
    r1 = torch.load(tmp_path / "rank1.pt")
    assert len(r0["digests"]) == len(r1["digests"]) == 6
    assert r0["digests"] == r1["digests"]  # same weights on both ranks at every step
    assert r0["digests"][0] != r0["digests"][-1]  # and they did train
    state = load_checkpoint(ws.last_checkpoint)
    assert state["world_size"] == 2 and state["step"] == 6 and len(state["opt_latent"]) == 2
    # rank r owns shapes r, r+2, ... and starts from their rows of the one initial draw
    cfg = tiny()
    init = init_latents(4, cfg.model.latent_size, cfg.train.latent_init_std, torch.Generator().manual_seed(0))
    assert torch.equal(r0["latents"], init[0::2]) and torch.equal(r1["latents"], init[1::2])
    assert state["latents"].shape == init.shape and not torch.allclose(state["latents"], init)
    assert [int(r["step"]) for r in read_log(Workspace(ws.root))] == list(range(1, 7))
    with pytest.raises(WorkspaceError, match="made by 2 processes"):
        train_stage(ws, tiny(steps=8, checkpoint_every=3), resume=True)


def test_training_is_never_lost_nor_mixed(tmp_path, capsys):
    ws = make_workspace(tmp_path / "ws")
    cfg = tiny(steps=10, checkpoint_every=5)
    train_stage(ws, cfg)
    assert {p.name for p in ws.checkpoints_dir.glob("*.pt")} == {"step_5.pt", "step_10.pt", "last.pt"}
    before = ws.last_checkpoint.read_bytes()
    # a second run without --resume or --force refuses and leaves everything as it was
    with pytest.raises(WorkspaceError, match="--resume.*--force"):
        train_stage(ws, cfg)
    assert ws.last_checkpoint.read_bytes() == before
    # last.pt gone and step_10.pt damaged: resume from the newest step file that loads, and say so
    ws.last_checkpoint.unlink()
    ws.checkpoint(10).write_bytes(ws.checkpoint(10).read_bytes()[:100])
    assert train_stage(ws, tiny(steps=15, checkpoint_every=5), resume=True)["step"] == 15
    assert "resuming from step_5.pt (step 5)" in capsys.readouterr().out
    assert load_checkpoint(ws.last_checkpoint, cfg)["step"] == 15
    # --force starts again and removes the old run's checkpoints first
    train_stage(ws, tiny(steps=4, checkpoint_every=4), force=True)
    assert {p.name for p in ws.checkpoints_dir.glob("*.pt")} == {"step_4.pt", "last.pt"}
    # nothing loads: one error naming the folder
    for path in ws.checkpoints_dir.glob("*.pt"):
        path.write_bytes(b"junk")
    with pytest.raises(WorkspaceError, match="no checkpoint loads"):
        train_stage(ws, cfg, resume=True)


def test_train_writes_the_trained_codes_where_the_later_stages_read_them(tmp_path):
    from genanalysis.model.reconstruct import read_latent

    ws = make_workspace(tmp_path / "ws")
    cfg = tiny(steps=6, checkpoint_every=3)
    train_stage(ws, cfg)
    state = load_checkpoint(ws.last_checkpoint, cfg)
    for shape_id, code in zip(state["train_ids"], state["latents"]):
        np.testing.assert_array_equal(read_latent(ws, shape_id), code.float().numpy())
