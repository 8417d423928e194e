"""Pictures of one shape or one pair from a workspace's stage outputs, and the
``genanalysis render`` entry point.

Each ``*_image`` function reads what it shows through :mod:`genanalysis.viz.data`
(a missing or malformed output raises :class:`WorkspaceError` naming the file),
and returns an ``(H, W, 3) uint8`` image seen through the given :class:`View`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np

from genanalysis.errors import InputError, WorkspaceError
from genanalysis.viz import data
from genanalysis.viz.colors import carry_colors, label_colors, scalar_colors, xyz_colors
from genanalysis.viz.render import View, collection_view, render_mesh, render_points, render_vectors, save_png
from genanalysis.workspace import Workspace

WHAT = ("labels", "weights", "field", "recon", "distance")


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def labels_image(ws: Workspace, shape_id: str, view: View, title: str | None = None) -> np.ndarray:
    """Analysis samples of a shape coloured by their consistent part label."""
    data.require(ws.segmentation_labels(shape_id), "labels")
    an = data.read_analysis(ws, shape_id)
    labels = data.read_labels(ws, shape_id, len(an.points))
    return render_points(an.points, view, label_colors(labels), title=title)


def recon_image(ws: Workspace, shape_id: str, view: View, title: str | None = None) -> np.ndarray:
    """The reconstruction mesh, uncoloured."""
    v, f = data.read_mesh(ws.reconstruction(shape_id))
    return render_mesh(v, f, view, title=title)


def samples_image(ws: Workspace, shape_id: str, view: View, title: str | None = None) -> np.ndarray:
    """The prepared surface samples (at most 4000), shaded by their normals."""
    pts, normals = data.read_surface_samples(ws, shape_id)
    step = max(1, len(pts) // 4000)
    return render_points(pts[::step], view, normals=None if normals is None else normals[::step], title=title)


class GalleryImage(NamedTuple):
    image: np.ndarray
    kind: str  # "labels", "reconstruction" or "samples"
    note: str | None  # why a richer picture was not possible


def gallery_image(ws: Workspace, shape_id: str, view: View, title: str | None = None) -> GalleryImage:
    """Labels if segmented, else the reconstruction, else the surface samples."""
    note = None
    if ws.segmentation_labels(shape_id).exists():
        try:
            return GalleryImage(labels_image(ws, shape_id, view, title), "labels", None)
        except WorkspaceError as err:
            note = str(err)
    if ws.reconstruction(shape_id).exists():
        try:
            return GalleryImage(recon_image(ws, shape_id, view, title), "reconstruction", note)
        except WorkspaceError as err:
            note = note or str(err)
    return GalleryImage(samples_image(ws, shape_id, view, title), "samples", note)


def pick_target(ws: Workspace, source: str, ids: list[str]) -> data.Pair:
    """The target of the source's highest mean match weight."""
    pairs, _ = data.best_pairs(ws, ids)
    for p in pairs:
        if p.source == source:
            return p
    raise WorkspaceError(f"no match with source {source!r} (run `genanalysis match` first)", ws.matches_dir)


class PairImages(NamedTuple):
    source: np.ndarray  # source coloured by position
    target: np.ndarray  # target coloured through the match
    weight: np.ndarray  # source coloured by match weight
    mean_weight: float
    coverage: float     # fraction of target samples reached


def correspondence_images(ws: Workspace, source: str, target: str, view: View) -> PairImages:
    """Source samples coloured by normalised xyz (box of the view), the same colours
    carried to the target through the match, and the source coloured by weight.

    The target panel shows the target's own analysis samples, each with the colour
    of the nearest matched point (grey where no source sample arrived nearby,
    :func:`carry_colors`); without the target's analysis, the matched points themselves.
    """
    m = data.read_match(ws, source, target)
    c = np.asarray(view.center)
    rgb = xyz_colors(m.source_points, c - view.radius, c + view.radius)
    src = render_points(m.source_points, view, rgb, title=f"{source} (source)")
    coverage = float("nan")
    if ws.analysis(target).exists():
        tpts = data.read_analysis(ws, target).points
        trgb, covered = carry_colors(rgb.rgb, m.target_points, tpts)
        coverage = float(covered.mean()) if len(covered) else float("nan")
        tgt = render_points(tpts, view, trgb, title=f"{target} (target)")
    else:
        tgt = render_points(m.target_points, view, rgb, title=f"{target} (matched points)")
    mean = float(np.nanmean(m.weight)) if np.isfinite(m.weight).any() else float("nan")
    wimg = render_points(m.source_points, view, scalar_colors(m.weight, 0.0, 1.0, label="weight"),
                         title=f"weight, mean {_fmt(mean)}")
    return PairImages(src, tgt, wimg, mean, coverage)


def weights_image(ws: Workspace, source: str, view: View, target: str | None = None,
                  ids: list[str] | None = None) -> np.ndarray:
    """Source samples coloured by the match weight towards ``target`` (default: its best target)."""
    if target is None:
        target = pick_target(ws, source, ids or []).target
    m = data.read_match(ws, source, target)
    return render_points(m.source_points, view, scalar_colors(m.weight, 0.0, 1.0, label="weight"),
                         title=f"{source} -> {target}: weight")


def field_image(ws: Workspace, shape_id: str, view: View, index: int = 0) -> np.ndarray:
    """Tangent-space vector field ``index`` (0 = smallest eigenvalue) of a shape; the title
    names it by the same index."""
    an = data.read_analysis(ws, shape_id)
    if not 0 <= index < len(an.fields):
        raise WorkspaceError(f"field {index} asked, the analysis holds {len(an.fields)}", ws.analysis(shape_id))
    return render_vectors(an.points, an.fields[index], view,
                          title=f"{shape_id}: field {index}, λ={_fmt(an.eigenvalues[index])}")


def distance_image(ws: Workspace, shape_id: str, view: View, sample: int = 0) -> np.ndarray:
    """Row ``sample`` of the distance matrix D, on the analysis samples (the sample starred)."""
    an = data.read_analysis(ws, shape_id, with_D=True)
    if not 0 <= sample < len(an.points):
        raise WorkspaceError(f"sample {sample} asked, the analysis holds {len(an.points)}", ws.analysis(shape_id))
    row = np.asarray(an.D[sample], dtype=np.float64)
    return render_points(an.points, view, scalar_colors(row, vmin=0.0, label=f"D({sample}, ·)"),
                         highlight=[sample], title=f"{shape_id}: D({sample}, ·)")


def shape_points(ws: Workspace, shape_id: str) -> np.ndarray:
    """Whatever point set the workspace has for a shape (for the camera), (n, 3)."""
    for path, read in ((ws.analysis(shape_id), lambda: data.read_analysis(ws, shape_id).points),
                       (ws.reconstruction(shape_id), lambda: data.read_mesh(ws.reconstruction(shape_id))[0]),
                       (ws.samples(shape_id), lambda: data.read_surface_samples(ws, shape_id)[0])):
        if path.exists():
            try:
                return read()
            except WorkspaceError:
                continue
    return np.zeros((0, 3))


def render_stage(workspace: str | Path, shape_id: str,
                 what: Literal["labels", "weights", "field", "recon", "distance"],
                 out: str | Path, *, target: str | None = None, index: int = 0, size: int = 320) -> Path:
    """``genanalysis render``: one PNG of one shape's stage output.

    Parameters
    ----------
    workspace : workspace folder
    shape_id : shape id
    what : labels | weights | field | recon | distance
    out : PNG path to write
    target : for ``weights``, the match target (default: the best one)
    index : field index for ``field``, sample index for ``distance``
    size : picture side in pixels
    """
    ws = Workspace(workspace)
    if not ws.root.is_dir():
        raise WorkspaceError("not a workspace folder", ws.root)
    if what not in WHAT:
        raise InputError(f"--what must be one of {', '.join(WHAT)}, got {what!r}")
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise InputError("output must be a .png file", out)
    if index < 0:
        raise InputError(f"index must be >= 0, got {index}")
    records, _ = data.shape_ids(ws)
    ids = [r["id"] for r in records]
    if shape_id not in ids:
        raise WorkspaceError(f"no shape {shape_id!r} in the workspace", ws.shapes_json)
    view = collection_view([shape_points(ws, shape_id)], size=size)
    if what == "labels":
        image = labels_image(ws, shape_id, view, title=f"{shape_id}: parts")
    elif what == "weights":
        image = weights_image(ws, shape_id, view, target, ids)
    elif what == "field":
        image = field_image(ws, shape_id, view, index)
    elif what == "distance":
        image = distance_image(ws, shape_id, view, index)
    else:
        image = recon_image(ws, shape_id, view, title=f"{shape_id}: reconstruction")
    return save_png(image, out)
