"""The co-segmentation ladder of a finished workspace (vote mIoU x 100 per input element).

    python bench/ladder.py WS [--parts K] [--set segment.num_oversegments=60 ...]

Rungs (``genanalysis.evaluation.ladder``): samples (true part per analysis sample,
mapped back to the input), over-segments (majority true part per segment), Stage IV on
oracle / frame-nn / Stage III matches at K (default: the true part count), the product's
own labels, the same three at automatic K, and the trivial baseline (k-means of the
input elements' positions in the normalised frame, K parts). Each rung should be at
most the one above it; the gaps say where quality is lost. ``--set`` changes Stage IV
settings for this table only (the workspace is not written).

A second table says why the clustering loses what it does (``affinity_contrast``): the mean
affinity of adjacent segments of one shape with the same and with another true part, their
ratio, and the fraction of the cross-shape affinity that joins segments of the same part,
for each rung's matches; and the normalised cut (the objective the spectral clustering relaxes)
of the true parts and of Stage IV's clusters at the true K: where the truth's is the larger, no
better clustering of this affinity finds the truth, and the affinity is what must change; the part
of the truth's cut carried by the links between shapes says which block is at fault.

A last line says how well the within-shape cues themselves see the true parts (``edge_contrast``):
Stage II's D and the No-TanAnal angle distance on the samples' kNN edges, across a true part
boundary over inside a part; near 1, no affinity built from the cue separates the parts.
"""

from __future__ import annotations

import argparse
import time

import _realbench as rb

from genanalysis.evaluation.ladder import ladder, ladder_affinity, ladder_cues
from genanalysis.config import apply_overrides
from genanalysis.workspace import Workspace


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("workspace")
    p.add_argument("--parts", type=int, default=None, help="K of the fixed-K rungs (default: the true count)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    args = p.parse_args()
    ws = Workspace(args.workspace)
    cfg = apply_overrides(ws.read_config(), args.set)
    t = time.perf_counter()
    rows = ladder(ws, cfg, args.parts)
    table = [{k: (100 * v if isinstance(v, float) else v) for k, v in row.items()} for row in rows]
    rb.print_table(f"Ladder of {args.workspace} (vote mIoU x 100, per input element; {time.perf_counter() - t:.0f} s)",
                   table)
    rb.print_table("Stage IV's affinity (within: adjacent segments of one shape; cross: between shapes)",
                   [{"matches": r["matches"], "within, same part": f"{r['within_same']:.3f}",
                     "within, other part": f"{r['within_other']:.3f}", "contrast": f"{r['contrast']:.2f}",
                     "cross, same part": f"{r['cross_same']:.3f}", "Ncut truth": f"{r['ncut_truth']:.3f}",
                     "of it between shapes": f"{r['ncut_truth_cross']:.3f}",
                     "Ncut Stage IV": f"{r['ncut_found']:.3f}"} for r in ladder_affinity(ws, cfg)])
    cues = ladder_cues(ws, cfg)
    print(f"\nWithin-shape cues at the samples' kNN edges (median over shapes of median across a true part"
          f" boundary / inside a part): D {cues['D']:.2f}, No-TanAnal angle {cues['angle']:.2f}")


if __name__ == "__main__":
    main()
