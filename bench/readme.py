"""The README's figures: its own command for several training seeds, and the range they span.

    python bench/readme.py --out DIR [--seeds 0,1,2] [--threads N]
    python bench/readme.py --out DIR --family table --set regularizer.weight=3e-5   # another cell

For each seed S, ``genanalysis run --data builtin:chair:12 --workspace DIR/seed_S/ws --preset
cpu --set train.seed=S`` (seed 0 is the README command itself; a finished workspace is reused,
with the time its run took, from DIR/seed_S/seconds.txt), then the co-segmentation ladder of the
workspace. ``--family`` runs another built-in family of 12 and ``--set`` adds settings to every
run (one folder per family and setting: the study of the regulariser's weight in the README is
this script per family and weight). Prints one row per seed and the min–max range of every
figure: run time, Chamfer-L2, co-seg vote mIoU at automatic K with that K, correspondence error
beside frame-nn's and their ratio, how often ours is the closer point, the confident fractions
on shared / absent parts, and the ladder's rungs (samples, over-segments, Stage IV on oracle /
frame-nn / our matches at the true K, the trivial k-means of face positions).

``--threads`` sets OMP_NUM_THREADS for the runs. At a fixed thread count a run repeats to the
bit (same seed, same machine); another thread count sums in another order and gives other
figures, as another seed does.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import _realbench as rb

from genanalysis.evaluation.ladder import ladder
from genanalysis.workspace import Workspace

COMMAND = [sys.executable, "-m", "genanalysis", "run", "--preset", "cpu", "--quiet"]  # this interpreter's install
#: Ladder rungs shown, and their column names.
RUNGS = {"samples": "samples", "over-segments": "over-seg", "oracle": "oracle", "frame-nn": "on frame-nn",
         "ours": "on ours", "trivial k-means": "trivial"}


def run_seed(folder: Path, seed: int, threads: int | None, family: str = "chair",
             settings: tuple[str, ...] = ()) -> float:
    """Run the README command for one training seed (unless done); its wall time in seconds."""
    ws, stamp = folder / "ws", folder / "seconds.txt"
    if (ws / "metrics.json").exists() and stamp.exists():
        return float(stamp.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ) | ({"OMP_NUM_THREADS": str(threads)} if threads else {})
    t = time.perf_counter()
    with open(folder / "run.log", "w") as log:
        extra = [a for kv in settings for a in ("--set", kv)]
        code = subprocess.call(COMMAND + ["--data", f"builtin:{family}:12", "--workspace", str(ws),
                                          "--set", f"train.seed={seed}"] + extra,
                               stdout=log, stderr=subprocess.STDOUT, env=env)
    seconds = time.perf_counter() - t
    if code not in (0, 3):
        sys.exit(f"seed {seed}: the run ended with exit code {code} (see {folder / 'run.log'})")
    stamp.write_text(f"{seconds:.0f}\n")
    return seconds


def figures(ws: Workspace, seconds: float) -> dict:
    m = json.loads(ws.metrics_json.read_text())
    gt = m["procedural-gt"]
    K = json.loads(ws.segmentation_summary.read_text())["num_parts"]
    rungs = {r["rung"]: 100 * r["mean"] for r in ladder(ws, ws.read_config(), None)}
    return {"minutes": seconds / 60, "CD x1e3": 1e3 * m["chamfer-l2"]["mean"], "co-seg": 100 * m["coseg-vote"]["mean"],
            "K": K, "error": gt["mean_error"], "frame-nn error": gt["frame_nn_error"],
            "÷ frame-nn": gt["mean_error"] / gt["frame_nn_error"],
            "closer %": 100 * gt["closer_fraction"], "conf shared %": 100 * gt["confident_shared"],
            "conf absent %": 100 * gt["confident_absent"]} | {name: rungs[r] for r, name in RUNGS.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, type=Path, help="folder of the runs (kept, reused when rerun)")
    p.add_argument("--seeds", default="0,1,2", help="training seeds (default 0,1,2; 0 is the README command)")
    p.add_argument("--threads", type=int, default=None, help="OMP_NUM_THREADS of the runs (default: torch's)")
    p.add_argument("--family", default="chair", help="built-in family of 12 shapes (default: chair, the README's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="setting of every run")
    args = p.parse_args()
    rows = []
    for seed in [int(s) for s in args.seeds.split(",")]:
        folder = args.out / f"seed_{seed}"
        seconds = run_seed(folder, seed, args.threads, args.family, tuple(args.set))
        rows.append({"seed": seed} | figures(Workspace(folder / "ws"), seconds))
    keys = [k for k in rows[0] if k != "seed"]
    fmt = {"error": "{:.4f}", "frame-nn error": "{:.4f}", "÷ frame-nn": "{:.2f}", "CD x1e3": "{:.2f}", "K": "{:d}"}
    lo = {k: min(r[k] for r in rows) for k in keys}
    hi = {k: max(r[k] for r in rows) for k in keys}
    span = {"seed": "range"} | {k: fmt.get(k, "{:.1f}").format(lo[k]) + "–" + fmt.get(k, "{:.1f}").format(hi[k])
                                for k in keys}
    shown = [{k: (fmt[k].format(v) if k in fmt and not isinstance(v, str) else v) for k, v in r.items()}
             for r in rows] + [span]
    setting = f"builtin:{args.family}:12" + "".join(f", {kv}" for kv in args.set)
    rb.print_table(f"README command by training seed, {setting} (vote mIoU x 100; errors / bounding diagonal; "
                   "rungs at the true K)", shown)


if __name__ == "__main__":
    main()
