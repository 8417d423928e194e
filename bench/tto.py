"""Reconstruction quality of a finished workspace's test and training shapes under TTO settings.

    python bench/tto.py WS [--variants untuned,stored,200:test,1500:test,1500:all] [--limit N]

The workspace must hold a trained decoder, fitted test codes and its samples; it is only read.
Each variant is ``untuned`` (the trained decoder, ``last.pt``), ``stored`` (the decoder the
workspace's Stages II-III read: ``tto.pt`` when TTO ran) or ``STEPS:SHAPES[:KEY=VALUE...]`` (TTO
from the trained decoder with ``tto.steps = STEPS``, ``tto.shapes = SHAPES`` and further ``tto``
settings, e.g. ``1500:all:schedule=cosine:lr=3e-4``; the workspace's other settings). Every
test and training shape is then reconstructed with that decoder and its Chamfer-L2 to its input
(the ``chamfer-l2`` protocol: 10,000 points, normalised frame) printed per split: TTO's aim is
the test shapes, and since Stages II-III read every shape through the one tuned decoder, the
training shapes must not lose theirs.
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np
import torch

from genanalysis.config import apply_overrides, load_config
from genanalysis.errors import GenAnalysisError
from genanalysis.evaluation.chamfer import NUM_POINTS, chamfer_l2, sample_mesh_points
from genanalysis.evaluation.stage import ground_truth_points
from genanalysis.evaluation.table import format_table
from genanalysis.model.checkpoint import load_stage_model, load_trained
from genanalysis.model.data import load_samples, select_shapes
from genanalysis.model.reconstruct import extract_mesh, read_latent
from genanalysis.model.tto import test_time_optimize, training_term
from genanalysis.workspace import Workspace


def chamfers(decoder, codes: dict, truth: dict, rc) -> np.ndarray:
    """Chamfer-L2 of each shape's reconstruction (NaN where its level set is empty)."""
    out = []
    for shape_id, z in codes.items():
        try:
            mesh = extract_mesh(decoder, torch.as_tensor(z), rc.resolution, rc.chunk, rc.coarse_to_fine,
                                rc.largest_component, min_component_fraction=rc.min_component_fraction)
            out.append(chamfer_l2(sample_mesh_points(mesh.vertices, mesh.faces, NUM_POINTS, 0), truth[shape_id]))
        except GenAnalysisError as err:  # an empty level set is a result here, not a stop
            print(f"{shape_id}: {err}")
            out.append(float("nan"))
    return np.asarray(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("workspace")
    p.add_argument("--variants", default="untuned,stored,200:test,1500:test,1500:all")
    p.add_argument("--limit", type=int, default=None, help="first N shapes of each split")
    args = p.parse_args()
    ws = Workspace(args.workspace)
    cfg = load_config(ws.root / "config.json")
    records = ws.records_by_id()
    trained = load_trained(ws, cfg)
    test_ids = [str(r["id"]) for r in select_shapes(ws, split="test")]
    splits = {"test": test_ids[:args.limit], "train": list(trained.train_ids)[:args.limit]}
    codes = {split: {i: read_latent(ws, i) for i in ids} for split, ids in splits.items()}
    truth = {i: ground_truth_points(ws, records[i])[0] for ids in splits.values() for i in ids}
    test_codes = torch.as_tensor(np.stack([read_latent(ws, i) for i in test_ids]))
    test_samples = [load_samples(ws.samples(i)) for i in test_ids]
    train_term = training_term(ws, trained)
    rows = []
    for variant in [v for v in args.variants.split(",") if v]:
        t0 = time.perf_counter()
        decoder = trained.decoder
        if variant == "stored":
            decoder = load_stage_model(ws, cfg).decoder
        elif variant != "untuned":
            steps, shapes, *settings = variant.split(":")
            run = apply_overrides(cfg, [f"tto.steps={steps}", f"tto.shapes={shapes}"] + [f"tto.{s}" for s in settings])
            decoder = copy.deepcopy(trained.decoder)
            test_time_optimize(decoder, test_codes, test_samples, trained.latents, run,
                               torch.Generator().manual_seed(run.tto.seed), progress=False,
                               kept=train_term if shapes == "all" else None)
        tuned = time.perf_counter() - t0
        row = {"variant": variant}
        for split in splits:
            cd = chamfers(decoder, codes[split], truth, cfg.reconstruct) * 1e3
            row |= {f"{split} CD x1e3 mean": float(np.nanmean(cd)), f"{split} median": float(np.nanmedian(cd))}
        row |= {"TTO s": tuned}
        rows.append(row)
        print(f"{variant}: " + ", ".join(f"{k} {v:.2f}" for k, v in row.items() if k != "variant")
              + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
    print(f"\n{ws.root}: {len(splits['test'])} test, {len(splits['train'])} training shapes")
    print(format_table(rows, floatfmt=".2f"))


if __name__ == "__main__":
    try:
        main()
    except GenAnalysisError as err:  # e.g. a workspace without test shapes: one line, no traceback
        raise SystemExit(f"bench/tto.py: {err}") from None
