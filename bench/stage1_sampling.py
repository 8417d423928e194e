"""Stage I reconstruction against the SDF samples and the data term: thin parts kept or lost.

    python bench/stage1_sampling.py --out DIR [--data FOLDER] [--steps 800] [--grid NAME:KEY=V,KEY=V ...]

For each setting of the grid (default: the paper's DeepSDF sampling with the squared error, then
the clamped L1 and tighter near-surface noise with a larger uniform share, the package's default
being ``l1+noise/5+uniform20``), the shapes of ``--data`` (default: 10
COSEG aliens of shared/data, those whose thin limbs and antennae the cpu preset loses most) are
prepared, a cpu-preset generator is trained on them for ``--steps`` steps (the learning rates
halved every 0.4 x steps, so that 10 shapes see the number of passes 31 shapes see in the full
2500-step run), reconstructed and scored: Chamfer-L2 x 1e3 (protocol ``chamfer-l2``) and its two
halves, accuracy (reconstruction -> true surface) and completeness (true surface ->
reconstruction, what a lost part costs), and the fraction of true surface points farther than
0.1 from the reconstruction. One workspace per setting under ``--out`` (a rerun reuses it).
Run alone, or one per core with OMP_NUM_THREADS=1.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from genanalysis.evaluation.chamfer import NUM_POINTS, sample_mesh_points
from genanalysis.evaluation.stage import ground_truth_points
from genanalysis.evaluation.table import format_table
from genanalysis.io.mesh import read_triangles
from genanalysis.workspace import Workspace

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "coseg" / "meshcnn" / "coseg_aliens"
ALIENS = ("1", "12", "15", "21", "26", "29", "30", "6", "8", "9")
GRID = (
    "paper:train.loss=l2,data.noise_variances=[0.005;0.0005],data.near_fraction=0.94",
    "clamped-l1:train.loss=clamped_l1,data.noise_variances=[0.005;0.0005],data.near_fraction=0.94",
    "l1+noise/2:train.loss=clamped_l1,data.noise_variances=[0.0025;0.00025],data.near_fraction=0.94",
    "l1+noise/5:train.loss=clamped_l1,data.noise_variances=[0.001;0.0001],data.near_fraction=0.94",
    "l1+noise/5+uniform20:train.loss=clamped_l1,data.noise_variances=[0.001;0.0001],data.near_fraction=0.8",
    "l1+noise/12+uniform20:train.loss=clamped_l1,data.noise_variances=[0.0004;0.00004],data.near_fraction=0.8",
    "l2+noise/5+uniform20:train.loss=l2,data.noise_variances=[0.001;0.0001],data.near_fraction=0.8",
    "default+reg2e-3:regularizer.weight=2e-3",
)
"""NAME:KEY=VALUE,KEY=VALUE (";" separates a list's values inside one VALUE)."""


def settings(spec: str) -> tuple[str, list[str]]:
    name, _, body = spec.partition(":")
    return name, [kv.replace(";", ",") for kv in body.split(",") if kv]


def halves(ws: Workspace) -> tuple[float, float, float]:
    """Mean accuracy and completeness (squared distances) over the shapes, and the lost fraction."""
    acc, comp, lost = [], [], []
    records = ws.records_by_id()
    for shape_id, record in records.items():
        v, f = read_triangles(ws.reconstruction(shape_id))
        pred = sample_mesh_points(v, f, NUM_POINTS, seed=0)
        true, _ = ground_truth_points(ws, record, None, NUM_POINTS, seed=1)
        a, b = cKDTree(true).query(pred)[0], cKDTree(pred).query(true)[0]
        acc.append(np.mean(a ** 2)), comp.append(np.mean(b ** 2)), lost.append(np.mean(b > 0.1))
    return float(np.mean(acc)), float(np.mean(comp)), float(np.mean(lost))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, type=Path, help="folder of the workspaces (reused when rerun)")
    p.add_argument("--data", type=Path, help="folder of meshes (default: 10 COSEG aliens of shared/data)")
    p.add_argument("--steps", type=int, default=800, help="training steps (default 800)")
    p.add_argument("--grid", nargs="+", default=list(GRID), help="settings, NAME:KEY=VALUE,KEY=VALUE")
    args = p.parse_args()
    data = args.data
    if data is None:  # links in COSEG's layout, so the shapes read as COSEG (ids data_<n>), as in the README
        data = args.out / "data"
        (data / "train").mkdir(parents=True, exist_ok=True)
        for name in [f"train/{n}.obj" for n in ALIENS] + ["seg"]:
            if not (data / name).exists():
                (data / name).symlink_to(DATA / name)
    schedule = [f"train.steps={args.steps}", f"train.lr_decay_every={max(1, int(0.4 * args.steps))}",
                "train.checkpoint_every=100000"]
    rows = []
    for spec in args.grid:
        name, keys = settings(spec)
        ws = args.out / name
        sets = [a for kv in schedule + keys for a in ("--set", kv)]
        common = ["--workspace", str(ws), "--preset", "cpu", "--quiet", *sets]
        t0 = time.perf_counter()
        if not (ws / "metrics.json").exists():  # a finished setting is reused
            for command in (["prepare", str(data)], ["train"], ["reconstruct"], ["evaluate", "--protocol", "chamfer-l2"]):
                subprocess.run([sys.executable, "-m", "genanalysis", *command, *common], check=True, env=os.environ)
        acc, comp, lost = halves(Workspace(ws))
        rows.append({"setting": name, "CD x1e3": 1e3 * (acc + comp), "accuracy": 1e3 * acc,
                     "completeness": 1e3 * comp, "lost > 0.1": lost, "minutes": (time.perf_counter() - t0) / 60})
        print(format_table(rows[-1:], floatfmt=".2f"), flush=True)
    print(f"\nStage I on {data} ({args.steps} steps, cpu preset; x 1e3 = squared distances x 1000)")
    print(format_table(rows, floatfmt=".2f"))


if __name__ == "__main__":
    main()
