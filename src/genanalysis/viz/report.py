"""``genanalysis report``: one self-contained, interactive HTML file of a workspace's results.

The page (default ``WS/report.html``) inlines plotly.js, its figure data, its CSS and
its few PNGs (as data URIs): copied alone to another machine it opens offline in any
browser. Sections: the collection as meshes coloured by consistent part (turnable,
side by side, a legend entry per part); a correspondence view (hover over or click a
source point to see where it lands on the target and its weight); the tangent-space
fields of one shape as arrows and colour; interpolation strips with and without the
regulariser (PNGs); training curves; the metrics with the direction and scale of
each figure and the frame-nn baseline beside ours. A section whose inputs are
missing is replaced by a one-line note; a malformed file becomes a note naming it.
The file is written atomically, so an interrupted run leaves the previous report.
"""

from __future__ import annotations

import base64
import html
import io
import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import NamedTuple

import numpy as np

from genanalysis.errors import InputError, WorkspaceError
from genanalysis.progress import tqdm
from genanalysis.viz import data
from genanalysis.viz.colors import carry_colors, xyz_colors
from genanalysis.viz.curves import read_train_log
from genanalysis.viz.interactive import (PairView, ShapeView, collection_figure, correspondence_payload,
                                         field_figure, part_color, plotly_js, training_figure)
from genanalysis.viz.render import View, decimate_for_display, render_mesh
from genanalysis.workspace import Workspace, atomic_write_text

#: The page's generator tag: a file that has it is a report and may be replaced.
MARKER = '<meta name="generator" content="genanalysis report">'

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px;color:#222;background:#fafafa}
h1{font-size:22px;margin:0 0 4px}h2{font-size:18px;margin:28px 0 8px;border-bottom:1px solid #ddd;padding-bottom:4px}
h3{font-size:14px;margin:14px 0 6px}
.meta{color:#666;font-size:13px}.note{color:#8a5a00;background:#fff6e0;padding:4px 8px;border-radius:4px;font-size:13px}
.row{display:flex;gap:8px;align-items:flex-start;overflow-x:auto}
figure{margin:0;background:#fff;border:1px solid #e3e3e3;border-radius:4px;padding:4px;text-align:center}
figcaption{font-size:12px;color:#444;max-width:260px;overflow-wrap:anywhere}
img{display:block}.plot{background:#fff;border:1px solid #e3e3e3;border-radius:4px}
table{border-collapse:collapse;font-size:13px;background:#fff}
td,th{border:1px solid #ddd;padding:3px 8px;text-align:left}th{background:#f0f0f0}td.num{text-align:right}
.sw{display:inline-block;width:12px;height:12px;border:1px solid #888;margin:0 3px -2px 10px}
ul.notes{font-size:13px;color:#8a5a00}select{font-size:13px;margin-right:12px}
#corr-status{font-size:13px;margin:6px 0;min-height:1.2em;font-family:ui-monospace,Menlo,Consolas,monospace}
"""

#: First script of the page: keeps every uncaught error and console.error in ``window.gaErrors``.
CATCH = r"""
window.gaErrors = [];
window.addEventListener('error', function (e) { window.gaErrors.push(String(e.message)); });
window.addEventListener('unhandledrejection', function (e) { window.gaErrors.push(String(e.reason)); });
(function () {
  var err = console.error;
  console.error = function () { window.gaErrors.push(Array.prototype.join.call(arguments, ' ')); err.apply(console, arguments); };
})();
"""

#: The page's script: draws every figure spec and wires the correspondence view; then
#: ``document.body.dataset.plots`` holds the number drawn and ``dataset.errors`` the number
#: of errors seen (``#selftest`` first hovers over source sample 3 of the correspondence view).
SCRIPT = r"""
(function () {
  var config = {displaylogo: false, responsive: true};
  var specs = document.querySelectorAll('script[type="application/json"][data-plot]');
  var drawn = [];
  specs.forEach(function (el) {
    var spec = JSON.parse(el.textContent);
    drawn.push(Plotly.newPlot(el.dataset.plot, spec.data, spec.layout, config));
  });
  var corr = document.getElementById('corr-data');
  if (corr) drawn.push(correspondences(JSON.parse(corr.textContent)));
  Promise.all(drawn).then(function () {
    if (location.hash === '#selftest' && corr) {
      document.getElementById('corr-plot').emit('plotly_hover', {points: [{curveNumber: 0, pointNumber: 3}]});
    }
    document.body.dataset.plots = String(drawn.length);
  }).catch(function (e) { window.gaErrors.push(String(e)); }).then(function () {
    document.body.dataset.errors = String(window.gaErrors.length);
  });

  function correspondences(payload) {
    var div = document.getElementById('corr-plot');
    var pairSel = document.getElementById('corr-pair'), colourSel = document.getElementById('corr-colour');
    var status = document.getElementById('corr-status');
    var cur = null;
    function traces(p, mode) {
      var marker = mode === 'weight'
        ? {size: 3, color: p.w, colorscale: 'Viridis', cmin: 0, cmax: 1, showscale: true,
           colorbar: {title: {text: 'match weight'}, len: 0.8}}
        : {size: 3, color: p.scol};
      return [
        {type: 'scatter3d', mode: 'markers', name: 'source ' + p.source_label, x: p.sx, y: p.sy, z: p.sz,
         marker: marker, hoverinfo: 'name'},
        {type: 'scatter3d', mode: 'markers', name: 'target ' + p.target_label, x: p.tx, y: p.ty, z: p.tz,
         marker: {size: 3, color: p.tcol}, hoverinfo: 'skip'},
        {type: 'scatter3d', mode: 'lines+markers', name: 'picked match', x: [], y: [], z: [],
         line: {color: 'red', width: 5}, marker: {size: 7, color: 'red'}, hoverinfo: 'skip'}];
    }
    function show() {
      cur = payload.pairs[Number(pairSel.value)];
      status.textContent = cur.source + ' \u2192 ' + cur.target + ' (mean weight ' + cur.mean_weight +
        '): hover over or click a source point';
      return Plotly.react(div, traces(cur, colourSel.value), payload.layout, config);
    }
    function pick(i) {
      var p = cur;
      Plotly.restyle(div, {x: [[p.sx[i], p.mx[i]]], y: [[p.sy[i], p.my[i]]], z: [[p.sz[i], p.mz[i]]]}, [2]);
      var w = p.w[i];
      status.dataset.sample = String(i);
      status.textContent = p.source + ' sample ' + i + ' \u2192 ' + p.target + ': weight ' +
        (w === null ? 'n/a' : w.toFixed(3)) + (w !== null && w > 0.5 ? ' (confident)' : ' (not confident)') +
        ', nearest target sample ' + p.nearest[i];
    }
    pairSel.addEventListener('change', show);
    colourSel.addEventListener('change', show);
    return show().then(function () {
      function onPoint(ev) { var q = ev.points[0]; if (q && q.curveNumber === 0) pick(q.pointNumber); }
      div.on('plotly_hover', onPoint);
      div.on('plotly_click', onPoint);
    });
  }
})();
"""


class ReportResult(NamedTuple):
    index: Path          # the report's HTML file
    sections: list[str]  # titles of the sections that have content
    images: int          # number of PNGs embedded
    notes: list[str]     # one line per omitted section or unreadable file


@dataclass
class _Ctx:
    ws: Workspace
    view: View
    ids: list[str]
    records: list[dict]
    notes: list[str] = field(default_factory=list)
    images: int = 0
    plots: int = 0

    def png(self, image: np.ndarray) -> str:
        """A data URI of an (H, W, 3) uint8 image, embedded in the page."""
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(np.asarray(image)).save(buf, format="PNG")
        self.images += 1
        return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")

    def plot(self, spec: dict, anchor: str) -> str:
        """A figure div and its spec (JSON, drawn by :data:`SCRIPT`)."""
        self.plots += 1
        div = f"plot-{anchor}-{self.plots}"
        return f'<div id="{div}" class="plot"></div>' + _json_script(spec, {"data-plot": div})


def _json_script(obj, attrs: dict[str, str]) -> str:
    # "</" cannot end the script element early once escaped
    text = json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    extra = "".join(f' {k}="{_e(v)}"' for k, v in attrs.items())
    return f'<script type="application/json"{extra}>{text}</script>'


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _fmt(x) -> str:
    if isinstance(x, bool) or x is None:
        return "—" if x is None else str(x)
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


def _read_or_note(ctx: _Ctx, read, default):
    try:
        return read()
    except WorkspaceError as err:
        ctx.notes.append(str(err))
        return default


# ----------------------------------------------------------------- sections
def _shape_view(ws: Workspace, sid: str, caption: str, max_faces: int) -> tuple[ShapeView, str, list[str]]:
    """The richest picture of a shape: the input coloured by part, else the analysis samples
    coloured by part, else the reconstruction, else the surface samples; with its kind and
    why each richer one could not be read."""
    notes = []
    if ws.segmentation_ply(sid).exists():
        try:
            pts, faces, labels = data.read_labelled_input(ws, sid)
            if faces is not None:
                pts, faces, birth = decimate_for_display(pts, faces, max_faces)
                labels = labels[birth]
            return ShapeView(sid, caption, pts, faces, labels), "input", notes
        except WorkspaceError as err:
            notes.append(str(err))
    if ws.segmentation_labels(sid).exists():
        try:
            an = data.read_analysis(ws, sid)
            return ShapeView(sid, caption, an.points, None, data.read_labels(ws, sid, len(an.points))), "samples", notes
        except WorkspaceError as err:
            notes.append(str(err))
    if ws.reconstruction(sid).exists():
        try:
            v, f = data.read_mesh(ws.reconstruction(sid))
            v, f, _ = decimate_for_display(v, f, max_faces)
            return ShapeView(sid, caption, v, f, None), "reconstruction", notes
        except WorkspaceError as err:
            notes.append(str(err))
    pts, _ = data.read_surface_samples(ws, sid)
    return ShapeView(sid, caption, pts[:: max(1, len(pts) // 3000)], None, None), "surface samples", notes


def _gallery(ctx: _Ctx, max_shapes: int) -> tuple[str, bool]:
    title, anchor = "Collection", "collection"
    if not ctx.ids:
        return _omitted(ctx, title, anchor, f"no shapes found in {ctx.ws.root}"), False
    iou, _ = _read_or_note(ctx, lambda: data.read_iou(ctx.ws), ({}, None))
    shown = ctx.ids[:max_shapes]
    cat = {r["id"]: r.get("category") for r in ctx.records}
    views, kinds = [], set()
    max_faces = max(1500, 200_000 // max(len(shown), 1))
    for sid in tqdm(shown, desc="report: collection", leave=False):
        caption = sid + (f" · {cat[sid]}" if cat.get(sid) else "") + (f" · IoU {iou[sid]:.3f}" if sid in iou else "")
        try:
            view, kind, notes = _shape_view(ctx.ws, sid, caption, max_faces)
        except WorkspaceError as err:
            ctx.notes.append(f"shape {sid}: {err}")
            continue
        ctx.notes.extend(f"shape {sid}: {n}" for n in notes)
        views.append(view)
        kinds.add(kind)
    if not views:
        return _omitted(ctx, title, anchor, "no shape has samples, a reconstruction or labels to show"), False
    labels_seen = sorted({int(k) for v in views if v.labels is not None for k in np.unique(v.labels)})
    head = []
    if labels_seen:
        sw = "".join(f'<span class="sw" style="background:{part_color(k)}"></span>'
                     + ("unlabelled" if k < 0 else f"part {k}") for k in labels_seen)
        head.append("<p>Consistent part labels (the same colour is the same part in every shape; shown on "
                    f"{_e(', '.join(sorted(kinds)))}): {sw}</p>")
    else:
        head.append(f'<p class="note">No segmentation yet: shapes shown uncoloured ({_e(", ".join(sorted(kinds)))}).</p>')
    if len(ctx.ids) > len(shown):
        head.append(f'<p class="note">Showing the first {len(shown)} of {len(ctx.ids)} shapes (--max-shapes).</p>')
    return _section(title, "\n".join(head) + "\n" + ctx.plot(collection_figure(views), anchor), anchor), True


def _pair_view(ws: Workspace, source: str, target: str) -> PairView:
    m = data.read_match(ws, source, target)
    rgb = xyz_colors(m.source_points, -np.ones(3), np.ones(3)).rgb
    if ws.analysis(target).exists():
        tpts = data.read_analysis(ws, target).points
        trgb = carry_colors(rgb, m.target_points, tpts)[0].rgb
    else:
        tpts, trgb = m.target_points, rgb
    return PairView(source, target, m.source_points, m.target_points, m.weight, m.nearest, tpts, rgb, trgb)


def _correspondences(ctx: _Ctx, max_pairs: int) -> tuple[str, bool]:
    title, anchor = "Correspondences", "correspondences"
    pairs, bad = data.best_pairs(ctx.ws, ctx.ids)
    ctx.notes.extend(bad)
    if not pairs:
        return _omitted(ctx, title, anchor, f"no readable match files in {ctx.ws.matches_dir} "
                                            "(run `genanalysis match` first)"), False
    views = []
    for p in pairs[:max_pairs]:
        try:
            views.append(_pair_view(ctx.ws, p.source, p.target))
        except WorkspaceError as err:
            ctx.notes.append(str(err))
    if not views:
        return _omitted(ctx, title, anchor, "no match file could be shown"), False
    options = "".join(f'<option value="{k}">{_e(v.source)} → {_e(v.target)}</option>' for k, v in enumerate(views))
    intro = ("<p>Each shape with its most similar shape (highest mean match weight). Source points are "
             "coloured by their normalised position (or by their match weight); each target sample takes the "
             "colour of the nearest point a source sample was carried to (grey: no source sample arrived "
             "nearby). Hover over or click a source point: a red segment joins it to where it lands on the "
             "target, and the line below gives its weight (the confidence, in [0, 1]; above 0.5 counts as "
             "confident).</p>")
    if ctx.ws.config_json.exists():
        reading = ctx.ws.read_config().match.correspondence
        intro += (f"<p>Matches read as transfer and evaluation read them (<code>match.correspondence = "
                  f"{_e(reading)}</code>; <code>paper</code>: Stage III's own).</p>")
    more = (f'<p class="note">Showing {len(views)} of {len(pairs)} pairs.</p>' if len(pairs) > max_pairs else "")
    controls = (f'<p><label>pair <select id="corr-pair">{options}</select></label>'
                '<label>colour <select id="corr-colour"><option value="position">source position</option>'
                '<option value="weight">match weight</option></select></label></p>'
                '<p id="corr-status"></p><div id="corr-plot" class="plot"></div>')
    body = intro + more + controls + _json_script(correspondence_payload(views), {"id": "corr-data"})
    ctx.plots += 1
    return _section(title, body, anchor), True


def _fields(ctx: _Ctx, shape: str | None, sample: int, num_fields: int) -> tuple[str, bool]:
    title, anchor = "Shape variation", "fields"
    if shape is None:
        shape = next((s for s in ctx.ids if ctx.ws.analysis(s).exists()), None)
        if shape is None:
            return _omitted(ctx, title, anchor, f"no analysis files in {ctx.ws.analysis_dir} "
                                                "(run `genanalysis analyze` first)"), False
    try:
        an = data.read_analysis(ctx.ws, shape, with_D=True)
    except WorkspaceError as err:
        try:
            an = data.read_analysis(ctx.ws, shape)
            ctx.notes.append(str(err))
        except WorkspaceError as err2:
            return _omitted(ctx, title, anchor, str(err2)), False
    row = None
    if an.D is not None:
        if sample < len(an.points):
            row = np.asarray(an.D[sample], np.float64)
        else:
            ctx.notes.append(f"{title}: sample {sample} asked, shape {shape} has {len(an.points)} samples")
    spec = field_figure(an.points, an.fields[:num_fields], an.eigenvalues[:num_fields], row, sample)
    body = (f"<p>Shape {_e(shape)}: the leading tangent-space vector fields (field 0 has the smallest "
            "eigenvalue λ; arrows on a fixed subsample, colour = displacement magnitude |v|) and one row of the "
            "affine-fit distance matrix D. The buttons switch between them.</p>" + ctx.plot(spec, anchor))
    return _section(title, body, anchor), True


def _strip(ctx: _Ctx, folder: Path, max_steps: int) -> str:
    meshes = data.interpolation_meshes(folder)
    times = data.interpolation_times(folder, len(meshes))
    captions = [f"t = {t:.2f}" for t in times] if times else [p.stem for p in meshes]
    if len(meshes) > max_steps:
        keep = np.unique(np.linspace(0, len(meshes) - 1, max_steps).round().astype(int))
        meshes, captions = [meshes[i] for i in keep], [captions[i] for i in keep]
    size = max(120, ctx.view.size * 2 // 3)
    view = ctx.view._replace(size=size)
    figs = []
    for path, caption in zip(meshes, captions):
        try:
            v, f = data.read_mesh(path, "interpolation")
        except WorkspaceError as err:
            ctx.notes.append(str(err))
            continue
        figs.append(_figure(ctx.png(render_mesh(v, f, view, max_faces=3000)), caption, size))
    return f'<div class="row">{"".join(figs)}</div>'


def _interpolations(ctx: _Ctx, compare: Workspace | None, max_strips: int, max_steps: int) -> tuple[str, bool]:
    title, anchor = "Interpolation", "interpolation"
    names = data.interpolation_pairs(ctx.ws.interpolations_dir)
    nr_dirs = ([compare.interpolations_dir] if compare is not None else []) + [ctx.ws.interpolations_nr_dir]
    if not names:
        names = sorted({n for d in nr_dirs for n in data.interpolation_pairs(d)})
    if not names:
        return _omitted(ctx, title, anchor, f"no interpolation meshes in {ctx.ws.interpolations_dir} "
                                            "(run `genanalysis interpolate` first)"), False
    blocks = []
    for name in names[:max_strips]:
        st = data.split_pair(name, set(ctx.ids)) or (name, "")
        rows = []
        with_dir = ctx.ws.interpolations_dir / name
        if data.interpolation_meshes(with_dir):
            rows.append(f"<p>with the regulariser ({_e(with_dir)})</p>" + _strip(ctx, with_dir, max_steps))
        nr = next((d / name for d in nr_dirs if data.interpolation_meshes(d / name)), None)
        if nr is not None:
            rows.append(f"<p>without the regulariser ({_e(nr)})</p>" + _strip(ctx, nr, max_steps))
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
    spec = training_figure(log)
    if spec is None:
        return _omitted(ctx, title, anchor, f"{path}: no finite data / kl / reg values"), False
    last = {k: v[np.isfinite(v)][-1] for k, v in log.items() if np.isfinite(v).any()}
    cells = "".join(f"<th>{_e(k)}</th>" for k in last) + "</tr><tr>" + "".join(
        f'<td class="num">{_e(_fmt(v))}</td>' for v in last.values())
    body = (ctx.plot(spec, anchor) + f"<p>Last logged value of each column ({len(log['step'])} rows; the "
            f"regulariser's is from the last step it was computed):</p><table><tr>{cells}</tr></table>")
    return _section(title, body, anchor), True


class MetricRow(NamedTuple):
    name: str
    ours: object
    baseline: object
    better: str   # "higher" or "lower"
    scale: str


#: What each figure of metrics.json is, per protocol: (key, name, baseline key, better, scale).
METRIC_ROWS = {
    "chamfer-l2": [("mean", "Chamfer-L2 of the reconstructions", None, "lower",
                    "mean squared distance, normalised frame (unit ball); README tables ×1e3")],
    "procedural-gt": [
        ("mean_error", "correspondence error", "frame_nn_error", "lower",
         "distance / target bounding diagonal; baseline: frame-nn (nearest target sample in the normalised frame)"),
        ("closer_fraction", "samples where ours is the closer point", None, "higher", "fraction 0–1 (frame-nn: 0.5 would be a tie)"),
        ("confident_shared", "confident (w > 0.5) on parts both shapes have", None, "higher", "fraction 0–1"),
        ("confident_absent", "confident on parts the target lacks", None, "lower", "fraction 0–1"),
        ("coseg_vote", "co-segmentation mIoU (vote)", None, "higher", "0–1; README tables ×100"),
    ],
    "coseg-vote": [("mean", "co-segmentation mIoU, majority-vote mapping", None, "higher", "0–1; README tables ×100")],
    "coseg-daenet": [("mean", "co-segmentation mIoU, DAE-Net's mapping", None, "higher", "0–1; README tables ×100")],
    "label-transfer-pdc": [("mean", "few-shot label transfer mIoU", "baseline", "higher",
                            "0–1; baseline: frame-nn transfer")],
    "pck-keypointnet": [("mean", "keypoint transfer PCK", "baseline", "higher", "fraction 0–1; baseline: frame-nn")],
    "region-transfer-bsrc": [("mean", "region transfer IoU", "baseline", "higher", "0–1; baseline: frame-nn")],
}


def metric_rows(name: str, entry: dict) -> list[MetricRow]:
    """The figures of one metrics.json entry with what they mean (unknown ones as they are)."""
    protocol = entry.get("protocol", name)
    rows = []
    for key, label, base, better, scale in METRIC_ROWS.get(protocol, []):
        if key in entry:
            rows.append(MetricRow(label, entry[key], entry.get(base) if base else None, better, scale))
    if not rows:
        value = entry.get("mean", entry.get("value"))
        rows.append(MetricRow(name, value if not isinstance(value, (dict, list)) else data.compact_json(value, 80),
                              entry.get("baseline"), "", ""))
    return rows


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
    out = []
    for name, entry in sorted(metrics.items()):
        if not isinstance(entry, dict):
            entry = {"value": entry}
        per = entry.get("per_shape") or entry.get("per_pair") or entry.get("per_category")
        n = len(per) if isinstance(per, dict) else ""
        for k, r in enumerate(metric_rows(name, entry)):
            arrow = {"higher": "↑ higher is better", "lower": "↓ lower is better"}.get(r.better, "")
            out.append(f"<tr><td>{_e(name) if k == 0 else ''}</td><td>{_e(r.name)}</td>"
                       f'<td class="num"><b>{_e(_fmt(r.ours))}</b></td><td class="num">{_e(_fmt(r.baseline))}</td>'
                       f"<td>{_e(arrow)}</td><td>{_e(r.scale)}</td><td class=\"num\">{_e(n if k == 0 else '')}</td></tr>")
    body = ("<table><tr><th>protocol</th><th>figure</th><th>ours</th><th>baseline</th><th>direction</th>"
            "<th>scale</th><th>items</th></tr>" + "".join(out) + "</table>"
            f"<p class=\"meta\">From {_e(ctx.ws.metrics_json)}; items: shapes, pairs or categories evaluated. "
            "A dash: no baseline for that figure.</p>")
    return _section(title, body, anchor), True


# -------------------------------------------------------------------- stage
def _check_out(out: Path) -> None:
    if out.suffix.lower() not in (".html", ".htm"):
        raise InputError("the report is one HTML file: give --out a name ending in .html", out)
    if out.is_dir():
        raise InputError("report destination is a folder; give a file name ending in .html", out)
    if out.exists():
        with open(out, "rb") as f:
            head = f.read(4096).decode("utf-8", "replace")
        if MARKER not in head:
            raise InputError("report destination exists and is not a genanalysis report; choose another --out", out)


def report_stage(workspace: str | Path | Workspace, out: str | Path | None = None,
                 compare: str | Path | None = None, *, shape: str | None = None, sample: int = 0,
                 max_shapes: int = 48, max_pairs: int = 8, num_fields: int = 4, max_strips: int = 3,
                 max_steps: int = 8, size: int = 240) -> ReportResult:
    """Write the report (default WS/report.html) and return what it holds.

    Parameters
    ----------
    workspace : workspace folder
    out : the HTML file (replaced if it is an earlier report; refused if it is another file)
    compare : workspace trained without the regulariser, whose interpolations are shown beside
    shape : shape of the vector-field section (default: the first with an analysis)
    sample : sample index of the distance row D(sample, ·)
    max_shapes, max_pairs, num_fields, max_strips, max_steps : how much of each section to show
    size : side of each interpolation picture in pixels (two thirds of it)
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
    out = Path(out) if out is not None else ws.report_html
    _check_out(out)
    records, note = data.shape_ids(ws)
    ids = [r["id"] for r in records]
    if shape is not None and shape not in ids and not ws.analysis(shape).exists():
        raise WorkspaceError(f"no shape {shape!r} in the workspace", ws.shapes_json)

    ctx = _Ctx(ws, View(size=size), ids, records, notes=[note] if note else [])
    titles = [("Collection", "collection"), ("Correspondences", "correspondences"), ("Shape variation", "fields"),
              ("Interpolation", "interpolation"), ("Training", "training"), ("Metrics", "metrics")]
    parts = [_gallery(ctx, max_shapes), _correspondences(ctx, max_pairs), _fields(ctx, shape, sample, num_fields),
             _interpolations(ctx, cmp_ws, max_strips, max_steps), _training(ctx), _metrics(ctx)]
    present = [t for (t, _), (_, ok) in zip(titles, parts) if ok]
    nav = " · ".join(f'<a href="#{a}">{_e(t)}</a>' for t, a in titles)
    notes = ("<h2>Notes</h2><ul class=\"notes\">" + "".join(f"<li>{_e(n)}</li>" for n in ctx.notes) + "</ul>"
             if ctx.notes else "")
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    script = f"<script>{CATCH}</script><script>{plotly_js()}</script>" if ctx.plots else ""
    page = (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">{MARKER}"
            f"<title>GenAnalysis report: {_e(ws.root.resolve().name)}</title><style>{CSS}</style>"
            f"{script}</head><body>\n"
            f"<h1>GenAnalysis report</h1><p class=\"meta\">workspace {_e(ws.root.resolve().name)} · "
            f"{len(ids)} shapes · written {_e(stamp)}</p><p>{nav}</p>\n"
            + "\n".join(p for p, _ in parts) + "\n" + notes
            + (f"\n<script>{SCRIPT}</script>" if ctx.plots else "") + "\n</body></html>\n")
    atomic_write_text(out, page)
    return ReportResult(out, present, ctx.images, ctx.notes)
