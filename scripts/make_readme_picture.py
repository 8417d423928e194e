"""One overview picture of a workspace's results, for the README.

    python scripts/make_readme_picture.py WS --out docs/overview.png
    python scripts/make_readme_picture.py --synthetic --out /tmp/overview.png

Row 1: up to four shapes coloured by consistent part label (else reconstructions);
row 2: the first chosen pair (source by position, target through the match,
source by weight) and the leading vector field of the source. With
``--synthetic`` the picture is of the viz test workspace (boxes, exact labels),
not of results of the method, and says so in its caption.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw


def _grid(rows: list[list[np.ndarray]], caption: str, size: int) -> Image.Image:
    width = max(len(r) for r in rows) * size
    canvas = Image.new("RGB", (width, len(rows) * size + 22), "white")
    for i, row in enumerate(rows):
        for j, img in enumerate(row):
            canvas.paste(Image.fromarray(img).resize((size, size)), (j * size, i * size))
    ImageDraw.Draw(canvas).text((6, len(rows) * size + 5), caption, fill=(60, 60, 60))
    return canvas


def make_picture(workspace: Path, out: Path, caption: str, size: int = 240) -> Path:
    from genanalysis.errors import WorkspaceError
    from genanalysis.viz import data
    from genanalysis.viz.figures import correspondence_images, field_image, gallery_image, shape_points
    from genanalysis.viz.render import collection_view
    from genanalysis.workspace import Workspace

    ws = Workspace(workspace)
    records, _ = data.shape_ids(ws)
    ids = [r["id"] for r in records]
    if not ids:
        raise WorkspaceError("no shapes to show", ws.root)
    view = collection_view([shape_points(ws, s) for s in ids[:8]], size=size)
    rows = [[gallery_image(ws, s, view, title=s).image for s in ids[:4]]]
    pairs, _ = data.best_pairs(ws, ids)
    if pairs:
        p = pairs[0]
        im = correspondence_images(ws, p.source, p.target, view)
        row = [im.source, im.target, im.weight]
        if ws.analysis(p.source).exists():
            row.append(field_image(ws, p.source, view, 0))
        rows.append(row)
    picture = _grid(rows, caption, size)
    out.parent.mkdir(parents=True, exist_ok=True)
    picture.save(out)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("workspace", nargs="?", help="workspace folder")
    ap.add_argument("--synthetic", action="store_true", help="use the synthetic viz test workspace")
    ap.add_argument("--out", required=True, help="PNG to write")
    ap.add_argument("--size", type=int, default=240)
    args = ap.parse_args(argv)
    from genanalysis.errors import GenAnalysisError

    try:
        if args.synthetic:
            from genanalysis.viz.synthetic import make_synthetic_workspace

            with tempfile.TemporaryDirectory() as tmp:
                ws = make_synthetic_workspace(Path(tmp) / "ws", count=4, n=800)
                path = make_picture(ws.root, Path(args.out), "synthetic viz test workspace (exact labels and "
                                    "matches, not results of the method)", args.size)
        elif args.workspace:
            path = make_picture(Path(args.workspace), Path(args.out), f"GenAnalysis results: workspace {Path(args.workspace).name}",
                                args.size)
        else:
            ap.error("give a workspace or --synthetic")
    except GenAnalysisError as err:
        print(f"make_readme_picture: error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
