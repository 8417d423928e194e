"""`genanalysis run` end to end: a two-iteration smoke test on four procedural chairs (tiny preset)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from genanalysis.cli import main
from genanalysis.config import apply_overrides, preset
from genanalysis.errors import ConfigError
from genanalysis.pipeline import run_pipeline
from genanalysis.workspace import Workspace


def _cfg():
    return apply_overrides(preset("tiny"), ["train.steps=2", "train.checkpoint_every=2", "data.test_count=1",
                                            "tto.steps=1"])


def test_run_end_to_end_then_resume(tmp_path, capsys):
    root = tmp_path / "ws"
    lines: list[str] = []
    results = run_pipeline("builtin:chair:4", root, _cfg(), log=lines.append)
    names = [r.name for r in results]
    assert names[:10] == ["prepare", "train", "fit", "tto", "reconstruct", "analyze", "match", "segment",
                          "export-labels", "evaluate chamfer-l2"]
    assert {"evaluate procedural-gt", "evaluate coseg-vote", "evaluate coseg-daenet"} <= set(names)
    assert not any(r.failed for r in results), [r.failed for r in results if r.failed]
    ws = Workspace(root)
    records = ws.read_shapes()
    assert len(records) == 4 and sum(r["split"] == "test" for r in records) == 1
    assert ws.tto_checkpoint.exists()
    for rec in records:
        i = rec["id"]
        for path in (ws.samples(i), ws.latent(i), ws.reconstruction(i), ws.analysis(i), ws.segmentation_labels(i),
                     ws.segmentation_input_labels(i), ws.segmentation_ply(i)):
            assert path.exists(), path
        labels = (ws.exported_labels_dir / f"{i}.txt").read_text().split()
        assert len(labels) == rec["num_faces"]  # one label per input face
        assert all(v.lstrip("-").isdigit() for v in labels)
        assert any(ws.matches_dir.glob(f"{i}__*.npz"))
    summary = json.loads(ws.segmentation_summary.read_text())
    assert summary["ids"] == [r["id"] for r in records]
    metrics = json.loads(ws.metrics_json.read_text())
    for name in ("chamfer-l2", "procedural-gt", "coseg-vote", "coseg-daenet"):
        assert metrics[name]["protocol"] == name
    assert np.isfinite(metrics["procedural-gt"]["mean_error"])
    assert 0 <= metrics["procedural-gt"]["coseg_vote"] <= 1

    # a second run finds everything done
    mtimes = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file() and "logs" not in p.parts}
    again = run_pipeline("builtin:chair:4", root, _cfg(), log=lines.append)
    assert all(r.skipped for r in again), [r.name for r in again if not r.skipped]
    changed = [p for p, t in mtimes.items() if p.exists() and p.stat().st_mtime_ns != t
               and p.name not in ("config.json", "shapes.json")]
    assert not changed, changed

    # the CLI prints the headline numbers
    assert main(["run", "--data", "builtin:chair:4", "--workspace", str(root), "--preset", "tiny",
                 "--set", "train.steps=2", "--set", "data.test_count=1", "--set", "tto.steps=1",
                 "--set", "train.checkpoint_every=2"]) == 0
    out = capsys.readouterr().out
    assert "procedural-gt correspondence error" in out and "co-seg mIoU" in out

    # a copy that keeps no modification times, used from another folder, keeps its state
    import os
    import shutil

    moved = tmp_path / "moved"
    shutil.copytree(root, moved, copy_function=shutil.copyfile)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    cwd = os.getcwd()
    os.chdir(elsewhere)
    try:
        again = run_pipeline("builtin:chair:4", moved, _cfg(), log=lines.append)
        assert main(["evaluate", "--workspace", str(moved), "--protocol", "procedural-gt"]) == 0
    finally:
        os.chdir(cwd)
    assert all(r.skipped for r in again), [r.name for r in again if not r.skipped]
    assert json.loads((moved / "metrics.json").read_text()) == json.loads(ws.metrics_json.read_text())
    # another collection in this workspace is refused, before anything is written
    before = ws.shapes_json.read_text()
    assert main(["run", "--data", "builtin:table:3", "--workspace", str(root), "--preset", "tiny"]) == 2
    assert "holds another collection" in capsys.readouterr().err and ws.shapes_json.read_text() == before


def test_run_bad_override(tmp_path, capsys):
    code = main(["run", "--data", "builtin:chair:2", "--workspace", str(tmp_path / "ws"), "--preset", "tiny",
                 "--set", "segment.bogus=1"])
    assert code == 2
    err = capsys.readouterr().err
    assert "unknown key 'segment.bogus'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "ws").exists()


@pytest.mark.parametrize("item, message", [
    ("segment.embedding_columns=0", "embedding_columns"),
    ("segment.min_parts=1", "min_parts"),
    ("segment.num_oversegments=-3", "num_oversegments"),
    ("match.num_steps=-1", "num_steps"),
    ("device=\"banana\"", "device"),
    ("segment.input_smoothness=-1", "input_smoothness"),
    ("segment.input_mapping=\"nearest\"", "input_mapping"),
])
def test_stage_iv_mapping_settings_are_validated(item, message):
    with pytest.raises(ConfigError, match=message):
        apply_overrides(preset("tiny"), [item])


def test_version_and_workspace_flag_of_report_and_render(tmp_path, capsys):
    from genanalysis import __version__

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.strip() == f"genanalysis {__version__}"
    missing = str(tmp_path / "nowhere")
    for argv in (["report", missing], ["report", "--workspace", missing],
                 ["render", "--workspace", missing, "--shape", "a", "--what", "labels", "--out", str(tmp_path / "a.png")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "nowhere" in err and "Traceback" not in err, (argv, err)
    assert main(["report", missing, "--workspace", str(tmp_path / "other")]) == 2
    assert "two different workspaces" in capsys.readouterr().err
    assert main(["report"]) == 2
    assert "--workspace" in capsys.readouterr().err


def test_an_invalid_device_is_refused_before_anything_is_written(tmp_path, capsys):
    root = tmp_path / "ws"
    assert main(["run", "--data", "builtin:chair:2", "--workspace", str(root), "--preset", "tiny",
                 "--device", "banana"]) == 2
    assert "'device' must be cpu, cuda or cuda:<index>" in capsys.readouterr().err
    assert not root.exists()


@pytest.mark.parametrize("command", ["evaluate", "segment", "match", "analyze"])
def test_every_config_command_takes_set(tmp_path, capsys, command):
    assert main([command, "--workspace", str(tmp_path / "ws"), "--set", "segment.bogus=1"]) == 2
    assert "unknown key 'segment.bogus'" in capsys.readouterr().err
    assert not (tmp_path / "ws").exists()


def test_run_that_skipped_a_shape_says_so_and_exits_3(tmp_path, capsys):
    import trimesh

    from genanalysis.cli import EXIT_SKIPPED

    folder = tmp_path / "shapes"
    folder.mkdir()
    for k, mesh in enumerate([trimesh.creation.box(), trimesh.creation.icosphere(subdivisions=2),
                              trimesh.creation.cylinder(radius=0.4, height=1.0)]):
        mesh.export(folder / f"s{k}.off")
    (folder / "z_garbage.off").write_text("OFF\n3 1 0\n0 0 0\nnot a number\n")
    ws = tmp_path / "ws"
    code = main(["run", "--data", str(folder), "--workspace", str(ws), "--preset", "tiny", "--quiet",
                 "--set", "train.steps=2", "--set", "train.checkpoint_every=2", "--set", "analysis.max_components=20",
                 "--set", "match.max_residual=1.0"])
    captured = capsys.readouterr()
    assert code == EXIT_SKIPPED == 3
    assert "z_garbage.off" in captured.err and "skipped: 1 prepare" in captured.out
    assert f"results in {ws}" in captured.out and f"genanalysis report --workspace {ws}" in captured.out
    assert "\r" not in captured.err  # --quiet: no progress bars


def test_evaluate_help_lists_every_protocol(capsys, monkeypatch):
    from genanalysis.cli import PROTOCOL_NAMES
    from genanalysis.evaluation.stage import PROTOCOLS

    assert set(PROTOCOL_NAMES) == set(PROTOCOLS)
    monkeypatch.setenv("COLUMNS", "400")  # no line wrapping inside a hyphenated name
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert all(name in out for name in PROTOCOLS)


def test_every_flag_of_every_command_has_help_text():
    import argparse

    from genanalysis.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    missing = [f"{name} {a.option_strings or a.dest}" for name, p in sub.choices.items() for a in p._actions
               if not a.help]
    assert missing == []


def test_run_on_a_grown_collection_codes_analyses_and_segments_the_new_shapes(tmp_path):
    from genanalysis.workspace import Workspace

    root = tmp_path / "ws"
    cfg = apply_overrides(preset("tiny"), ["train.steps=4", "train.checkpoint_every=4", "analysis.max_components=20",
                                           "match.max_residual=1.0"])
    run_pipeline("builtin:chair:3", root, cfg, log=lambda s: None)
    ws = Workspace(root)
    trained = ws.last_checkpoint.read_bytes()
    run_pipeline("builtin:chair:4", root, cfg, log=lambda s: None)
    ids = [r["id"] for r in ws.read_shapes()]
    assert len(ids) == 4 and ws.last_checkpoint.read_bytes() == trained  # the new chair is fitted, not trained on
    for i in ids:
        assert ws.latent(i).exists() and ws.analysis(i).exists() and ws.segmentation_input_labels(i).exists(), i
    assert len(json.loads(ws.segmentation_summary.read_text())["ids"]) == 4


def test_the_same_command_twice_gives_the_same_figures(tmp_path):
    cfg = apply_overrides(preset("tiny"), ["train.steps=6", "train.checkpoint_every=6", "analysis.max_components=20",
                                           "match.max_residual=1.0"])
    runs = []
    for name in ("a", "b"):
        run_pipeline("builtin:chair:3", tmp_path / name, cfg, log=lambda s: None)
        runs.append(json.loads((tmp_path / name / "metrics.json").read_text()))
        assert (tmp_path / name / "logs" / "train.csv").read_text() == (tmp_path / "a" / "logs" / "train.csv").read_text()
    assert runs[0] == runs[1]
