"""Stage III against frame-nn, split by what the two shapes of a pair share (procedural workspaces).

    python bench/stage3_by_params.py WS

For every categorical parameter of the procedural family (a chair's base, arms, back style; a
table's top shape and base; ...) the pairs of WS/metrics.json's ``procedural-gt`` entry are split
into those whose two shapes agree on it and those that differ, and each group's mean
correspondence error (fraction of the target's bounding diagonal) is printed beside frame-nn's,
with the fraction of pairs where ours is the smaller. Run ``genanalysis evaluate --workspace WS
--protocol procedural-gt`` first.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from genanalysis.evaluation.table import format_table
from genanalysis.procedural.folder import read_manifest
from genanalysis.workspace import Workspace, read_json


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("workspace", metavar="WS")
    args = p.parse_args()
    ws = Workspace(args.workspace)
    if not ws.metrics_json.exists() or "procedural-gt" not in read_json(ws.metrics_json):
        raise SystemExit(f"{ws.metrics_json}: no procedural-gt entry "
                         "(run `genanalysis evaluate --protocol procedural-gt`)")
    per_pair = read_json(ws.metrics_json)["procedural-gt"]["per_pair"]
    params = {}
    for folder in {(r.get("files") or {}).get("folder", "") for r in ws.read_shapes()}:  # each manifest once
        params.update({s["id"]: s["params"] for s in read_manifest(Path(folder))["shapes"]})
    keys = sorted({k for v in params.values() for k, x in v.items() if isinstance(x, (str, bool))})
    rows = []
    for key in keys:
        for same in (True, False):
            errors = np.array([(v["mean_error"], v["frame_nn_error"]) for pair, v in per_pair.items()
                               if (params[pair.split(":")[0]].get(key) == params[pair.split(":")[1]].get(key)) == same
                               and v.get("mean_error") is not None and v.get("frame_nn_error") is not None], float)
            if len(errors):
                rows.append({"parameter": key, "shapes": "agree" if same else "differ", "pairs": len(errors),
                             "ours": errors[:, 0].mean(), "frame-nn": errors[:, 1].mean(),
                             "ours better (pairs)": float(np.mean(errors[:, 0] < errors[:, 1]))})
    print(f"\nStage III vs frame-nn by shared parameters, {ws.root} (error / target diagonal)")
    print(format_table(rows, floatfmt=".3f"))


if __name__ == "__main__":
    main()
