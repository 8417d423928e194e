"""Static renders of point sets, meshes and vector fields as small RGB images.

Matplotlib (Agg, no pyplot state) with an orthographic 3-D axes: points are a
depth-sorted scatter, meshes a :class:`Poly3DCollection` with Lambert shading
towards the viewer, vector fields quiver arrows on a subsample. A :class:`View`
fixes the camera and the box, so every shape of a collection is seen the same
way; :func:`view_for` makes one from the collection's point sets.

Every render returns an ``(H, W, 3) uint8`` array; :func:`save_png` writes it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, NamedTuple, Sequence

import numpy as np

from genanalysis.errors import InputError
from genanalysis.viz.colors import Coloring, NEUTRAL, scalar_colors
from genanalysis.workspace import atomic_path


class View(NamedTuple):
    """Camera and box of a picture.

    ``center`` and ``radius`` are in data units (the normalised frame); ``elev``
    and ``azim`` in degrees (matplotlib convention, after the up axis is turned
    to the screen's vertical); ``size`` is the picture's side in pixels.
    """

    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 1.0
    elev: float = 20.0
    azim: float = -60.0
    up: Literal["x", "y", "z"] = "y"
    size: int = 320


def view_for(point_sets: Sequence[np.ndarray], *, elev: float = 20.0, azim: float = -60.0,
             up: Literal["x", "y", "z"] = "y", size: int = 320, margin: float = 1.02) -> View:
    """One view holding every point set: centred on the union of their bounding
    boxes, radius = the farthest point from that centre (times ``margin``).

    Parameters
    ----------
    point_sets : sequence of (n_k, 3) float arrays
        Points (or mesh vertices) of every shape of the collection.
    """
    sets = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in point_sets]
    sets = [p[np.isfinite(p).all(axis=1)] for p in sets]
    sets = [p for p in sets if len(p)]
    if not sets:
        return View(elev=elev, azim=azim, up=up, size=size)
    lo = np.min([p.min(axis=0) for p in sets], axis=0)
    hi = np.max([p.max(axis=0) for p in sets], axis=0)
    center = (lo + hi) / 2
    reach = max(float(np.linalg.norm(p - center, axis=1).max()) for p in sets)
    return View(tuple(float(c) for c in center), max(reach * margin, 1e-6), elev, azim, up, size)


def collection_view(point_sets: Sequence[np.ndarray], **kwargs) -> View:
    """The normalised frame's view (centre 0, radius 1) when every point lies in the
    unit ball (DESIGN §4.1), else :func:`view_for` of the point sets."""
    sets = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in point_sets]
    reach = max((float(np.linalg.norm(p[np.isfinite(p).all(axis=1)], axis=1).max(initial=0.0)) for p in sets),
                default=0.0)
    if reach <= 1.05:
        return View(**kwargs)
    return view_for(sets, **kwargs)


_UP_ORDER = {"z": (0, 1, 2), "y": (2, 0, 1), "x": (1, 2, 0)}  # cyclic: keeps handedness


def to_display(points: np.ndarray, view: View) -> np.ndarray:
    """Data coordinates -> the axes' coordinates (``view.up`` becomes vertical), (n, 3)."""
    return np.asarray(points, dtype=np.float64)[:, _UP_ORDER[view.up]]


def eye_direction(view: View) -> np.ndarray:
    """Unit vector from the box centre towards the viewer, in display coordinates, (3,)."""
    e, a = np.radians(view.elev), np.radians(view.azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _check_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"{name} must be (n, 3), got shape {points.shape}")
    return points


def _rgb(colors: Coloring | np.ndarray | None, n: int, what: str) -> tuple[np.ndarray, object]:
    if colors is None:
        return np.tile(NEUTRAL, (n, 1)), None
    bar = colors if isinstance(colors, Coloring) else None
    rgb = np.asarray(colors.rgb if isinstance(colors, Coloring) else colors, dtype=np.float64)
    if rgb.shape != (n, 3):
        raise InputError(f"colours must be ({n}, 3) for {n} {what}, got shape {rgb.shape}")
    return np.clip(rgb, 0.0, 1.0), bar


def _figure(view: View, coloring: Coloring | None, title: str | None):
    """Figure and 3-D axes of a picture; the title, the scalar bar or the legend of
    ``coloring``, with text sized in proportion to the picture (8 pt at 320 px)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(view.size / dpi, view.size / dpi), dpi=dpi, facecolor="white")
    FigureCanvasAgg(fig)
    text = 8.0 * view.size / 320
    bar = coloring.scalar_bar if coloring is not None else None
    right = 0.80 if bar is not None else 1.0
    top = 0.93 if title else 1.0
    ax = fig.add_axes((0.0, 0.0, right, top), projection="3d", facecolor="white")
    ax.set_proj_type("ortho")
    ax.view_init(elev=view.elev, azim=view.azim)
    c, r = np.asarray(view.center, dtype=np.float64)[list(_UP_ORDER[view.up])], view.radius
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1), zoom=1.45)
    ax.set_axis_off()
    if title:
        fig.text(0.5, 0.985, title, ha="center", va="top", fontsize=text)
    if coloring is not None and coloring.legend:
        from matplotlib.patches import Patch

        fig.legend(handles=[Patch(facecolor=rgb, edgecolor="#666", label=name) for name, rgb in coloring.legend],
                   loc="lower left", fontsize=0.85 * text, frameon=False, handlelength=1.0,
                   ncol=max(1, (len(coloring.legend) + 5) // 6), borderaxespad=0.2, columnspacing=0.8)
    if bar is not None:
        import matplotlib
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        cax = fig.add_axes((0.81, 0.15, 0.035, 0.7))
        sm = ScalarMappable(Normalize(bar.vmin, bar.vmax), matplotlib.colormaps[bar.cmap])
        cb = fig.colorbar(sm, cax=cax)
        cb.ax.tick_params(labelsize=0.75 * text)
        cb.formatter.set_powerlimits((-3, 4))  # long tick labels in scientific form stay inside the picture
        cb.ax.yaxis.get_offset_text().set_fontsize(0.75 * text)
        if bar.label:
            cb.set_label(bar.label, fontsize=0.85 * text)
    return fig, ax


def _to_image(fig) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


def render_points(points: np.ndarray, view: View, colors: Coloring | np.ndarray | None = None, *,
                  normals: np.ndarray | None = None, highlight: Sequence[int] = (),
                  marker_size: float | None = None, title: str | None = None) -> np.ndarray:
    """Depth-sorted scatter of a point set.

    Parameters
    ----------
    points : (n, 3) float array
    view : View
    colors : Coloring or (n, 3) float array in [0, 1], optional (default: one neutral colour)
    normals : (n, 3) float array, optional
        When given, colours are shaded by ``|n . eye|`` (a light at the viewer).
    highlight : indices of points drawn as large red stars on top (e.g. a picked sample).
    marker_size : float, optional
        Marker area in points^2 (default: from n and the picture size).
    title : str, optional

    Returns
    -------
    (size, size, 3) uint8 image.
    """
    points = _check_points(points)
    rgb, bar = _rgb(colors, len(points), "points")
    if normals is not None:
        normals = _check_points(normals, "normals")
        if normals.shape != points.shape:
            raise InputError(f"normals must have the shape of points {points.shape}, got {normals.shape}")
        nd = to_display(normals, view)
        nd /= np.maximum(np.linalg.norm(nd, axis=1, keepdims=True), 1e-12)
        rgb = rgb * (0.55 + 0.45 * np.abs(nd @ eye_direction(view)))[:, None]
    fig, ax = _figure(view, bar, title)
    if marker_size is None:
        marker_size = float(np.clip(4000.0 / max(len(points), 1), 1.5, 40.0) * (view.size / 320) ** 2)
    d = to_display(points, view)
    if len(d):
        ax.scatter(d[:, 0], d[:, 1], d[:, 2], c=rgb, s=marker_size, depthshade=False,
                   linewidths=0, marker="o")
    hl = np.asarray(list(highlight), dtype=np.int64)
    if hl.size:
        if hl.min() < 0 or hl.max() >= len(points):
            raise InputError(f"highlight indices must lie in [0, {len(points)})")
        h = d[hl]
        ax.scatter(h[:, 0], h[:, 1], h[:, 2], c="red", s=120, marker="*", edgecolors="black",
                   linewidths=0.5, depthshade=False, zorder=10)
        ax.computed_zorder = False
    return _to_image(fig)


def _cluster(vertices: np.ndarray, faces: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lo = vertices.min(axis=0)
    cell = max(float((vertices.max(axis=0) - lo).max()), 1e-12) / cells
    q = np.floor((vertices - lo) / cell).astype(np.int64)
    _, cluster = np.unique(q[:, 0] * (cells + 1) ** 2 + q[:, 1] * (cells + 1) + q[:, 2], return_inverse=True)
    cluster = cluster.reshape(-1)
    counts = np.bincount(cluster)
    v = np.stack([np.bincount(cluster, weights=vertices[:, c]) for c in range(3)], axis=1) / counts[:, None]
    f = cluster[faces]
    keep = np.flatnonzero((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0]))
    _, first = np.unique(np.sort(f[keep], axis=1), axis=0, return_index=True)
    birth = keep[np.sort(first)]
    return v, f[birth], birth


def decimate_for_display(vertices: np.ndarray, faces: np.ndarray,
                         max_faces: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At most about ``max_faces`` faces for a picture, by vertex clustering on a grid.

    Vertices in one grid cell merge into their mean; collapsed and duplicate faces
    are dropped; the grid is refined until the count fits. (libigl's edge collapse
    gives nicer meshes but took 1.2 s on 82k faces here, longer than drawing them
    all; clustering takes a few tens of ms and accepts non-manifold meshes.)

    Returns
    -------
    (vertices (v, 3) float64, faces (f, 3) int64, birth (f,) int64 index of the
    input face each output face comes from, to carry face colours).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) <= max_faces:
        return vertices, faces, np.arange(len(faces))
    cells = max(int(np.sqrt(max_faces / 2.0) * 1.5), 2)
    for _ in range(6):
        v, f, birth = _cluster(vertices, faces, cells)
        if len(f) <= max_faces * 1.1:
            return v, f, birth
        cells = max(int(cells * np.sqrt(max_faces / len(f)) * 0.95), 2)
    return v, f, birth


def render_mesh(vertices: np.ndarray, faces: np.ndarray, view: View,
                colors: Coloring | np.ndarray | None = None, *, max_faces: int = 6000,
                title: str | None = None) -> np.ndarray:
    """Shaded triangle mesh (Poly3DCollection, Lambert shading with the light at the viewer).

    Parameters
    ----------
    vertices : (v, 3) float array
    faces : (f, 3) integer array
    view : View
    colors : Coloring or (f, 3) float array, optional
        Colour per face (default: one neutral colour).
    max_faces : int
        Larger meshes are simplified to about this many faces first (:func:`decimate_for_display`).
    title : str, optional

    Returns
    -------
    (size, size, 3) uint8 image.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    vertices = _check_points(vertices, "vertices")
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or (faces.size and not np.issubdtype(faces.dtype, np.integer)):
        raise InputError(f"faces must be (f, 3) integers, got shape {faces.shape} dtype {faces.dtype}")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise InputError(f"face indices must lie in [0, {len(vertices)})")
    rgb, bar = _rgb(colors, len(faces), "faces")
    vertices, faces, birth = decimate_for_display(vertices, faces.astype(np.int64), max_faces)
    rgb = rgb[birth]
    fig, ax = _figure(view, bar, title)
    if len(faces):
        tri = to_display(vertices, view)[faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)
        light = eye_direction(view) + np.array([0.0, 0.0, 0.6])
        light /= np.linalg.norm(light)
        shade = 0.3 + 0.7 * np.abs(n @ light)
        fc = np.clip(rgb * shade[:, None], 0, 1)  # edges in the face colour hide anti-aliasing seams
        ax.add_collection3d(Poly3DCollection(tri, facecolors=fc, edgecolors=fc, linewidths=0.3))
    return _to_image(fig)


def render_vectors(points: np.ndarray, vectors: np.ndarray, view: View,
                   colors: Coloring | np.ndarray | None = None, *, max_arrows: int = 120,
                   arrow_length: float = 0.2, seed: int = 0, title: str | None = None) -> np.ndarray:
    """A vector field: the points coloured (default: by displacement magnitude) and
    quiver arrows on a random subsample.

    Parameters
    ----------
    points : (n, 3) float array
    vectors : (n, 3) float array
        One vector per point, in data units (the picture rescales them).
    view : View
    colors : Coloring or (n, 3) float array, optional (default: |vector|, viridis, with a bar)
    max_arrows : int
        Number of arrows drawn (a fixed-seed random subsample of the points).
    arrow_length : float
        Length of the longest drawn arrow, as a fraction of ``view.radius``.
    seed : int
        Seed of the subsample.

    Returns
    -------
    (size, size, 3) uint8 image.
    """
    points = _check_points(points)
    vectors = _check_points(vectors, "vectors")
    if vectors.shape != points.shape:
        raise InputError(f"vectors must have the shape of points {points.shape}, got {vectors.shape}")
    mag = np.linalg.norm(vectors, axis=1)
    if colors is None:
        colors = scalar_colors(mag, vmin=0.0, label="|u|")
    rgb, bar = _rgb(colors, len(points), "points")
    fig, ax = _figure(view, bar, title)
    d, u = to_display(points, view), to_display(vectors, view)
    if len(d):
        ax.scatter(d[:, 0], d[:, 1], d[:, 2], c=rgb, s=float(np.clip(2500.0 / len(d), 1.0, 25.0)),
                   depthshade=False, linewidths=0, alpha=0.8)
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(d), size=min(max_arrows, len(d)), replace=False)
        longest = float(mag[pick].max()) if len(pick) else 0.0
        if longest > 0:
            s = arrow_length * view.radius / longest
            ax.quiver(d[pick, 0], d[pick, 1], d[pick, 2], u[pick, 0] * s, u[pick, 1] * s, u[pick, 2] * s,
                      color="black", linewidths=0.8, arrow_length_ratio=0.3)
    return _to_image(fig)


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an (H, W, 3) uint8 image as PNG, atomically."""
    from PIL import Image


    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise InputError(f"image must be (H, W, 3) uint8, got shape {image.shape} dtype {image.dtype}")
    path = Path(path)
    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")
    return path
