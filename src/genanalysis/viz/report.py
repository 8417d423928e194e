"""``genanalysis report``: a self-contained HTML page of a workspace's results.

The report folder holds ``index.html`` (inline CSS, no script, no network) and
``img/*.png`` referenced by relative paths, so it opens from disk in any browser.
Sections: the collection coloured by consistent part label, correspondences of
chosen pairs, vector fields and a distance row of one shape, interpolation strips
(with and without the regulariser), training curves, the metrics table. A section
whose inputs are missing is replaced by a one-line note; a malformed file becomes
a note naming it. The folder is built beside the destination and renamed onto it,
so an interrupted run leaves the previous report intact.
"""

from __future__ import annotations

import html
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import NamedTuple
from urllib.parse import quote

import numpy as np

from genanalysis.errors import InputError, WorkspaceError
from genanalysis.viz import data
from genanalysis.viz.colors import PALETTE
from genanalysis.viz.curves import read_train_log, render_curves
from genanalysis.viz.figures import (correspondence_images, distance_image, field_image, gallery_image,
                                     shape_points)
from genanalysis.viz.render import View, collection_view, render_mesh, save_png
from genanalysis.workspace import Workspace, atomic_write_text

MARKER = ".genanalysis-report"

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px;color:#222;background:#fafafa}
h1{font-size:22px;margin:0 0 4px}h2{font-size:18px;margin:28px 0 8px;border-bottom:1px solid #ddd;padding-bottom:4px}
h3{font-size:14px;margin:14px 0 6px}
.meta{color:#666;font-size:13px}.note{color:#8a5a00;background:#fff6e0;padding:4px 8px;border-radius:4px;font-size:13px}
.grid{display:flex;flex-wrap:wrap;gap:10px}.row{display:flex;gap:8px;align-items:flex-start;overflow-x:auto}
figure{margin:0;background:#fff;border:1px solid #e3e3e3;border-radius:4px;padding:4px;text-align:center}
figcaption{font-size:12px;color:#444;max-width:260px;overflow-wrap:anywhere}
img{display:block}
table{border-collapse:collapse;font-size:13px;background:#fff}
td,th{border:1px solid #ddd;padding:3px 8px;text-align:left}th{background:#f0f0f0}
.sw{display:inline-block;width:12px;height:12px;border:1px solid #888;margin:0 3px -2px 10px}
ul.notes{font-size:13px;color:#8a5a00}
"""


class ReportResult(NamedTuple):
    index: Path          # the report's index.html
    sections: list[str]  # titles of the sections that have content
    images: int          # number of PNGs written
    notes: list[str]     # one line per omitted section or unreadable file


@dataclass
class _Ctx:
    ws: Workspace
    img_dir: Path
    view: View
    ids: list[str]
    records: list[dict]
    notes: list[str] = field(default_factory=list)
    images: int = 0

    def save(self, image: np.ndarray, name: str) -> str:
        """Write a PNG under img/ and return its relative URL."""
        save_png(image, self.img_dir / name)
        self.images += 1
        return "img/" + quote(name)


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)[:80]


def _fmt(x) -> str:
    if isinstance(x, bool) or x is None:
        return str(x)
    if isinstance(x, (int, float, np.number)):
        return f"{float(x):.4g}"
    return str(x)


def _figure(src: str, caption: str, size: int) -> str:
    return (f'<figure><img src="{_e(src)}" width="{size}" height="{size}" alt="{_e(caption)}">'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _section(title: str, body: str, anchor: str) -> str:
    return f'<section id="{_e(anchor)}"><h2>{_e(title)}</h2>\n{body}\n</section>'


def _omitted(ctx: _Ctx, title: str, anchor: str, why: str) -> str:
    ctx.notes.append(f"{title}: {why}")
    return _section(title, f'<p class="note">Omitted: {_e(why)}</p>', anchor)


# ----------------------------------------------------------------- sections
def _gallery(ctx: _Ctx, max_shapes: int) -> tuple[str, bool]:
    from genanalysis.progress import tqdm

    title, anchor = "Collection", "collection"
    if not ctx.ids:
        return _omitted(ctx, title, anchor, f"no shapes found in {ctx.ws.root}"), False
    iou, _ = _read_or_note(ctx, lambda: data.read_iou(ctx.ws), ({}, None))
    shown = ctx.ids[:max_shapes]
    figs, labels_seen, kinds = [], set(), set()
    cat = {r["id"]: r.get("category") for r in ctx.records}
    for k, sid in enumerate(tqdm(shown, desc="report: collection", disable=None, leave=False)):
        try:
            g = gallery_image(ctx.ws, sid, ctx.view)
        except WorkspaceError as err:
            ctx.notes.append(f"shape {sid}: {err}")
            continue
        if g.note:
            ctx.notes.append(f"shape {sid}: {g.note}")
        kinds.add(g.kind)
        if g.kind == "labels":
            labels_seen.update(int(v) for v in np.unique(data.read_labels(ctx.ws, sid)))
        caption = sid + (f" · {cat[sid]}" if cat.get(sid) else "")
        if sid in iou:
            caption += f" · IoU {iou[sid]:.3f}"
        figs.append(_figure(ctx.save(g.image, f"collection_{k:04d}_{_safe(sid)}.png"), caption, ctx.view.size))
    if not figs:
        return _omitted(ctx, title, anchor, "no shape has samples, a reconstruction or labels to show"), False
    head = []
    if "labels" in kinds:
        sw = "".join(f'<span class="sw" style="background:rgb({",".join(str(int(round(255 * c))) for c in PALETTE[lab % len(PALETTE)])})"></span>part {lab}'
                     for lab in sorted(labels_seen) if lab >= 0)
        head.append(f"<p>Consistent part labels (same colour = same part in every shape): {sw}</p>")
    else:
        head.append('<p class="note">No segmentation yet: shapes shown uncoloured '
                    f"({', '.join(sorted(kinds))}).</p>")
    if len(ctx.ids) > len(shown):
        head.append(f'<p class="note">Showing the first {len(shown)} of {len(ctx.ids)} shapes.</p>')
    return _section(title, "\n".join(head) + f'\n<div class="grid">{"".join(figs)}</div>', anchor), True


def _read_or_note(ctx: _Ctx, read, default):
    try:
        return read()
    except WorkspaceError as err:
        ctx.notes.append(str(err))
        return default


def _correspondences(ctx: _Ctx, max_pairs: int) -> tuple[str, bool]:
    title, anchor = "Correspondences", "correspondences"
    pairs, bad = data.best_pairs(ctx.ws, ctx.ids)
    ctx.notes.extend(bad)
    if not pairs:
        return _omitted(ctx, title, anchor, f"no readable match files in {ctx.ws.matches_dir} "
                                            "(run `genanalysis match` first)"), False
    rows = []
    for k, p in enumerate(pairs[:max_pairs]):
        try:
            im = correspondence_images(ctx.ws, p.source, p.target, ctx.view)
        except WorkspaceError as err:
            ctx.notes.append(str(err))
            continue
        base = f"pair_{k:03d}_{_safe(p.source)}__{_safe(p.target)}"
        cov = "" if not np.isfinite(im.coverage) else f", {100 * im.coverage:.0f}% of the target reached"
        rows.append(f"<h3>{_e(p.source)} → {_e(p.target)} (mean weight {im.mean_weight:.3f}{_e(cov)})</h3>"
                    '<div class="row">'
                    + _figure(ctx.save(im.source, base + "_src.png"), "source, colour = position", ctx.view.size)
                    + _figure(ctx.save(im.target, base + "_tgt.png"), "target, colour carried by the match",
                              ctx.view.size)
                    + _figure(ctx.save(im.weight, base + "_w.png"), "source, colour = match weight", ctx.view.size)
                    + "</div>")
    if not rows:
        return _omitted(ctx, title, anchor, "no match file could be shown"), False
    intro = ("<p>Each shape with its most similar shape (highest mean match weight). Source points are "
             "coloured by their normalised position; each target sample takes the colour of the nearest "
             "point a source sample was carried to (grey: no source sample arrived nearby).</p>")
    more = (f'<p class="note">Showing {len(rows)} of {len(pairs)} pairs.</p>' if len(pairs) > max_pairs else "")
    return _section(title, intro + more + "\n".join(rows), anchor), True


def _fields(ctx: _Ctx, shape: str | None, sample: int, num_fields: int) -> tuple[str, bool]:
    title, anchor = "Shape variation", "fields"
    if shape is None:
        shape = next((s for s in ctx.ids if ctx.ws.analysis(s).exists()), None)
        if shape is None:
            return _omitted(ctx, title, anchor, f"no analysis files in {ctx.ws.analysis_dir} "
                                                "(run `genanalysis analyze` first)"), False
    try:
        an = data.read_analysis(ctx.ws, shape)
    except WorkspaceError as err:
        return _omitted(ctx, title, anchor, str(err)), False
    figs = []
    for l in range(min(num_fields, len(an.fields))):
        img = field_image(ctx.ws, shape, ctx.view, l)
        figs.append(_figure(ctx.save(img, f"field_{_safe(shape)}_{l}.png"),
                            f"field {l + 1}, λ = {_fmt(an.eigenvalues[l])}", ctx.view.size))
    d_fig = ""
    try:
        img = distance_image(ctx.ws, shape, ctx.view, sample)
        d_fig = _figure(ctx.save(img, f"distance_{_safe(shape)}_{sample}.png"),
                        f"D({sample}, ·): affine-fit distance from the starred sample", ctx.view.size)
    except WorkspaceError as err:
        ctx.notes.append(str(err))
    body = (f"<p>Shape {_e(shape)}: the leading tangent-space vector fields (arrows on a subsample, "
            "colour = displacement magnitude) and one row of the distance matrix D.</p>"
            f'<div class="row">{"".join(figs)}{d_fig}</div>')
    return _section(title, body, anchor), True


def _strip(ctx: _Ctx, folder: Path, prefix: str, max_steps: int) -> str:
    meshes = data.interpolation_meshes(folder)
    times = data.interpolation_times(folder, len(meshes))
    captions = [f"t = {t:.2f}" for t in times] if times else [p.stem for p in meshes]
    if len(meshes) > max_steps:
        keep = np.unique(np.linspace(0, len(meshes) - 1, max_steps).round().astype(int))
        meshes, captions = [meshes[i] for i in keep], [captions[i] for i in keep]
    size = max(120, ctx.view.size * 2 // 3)
    view = ctx.view._replace(size=size)
    figs = []
    for k, (path, caption) in enumerate(zip(meshes, captions)):
        try:
            v, f = data.read_mesh(path, "interpolation")
        except WorkspaceError as err:
            ctx.notes.append(str(err))
            continue
        figs.append(_figure(ctx.save(render_mesh(v, f, view, max_faces=3000), f"{prefix}_{k:02d}.png"),
                            caption, size))
    return f'<div class="row">{"".join(figs)}</div>'


def _interpolations(ctx: _Ctx, compare: Workspace | None, max_strips: int, max_steps: int) -> tuple[str, bool]:
    title, anchor = "Interpolation", "interpolation"
    names = data.interpolation_pairs(ctx.ws.interpolations_dir)
    nr_dirs = []
    if compare is not None:
        nr_dirs.append(compare.interpolations_dir)
    nr_dirs.append(ctx.ws.interpolations_nr_dir)
    if not names:
        names = [n for d in nr_dirs for n in data.interpolation_pairs(d)]
        names = sorted(set(names))
    if not names:
        return _omitted(ctx, title, anchor, f"no interpolation meshes in {ctx.ws.interpolations_dir} "
                                            "(run `genanalysis interpolate` first)"), False
    blocks = []
    for k, name in enumerate(names[:max_strips]):
        st = data.split_pair(name, set(ctx.ids)) or (name, "")
        rows = []
        with_dir = ctx.ws.interpolations_dir / name
        if data.interpolation_meshes(with_dir):
            rows.append(f"<p>with the regulariser ({_e(with_dir)})</p>"
                        + _strip(ctx, with_dir, f"interp_{k:02d}_reg", max_steps))
        nr = next((d / name for d in nr_dirs if data.interpolation_meshes(d / name)), None)
        if nr is not None:
            rows.append(f"<p>without the regulariser ({_e(nr)})</p>"
                        + _strip(ctx, nr, f"interp_{k:02d}_nr", max_steps))
        else:
            rows.append('<p class="note">No interpolation without the regulariser to compare '
                        "(give --compare WS_NR, or write WS/interpolations_nr/&lt;src&gt;__&lt;tgt&gt;/).</p>")
        blocks.append(f"<h3>{_e(st[0])} → {_e(st[1])}</h3>" + "".join(rows))
    return _section(title, "\n".join(blocks), anchor), True


def _training(ctx: _Ctx) -> tuple[str, bool]:
    title, anchor = "Training", "training"
    path = ctx.ws.train_log
    if not path.exists():
        return _omitted(ctx, title, anchor, f"no training log {path} (run `genanalysis train` first)"), False
    try:
        log = read_train_log(path)
    except WorkspaceError as err:
        return _omitted(ctx, title, anchor, str(err)), False
    img = render_curves(log)
    if img is None:
        return _omitted(ctx, title, anchor, f"{path}: no finite data / kl / reg values"), False
    src = ctx.save(img, "training.png")
    last = {k: v[np.isfinite(v)][-1] for k, v in log.items() if np.isfinite(v).any()}
    cells = "".join(f"<th>{_e(k)}</th>" for k in last) + "</tr><tr>" + "".join(
        f"<td>{_e(_fmt(v))}</td>" for v in last.values())
    body = (f'<img src="{_e(src)}" width="{img.shape[1]}" height="{img.shape[0]}" alt="training curves">'
            f"<p>Last logged values ({len(log['step'])} rows):</p><table><tr>{cells}</tr></table>")
    return _section(title, body, anchor), True


def _metrics(ctx: _Ctx) -> tuple[str, bool]:
    title, anchor = "Metrics", "metrics"
    if not ctx.ws.metrics_json.exists():
        return _omitted(ctx, title, anchor, f"no {ctx.ws.metrics_json} (run `genanalysis evaluate` first)"), False
    try:
        metrics = data.read_metrics(ctx.ws)
    except WorkspaceError as err:
        return _omitted(ctx, title, anchor, str(err)), False
    if not metrics:
        return _omitted(ctx, title, anchor, f"{ctx.ws.metrics_json}: holds no metric"), False
    rows = []
    for name, entry in sorted(metrics.items()):
        if not isinstance(entry, dict):
            rows.append(f"<tr><td>{_e(name)}</td><td></td><td>{_e(_fmt(entry))}</td><td></td><td></td></tr>")
            continue
        value = entry.get("mean", entry.get("value"))
        per = entry.get("per_shape")
        n = len(per) if isinstance(per, dict) else ""
        other = ", ".join(f"{k}={_fmt(v) if not isinstance(v, (dict, list)) else data.compact_json(v, 60)}"
                          for k, v in entry.items() if k not in ("protocol", "mean", "value", "per_shape"))
        value_text = data.compact_json(value, 80) if isinstance(value, (dict, list)) else _fmt(value)
        rows.append(f"<tr><td>{_e(name)}</td><td>{_e(entry.get('protocol', ''))}</td><td>{_e(value_text)}</td>"
                    f"<td>{_e(n)}</td><td>{_e(other)}</td></tr>")
    body = ("<table><tr><th>metric</th><th>protocol</th><th>value</th><th>shapes</th><th>details</th></tr>"
            + "".join(rows) + "</table>")
    return _section(title, body, anchor), True


# -------------------------------------------------------------------- stage
def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError("report destination exists and is not a folder", out)
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).exists():
        raise InputError("report destination is a non-empty folder that is not a report; "
                         "choose another --out", out)


def report_stage(workspace: str | Path, out: str | Path | None = None, compare: str | Path | None = None, *,
                 shape: str | None = None, sample: int = 0, max_shapes: int = 48, max_pairs: int = 8,
                 num_fields: int = 4, max_strips: int = 3, max_steps: int = 8, size: int = 240) -> ReportResult:
    """Write the report folder (default WS/report/) and return what it holds.

    Parameters
    ----------
    workspace : workspace folder
    out : report folder (replaced if it is an earlier report; refused if it is another non-empty folder)
    compare : workspace trained without the regulariser, whose interpolations are shown beside
    shape : shape of the vector-field section (default: the first with an analysis)
    sample : sample index of the distance row D(sample, ·)
    max_shapes, max_pairs, num_fields, max_strips, max_steps : how much of each section to show
    size : side of each picture in pixels
    """
    ws = Workspace(workspace)
    if not ws.root.is_dir():
        raise WorkspaceError("not a workspace folder", ws.root)
    cmp_ws = None
    if compare is not None:
        cmp_ws = Workspace(compare)
        if not cmp_ws.root.is_dir():
            raise WorkspaceError("--compare: not a workspace folder", cmp_ws.root)
    if sample < 0 or size < 64 or min(max_shapes, max_pairs, num_fields, max_strips, max_steps) < 0:
        raise InputError("sample must be >= 0, size >= 64 and the section limits >= 0")
    out = Path(out) if out is not None else ws.report_dir
    _check_out(out)
    records, note = data.shape_ids(ws)
    ids = [r["id"] for r in records]
    if shape is not None and shape not in ids and not ws.analysis(shape).exists():
        raise WorkspaceError(f"no shape {shape!r} in the workspace", ws.shapes_json)

    view = collection_view([shape_points(ws, s) for s in ids[:max_shapes]], size=size)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        ctx = _Ctx(ws, tmp / "img", view, ids, records, notes=[note] if note else [])
        ctx.img_dir.mkdir()
        titles = [("Collection", "collection"), ("Correspondences", "correspondences"),
                  ("Shape variation", "fields"), ("Interpolation", "interpolation"),
                  ("Training", "training"), ("Metrics", "metrics")]
        parts = [_gallery(ctx, max_shapes), _correspondences(ctx, max_pairs), _fields(ctx, shape, sample, num_fields),
                 _interpolations(ctx, cmp_ws, max_strips, max_steps), _training(ctx), _metrics(ctx)]
        present = [t for (t, _), (_, ok) in zip(titles, parts) if ok]
        nav = " · ".join(f'<a href="#{a}">{_e(t)}</a>' for t, a in titles)
        notes = ("<h2>Notes</h2><ul class=\"notes\">" + "".join(f"<li>{_e(n)}</li>" for n in ctx.notes) + "</ul>"
                 if ctx.notes else "")
        stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        page = (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>GenAnalysis report: {_e(ws.root.resolve().name)}</title><style>{CSS}</style></head><body>\n"
                f"<h1>GenAnalysis report</h1><p class=\"meta\">workspace {_e(ws.root.resolve())} · "
                f"{len(ids)} shapes · written {_e(stamp)}</p><p>{nav}</p>\n"
                + "\n".join(p for p, _ in parts) + "\n" + notes + "\n</body></html>\n")
        atomic_write_text(tmp / "index.html", page)
        (tmp / MARKER).write_text("written by genanalysis report\n")
        os.chmod(tmp, 0o755)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.replace(out, old / out.name)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return ReportResult(out / "index.html", present, ctx.images, ctx.notes)
