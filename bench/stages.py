"""Stages II-IV on procedural collections: generalised vs plain H, ablations, per-stage time.

    python bench/stages.py generalized [--family chair] [--count 8] [--steps 600]
    python bench/stages.py ablations   [--families chair,table,airplane] [--count 8] [--steps 600]
    python bench/stages.py scaling     [--family chair] [--counts 8,16] [--steps 300]
    python bench/stages.py all
    (any of them with --set key=value config overrides, e.g. --set analysis.max_components=3)

Every table trains small generators from scratch in temporary workspaces (a reduced
cpu preset: ``--steps`` training steps; Stage II-IV settings of the cpu preset), so
figures are for modest sizes on a shared 2-core CPU, not the paper's.

1. generalized: on one trained collection, Stage II with H v = λ v and with
   H v = λ Mᵀ M v; for each, the ratio of mean D between samples of different
   ground-truth part instances to mean D within one instance (higher separates
   parts better), and the co-seg mIoU of the resulting segmentation.
2. ablations: per family, co-seg mIoU (vote / daenet), mean correspondence error and
   fraction of confident points on shared / absent parts, for the full method, NR
   (no regulariser in training) and No-TanAnal (angle cues instead of D).
3. scaling: seconds per stage for 8 and 16 shapes.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import igl
import numpy as np

from genanalysis.analysis.stage import analyze_stage, read_analysis
from genanalysis.config import Config, apply_overrides, preset
from genanalysis.evaluation.procedural import procedural_shape
from genanalysis.evaluation.stage import evaluate_stage
from genanalysis.matching.stage import match_stage
from genanalysis.model.fit import fit_stage
from genanalysis.model.reconstruct import reconstruct_stage
from genanalysis.model.train import train_stage
from genanalysis.sdf.prepare import prepare_stage
from genanalysis.segmentation.stage import segment_stage
from genanalysis.workspace import Workspace


OVERRIDES: list[str] = []
"""Extra ``key=value`` config overrides from ``--set`` (applied to every workspace)."""


def bench_config(steps: int, extra: list[str] | None = None) -> Config:
    cfg = preset("cpu")
    cfg = apply_overrides(cfg, [f"train.steps={steps}", f"train.checkpoint_every={steps}",
                                f"train.lr_decay_every={max(steps // 2, 1)}", "data.num_samples=60000",
                                "data.num_surface=8000", "reconstruct.resolution=64"] + OVERRIDES + (extra or []))
    return cfg


def stage_one(data: str, root: Path, cfg: Config) -> dict[str, float]:
    times = {}
    for name, fn in (("prepare", lambda: prepare_stage(data, root, cfg, progress=False)),
                     ("train", lambda: train_stage(root, cfg)),
                     ("fit", lambda: fit_stage(root, cfg)),
                     ("reconstruct", lambda: reconstruct_stage(root, cfg))):
        t = time.perf_counter()
        fn()
        times[name] = time.perf_counter() - t
    return times


def stages_two_to_four(root: Path, cfg: Config, force: bool = False) -> dict[str, float]:
    times = {}
    for name, fn in (("analyze", lambda: analyze_stage(root, cfg, force=force)),
                     ("match", lambda: match_stage(root, cfg, force=force)),
                     ("segment", lambda: segment_stage(root, cfg, force=True))):
        t = time.perf_counter()
        fn()
        times[name] = time.perf_counter() - t
    return times


def scores(root: Path, cfg: Config) -> dict[str, float]:
    e = evaluate_stage(root, cfg, protocol="procedural-gt")
    return {k: float(e.get(k, float("nan"))) for k in
            ("coseg_vote", "coseg_daenet", "mean_error", "confident_shared", "confident_absent")}


def sample_instances(ws: Workspace, shape_id: str) -> np.ndarray:
    """GT part instance of each analysis sample (closest face of the exact mesh)."""
    rec = {r["id"]: r for r in ws.read_shapes()}[shape_id]
    shape = procedural_shape(rec)
    p = read_analysis(ws, shape_id)["points"].astype(np.float64) / rec["scale"] + np.asarray(rec["center"])
    _, face, _ = igl.point_mesh_squared_distance(p, shape.vertices, shape.faces)
    return np.asarray(shape.face_instances)[face]


def part_ratio(ws: Workspace) -> float:
    """Mean over shapes of mean D across GT instances / mean D within an instance."""
    ratios = []
    for rec in ws.read_shapes():
        if not ws.analysis(rec["id"]).exists():
            continue
        inst = sample_instances(ws, rec["id"])
        D = read_analysis(ws, rec["id"])["D"].astype(np.float64)
        same = inst[:, None] == inst[None]
        off = ~np.eye(len(inst), dtype=bool)
        ratios.append(D[~same].mean() / D[same & off].mean())
    return float(np.mean(ratios))


def table_generalized(family: str, count: int, steps: int) -> None:
    print(f"\n== generalised vs plain H ({family}, {count} shapes, {steps} training steps) ==")
    print(f"{'variant':<14}{'D across/within':>17}{'coseg vote':>12}{'coseg dae':>11}{'analyze s':>11}")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ws"
        cfg = bench_config(steps)
        stage_one(f"builtin:{family}:{count}", root, cfg)
        for generalized in (False, True):
            c = apply_overrides(cfg, [f"analysis.generalized={str(generalized).lower()}"])
            shutil.rmtree(Workspace(root).matches_dir, ignore_errors=True)
            t = stages_two_to_four(root, c, force=True)
            s = scores(root, c)
            name = "generalised" if generalized else "plain"
            print(f"{name:<14}{part_ratio(Workspace(root)):>17.3f}{s['coseg_vote']:>12.3f}"
                  f"{s['coseg_daenet']:>11.3f}{t['analyze']:>11.1f}")


def table_ablations(families: list[str], count: int, steps: int) -> None:
    print(f"\n== ablations ({count} shapes per family, {steps} training steps) ==")
    print(f"{'family':<10}{'variant':<12}{'coseg vote':>11}{'coseg dae':>10}{'corr err':>10}"
          f"{'conf shared':>12}{'conf absent':>12}")
    for family in families:
        with tempfile.TemporaryDirectory() as tmp:
            for variant, extra in (("full", []), ("NR", ["regularizer.enabled=false"])):
                root = Path(tmp) / variant
                cfg = bench_config(steps, extra)
                stage_one(f"builtin:{family}:{count}", root, cfg)
                stages_two_to_four(root, cfg)
                rows = [(variant, scores(root, cfg))]
                if variant == "full":
                    c = apply_overrides(cfg, ["segment.tangent_cue=false"])
                    segment_stage(root, c, force=True)
                    rows.append(("No-TanAnal", scores(root, c)))
                for name, s in rows:
                    print(f"{family:<10}{name:<12}{s['coseg_vote']:>11.3f}{s['coseg_daenet']:>10.3f}"
                          f"{s['mean_error']:>10.4f}{s['confident_shared']:>12.3f}{s['confident_absent']:>12.3f}")


def table_scaling(family: str, counts: list[int], steps: int) -> None:
    print(f"\n== seconds per stage ({family}, {steps} training steps) ==")
    names = ["prepare", "train", "fit", "reconstruct", "analyze", "match", "segment"]
    print(f"{'shapes':<8}" + "".join(f"{n:>12}" for n in names) + f"{'pairs':>8}")
    for count in counts:
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp) / "ws"
            cfg = bench_config(steps)
            t = stage_one(f"builtin:{family}:{count}", root, cfg)
            t.update(stages_two_to_four(root, cfg))
            pairs = len(list(Workspace(root).matches_dir.glob("*.npz")))
            print(f"{count:<8}" + "".join(f"{t[n]:>12.1f}" for n in names) + f"{pairs:>8}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["generalized", "ablations", "scaling", "all"])
    ap.add_argument("--family", default="chair")
    ap.add_argument("--families", default="chair,table,airplane")
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--counts", default="8,16")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override, e.g. analysis.max_components=3")
    args = ap.parse_args()
    OVERRIDES.extend(args.set)
    if args.what in ("generalized", "all"):
        table_generalized(args.family, args.count, args.steps)
    if args.what in ("ablations", "all"):
        table_ablations(args.families.split(","), args.count, args.steps)
    if args.what in ("scaling", "all"):
        table_scaling(args.family, [int(c) for c in args.counts.split(",")], min(args.steps, 300))


if __name__ == "__main__":
    main()
