"""Interactive figures of the report: plotly.js figure specs built from arrays.

Each ``*_figure`` function takes NumPy arrays (the normalised frame, y up) and
returns a plain ``{"data": [...], "layout": {...}}`` dict that ``Plotly.newPlot``
draws; the page inlines plotly.js once (:func:`plotly_js`), so it opens offline.
Plotly was chosen because its Python package ships the whole JavaScript bundle
(no CDN), and its WebGL 3-D scenes turn, zoom and hover on meshes and point sets.
"""

from __future__ import annotations

import html
import math
from typing import NamedTuple, Sequence

import numpy as np

from genanalysis.viz.colors import MISSING, NEUTRAL, PALETTE

#: Distance between neighbouring shapes of a grid, in normalised units (the frame is the unit ball).
SPACING = 2.3

#: Camera of every 3-D scene: the normalised frame's y axis up, seen from the front and a little above.
CAMERA = {"up": {"x": 0, "y": 1, "z": 0}, "eye": {"x": 0.6, "y": 0.8, "z": 1.8},
          "projection": {"type": "orthographic"}}


def plotly_js() -> str:
    """The plotly.js bundle that the installed plotly package ships (about 5 MB)."""
    from plotly.offline import get_plotlyjs  # deferred: 5 MB read only when a report is written

    return get_plotlyjs()


def css_rgb(rgb: Sequence[float]) -> str:
    """``"rgb(r,g,b)"`` of a colour in [0, 1]."""
    r, g, b = (int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in rgb[:3])
    return f"rgb({r},{g},{b})"


def part_color(label: int) -> str:
    """CSS colour of a part label, the palette of the PNG renders (grey: unlabelled)."""
    return css_rgb(PALETTE[label % len(PALETTE)] if label >= 0 else MISSING)


def _text(s: str) -> str:
    """Text for plotly, which renders a subset of HTML: ids and captions shown as written."""
    return html.escape(str(s), quote=True)


def _r(a: np.ndarray, digits: int = 4) -> list:
    """Rounded nested list of an array (smaller page; NaN -> None, which plotly skips)."""
    a = np.round(np.asarray(a, dtype=np.float64), digits)
    return [None if not math.isfinite(v) else v for v in a.ravel().tolist()] if a.ndim == 1 else \
        [_r(row, digits) for row in a]


class ShapeView(NamedTuple):
    """What the collection view shows of one shape (normalised frame)."""

    id: str
    caption: str
    points: np.ndarray            # (v, 3) vertices of a mesh, or the points of a point set
    faces: np.ndarray | None      # (f, 3) int, or None for a point set
    labels: np.ndarray | None     # (f,) or (v,) int part label per face / point, or None (uncoloured)


def grid_offsets(count: int, columns: int | None = None) -> np.ndarray:
    """(count, 3) offsets laying shapes out in rows (x to the right, rows downwards in y)."""
    columns = columns or max(1, math.ceil(math.sqrt(count * 1.6)))
    k = np.arange(count)
    return np.column_stack([(k % columns) * SPACING, -(k // columns) * SPACING, np.zeros(count)])


def _scene(**extra) -> dict:
    axis = {"visible": False, "showspikes": False}
    return {"xaxis": axis, "yaxis": dict(axis), "zaxis": dict(axis), "aspectmode": "data", "camera": CAMERA,
            "dragmode": "orbit", **extra}  # plotly's "turntable" turns about z and would tip y-up shapes over


def _layout(height: int, **extra) -> dict:
    return {"height": height, "margin": {"l": 0, "r": 0, "t": 30, "b": 0}, "paper_bgcolor": "white",
            "legend": {"itemsizing": "constant", "font": {"size": 13}}, "scene": _scene(), **extra}


def _mesh_trace(name: str, vertices: np.ndarray, faces: np.ndarray, color: str, text: list[str],
                legendgroup: str, showlegend: bool = True) -> dict:
    return {"type": "mesh3d", "name": name, "legendgroup": legendgroup, "showlegend": showlegend,
            "x": _r(vertices[:, 0]), "y": _r(vertices[:, 1]), "z": _r(vertices[:, 2]),
            "i": faces[:, 0].tolist(), "j": faces[:, 1].tolist(), "k": faces[:, 2].tolist(),
            "color": color, "flatshading": True, "hovertext": text, "hoverinfo": "text+name",
            "lighting": {"ambient": 0.55, "diffuse": 0.7, "specular": 0.05, "roughness": 0.9},
            "lightposition": {"x": 1000, "y": 2000, "z": 3000}}


def _points_trace(name: str, points: np.ndarray, color, text: list[str] | str, legendgroup: str,
                  size: float = 2.5, showlegend: bool = True, **marker) -> dict:
    return {"type": "scatter3d", "mode": "markers", "name": name, "legendgroup": legendgroup,
            "showlegend": showlegend, "x": _r(points[:, 0]), "y": _r(points[:, 1]), "z": _r(points[:, 2]),
            "marker": {"size": size, "color": color, **marker}, "hovertext": text, "hoverinfo": "text+name"}


def collection_figure(shapes: Sequence[ShapeView], columns: int | None = None) -> dict:
    """Every shape side by side in one turnable scene, one legend entry per part.

    Faces (or points) of one part label across all shapes form one trace named
    ``part k``, so clicking a legend entry hides that part everywhere; uncoloured
    shapes form one grey trace. Each shape's caption is written under it.
    """
    offsets = grid_offsets(len(shapes), columns)
    groups: dict[int | None, list[tuple[np.ndarray, np.ndarray | None, str]]] = {}
    for shape, off in zip(shapes, offsets):
        pts = np.asarray(shape.points, np.float64) + off
        if shape.labels is None:
            groups.setdefault(None, []).append((pts, shape.faces, _text(shape.id)))
            continue
        labels = np.asarray(shape.labels, np.int64)
        for k in np.unique(labels).tolist():
            sel = labels == k
            if shape.faces is None:
                groups.setdefault(k, []).append((pts[sel], None, _text(shape.id)))
                continue
            faces = np.asarray(shape.faces, np.int64)[sel]
            used, inverse = np.unique(faces, return_inverse=True)
            groups.setdefault(k, []).append((pts[used], inverse.reshape(-1, 3), _text(shape.id)))
    data = []
    for k in sorted(groups, key=lambda g: (g is None, -1 if g is None else g)):
        name = "no labels yet" if k is None else ("unlabelled" if k < 0 else f"part {k}")
        color = css_rgb(NEUTRAL) if k is None else part_color(k)
        meshes = [(p, f, s) for p, f, s in groups[k] if f is not None]
        clouds = [(p, s) for p, f, s in groups[k] if f is None]
        if meshes:
            verts, faces, text, base = [], [], [], 0
            for p, f, s in meshes:
                verts.append(p)
                faces.append(f + base)
                text += [s] * len(p)
                base += len(p)
            data.append(_mesh_trace(name, np.concatenate(verts), np.concatenate(faces), color, text, name))
        if clouds:
            data.append(_points_trace(name, np.concatenate([p for p, _ in clouds]), color,
                                      [s for p, s in clouds for _ in range(len(p))], name,
                                      showlegend=not meshes))
    centres = offsets + np.array([0.0, -1.15, 0.0])
    data.append({"type": "scatter3d", "mode": "text", "name": "shape", "showlegend": False, "hoverinfo": "skip",
                 "x": _r(centres[:, 0]), "y": _r(centres[:, 1]), "z": _r(centres[:, 2]),
                 "text": [_text(s.caption) for s in shapes], "textfont": {"size": 12, "color": "#333"}})
    rows = math.ceil(len(shapes) / (columns or max(1, math.ceil(math.sqrt(len(shapes) * 1.6))))) if shapes else 1
    layout = _layout(min(250 + 190 * rows, 1100), title={"text": "drag to turn, scroll to zoom; "
                                                                "click a part in the legend to hide it"})
    return {"data": data, "layout": layout}


class PairView(NamedTuple):
    """One ordered pair of the correspondence view (normalised frame)."""

    source: str
    target: str
    source_points: np.ndarray   # (n, 3)
    matched_points: np.ndarray  # (n, 3): where each source sample is carried on the target
    weight: np.ndarray          # (n,) confidence in [0, 1]
    nearest: np.ndarray         # (n,) int: nearest target analysis sample of each matched point
    target_points: np.ndarray   # (m, 3) the target's own samples
    source_rgb: np.ndarray      # (n, 3) colour by source position, in [0, 1]
    target_rgb: np.ndarray      # (m, 3) colour carried to the target through the match


def correspondence_payload(pairs: Sequence[PairView]) -> dict:
    """Data of the correspondence view: the source at the left, the target :data:`SPACING`
    to its right (the offset is in the coordinates), per pair; the page's script draws it."""
    off = np.array([SPACING, 0.0, 0.0])
    out = []
    for p in pairs:
        tgt, matched = np.asarray(p.target_points) + off, np.asarray(p.matched_points) + off
        out.append({
            "source": p.source, "target": p.target, "source_label": _text(p.source), "target_label": _text(p.target),
            "sx": _r(p.source_points[:, 0]), "sy": _r(p.source_points[:, 1]), "sz": _r(p.source_points[:, 2]),
            "mx": _r(matched[:, 0]), "my": _r(matched[:, 1]), "mz": _r(matched[:, 2]),
            "tx": _r(tgt[:, 0]), "ty": _r(tgt[:, 1]), "tz": _r(tgt[:, 2]),
            "w": _r(p.weight, 3), "nearest": np.asarray(p.nearest, np.int64).tolist(),
            "scol": [css_rgb(c) for c in p.source_rgb], "tcol": [css_rgb(c) for c in p.target_rgb],
            "mean_weight": round(float(np.nanmean(p.weight)), 3) if np.isfinite(p.weight).any() else None,
        })
    layout = _layout(560, title={"text": "source (left) and target (right): hover over or click a source point"})
    return {"pairs": out, "layout": layout}


def field_figure(points: np.ndarray, fields: np.ndarray, eigenvalues: np.ndarray,
                 distance_row: np.ndarray | None = None, sample: int = 0, max_arrows: int = 150,
                 seed: int = 0) -> dict:
    """The tangent-space fields of one shape: samples coloured by |v|, arrows (cones) on a
    fixed subsample; buttons switch between field 0, 1, ... (0 = smallest eigenvalue) and,
    when given, the distance row D(sample, ·)."""
    points = np.asarray(points, np.float64)
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(len(points), size=min(max_arrows, len(points)), replace=False))
    data, options = [], []
    for l, v in enumerate(np.asarray(fields, np.float64)):
        mag = np.linalg.norm(v, axis=1)
        top = float(mag.max()) if len(mag) and mag.max() > 0 else 1.0
        scale = 0.12 / top  # longest arrow: 0.12 of the unit ball's radius
        data.append(_points_trace(f"field {l}", points, _r(mag, 5), [f"|v| = {m:.3g}" for m in mag], f"f{l}",
                                  size=3, showlegend=False, colorscale="Viridis", cmin=0.0, cmax=top,
                                  showscale=True, colorbar={"title": {"text": f"|v| of field {l}"}, "len": 0.8,
                                                            "exponentformat": "e"}))
        d = v[pick] * scale
        data.append({"type": "cone", "name": f"arrows {l}", "showlegend": False, "showscale": False,
                     "x": _r(points[pick, 0]), "y": _r(points[pick, 1]), "z": _r(points[pick, 2]),
                     "u": _r(d[:, 0], 5), "v": _r(d[:, 1], 5), "w": _r(d[:, 2], 5), "anchor": "tail",
                     "sizemode": "absolute", "sizeref": 0.12, "colorscale": [[0, "#222"], [1, "#222"]],
                     "hoverinfo": "skip"})
        options.append((f"field {l} (λ = {float(eigenvalues[l]):.3g})", [len(data) - 2, len(data) - 1]))
    if distance_row is not None:
        row = np.asarray(distance_row, np.float64)
        data.append(_points_trace(f"D({sample}, ·)", points, _r(row, 5), [f"D = {x:.3g}" for x in row], "d",
                                  size=3, showlegend=False, colorscale="Magma", reversescale=True, showscale=True,
                                  colorbar={"title": {"text": f"D({sample}, ·)"}, "len": 0.8}))
        data.append(_points_trace("picked sample", points[[sample]], "red", "the starred sample", "d", size=9,
                                  showlegend=False, symbol="diamond"))
        options.append((f"distance from sample {sample}", [len(data) - 2, len(data) - 1]))
    buttons = []
    for label, shown in options:
        visible = [i in shown for i in range(len(data))]
        buttons.append({"label": label, "method": "update", "args": [{"visible": visible}]})
    for i, tr in enumerate(data):
        tr["visible"] = i in options[0][1] if options else True
    layout = _layout(520, updatemenus=[{"type": "buttons", "direction": "down", "x": 0.0, "y": 1.0,
                                        "xanchor": "left", "yanchor": "top", "buttons": buttons,
                                        "showactive": True}] if buttons else [])
    return {"data": data, "layout": layout}


#: Panels of the training curves: log column, title.
CURVE_PANELS = (("data", "data loss"), ("kl", "KL"), ("reg", "regulariser (on the steps it is computed)"))


def training_figure(log: dict[str, np.ndarray]) -> dict | None:
    """Training curves against step, one panel per loss with finite values (logarithmic
    y when positive); rows where a loss was not computed (NaN) are left out of its panel."""
    step = log["step"]
    panels = [(k, t) for k, t in CURVE_PANELS if k in log and np.isfinite(log[k]).any()]
    if not panels:
        return None
    data, layout = [], {"height": 330, "margin": {"l": 60, "r": 20, "t": 40, "b": 50}, "showlegend": True,
                        "legend": {"orientation": "h", "y": -0.25}, "annotations": []}
    width = 1.0 / len(panels)
    for n, (key, title) in enumerate(panels, start=1):
        suffix = "" if n == 1 else str(n)
        ok = np.isfinite(log[key]) & np.isfinite(step)
        data.append({"type": "scatter", "mode": "lines", "name": key, "x": _r(step[ok], 1),
                     "y": _r(log[key][ok], 8), "xaxis": f"x{suffix}", "yaxis": f"y{suffix}"})
        if key == "data" and "total" in log and np.isfinite(log["total"]).any():
            okt = np.isfinite(log["total"]) & np.isfinite(step)
            data.append({"type": "scatter", "mode": "lines", "name": "total", "line": {"dash": "dash", "color": "#999"},
                         "x": _r(step[okt], 1), "y": _r(log["total"][okt], 8), "xaxis": "x", "yaxis": "y"})
        lo, hi = (n - 1) * width + 0.06, n * width - 0.02
        layout[f"xaxis{suffix}"] = {"domain": [lo, hi], "title": {"text": "step"}, "anchor": f"y{suffix}"}
        layout[f"yaxis{suffix}"] = {"type": "log" if (log[key][ok] > 0).all() else "linear",
                                    "anchor": f"x{suffix}", "exponentformat": "e"}
        layout["annotations"].append({"text": title, "x": (lo + hi) / 2, "y": 1.08, "xref": "paper", "yref": "paper",
                                      "showarrow": False, "font": {"size": 13}})
    return {"data": data, "layout": layout}
