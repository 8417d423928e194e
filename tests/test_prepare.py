"""The prepare stage: samples, shapes.json, resuming, shards, bad shapes, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from genanalysis.cli import main
from genanalysis.config import preset
from genanalysis.errors import ConfigError, WorkspaceError
from genanalysis.sdf.normalize import Normalization, denormalize
from genanalysis.sdf.prepare import prepare_stage

KEYS = {"points", "sdf", "surface_points", "surface_normals", "center", "scale"}


def _cfg(num_samples: int = 5000):
    cfg = preset("tiny")
    cfg.data.num_samples = num_samples
    cfg.data.num_surface = 500
    return cfg


@pytest.fixture
def meshes(tmp_path):
    folder = tmp_path / "meshes"
    folder.mkdir()
    shapes = {
        "a_box": trimesh.creation.box(extents=(2.0, 1.0, 0.5)),
        "b_sphere": trimesh.creation.icosphere(subdivisions=2, radius=3.0),
        "c_cylinder": trimesh.creation.cylinder(radius=0.5, height=2.0, sections=24),
        "d_capsule": trimesh.creation.capsule(height=1.0, radius=0.4),
    }
    for i, (name, mesh) in enumerate(shapes.items()):
        mesh.apply_translation((10.0 * i, -3.0, 1.0))
        mesh.export(folder / f"{name}.off")
    return folder, shapes


def _no_temp_files(root: Path) -> bool:
    return not [p for p in root.rglob("*") if ".tmp" in p.name]


def test_prepare_writes_samples_records_and_config(meshes, tmp_path):
    folder, shapes = meshes
    ws = tmp_path / "ws"
    report = prepare_stage(str(folder), ws, _cfg(), test_count=1, progress=False)
    assert report.failed == {} and len(report.done) == 4 and report["shapes"] == 4
    records = json.loads((ws / "shapes.json").read_text())
    assert [r["id"] for r in records] == sorted(shapes)
    assert [r["split"] for r in records] == ["train", "train", "train", "test"]
    config = json.loads((ws / "config.json").read_text())
    assert config["data"]["num_samples"] == 5000 and config["data"]["test_count"] == 1
    for r in records:
        mesh = shapes[r["id"]]
        with np.load(ws / "samples" / f"{r['id']}.npz") as z:
            assert set(z.files) == KEYS
            assert all(z[k].dtype == np.float32 for k in KEYS)
            assert z["points"].shape == (5000, 3) and z["sdf"].shape == (5000,)
            assert z["surface_points"].shape == z["surface_normals"].shape == (500, 3)
            np.testing.assert_allclose(z["center"], r["center"], rtol=1e-6)
            assert float(z["scale"]) == pytest.approx(r["scale"], rel=1e-6)
            # the stored normalisation maps the surface samples back onto the input mesh
            back = denormalize(z["surface_points"], Normalization(np.array(r["center"]), r["scale"]))
            _, dist, _ = trimesh.proximity.closest_point(mesh, back)
            assert dist.max() < 1e-5 * mesh.scale
            assert np.abs(z["surface_points"]).max() <= 1 / 1.03 + 1e-6
            inside = mesh.contains(denormalize(z["points"][::20], Normalization(np.array(r["center"]), r["scale"])))
            assert (inside == (z["sdf"][::20] < 0)).mean() > 0.99
        assert r["source_path"] == str((folder / f"{r['id']}.off").resolve())
        assert r["num_faces"] == len(mesh.faces) and r["num_points"] == len(mesh.vertices)
        assert r["kind"] == "mesh" and r["watertight"] is True and r["sign"] == "winding_number"
    assert _no_temp_files(ws)


def test_prepare_resumes_and_force_redoes(meshes, tmp_path):
    folder, _ = meshes
    ws = tmp_path / "ws"
    prepare_stage(str(folder), ws, _cfg(), progress=False)
    stamps = {p.name: p.stat().st_mtime_ns for p in (ws / "samples").iterdir()}
    again = prepare_stage(str(folder), ws, _cfg(), progress=False)
    assert len(again.done) == 0 and len(again.skipped) == 4
    assert stamps == {p.name: p.stat().st_mtime_ns for p in (ws / "samples").iterdir()}
    forced = prepare_stage(str(folder), ws, _cfg(), force=True, progress=False)
    assert len(forced.done) == 4
    assert all(p.stat().st_mtime_ns != stamps[p.name] for p in (ws / "samples").iterdir())
    # samples are a function of (seed, id): resampling gives the same arrays
    with np.load(ws / "samples" / "a_box.npz") as z:
        first = z["points"].copy()
    prepare_stage(str(folder), ws, _cfg(), force=True, progress=False)
    with np.load(ws / "samples" / "a_box.npz") as z:
        np.testing.assert_array_equal(z["points"], first)


def test_prepare_refuses_other_data_settings_without_force(meshes, tmp_path):
    folder, _ = meshes
    ws = tmp_path / "ws"
    prepare_stage(str(folder), ws, _cfg(), progress=False)
    with pytest.raises(WorkspaceError, match="num_samples"):
        prepare_stage(str(folder), ws, _cfg(num_samples=3000), progress=False)
    assert len(prepare_stage(str(folder), ws, _cfg(num_samples=3000), force=True, progress=False).done) == 4


def test_shards_together_give_all(meshes, tmp_path):
    folder, shapes = meshes
    ws = tmp_path / "ws"
    r0 = prepare_stage(str(folder), ws, _cfg(), shard=(0, 2), progress=False)
    listing0 = (ws / "shapes.json").read_text()
    assert len(r0.done) == 2 and len(r0["checked"]) == 2
    assert sorted(p.stem for p in (ws / "samples").iterdir()) == ["a_box", "c_cylinder"]
    r1 = prepare_stage(str(folder), ws, _cfg(), shard=(1, 2), progress=False)
    assert len(r1.done) == 2
    assert (ws / "shapes.json").read_text() == listing0
    assert sorted(p.stem for p in (ws / "samples").iterdir()) == sorted(shapes)
    # identical to an unsharded run
    whole = tmp_path / "whole"
    prepare_stage(str(folder), whole, _cfg(), progress=False)
    assert (whole / "shapes.json").read_text() == listing0
    for name in shapes:
        with np.load(ws / "samples" / f"{name}.npz") as a, np.load(whole / "samples" / f"{name}.npz") as b:
            np.testing.assert_array_equal(a["sdf"], b["sdf"])


def test_bad_shapes_are_skipped_and_reported(meshes, tmp_path, capsys):
    folder, _ = meshes
    (folder / "e_garbage.off").write_text("OFF\n3 1 0\n0 0 0\nnot a number\n")
    nan = trimesh.creation.box()
    nan.vertices[0, 0] = np.nan
    nan.export(folder / "f_nan.off")
    sheet = trimesh.creation.icosphere(subdivisions=2)
    sheet.update_faces(sheet.vertices[sheet.faces][:, :, 2].max(axis=1) < 0.0)
    sheet.export(folder / "g_open.off")
    ws = tmp_path / "ws"
    report = prepare_stage(str(folder), ws, _cfg(), progress=False)
    assert len(report.done) == 4 and len(report["failed"]) == 3
    err = capsys.readouterr().err
    for name in ("e_garbage.off", "f_nan.off", "g_open.off"):
        line = next(f for f in report.failed.values() if name in f)
        assert "\n" not in line and f"{name}: " in line
        assert name in err
    assert "not watertight after repair" in next(f for f in report.failed.values() if "g_open" in f)
    ids = [r["id"] for r in json.loads((ws / "shapes.json").read_text())]
    assert ids == ["a_box", "b_sphere", "c_cylinder", "d_capsule"]
    assert sorted(p.stem for p in (ws / "samples").iterdir()) == ids
    assert _no_temp_files(ws)


def test_repair_off_refuses_open_mesh(meshes, tmp_path, capsys):
    folder, _ = meshes
    box = trimesh.creation.box()
    box.update_faces(np.arange(1, 12))
    box.export(folder / "e_holed.off")
    cfg = _cfg()
    cfg.data.repair = False
    report = prepare_stage(str(folder), tmp_path / "off", cfg, progress=False)
    assert len(report["failed"]) == 1 and "repair is off" in next(iter(report.failed.values()))
    capsys.readouterr()
    report = prepare_stage(str(folder), tmp_path / "on", _cfg(), progress=False)
    assert report.failed == {} and list(report["repaired"]) == ["e_holed"]
    err = capsys.readouterr().err  # the repair is printed, not only recorded
    assert "genanalysis: e_holed: " in err and "filled holes" in err
    rec = next(r for r in json.loads((tmp_path / "on" / "shapes.json").read_text()) if r["id"] == "e_holed")
    assert rec["watertight"] is True and any("filled holes" in a for a in rec["repair"])


def test_test_count_must_leave_training_shapes(meshes, tmp_path):
    folder, _ = meshes
    with pytest.raises(ConfigError, match="no training shape"):
        prepare_stage(str(folder), tmp_path / "ws", _cfg(), test_count=4, progress=False)
    assert not (tmp_path / "ws" / "shapes.json").exists()


def test_workers_give_the_same_samples(meshes, tmp_path):
    folder, shapes = meshes
    prepare_stage(str(folder), tmp_path / "one", _cfg(), progress=False)
    report = prepare_stage(str(folder), tmp_path / "two", _cfg(), workers=2, progress=False)
    assert len(report.done) == 4
    for name in shapes:
        with np.load(tmp_path / "one" / "samples" / f"{name}.npz") as a, \
                np.load(tmp_path / "two" / "samples" / f"{name}.npz") as b:
            np.testing.assert_array_equal(a["sdf"], b["sdf"])


def test_cli_prepare_exit_codes(meshes, tmp_path, capsys):
    folder, _ = meshes
    config = tmp_path / "cfg.json"
    config.write_text(json.dumps({"preset": "tiny", "data": {"num_samples": 3000, "num_surface": 300}}))
    ws = tmp_path / "ws"
    assert main(["prepare", str(folder), "--workspace", str(ws), "--config", str(config), "--test-count", "1"]) == 0
    assert "prepared 4 shapes" in capsys.readouterr().out
    (folder / "z_bad.off").write_text("garbage")
    assert main(["prepare", str(folder), "--workspace", str(ws)]) == 1
    captured = capsys.readouterr()
    assert "z_bad.off" in captured.err and "sampled 0" in captured.out
    assert main(["prepare", str(tmp_path / "missing"), "--workspace", str(tmp_path / "ws2")]) == 2
    assert captured.err.count("\n") >= 1
    assert "missing" in capsys.readouterr().err


def _write_ply_points(path: Path, points: np.ndarray, normals: np.ndarray | None) -> None:
    from plyfile import PlyData, PlyElement

    names = ["x", "y", "z"] + (["nx", "ny", "nz"] if normals is not None else [])
    data = points if normals is None else np.concatenate([points, normals], axis=1)
    arr = np.empty(len(points), dtype=[(n, "f4") for n in names])
    for i, n in enumerate(names):
        arr[n] = data[:, i]
    PlyData([PlyElement.describe(arr, "vertex")]).write(str(path))


def test_prepare_point_clouds_with_and_without_normals(tmp_path):
    folder = tmp_path / "clouds"
    folder.mkdir()
    rng = np.random.default_rng(0)
    unit = rng.normal(size=(3000, 3))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    _write_ply_points(folder / "oriented.ply", 2.0 * unit + 5.0, unit)
    _write_ply_points(folder / "bare.ply", 2.0 * unit + 5.0, None)
    ws = tmp_path / "ws"
    report = prepare_stage(str(folder), ws, _cfg(), progress=False)
    assert report.failed == {} and len(report.done) == 2
    records = {r["id"]: r for r in json.loads((ws / "shapes.json").read_text())}
    assert records["oriented"]["sign"] == "normals" and records["bare"]["sign"] == "estimated_normals"
    assert records["oriented"]["kind"] == "pointcloud" and records["oriented"]["num_faces"] == 0
    for name in records:
        with np.load(ws / "samples" / f"{name}.npz") as z:
            radius = 1 / 1.03 * 2.0 / np.linalg.norm(2.0 * unit + 5.0 - records[name]["center"], axis=1).max()
            exact = np.linalg.norm(z["points"], axis=1) - radius
            clear = np.abs(exact) > 0.05
            assert (np.sign(z["sdf"][clear]) == np.sign(exact[clear])).all()
            assert (np.einsum("ij,ij->i", z["surface_normals"], z["surface_points"]) > 0).mean() > 0.99


def test_assign_splits_official_and_by_count():
    from genanalysis.sdf.prepare import assign_splits

    recs = [{"id": i, "official_split": s} for i, s in [("a", "train"), ("b", "val"), ("c", "test"), ("d", None)]]
    assign_splits(recs, test_count=3)
    assert [r["split"] for r in recs] == ["train", "train", "test", "train"]
    recs = [{"id": i, "official_split": None} for i in ("c", "a", "b")]
    assign_splits(recs, test_count=2)
    assert {r["id"]: r["split"] for r in recs} == {"a": "train", "b": "test", "c": "test"}


def test_prepare_shapenetpart_official_splits(data_root, tmp_path):
    src = data_root / "shapenetpart" / "shapenetcore_partanno_segmentation_benchmark_v0"
    report = prepare_stage(str(src), tmp_path / "ws", _cfg(num_samples=2000), test_count=5, progress=False)
    assert report.failed == {} and len(report.done) == 16
    records = {r["category"]: r for r in json.loads((tmp_path / "ws" / "shapes.json").read_text())}
    # README: Earphone, Rocket and Table are in the official test list, the rest in train
    assert sorted(c for c, r in records.items() if r["split"] == "test") == ["Earphone", "Rocket", "Table"]
    chair = records["Chair"]
    assert chair["kind"] == "pointcloud" and chair["sign"] == "estimated_normals"
    assert chair["labels"]["per"] == "point" and chair["labels"]["values"] == [1, 2, 3]
    assert chair["num_points"] == 2750 and Path(chair["source_path"]).is_file()


def test_prepare_builtin_family(tmp_path):
    ws = tmp_path / "ws"
    report = prepare_stage("builtin:chair:3", ws, _cfg(num_samples=2000), test_count=1, progress=False)
    assert report.failed == {} and len(report.done) == 3
    manifest = ws / "data" / "chair" / "manifest.json"
    stamp = manifest.stat().st_mtime_ns
    records = json.loads((ws / "shapes.json").read_text())
    assert [r["split"] for r in records] == ["train", "train", "test"]
    assert all(r["format"] == "procedural" and r["labels"]["per"] == "face" for r in records)
    again = prepare_stage("builtin:chair:3", ws, _cfg(num_samples=2000), test_count=1, progress=False)
    assert len(again.skipped) == 3 and manifest.stat().st_mtime_ns == stamp
    from genanalysis.errors import InputError

    for bad in ("builtin:", "builtin:chair:x", "builtin:chair:0"):
        with pytest.raises(InputError):
            prepare_stage(bad, tmp_path / "bad", _cfg(), progress=False)


def test_workspace_that_is_a_file_is_refused(meshes, tmp_path):
    folder, _ = meshes
    ws = tmp_path / "ws"
    ws.write_text("not a folder")
    with pytest.raises(WorkspaceError, match="is not a folder"):
        prepare_stage(str(folder), ws, _cfg(), progress=False)
    assert ws.read_text() == "not a folder"


def test_a_workspace_made_from_a_relative_path_reads_from_any_directory(tmp_path, monkeypatch):
    from genanalysis.segmentation.stage import read_input_shape
    from genanalysis.workspace import Workspace

    (tmp_path / "here").mkdir()
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "here")
    prepare_stage("builtin:chair:2", "ws", preset("tiny"))
    monkeypatch.chdir(tmp_path / "elsewhere")
    records = Workspace(tmp_path / "here" / "ws").read_shapes()
    for record in records:
        assert all(Path(v).is_absolute() for v in record["files"].values())
        assert len(read_input_shape(record).faces) == record["num_faces"]
