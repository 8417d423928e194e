"""The HTML report and the render command on small synthetic workspaces."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from genanalysis.cli import main
from genanalysis.errors import InputError, WorkspaceError
from genanalysis.viz import data
from genanalysis.viz.curves import read_train_log
from genanalysis.viz.report import MARKER, report_stage
from genanalysis.viz.synthetic import make_synthetic_workspace
from genanalysis.workspace import Workspace

SMALL = dict(count=3, n=100, steps=3)


def _imgs(index: Path) -> list[str]:
    return re.findall(r'<img src="([^"]+)"', index.read_text())


def _plots(index: Path) -> list[dict]:
    """The figure specs the page draws, in page order."""
    return [json.loads(m) for m in
            re.findall(r'<script type="application/json" data-plot="[^"]+">(.*?)</script>', index.read_text(), re.S)]


def _corr(index: Path) -> dict:
    return json.loads(re.search(r'<script type="application/json" id="corr-data">(.*?)</script>',
                                index.read_text(), re.S).group(1))


def _non_blank(path: Path) -> bool:
    a = np.asarray(Image.open(path).convert("RGB"))
    return len(np.unique(a.reshape(-1, 3), axis=0)) > 1


@pytest.fixture(scope="module")
def full_ws(tmp_path_factory) -> Workspace:
    return make_synthetic_workspace(tmp_path_factory.mktemp("ws") / "ws", **SMALL)


def test_full_report_is_one_file_with_every_section(full_ws, tmp_path):
    out = tmp_path / "rep.html"
    r = report_stage(full_ws.root, out, size=96)
    assert r.index == out and sorted(p.name for p in tmp_path.iterdir()) == ["rep.html"]
    assert r.sections == ["Collection", "Correspondences", "Shape variation", "Interpolation", "Training",
                          "Metrics"]
    assert r.notes == []
    text = out.read_text()
    assert MARKER in text and "Plotly" in text  # plotly.js inlined
    assert not re.search(r'<(script|link|img)[^>]+(src|href)="(?!data:)', text)  # nothing loaded from elsewhere
    srcs = _imgs(out)
    assert len(srcs) == r.images == 6 and all(s.startswith("data:image/png;base64,") for s in srcs)
    collection, fields, training = _plots(out)
    # one mesh trace per part across the three tables: 12 faces a box, the top part 0, four legs part 1
    meshes = {t["name"]: t for t in collection["data"] if t["type"] == "mesh3d"}
    assert sorted(meshes) == ["part 0", "part 1"]
    assert len(meshes["part 0"]["i"]) == 3 * 12 and len(meshes["part 1"]["i"]) == 3 * 48
    assert max(meshes["part 1"]["i"] + meshes["part 1"]["j"] + meshes["part 1"]["k"]) == len(meshes["part 1"]["x"]) - 1
    captions = next(t for t in collection["data"] if t.get("mode") == "text")["text"]
    assert captions[0] == "table_00 · table · IoU 0.900"
    # correspondences: each shape with its highest-mean-weight partner, weights as in the match file
    pairs = _corr(out)["pairs"]
    assert [(p["source"], p["target"]) for p in pairs] == [("table_00", "table_01"), ("table_01", "table_00"),
                                                          ("table_02", "table_01")]
    m = data.read_match(full_ws, "table_00", "table_01")
    assert pairs[0]["w"] == pytest.approx(m.weight, abs=1e-3) and pairs[0]["nearest"] == m.nearest.tolist()
    assert pairs[0]["sx"] == pytest.approx(m.source_points[:, 0], abs=1e-4)
    # fields: three fields, then the distance row, one button each
    labels = [b["label"] for b in fields["layout"]["updatemenus"][0]["buttons"]]
    assert labels == ["field 0 (λ = 0.01)", "field 1 (λ = 0.05)", "field 2 (λ = 0.2)", "distance from sample 0"]
    # training: the regulariser's panel holds only the steps where it was computed
    log = read_train_log(full_ws.train_log)
    reg = next(t for t in training["data"] if t["name"] == "reg")
    assert reg["x"] == log["step"][np.isfinite(log["reg"])].tolist() and len(reg["x"]) < len(log["step"])
    # metrics with direction and scale, interpolation rows with their times
    assert "Chamfer-L2 of the reconstructions" in text and "↓ lower is better" in text and "0.00123" in text
    assert "with the regulariser" in text and "without the regulariser" in text and "t = 0.50" in text


def test_best_pairs_pick_highest_mean_weight(full_ws):
    pairs, notes = data.best_pairs(full_ws, ["table_00", "table_01", "table_02"])
    assert notes == []
    assert [(p.source, p.target) for p in pairs] == [("table_00", "table_01"), ("table_01", "table_00"),
                                                   ("table_02", "table_01")]
    w = data.read_match(full_ws, "table_00", "table_01").weight
    assert pairs[0].mean_weight == pytest.approx(w.mean())


def test_report_before_segmentation_and_missing_sections(tmp_path):
    ws = make_synthetic_workspace(tmp_path / "ws", stages=("samples",), **SMALL)
    r = report_stage(ws.root, size=96)
    assert r.index == ws.report_html
    assert r.sections == ["Collection"]
    text = r.index.read_text()
    assert "No segmentation yet" in text and "surface samples" in text
    for title in ("Correspondences", "Shape variation", "Interpolation", "Training", "Metrics"):
        assert any(n.startswith(title + ":") for n in r.notes)
    assert text.count('class="note">Omitted:') == 5
    # with reconstructions the collection shows uncoloured meshes instead
    ws = make_synthetic_workspace(tmp_path / "ws2", stages=("reconstructions",), **SMALL)
    r = report_stage(ws.root, size=96)
    (collection,) = _plots(r.index)
    (mesh,) = [t for t in collection["data"] if t["type"] == "mesh3d"]
    assert mesh["name"] == "no labels yet" and len(mesh["i"]) == 3 * 60


def test_malformed_files_become_notes_and_ids_are_escaped(tmp_path):
    ws = make_synthetic_workspace(tmp_path / "ws", **SMALL)
    ws.match("table_01", "table_02").write_bytes(b"not a zip")
    ws.train_log.write_text("step,data\n0,x\n")
    odd = 'a<b>&"c'
    recs = ws.read_shapes()
    recs.append({"id": odd, "category": "<i>x</i>"})
    ws.write_shapes(recs)
    pts, normals = data.read_surface_samples(ws, "table_00")
    np.savez(ws.samples(odd), surface_points=pts, surface_normals=normals)
    an = dict(np.load(ws.analysis("table_00")))
    del an["D"]
    np.savez(ws.analysis("table_00"), **an)  # fields without D
    ws.segmentation_ply("table_02").write_bytes(b"ply\nformat nonsense\n")
    np.save(ws.segmentation_labels("table_02"), np.zeros(7, dtype=np.int64))  # wrong length
    r = report_stage(ws.root, size=96)
    text = r.index.read_text()
    assert any("analysis/table_00.npz: lacks array(s) D" in n for n in r.notes)
    fields = _plots(r.index)[1]
    assert [b["label"] for b in fields["layout"]["updatemenus"][0]["buttons"]][-1] == "field 2 (λ = 0.2)"
    assert any("ply/table_02.ply: cannot parse PLY file" in n for n in r.notes)  # then the samples' labels,
    assert any("table_02.npy: 7 labels for 100 analysis samples" in n for n in r.notes)  # then the mesh
    assert any("table_01__table_02.npz: not a readable .npz" in n for n in r.notes)
    assert any("train.csv: line 2" in n for n in r.notes)
    assert html.escape(odd) in text and odd not in text and "<i>x</i>" not in text


def test_report_refuses_foreign_files_and_replaces_its_own(tmp_path):
    ws = make_synthetic_workspace(tmp_path / "ws", stages=("samples",), **SMALL)
    foreign = tmp_path / "mine.html"
    foreign.write_text("<html>my page</html>")
    with pytest.raises(InputError, match="not a genanalysis report"):
        report_stage(ws.root, foreign)
    assert foreign.read_text() == "<html>my page</html>"
    with pytest.raises(InputError, match="ending in .html"):
        report_stage(ws.root, tmp_path / "report.txt")
    with pytest.raises(InputError, match="is a folder"):
        (tmp_path / "dir.html").mkdir()
        report_stage(ws.root, tmp_path / "dir.html")
    out = tmp_path / "rep.html"
    report_stage(ws.root, out, size=96, max_shapes=1)
    r = report_stage(ws.root, out, size=96, max_shapes=2)
    assert "Showing the first 2 of 3 shapes" in r.index.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.html", "mine.html", "rep.html", "ws"]
    with pytest.raises(WorkspaceError, match="not a workspace folder"):
        report_stage(tmp_path / "nope")
    with pytest.raises(WorkspaceError, match="--compare"):
        report_stage(ws.root, out, compare=tmp_path / "nope")


def test_compare_workspace_gives_the_no_regulariser_strip(tmp_path):
    ws = make_synthetic_workspace(tmp_path / "ws", stages=("interpolations",), **SMALL)
    nr = Workspace(tmp_path / "nr")
    nr.interpolations_dir.mkdir(parents=True)
    ws.interpolations_nr_dir.rename(tmp_path / "moved")
    (tmp_path / "moved" / "table_00__table_02").rename(nr.interpolations_dir / "table_00__table_02")
    r = report_stage(ws.root, compare=nr.root, size=96)
    text = r.index.read_text()
    marker = f"without the regulariser ({html.escape(str(nr.interpolations_dir))}"
    assert marker in text and text.split(marker)[1].split("</section>")[0].count("<img ") == 3
    r = report_stage(ws.root, size=96)
    assert "No interpolation without the regulariser" in r.index.read_text()


def test_render_command_writes_png_or_names_the_missing_output(full_ws, tmp_path, capsys):
    for what in ("labels", "weights", "field", "recon", "distance"):
        out = tmp_path / f"{what}.png"
        assert main(["render", str(full_ws.root), "--shape", "table_01", "--what", what, "--out", str(out),
                     "--size", "96"]) == 0
        assert Image.open(out).size == (96, 96) and _non_blank(out)
    # without --out the picture goes into the workspace, named after what it shows
    assert main(["render", "--workspace", str(full_ws.root), "--shape", "table_01", "--what", "labels",
                 "--size", "96"]) == 0
    default = full_ws.root / "render" / "table_01_labels.png"
    assert Image.open(default).size == (96, 96) and f"wrote {default}" in capsys.readouterr().out
    default.unlink()
    ws = make_synthetic_workspace(tmp_path / "bare", stages=("samples",), **SMALL)
    for what, missing in (("labels", "segmentation/labels/table_00.npy: no labels"),
                          ("weights", "matches: no match with source"),
                          ("field", "analysis/table_00.npz: no analysis"),
                          ("recon", "reconstructions/table_00.ply: no reconstruction")):
        out = tmp_path / f"bare_{what}.png"
        capsys.readouterr()
        assert main(["render", str(ws.root), "--shape", "table_00", "--what", what, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("genanalysis: error: ") and missing in err and "\n" not in err
        assert not out.exists()
    assert main(["render", str(full_ws.root), "--shape", "table_00", "--what", "field", "--index", "9",
                 "--out", str(tmp_path / "f.png")]) == 2
    assert "field 9 asked, the analysis holds 3" in capsys.readouterr().err


def test_report_command_line(full_ws, tmp_path, capsys):
    out = tmp_path / "r.html"
    assert main(["report", str(full_ws.root), "--out", str(out), "--size", "64", "--shape", "table_02",
                 "--sample", "3", "--max-shapes", "1"]) == 0
    assert "6 sections" in capsys.readouterr().out
    assert "Shape table_02" in out.read_text()
    assert main(["report", str(full_ws.root), "--out", str(out), "--shape", "zzz"]) == 2
    assert "no shape 'zzz'" in capsys.readouterr().err


def test_interpolation_meshes_in_step_order(tmp_path):
    for name in ("t_010.ply", "t_002.ply", "t_001.ply", "notes.ply", ".t_003.ply.tmp.ply"):
        (tmp_path / name).write_text("")
    assert [p.name for p in data.interpolation_meshes(tmp_path)] == ["t_001.ply", "t_002.ply", "t_010.ply",
                                                                     "notes.ply"]
    assert data.interpolation_times(tmp_path, 4) is None
    (tmp_path / "interpolation.json").write_text('{"t": [0, 0.5, 1, 1]}')
    assert data.interpolation_times(tmp_path, 4) == [0.0, 0.5, 1.0, 1.0]
    assert data.interpolation_times(tmp_path, 3) is None
    assert data.interpolation_meshes(tmp_path / "absent") == []
