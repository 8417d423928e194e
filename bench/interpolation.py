"""Interpolations between two shapes with and without the AAAP regulariser, side by side.

    genanalysis prepare builtin:chair:8 --workspace /tmp/chairs --preset tiny
    python bench/interpolation.py --workspace /tmp/chairs --preset tiny --train-steps 400 --out /tmp/interp

Trains two workspaces the same way on the prepared samples of ``--workspace`` (same
seed, same steps), one with ``regularizer.enabled`` false (the NR ablation); then
decodes ``--frames`` codes (1 - t) z_a + t z_b between two training shapes in each,
writes the meshes (OUT/<variant>/interp/t_<k>.ply) and a PNG strip OUT/strip.png
(top row with the regulariser, bottom row without), and prints per variant the
Chamfer distance between consecutive frames and its sum relative to the endpoints'
distance (a path-length ratio; a smooth, near-linear morph is close to 1).
Workspaces already trained under OUT are reused.
"""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree


def _chamfer(a: np.ndarray, b: np.ndarray) -> float:
    return float((cKDTree(b).query(a)[0] ** 2).mean() + (cKDTree(a).query(b)[0] ** 2).mean())


def _variant(base, out: Path, name: str, cfg, train_steps: int):
    from genanalysis.model.fit import fit_stage
    from genanalysis.model.train import train_stage
    from genanalysis.workspace import Workspace

    ws = Workspace(out / name)
    if not ws.last_checkpoint.exists():
        ws.root.mkdir(parents=True, exist_ok=True)
        if not ws.samples_dir.exists():
            os.symlink(base.samples_dir.resolve(), ws.samples_dir)
        shutil.copy(base.shapes_json, ws.shapes_json)
        train_stage(ws, cfg, max_steps=train_steps)
    fit_stage(ws, cfg)  # exports the training codes to WS/latents (and fits any test shapes)
    return ws


def main() -> None:
    from genanalysis.config import load_config, preset
    from genanalysis.model.reconstruct import interpolate_stage
    from genanalysis.viz.render import View, collection_view, render_mesh, save_png
    from genanalysis.workspace import Workspace

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workspace", required=True, help="a prepared workspace (samples + shapes.json)")
    parser.add_argument("--out", required=True)
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--preset", default="tiny")
    g.add_argument("--config")
    parser.add_argument("--train-steps", type=int, default=400)
    parser.add_argument("--source")
    parser.add_argument("--target")
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--reg-weight", type=float, help="regularizer.weight of the regularised run (default: the config's)")
    parser.add_argument("--reg-normalize", choices=["none", "displacement"], help="regularizer.normalize of that run")
    parser.add_argument("--resolution", type=int, default=64)
    args = parser.parse_args()
    torch.set_num_threads(2)

    base = Workspace(args.workspace)
    out = Path(args.out)
    rows, stats = [], {}
    meshes = {}
    for name, enabled in (("reg", True), ("noreg", False)):
        cfg = load_config(args.config) if args.config else preset(args.preset)
        cfg.regularizer.enabled = enabled
        if args.reg_weight is not None:
            cfg.regularizer.weight = args.reg_weight
        if args.reg_normalize is not None:
            cfg.regularizer.normalize = args.reg_normalize
        cfg.reconstruct.resolution = args.resolution
        cfg.train.checkpoint_every = max(cfg.train.checkpoint_every, args.train_steps)
        ws = _variant(base, out, name, cfg, args.train_steps)
        train_ids = [str(r["id"]) for r in ws.read_shapes() if r.get("split", "train") == "train"]
        source, target = args.source or train_ids[0], args.target or train_ids[1]
        paths = interpolate_stage(ws, cfg, source, target, steps=args.frames, out=out / name / "interp")
        meshes[name] = [trimesh.load(p, process=False) for p in paths]
        pts = [np.asarray(trimesh.sample.sample_surface(m, 5000, seed=0)[0]) for m in meshes[name]]
        steps = [_chamfer(a, b) for a, b in zip(pts[:-1], pts[1:])]
        stats[name] = (steps, sum(steps) / max(_chamfer(pts[0], pts[-1]), 1e-12))
    view = collection_view([m.vertices for ms in meshes.values() for m in ms], size=240)
    for name, ms in meshes.items():
        t = np.linspace(0, 1, len(ms))
        rows.append(np.concatenate([render_mesh(m.vertices, m.faces, view, title=f"{name} t={tk:.2f}")
                                    for m, tk in zip(ms, t)], axis=1))
    strip = save_png(np.concatenate(rows, axis=0), out / "strip.png")
    print(f"source {source}, target {target}, {args.frames} frames, {args.train_steps} training steps")
    print(f"{'variant':>7} {'path/direct':>11}  consecutive Chamfer (x1e3)")
    for name, (steps, ratio) in stats.items():
        print(f"{name:>7} {ratio:11.3f}  " + " ".join(f"{1e3 * s:.3f}" for s in steps))
    print(f"wrote {strip} and the meshes under {out}/<variant>/interp/")


if __name__ == "__main__":
    main()
