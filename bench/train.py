"""Stage I figures: training step time and peak memory, reconstruction time, Chamfer on procedural chairs.

Usage
-----
    python bench/train.py steps [--presets cpu paper] [--steps 5]
    python bench/train.py reconstruct [--resolutions 64 128]
    python bench/train.py chairs --workspace WS [--steps N] [--config FILE]

``steps`` runs each preset in its own subprocess (so ``ru_maxrss`` is that
preset's peak) on synthetic SDF batches of the preset's size; where a preset's
batch does not fit this machine (``paper``: 64 x 16384 points through 8 x 512),
it runs a reduced batch and also prints the extrapolated time of the full step.
``chairs`` expects a workspace made by
``genanalysis prepare builtin:chair:17 --workspace WS --preset cpu --test-count 1``
and trains, fits, reconstructs and evaluates it (regulariser off), then prints the
Chamfer table next to two trivial baselines (a sphere; the mean training code).

Measured 2026-12-14 on the shared 2-core CPU (load average 3-5 from other jobs), torch threads 1:
  steps: tiny 0.007 s/step; cpu (4x128, q=32, 8x2048) 0.17 s/step, peak RSS 413 MiB;
         paper (8x512, q=256) 19.5 s for 64x1024 points -> ~310 s for its 64x16384 step (not run)
  reconstruct (cpu decoder): 64^3 1.84 s full / 0.67 s coarse-to-fine; 128^3 14.6 s / 2.9 s
  chairs (16 train + 1 held-out, 2500 steps, 470 s train+fit+reconstruct+evaluate; prepare 129 s):
         CD x1e3 train 2.87, held-out 10.1; mean code 29.8 / 38.4; fitted sphere 77.8 / 91.9
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch


def _maxrss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def step_worker(preset_name: str, steps: int, max_points: int) -> dict:
    from genanalysis.config import preset
    from genanalysis.model.decoder import Decoder
    from genanalysis.model.losses import data_loss, kl_batch_gaussian

    cfg = preset(preset_name)
    tc = cfg.train
    shapes, per_shape = tc.shapes_per_batch, tc.samples_per_shape
    full_points = shapes * per_shape
    if full_points > max_points:  # reduce samples per shape, keep the shapes
        per_shape = max(1, max_points // shapes)
    rss0 = _maxrss_mib()
    torch.manual_seed(0)
    dec = Decoder.from_config(cfg.model)
    lat = torch.nn.Parameter(torch.randn(shapes, cfg.model.latent_size) * 0.01)
    opt = torch.optim.Adam([{"params": dec.parameters(), "lr": tc.lr_net}, {"params": [lat], "lr": tc.lr_latent}])
    x = torch.rand(shapes, per_shape, 3) * 2 - 1
    s = x.norm(dim=-1) - 0.5
    times = []
    for i in range(steps + 1):
        t0 = time.perf_counter()
        loss = data_loss(dec(x, lat[:, None, :]), s) + tc.kl_weight * kl_batch_gaussian(lat)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i > 0:  # the first step warms up
            times.append(time.perf_counter() - t0)
    t = float(np.median(times))
    return {"preset": preset_name, "params": sum(p.numel() for p in dec.parameters()),
            "batch": f"{shapes}x{per_shape}", "full_batch": f"{shapes}x{tc.samples_per_shape}",
            "step_s": t, "steps_per_s": 1.0 / t, "full_step_s_est": t * full_points / (shapes * per_shape),
            "peak_rss_mib": _maxrss_mib(), "rss_before_mib": rss0, "threads": torch.get_num_threads()}


def cmd_steps(args) -> None:
    print(f"training step, synthetic batches, torch threads {torch.get_num_threads()}, "
          f"{args.steps} timed steps (median)")
    print(f"{'preset':8} {'params':>9} {'batch':>12} {'s/step':>8} {'steps/s':>8} {'full batch':>12} "
          f"{'est s/step':>10} {'peak RSS MiB':>12}")
    for name in args.presets:
        out = subprocess.run([sys.executable, __file__, "_step", name, str(args.steps), str(args.max_points),
                              str(args.threads)],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{r['preset']:8} {r['params']:9d} {r['batch']:>12} {r['step_s']:8.3f} {r['steps_per_s']:8.2f} "
              f"{r['full_batch']:>12} {r['full_step_s_est']:10.2f} {r['peak_rss_mib']:12.0f}")


def cmd_reconstruct(args) -> None:
    from genanalysis.config import preset
    from genanalysis.model.decoder import Decoder
    from genanalysis.model.reconstruct import extract_mesh

    cfg = preset("cpu")
    torch.manual_seed(0)
    dec = Decoder.from_config(cfg.model).eval()
    z = torch.zeros(cfg.model.latent_size)
    print(f"reconstruction of the cpu-preset decoder at init (a sphere), chunk {cfg.reconstruct.chunk}")
    print(f"{'res':>5} {'coarse_to_fine':>14} {'seconds':>8} {'faces':>8}")
    for res in args.resolutions:
        for c2f in (False, True):
            t0 = time.perf_counter()
            mesh = extract_mesh(dec, z, res, cfg.reconstruct.chunk, c2f, True)
            print(f"{res:5d} {str(c2f):>14} {time.perf_counter() - t0:8.2f} {len(mesh.faces):8d}")


def _sphere_cd(ws, records, count=10_000) -> dict:
    """CD of the best sphere about the origin: radius = mean GT point norm."""
    import trimesh

    from genanalysis.evaluation.chamfer import chamfer_l2, sample_mesh_points
    from genanalysis.evaluation.stage import ground_truth_points

    out = {}
    for rec in records:
        gt, _ = ground_truth_points(ws, rec, None, count, seed=1)
        r = float(np.linalg.norm(gt, axis=1).mean())
        s = trimesh.creation.icosphere(subdivisions=5, radius=r)
        out[rec["id"]] = chamfer_l2(sample_mesh_points(s.vertices, s.faces, count, 0), gt)
    return out


def cmd_chairs(args) -> None:
    from genanalysis.config import load_config, preset
    from genanalysis.evaluation.chamfer import chamfer_l2, sample_mesh_points
    from genanalysis.evaluation.stage import evaluate_stage, ground_truth_points
    from genanalysis.model.checkpoint import load_trained
    from genanalysis.model.fit import fit_stage
    from genanalysis.model.reconstruct import extract_mesh, reconstruct_stage
    from genanalysis.model.train import train_stage
    from genanalysis.workspace import Workspace

    ws = Workspace(args.workspace)
    cfg = load_config(args.config) if args.config else preset("cpu")
    cfg.regularizer.enabled = False
    if args.steps:
        cfg.train.steps = args.steps
    records = ws.read_shapes()
    n_train = sum(r["split"] == "train" for r in records)
    print(f"workspace {ws.root}: {n_train} train, {len(records) - n_train} test shapes; preset {cfg.preset}, "
          f"model {cfg.model.depth}x{cfg.model.width} q={cfg.model.latent_size}, {cfg.train.steps} steps of "
          f"{cfg.train.shapes_per_batch}x{cfg.train.samples_per_shape}, torch threads {torch.get_num_threads()}")
    times = {}
    t0 = time.perf_counter()
    train_stage(ws, cfg, resume=args.resume and ws.last_checkpoint.exists())
    times["train"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit_stage(ws, cfg, force=True)
    times["fit"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    reconstruct_stage(ws, cfg, force=True)
    times["reconstruct"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    entry = evaluate_stage(ws, cfg, "chamfer-l2")
    times["evaluate"] = time.perf_counter() - t0

    model = load_trained(ws, cfg)
    mean_code = model.latents.mean(0)
    mean_mesh = extract_mesh(model.decoder, mean_code, cfg.reconstruct.resolution, cfg.reconstruct.chunk)
    mean_pts = sample_mesh_points(mean_mesh.vertices, mean_mesh.faces, 10_000, 0)
    mean_cd = {r["id"]: chamfer_l2(mean_pts, ground_truth_points(ws, r, None, 10_000, 1)[0]) for r in records}
    sphere_cd = _sphere_cd(ws, records)

    def split_mean(values, split):
        ids = [r["id"] for r in records if r["split"] == split and r["id"] in values]
        return float(np.mean([values[i] for i in ids])) if ids else float("nan")

    print("\nChamfer-L2 x 1e3 (10k points per surface, normalised frame, squared, both directions summed)")
    print(f"{'method':28} {'train (mean)':>12} {'test':>10}")
    for name, vals in [("GenAnalysis Stage I (cpu)", entry["per_shape"]), ("mean code", mean_cd),
                       ("sphere (radius fitted)", sphere_cd)]:
        print(f"{name:28} {1e3 * split_mean(vals, 'train'):12.3f} {1e3 * split_mean(vals, 'test'):10.3f}")
    print("\nwall time (s): " + ", ".join(f"{k} {v:.0f}" for k, v in times.items()) +
          f", total {sum(times.values()):.0f}")
    print(json.dumps({"per_shape_x1e3": {k: round(1e3 * v, 4) for k, v in entry["per_shape"].items()},
                      "seconds": times}))


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "_step":
        torch.set_num_threads(int(sys.argv[5]))
        print(json.dumps(step_worker(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))))
        return
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 is faster on a loaded 2-core machine)")
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("steps")
    s.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    s.add_argument("--steps", type=int, default=5)
    s.add_argument("--max-points", type=int, default=65_536, help="reduce larger batches to this many points")
    s = sub.add_parser("reconstruct")
    s.add_argument("--resolutions", nargs="+", type=int, default=[64, 128])
    s = sub.add_parser("chairs")
    s.add_argument("--workspace", required=True)
    s.add_argument("--config")
    s.add_argument("--steps", type=int)
    s.add_argument("--resume", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    {"steps": cmd_steps, "reconstruct": cmd_reconstruct, "chairs": cmd_chairs}[args.cmd](args)


if __name__ == "__main__":
    main()
