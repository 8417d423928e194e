"""Training curves from ``WS/logs/train.csv`` (columns step, data, kl, reg, total, lr)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from genanalysis.errors import WorkspaceError

#: Loss columns drawn, each in its own panel, with their captions.
CURVES = (("data", "data loss"), ("kl", "KL"), ("reg", "regulariser"))


def read_train_log(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a training log as float64 arrays (empty cells -> NaN).

    Returns
    -------
    dict column name -> (rows,) float64, always with ``step``.
    """
    path = Path(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise WorkspaceError("missing", path) from None
    except (OSError, UnicodeDecodeError) as err:
        raise WorkspaceError(f"cannot read ({err})", path) from None
    if not rows or "step" not in [h.strip() for h in rows[0]]:
        raise WorkspaceError("needs a header row with a 'step' column", path)
    header = [h.strip() for h in rows[0]]
    cols: dict[str, list[float]] = {h: [] for h in header if h}
    for line_no, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        for h, cell in zip(header, row + [""] * (len(header) - len(row))):
            if not h:
                continue
            cell = cell.strip()
            try:
                cols[h].append(float(cell) if cell else math.nan)
            except ValueError:
                raise WorkspaceError(f"line {line_no}: column {h!r} is not a number: {cell!r}", path) from None
    return {h: np.asarray(v, dtype=np.float64) for h, v in cols.items()}


def render_curves(log: dict[str, np.ndarray], *, width: int = 960, height: int = 260) -> np.ndarray | None:
    """One panel per loss of :data:`CURVES` that has finite values, against ``step``.

    The y axis is logarithmic when every value of the panel is positive.

    Returns
    -------
    (height, width, 3) uint8 image, or None when no column has a finite value.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    step = log["step"]
    panels = [(k, cap) for k, cap in CURVES if k in log and np.isfinite(log[k]).any()]
    if not panels:
        return None
    fig = Figure(figsize=(width / 100, height / 100), dpi=100, facecolor="white")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (key, caption) in zip(axes, panels):
        ok = np.isfinite(log[key]) & np.isfinite(step)
        ax.plot(step[ok], log[key][ok], lw=1.2, color="#1f77b4", label=key)
        if key == "data" and "total" in log and np.isfinite(log["total"]).any():
            okt = np.isfinite(log["total"]) & np.isfinite(step)
            ax.plot(step[okt], log["total"][okt], lw=1.0, color="#999999", ls="--", label="total")
            ax.legend(fontsize=7, frameon=False)
        if (log[key][ok] > 0).all():
            ax.set_yscale("log")
        ax.set_title(caption, fontsize=9)
        ax.set_xlabel("step", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
