"""Correspondence error of each way of reading Stage III's matches, beside frame-nn's.

    python bench/correspondence.py WS [WS ...] [--modes paper,round-trip,consistent]

For each finished workspace of procedural shapes (e.g. the README command's, or the same
with ``builtin:table:12``) and each ``match.correspondence`` reading, one row of the
``procedural-gt`` protocol: mean error / target bounding diagonal, frame-nn's error (nearest
target sample in the common frame, learns nothing) and the ratio of the two, how often ours
is the closer point, the confident fraction (weight > 0.5) on parts the target has and on
parts it lacks, and the pairs where ours is the worse. Nothing is written to the workspace.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from genanalysis.evaluation.procedural import procedural_gt_protocol
from genanalysis.workspace import Workspace


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("workspaces", nargs="+", help="finished workspaces of procedural shapes")
    p.add_argument("--modes", default="paper,round-trip,consistent", help="match.correspondence values")
    args = p.parse_args()
    print(f"{'workspace':28s} {'reading':11s} {'error':>7s} {'frame-nn':>8s} {'ratio':>6s} {'closer':>6s} "
          f"{'shared':>6s} {'absent':>6s} {'worse':>7s} {'s':>4s}")
    for path in args.workspaces:
        ws = Workspace(path)
        cfg = ws.read_config()
        for mode in args.modes.split(","):
            t0 = time.perf_counter()
            c = dataclasses.replace(cfg, match=dataclasses.replace(cfg.match, correspondence=mode))
            e = procedural_gt_protocol(ws, c)
            print(f"{str(path)[-28:]:28s} {mode:11s} {e['mean_error']:7.4f} {e['frame_nn_error']:8.4f} "
                  f"{e['mean_error'] / e['frame_nn_error']:6.3f} {e['closer_fraction']:6.3f} "
                  f"{e['confident_shared']:6.3f} {e['confident_absent']:6.3f} "
                  f"{len(e['worse_than_frame_nn']):3d}/{e['pairs']:<3d} {time.perf_counter() - t0:4.0f}", flush=True)


if __name__ == "__main__":
    main()
