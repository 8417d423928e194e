"""Does the AAAP regulariser help Stages II-IV? Full method vs the NR ablation on procedural shapes.

    python bench/regularizer.py --out /tmp/reg --count 12 --preset cpu
    python bench/regularizer.py --out /tmp/reg --ws full=/tmp/readme_ws --reuse /tmp/readme_ws
    python bench/regularizer.py --out /tmp/reg --variant w1e-2=regularizer.weight=0.01
    python bench/regularizer.py --out /tmp/reg_tiny --count 4 --preset tiny --steps 50   # quick check

One workspace per variant under ``--out`` (``full``: the preset with ``--set``;
``nr``: the same with ``regularizer.enabled=false``; ``--variant NAME=K=V[,K=V]``
adds one), each made by ``pipeline.run_pipeline`` (resumable: a rerun skips what is
done). ``--ws NAME=PATH`` uses an existing workspace for a variant instead (read
only); ``--reuse WS`` copies WS's prepared samples into new workspaces.

Printed: the headline table (chamfer-l2, co-seg mIoU, procedural-gt error and
confident fractions) and, per variant, cheap diagnostics of the trained model:

- field: the AAAP residual of the least-energy fields d = M v (DESIGN §5.4) at codes
  interpolated between training codes and at the training codes themselves, as the
  non-affine fraction (``normalize="displacement"``, the trained quantity with the cpu
  preset) and the plain sum, with the mean |d|. Same pairs, t and v for every variant.
- D: the Stage II affine-fit distance between samples of different ground-truth parts
  over that within a part (mean ratio, all pairs and k-NN pairs) and the ROC AUC of D
  separating "different part" from "same part" pairs (0.5 = no part information).
- match: correspondence error per source part; distortion and confident fraction on
  shared vs absent parts, ROC AUC of the distortion flagging absent-part samples.
- recon: connected components of the reconstructions, and the correspondence error of
  source samples off the largest component (detached pieces) vs on it.
- grad: |grad_theta (weight * r)| / |grad_theta data| at the final checkpoint (with the
  variant's regulariser settings, also for NR): how hard the regulariser pulls.
- seg: share of all samples in the largest Stage IV part, and of the samples of the
  small parts that lie on detached reconstruction pieces.

On a shared few-core machine run with OMP_NUM_THREADS=1: with several torch processes
at their default thread count, training with the regulariser ran 10x slower.
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path
from typing import Any

import igl
import numpy as np
import torch
import trimesh
from sklearn.metrics import roc_auc_score
from tqdm import tqdm

from genanalysis.config import Config, apply_overrides, preset
from genanalysis.evaluation.table import format_table
from genanalysis.pipeline import run_pipeline
from genanalysis.workspace import Workspace, read_json


# ------------------------------------------------------------------ running
def _copy_prepared(src: Workspace, dst: Workspace) -> None:
    """Prepared samples, shapes.json, config.json and data/ of ``src`` into an empty ``dst``."""
    if dst.shapes_json.exists():
        return
    dst.root.mkdir(parents=True, exist_ok=True)
    for name in ("samples", "data"):
        if (src.root / name).is_dir():
            shutil.copytree(src.root / name, dst.root / name, dirs_exist_ok=True)
    for path in (src.config_json, src.shapes_json):  # shapes.json last: it marks the copy complete
        shutil.copy2(path, dst.root / path.name)


def variant_configs(args: argparse.Namespace) -> dict[str, Config]:
    base = apply_overrides(preset(args.preset), args.set)
    if args.steps is not None:
        base = apply_overrides(base, [f"train.steps={args.steps}"])
    out = {"full": base, "nr": apply_overrides(base, ["regularizer.enabled=false"])}
    for item in args.variant or []:
        name, sep, rest = item.partition("=")
        if not sep or not rest:
            raise SystemExit(f"--variant expects NAME=KEY=VALUE[,KEY=VALUE], got {item!r}")
        out[name] = apply_overrides(base, rest.split(","))
    if args.only:
        keep = args.only.split(",")
        unknown = [n for n in keep if n not in out]
        if unknown:
            raise SystemExit(f"--only: unknown variant(s) {', '.join(unknown)} (have {', '.join(out)})")
        out = {n: out[n] for n in keep}
    return out


def run_variants(args: argparse.Namespace) -> dict[str, tuple[Workspace, Config, float]]:
    given = dict(item.split("=", 1) for item in args.ws or [])
    result = {}
    for name, cfg in variant_configs(args).items():
        if name in given:
            ws = Workspace(given[name])
            result[name] = (ws, ws.read_config(), float("nan"))
            continue
        ws = Workspace(Path(args.out) / name)
        if args.reuse:
            _copy_prepared(Workspace(args.reuse), ws)
        t0 = time.perf_counter()
        log = (lambda s: None) if args.quiet else print
        run_pipeline(f"builtin:{args.family}:{args.count}", ws.root, cfg, log=log)
        result[name] = (ws, cfg, time.perf_counter() - t0)
    return result


def headline(ws: Workspace) -> dict[str, float]:
    m = read_json(ws.metrics_json) if ws.metrics_json.exists() else {}
    pg = m.get("procedural-gt", {})
    return {"chamfer-l2 x1e3": 1e3 * m.get("chamfer-l2", {}).get("mean", float("nan")),
            "mIoU vote": pg.get("coseg_vote", float("nan")), "mIoU daenet": pg.get("coseg_daenet", float("nan")),
            "corr err": pg.get("mean_error", float("nan")), "conf shared": pg.get("confident_shared", float("nan")),
            "conf absent": pg.get("confident_absent", float("nan")), "pairs": pg.get("pairs", 0)}


# ------------------------------------------------------------------ ground truth
class Truth:
    """Procedural meshes of a workspace and the true part of a normalised-frame point."""

    def __init__(self, ws: Workspace):
        from genanalysis.evaluation.procedural import procedural_shape

        self.records = {str(r["id"]): r for r in ws.read_shapes()}
        self.shapes = {i: procedural_shape(r) for i, r in self.records.items()}
        first = next(iter(self.shapes.values()))
        self.part_names = list(first.part_names)

    def labels(self, shape_id: str, points: np.ndarray) -> np.ndarray:
        """(n,) int64 part id of the closest face of the exact mesh to each point (normalised frame)."""
        rec, shape = self.records[shape_id], self.shapes[shape_id]
        x = np.asarray(points, np.float64) / float(rec["scale"]) + np.asarray(rec["center"], np.float64)
        _, face, _ = igl.point_mesh_squared_distance(x, np.asarray(shape.vertices, np.float64),
                                                     np.asarray(shape.faces, np.int64))
        return np.asarray(shape.face_labels, np.int64)[np.asarray(face, np.int64)]


# ------------------------------------------------------------------ diagnostics
def field_residuals(ws: Workspace, cfg: Config, codes: int, seed: int) -> dict[str, float]:
    """Non-affine fraction, plain AAAP sum and mean |d| of d = M v at interpolated and training codes."""
    from genanalysis.aaap.energy import aaap_matrices
    from genanalysis.aaap.neighbors import knn_neighborhoods
    from genanalysis.aaap.regularizer import constrained_displacements, robust_residual, unit_ball
    from genanalysis.aaap.surface import newton_project, sdf_gradients
    from genanalysis.model.checkpoint import load_stage_model

    rc = cfg.regularizer
    model = load_stage_model(ws, cfg, "cpu")
    lat = model.latents.double()
    dec = model.decoder.double()
    surf = [np.load(ws.samples(i))["surface_points"] for i in model.train_ids]
    gen = torch.Generator().manual_seed(seed)
    out: dict[str, list[float]] = {}
    for c in tqdm(range(codes), desc=f"fields {ws.root.name}", leave=False):
        a, b = (int(v) for v in torch.randint(len(lat), (2,), generator=gen))
        t = float(torch.rand((), generator=gen))
        v = unit_ball(rc.num_directions, lat.shape[1], gen)
        pick = torch.randperm(len(surf[0]), generator=gen)[: rc.num_points]
        for kind, z, near in (("interp", (1 - t) * lat[a] + t * lat[b], a if t < 0.5 else b), ("train", lat[a], a)):
            seeds = torch.as_tensor(surf[near][pick.numpy() % len(surf[near])], dtype=torch.float64)
            x = newton_project(dec, seeds, z, steps=rc.newton_steps, max_step=rc.newton_max_step)
            with torch.no_grad():
                x = x[(dec(x, z).abs() < rc.projection_tol) & torch.isfinite(x).all(1)]
            if len(x) < rc.k + 2:
                continue
            g = sdf_gradients(dec, x, z)
            p, nrm = x.numpy(), g.grad_x.numpy()
            mats = aaap_matrices(p, knn_neighborhoods(p, nrm, rc.k, rc.max_angle), rc.mu_r, rc.mu_s, rc.model,
                                 rc.penalty)
            d = constrained_displacements(g.grad_x, g.grad_z @ v.T, p, mats)
            out.setdefault(f"{kind} frac", []).append(float(robust_residual(p, mats, d, rc.alpha,
                                                                            normalize="displacement")))
            out.setdefault(f"{kind} sum", []).append(float(robust_residual(p, mats, d, rc.alpha)))
            out.setdefault(f"{kind} |d|", []).append(float(d.norm(dim=1).mean()))
    return {k: float(np.mean(vals)) for k, vals in out.items()}


def distance_separation(ws: Workspace, truth: Truth) -> dict[str, float]:
    """Stage II D across/within ground-truth parts (mean ratio, all and k-NN pairs) and its ROC AUC."""
    from genanalysis.analysis.stage import read_analysis

    ratios, knn_ratios, aucs = [], [], []
    for i in truth.records:
        if not ws.analysis(i).exists():
            continue
        an = read_analysis(ws, i)
        lab = truth.labels(i, an["points"])
        D = np.asarray(an["D"], np.float64)
        off = ~np.eye(len(lab), dtype=bool)
        across = (lab[:, None] != lab[None, :]) & off
        within = (lab[:, None] == lab[None, :]) & off
        if across.any() and within.any():
            ratios.append(D[across].mean() / max(D[within].mean(), 1e-30))
            aucs.append(roc_auc_score(across[off].astype(int), D[off]))
        nb = an["neighbors"]
        rows = np.repeat(np.arange(len(lab)), nb.shape[1])
        cols = nb.reshape(-1)
        ok = cols >= 0
        rows, cols = rows[ok], cols[ok]
        acr = lab[rows] != lab[cols]
        if acr.any() and (~acr).any():
            knn_ratios.append(D[rows[acr], cols[acr]].mean() / max(D[rows[~acr], cols[~acr]].mean(), 1e-30))
    return {"D ratio all": float(np.mean(ratios)) if ratios else float("nan"),
            "D ratio kNN": float(np.mean(knn_ratios)) if knn_ratios else float("nan"),
            "D AUC": float(np.mean(aucs)) if aucs else float("nan"), "shapes": len(ratios)}


def reconstruction_pieces(ws: Workspace, min_fraction: float = 0.01) -> dict[str, tuple[int, Any]]:
    """Per reconstruction: its components with at least ``min_fraction`` of the faces, and a
    function (n, 3) points -> (n,) bool "closest reconstruction vertex is off the largest component"."""
    from scipy.spatial import cKDTree

    out = {}
    for i in (str(r["id"]) for r in ws.read_shapes()):
        path = ws.reconstruction(i)
        if not path.exists():
            continue
        mesh = trimesh.load(path, force="mesh", process=False)
        comps = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces)))
        big = max(comps, key=len)
        on_main = np.zeros(len(mesh.vertices), bool)
        on_main[np.unique(mesh.faces[big])] = True
        tree = cKDTree(mesh.vertices)
        out[i] = (int(sum(len(c) >= min_fraction * len(mesh.faces) for c in comps)),
                  lambda x, tree=tree, on_main=on_main: ~on_main[tree.query(np.asarray(x, np.float64))[1]])
    return out


def match_diagnostics(ws: Workspace, truth: Truth) -> dict[str, Any]:
    """Error per source part, distortion on shared vs absent parts, and the effect of split reconstructions."""
    from genanalysis.evaluation.procedural import true_matches
    from genanalysis.matching.stage import read_match

    pieces = reconstruction_pieces(ws)
    ids = list(truth.records)
    per_part: dict[int, list[np.ndarray]] = {}
    dist_sh, dist_ab, w_sh, w_ab, auc, det_err, main_err = [], [], [], [], [], [], []
    for a in ids:
        for b in ids:
            if a == b or not ws.match(a, b).exists():
                continue
            mt = read_match(ws, a, b)
            true = true_matches(truth.shapes[a], truth.records[a], truth.shapes[b], truth.records[b],
                                mt["source_points"])
            shared = ~np.isnan(true[:, 0])
            rec = truth.records[b]
            tgt = (np.asarray(truth.shapes[b].vertices) - np.asarray(rec["center"])) * float(rec["scale"])
            diag = float(np.linalg.norm(tgt.max(0) - tgt.min(0)))
            err = np.linalg.norm(mt["target_points"][shared] - true[shared], axis=1) / diag
            lab = truth.labels(a, mt["source_points"])
            for part in np.unique(lab[shared]):
                per_part.setdefault(int(part), []).append(err[lab[shared] == part])
            dist, w = np.asarray(mt["distortion"], np.float64), np.asarray(mt["weight"], np.float64)
            dist_sh.append(dist[shared])
            w_sh.append(w[shared])
            if (~shared).any():
                dist_ab.append(dist[~shared])
                w_ab.append(w[~shared])
                auc.append(roc_auc_score((~shared).astype(int), dist))
            if a in pieces:
                detached = pieces[a][1](mt["source_points"])[shared]
                det_err.append(err[detached])
                main_err.append(err[~detached])
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    mean = lambda x: float(np.mean(x)) if len(x) else float("nan")  # noqa: E731
    all_err = cat([e for es in per_part.values() for e in es])
    parts = {truth.part_names[p]: {"err": mean(cat(es)), "share of error": float(cat(es).sum() / all_err.sum()),
                                   "share of samples": len(cat(es)) / len(all_err)}
             for p, es in sorted(per_part.items())}
    return {"distortion shared": mean(cat(dist_sh)), "distortion absent": mean(cat(dist_ab)),
            "weight shared": mean(cat(w_sh)), "weight absent": mean(cat(w_ab)),
            "absent AUC": mean(auc), "err detached": mean(cat(det_err)), "err main piece": mean(cat(main_err)),
            "detached share of samples": len(cat(det_err)) / max(len(all_err), 1),
            "detached share of error": float(cat(det_err).sum() / max(all_err.sum(), 1e-30)),
            "parts": parts, "pieces": {i: c for i, (c, _) in pieces.items()}}


def gradient_ratio(ws: Workspace, cfg: Config, batches: int = 4, seed: int = 1) -> dict[str, float]:
    """|grad (weight * r)| / |grad data| over the decoder weights at the last checkpoint."""
    from genanalysis.aaap.regularizer import make_training_regularizer
    from genanalysis.model.checkpoint import load_trained
    from genanalysis.model.losses import data_loss

    cfg = apply_overrides(cfg, ["regularizer.enabled=true"])
    model = load_trained(ws, cfg, "cpu")
    dec = model.decoder.train().requires_grad_(True)
    params = list(dec.parameters())
    samples = [np.load(ws.samples(i)) for i in model.train_ids]
    reg = make_training_regularizer(cfg, torch.stack([torch.as_tensor(s["surface_points"]) for s in samples]))
    gen = torch.Generator().manual_seed(seed)
    tc = cfg.train

    def norm(loss: torch.Tensor) -> float:
        grads = torch.autograd.grad(loss, params, allow_unused=True)
        return float(torch.sqrt(sum((g ** 2).sum() for g in grads if g is not None)))

    g_data, g_reg = [], []
    for _ in range(batches):
        idx = torch.randperm(len(samples), generator=gen)[: tc.shapes_per_batch].tolist()
        sel = [torch.randint(len(samples[i]["sdf"]), (tc.samples_per_shape,), generator=gen).numpy() for i in idx]
        pts = torch.stack([torch.as_tensor(samples[i]["points"][j]) for i, j in zip(idx, sel)])
        sdf = torch.stack([torch.as_tensor(samples[i]["sdf"][j]) for i, j in zip(idx, sel)])
        g_data.append(norm(data_loss(dec(pts, model.latents[idx][:, None, :]), sdf, tc.loss, tc.clamp)))
        g_reg.append(cfg.regularizer.weight * norm(reg(dec, model.latents, gen)))
    return {"|grad data|": float(np.mean(g_data)), "|grad w*r|": float(np.mean(g_reg)),
            "grad ratio": float(np.mean(g_reg) / np.mean(g_data))}


def segmentation_pieces(ws: Workspace) -> dict[str, float]:
    """Share of samples in the largest Stage IV part; share of the other parts' samples on detached pieces."""
    pieces = reconstruction_pieces(ws)
    sizes: dict[int, int] = {}
    small_detached = small = 0
    per_shape = []
    for i in (str(r["id"]) for r in ws.read_shapes()):
        path = ws.segmentation_dir / "labels" / f"{i}.npy"
        if not path.exists() or not ws.analysis(i).exists() or i not in pieces:
            continue
        lab = np.load(path)
        per_shape.append((lab, pieces[i][1](np.load(ws.analysis(i))["points"])))
        for part, count in zip(*np.unique(lab, return_counts=True)):
            sizes[int(part)] = sizes.get(int(part), 0) + int(count)
    if not sizes:
        return {"parts": 0}
    big = max(sizes, key=sizes.get)
    for lab, detached in per_shape:
        small += int((lab != big).sum())
        small_detached += int(((lab != big) & detached).sum())
    return {"parts": len(sizes), "largest part share": sizes[big] / sum(sizes.values()),
            "small parts on detached": small_detached / small if small else float("nan")}


# ------------------------------------------------------------------ main
def show(title: str, rows: list[dict]) -> None:
    print(f"\n{title}\n{format_table(rows, floatfmt='.4g')}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="folder of the variants' workspaces (resumable)")
    p.add_argument("--family", default="chair", choices=["chair", "table", "airplane", "lamp", "mug"])
    p.add_argument("--count", type=int, default=12, help="procedural shapes (builtin:<family>:<count>)")
    p.add_argument("--preset", default="cpu", choices=["tiny", "cpu", "paper"])
    p.add_argument("--steps", type=int, help="training steps (train.steps)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override for every variant (repeatable)")
    p.add_argument("--variant", action="append", metavar="NAME=KEY=VALUE[,KEY=VALUE]",
                   help="one more variant: the base config with these overrides (repeatable)")
    p.add_argument("--ws", action="append", metavar="NAME=PATH", help="use an existing workspace for a variant")
    p.add_argument("--only", metavar="NAME[,NAME]", help="run / diagnose only these variants")
    p.add_argument("--reuse", metavar="WS", help="copy WS's prepared samples into new workspaces")
    p.add_argument("--codes", type=int, default=8, help="interpolated codes of the field diagnostic")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true", help="only the tables")
    args = p.parse_args()

    runs = run_variants(args)
    rows = [{"variant": n, **headline(ws), "minutes": s / 60} for n, (ws, _, s) in runs.items()]
    show(f"builtin:{args.family}:{args.count}, preset {args.preset} "
         "(corr err / target diagonal; conf = fraction of weights > 0.5)", rows)
    truth = Truth(next(iter(runs.values()))[0])
    diag_rows, part_rows, extra, pull = [], [], [], []
    for name, (ws, cfg, _) in runs.items():
        fr = field_residuals(ws, cfg, args.codes, args.seed)
        ds = distance_separation(ws, truth)
        md = match_diagnostics(ws, truth)
        diag_rows.append({"variant": name, **fr, **{k: v for k, v in ds.items() if k != "shapes"}})
        pull.append({"variant": name, "weight": cfg.regularizer.weight, **gradient_ratio(ws, cfg),
                     **segmentation_pieces(ws)})
        extra.append({"variant": name, **{k: v for k, v in md.items() if k not in ("parts", "pieces")}})
        for part, vals in md["parts"].items():
            part_rows.append({"variant": name, "source part": part, **vals})
        counts = md["pieces"]
        print(f"{name}: components (>= 1% of faces) per reconstruction: "
              + " ".join(str(c) for c in counts.values()) + f" (mean {np.mean(list(counts.values())):.2f})")
    show("fields d = M v (frac = non-affine fraction, sum = plain AAAP sum) "
         "and Stage II D across/within true parts", diag_rows)
    show("matching: distortion / weight on shared vs absent parts", extra)
    show("correspondence error per true source part", part_rows)
    show("regulariser pull at the final checkpoint, and Stage IV parts vs detached pieces", pull)


if __name__ == "__main__":
    main()
