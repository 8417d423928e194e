"""Stage IV's rungs under settings, over several k-means seeds, on finished workspaces.

    python bench/stage4_sweep.py WS [WS ...] --grid segment.mirror_weight=0,0.5,1 [--grid KEY=V1,V2] [--seeds 0,1,2]

For workspaces whose shapes carry ground truth (those of ``bench/ladder.py``), every
combination of the ``--grid`` values: Stage IV on oracle and on Stage III's matches, at the true
K and at automatic K (vote mIoU x 100 per input element, mean ± standard deviation over the
k-means seeds, K of the first seed in brackets), beside the over-segment ceiling and the
trivial k-means baseline. Settings that change the over-segments (``segment.tangent_cue``,
``segment.num_oversegments``, ``analysis.k``) or how Stage IV reads the matches
(``segment.correspondence`` and the ``match.*`` reading settings) rebuild them. A setting
counts when it helps on every collection, not one: Stage IV moves by several points with the
k-means seed alone. Nothing is written to the workspaces.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from genanalysis.config import apply_overrides
from genanalysis.evaluation.ladder import _Collection, _matches, kmeans_baseline, segment_majority
from genanalysis.segmentation.cosegment import cosegment
from genanalysis.segmentation.stage import cosegment_options, stage4_matches
from genanalysis.workspace import Workspace


def sweep(path: str, grid: list[list[str]], seeds: list[int]) -> None:
    ws = Workspace(path)
    base = ws.read_config()
    made: dict[str, tuple] = {}

    def inputs(cfg):
        """The collection and the matches for cfg; rebuilt when a setting they depend on changes."""
        sc = cfg.segment
        key = repr((sc.tangent_cue, sc.num_oversegments, cfg.analysis.k, stage4_matches(cfg)))
        if key not in made:
            col = _Collection(ws, cfg)
            ceiling = 100 * col.score([segment_majority(s, t) for s, t in zip(col.segments, col.truth)])["mean"]
            made[key] = col, _matches(ws, col), ceiling
        return made[key]

    col, _, ceiling = inputs(base)
    trivial = 100 * col.score_elements(kmeans_baseline(col.elements, col.num_parts))["mean"]
    print(f"\n{path}: true K {col.num_parts}, over-segments {ceiling:.1f}, trivial {trivial:.1f}")
    cols = ["over-segments", "oracle K", "oracle auto", "ours K", "ours auto"]
    print(f"{'setting':44s} " + "  ".join(f"{c:>16s}" for c in cols))
    for combo in itertools.product(*grid):
        cfg = apply_overrides(base, list(combo))
        col, matches, ceiling = inputs(cfg)
        points = [a["points"] for a in col.analyses]
        cells = [f"{ceiling:5.1f}"]
        for name in ("oracle", "ours"):
            for K in (col.num_parts, None):
                runs = [cosegment(col.distances, col.segments, points, matches[name], num_parts=K, seed=seed,
                                  **cosegment_options(cfg)) for seed in seeds]
                scores = [100 * col.score(r.sample_labels)["mean"] for r in runs]
                cells.append(f"{np.mean(scores):5.1f} ±{np.std(scores):4.1f} ({runs[0].num_parts})")
        print(f"{' '.join(combo) or 'workspace config':44s} " + "  ".join(f"{c:>16s}" for c in cells), flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("workspaces", nargs="+")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2", help="a setting and its values")
    p.add_argument("--seeds", default="0,1,2", help="k-means seeds (default 0,1,2)")
    args = p.parse_args()
    grid = [[f"{key}={v}" for v in values.split(",")] for key, values in (g.split("=", 1) for g in args.grid)]
    seeds = [int(s) for s in args.seeds.split(",")]
    for path in args.workspaces:
        sweep(path, grid, seeds)


if __name__ == "__main__":
    main()
