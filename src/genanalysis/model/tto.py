"""Test-time optimisation (TTO) of the decoder weights around the fitted test codes (DESIGN §5.5).

    min_theta mean_S [ l_data(S, g(., z_S0)) + mu * E_{z ~ U(B(z_S0, c1))} w(z) r(theta, z) ]

with w(z) = exp(-|z - z_S0|^2 / (2 c2^2)) (or 1 for the "no weighting" ablation),
c1 = median over the test shapes of the distance from z_S0 to the nearest training
code, c2 = c1 / 3 and mu = ``tto.weight``. The ball integral of the paper is
estimated by Monte Carlo over z uniform in the ball (its volume is a constant folded
into mu). With ``tto.shapes = "all"`` the training shapes' data term (their trained codes, as
many shapes per step) enters beside the test shapes', so the one decoder that Stages II-III read
for every shape keeps fitting the training shapes. The codes stay fixed; the fine-tuned weights
are written to ``WS/checkpoints/tto.pt`` and the trained ``last.pt`` is left intact.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from genanalysis import provenance
from genanalysis.aaap.regularizer import regularizer_from_seeds, unit_ball
from genanalysis.config import Config
from genanalysis.errors import InputError, TrainingError, WorkspaceError
from genanalysis.model.checkpoint import load_checkpoint, load_trained
from genanalysis.model.data import draw_batch, load_samples, select_shapes
from genanalysis.model.device import resolve_device
from genanalysis.model.losses import data_loss
from genanalysis.progress import tqdm
from genanalysis.stage_report import StageReport
from genanalysis.workspace import Workspace, atomic_torch_save, atomic_write_text, load_arrays


class TTOResult(NamedTuple):
    """Outcome of :func:`test_time_optimize`."""

    c1: float
    """Radius of the balls around the test codes."""
    c2: float
    """Width of the Gaussian weight."""
    log: list[dict[str, float]]
    """Per step: step, data, reg (weighted mean of r), total, lr (the step's learning rate)."""


def ball_radius(codes: torch.Tensor, train_codes: torch.Tensor) -> float:
    """c1: median over the rows of ``codes`` (T, q) of the distance to the nearest row of ``train_codes`` (S, q)."""
    dist = torch.cdist(codes.double(), train_codes.double()).min(1).values
    return float(dist.median())


def test_time_optimize(decoder: torch.nn.Module, codes: torch.Tensor, samples: list, train_codes: torch.Tensor,
                       cfg: Config, generator: torch.Generator, progress: bool = True,
                       kept: tuple[torch.Tensor, list] | None = None) -> TTOResult:
    """Fine-tune ``decoder`` in place on the test shapes (codes fixed).

    Parameters
    ----------
    decoder : the trained decoder (its parameters are made trainable).
    codes : (T, q) fitted codes z_S0 of the test shapes.
    samples : T ShapeSamples (points, sdf, surface) of the test shapes, normalised frame.
    train_codes : (S, q) training codes (for c1).
    cfg : full config (``tto``, ``regularizer`` for r's settings, ``train`` for the data term).
    generator : CPU generator of every random draw.
    kept : (codes (S', q), S' ShapeSamples) of shapes whose data term enters each step beside the
        test shapes' (as many of them per step, no regulariser around them): ``tto.shapes = "all"``.
    """

    tc = cfg.tto
    param = next(decoder.parameters())
    codes = codes.to(param)
    c1 = ball_radius(codes, train_codes.to(param))
    if not math.isfinite(c1) or c1 <= 0:
        raise InputError(f"test codes coincide with training codes (c1 = {c1}); nothing to regularise around",
                         "latents")
    c2 = c1 / 3.0
    decoder.requires_grad_(True)
    opt = torch.optim.Adam(decoder.parameters(), lr=tc.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, tc.steps) if tc.schedule == "cosine" else None
    batch = max(1, min(tc.shapes_per_step, len(codes)))
    kept_codes, kept_samples = (kept[0].to(param), kept[1]) if kept is not None and len(kept[1]) else (None, [])
    log: list[dict[str, float]] = []
    for step in tqdm(range(1, tc.steps + 1), desc="tto", disable=not progress, mininterval=1.0):
        idx = torch.randperm(len(codes), generator=generator)[:batch]
        pts, sdf = draw_batch(samples, idx, cfg.train.samples_per_shape, generator)
        pred = decoder(pts.to(param), codes[idx.to(param.device)][:, None, :])
        l_data = data_loss(pred, sdf.to(param), cfg.train.loss, cfg.train.clamp)
        if kept_codes is not None:
            kidx = torch.randperm(len(kept_samples), generator=generator)[:batch]
            kpts, ksdf = draw_batch(kept_samples, kidx, cfg.train.samples_per_shape, generator)
            kpred = decoder(kpts.to(param), kept_codes[kidx.to(param.device)][:, None, :])
            l_data = (l_data + data_loss(kpred, ksdf.to(param), cfg.train.loss, cfg.train.clamp)) / 2
        l_reg = torch.zeros((), dtype=param.dtype, device=param.device)
        for _ in range(tc.latents_per_step):
            t = int(idx[torch.randint(len(idx), (), generator=generator)])
            offset = c1 * unit_ball(1, codes.shape[1], generator)[0].to(param)
            w = math.exp(-float((offset ** 2).sum()) / (2 * c2 ** 2)) if tc.weighting else 1.0
            r = regularizer_from_seeds(decoder, codes[t] + offset, samples[t].surface.to(param), cfg.regularizer,
                                       generator)
            if r is not None:
                l_reg = l_reg + w * r
        l_reg = l_reg / tc.latents_per_step
        total = l_data + tc.weight * l_reg
        values = [float(l_data.detach()), float(l_reg.detach()), float(total.detach())]
        if not all(math.isfinite(v) for v in values):
            raise TrainingError(f"TTO loss became non-finite at step {step} (data={values[0]:.4g}, "
                                f"reg={values[1]:.4g}); lower tto.lr or tto.weight", "tto")
        lr = opt.param_groups[0]["lr"]
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()
        if schedule is not None:
            schedule.step()
        log.append({"step": step, "data": values[0], "reg": values[1], "total": values[2], "lr": lr})
    decoder.requires_grad_(False)
    return TTOResult(c1, c2, log)


def training_term(ws: Workspace, model) -> tuple[torch.Tensor, list]:
    """``test_time_optimize``'s ``kept`` for ``tto.shapes = "all"``: the trained model's codes
    (S, q) on the CPU and the samples of its S training shapes."""
    return model.latents.cpu(), [load_samples(ws.samples(i)) for i in model.train_ids]


def _read_code(ws: Workspace, shape_id: str, q: int) -> np.ndarray:
    path = ws.require(ws.latent(shape_id), "fitted code", "genanalysis fit")
    code = load_arrays(path, "code")
    if code.shape != (q,) or not np.isfinite(code).all():
        raise WorkspaceError(f"a code must hold {q} finite numbers, got shape {code.shape}", path)
    return code


def tto_record(ws: Workspace, cfg: Config, ids: list[str]) -> str:
    """What tto.pt is made from: the trained checkpoint, the codes of the shapes optimised
    around and the TTO settings (:mod:`genanalysis.provenance`)."""
    return provenance.record("tto/1", {"model": ws.last_checkpoint} | {f"code {i}": ws.latent(i) for i in ids},
                             {"tto": dataclasses.asdict(cfg.tto), "ids": list(ids)})


def tto_done(ws: Workspace, cfg: Config) -> bool:
    """tto.pt loads and was made from the current checkpoint, test codes and settings."""

    if not ws.tto_checkpoint.exists():
        return False
    try:
        stored = load_checkpoint(ws.tto_checkpoint).get("tto", {}).get("provenance")
        ids = [str(r["id"]) for r in select_shapes(ws, split="test")]
    except WorkspaceError:
        return False
    return stored == tto_record(ws, cfg, ids)


def tto_stage(ws: Workspace | str | Path, cfg: Config, shape_ids: list[str] | None = None) -> StageReport:
    """Run TTO on the fitted test shapes and write ``WS/checkpoints/tto.pt``.

    Parameters
    ----------
    ws : workspace after ``train`` and ``fit``.
    cfg : full config; ``tto.enabled`` False skips the stage (the "no TTO" ablation).
    shape_ids : shapes to optimise around (default: the "test" split).

    Returns
    -------
    StageReport: ``done`` tto.pt (``skipped`` when tto.enabled is false), ``details``
    ``checkpoint`` (path or None), ``shapes``, ``c1``, ``c2``, ``losses`` (last step), ``reason``.
    """

    ws = Workspace(ws)
    if not cfg.tto.enabled:
        return StageReport("tto", skipped=["tto"], details={"checkpoint": None, "shapes": [],
                                                           "reason": "tto.enabled is false"})
    records = select_shapes(ws, split="test" if shape_ids is None else None, ids=shape_ids)
    ids = [str(r["id"]) for r in records]
    device = resolve_device(cfg.device)
    model = load_trained(ws, cfg, device)
    codes = torch.as_tensor(np.stack([_read_code(ws, i, cfg.model.latent_size) for i in ids]))
    samples = [load_samples(ws.samples(i)) for i in ids]
    for i, s in zip(ids, samples):
        if len(s.surface) == 0:
            raise WorkspaceError("samples hold no surface_points, which TTO needs", ws.samples(i))
    gen = torch.Generator().manual_seed(cfg.tto.seed)
    kept = training_term(ws, model) if cfg.tto.shapes == "all" else None
    result = test_time_optimize(model.decoder, codes, samples, model.latents, cfg, gen, kept=kept)

    state = load_checkpoint(ws.last_checkpoint, cfg)
    state["decoder"] = {k: v.detach().cpu() for k, v in model.decoder.state_dict().items()}
    state["tto"] = {"shape_ids": ids, "c1": result.c1, "c2": result.c2, "steps": cfg.tto.steps,
                    "weight": cfg.tto.weight, "weighting": cfg.tto.weighting, "trained_step": model.step,
                    "provenance": tto_record(ws, cfg, ids)}
    atomic_torch_save(ws.tto_checkpoint, state)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=["step", "data", "reg", "total", "lr"])
    writer.writeheader()
    writer.writerows(result.log)
    atomic_write_text(ws.logs_dir / "tto.csv", text.getvalue())
    return StageReport("tto", done=[str(ws.tto_checkpoint)], details={
        "checkpoint": str(ws.tto_checkpoint), "shapes": ids, "c1": result.c1, "c2": result.c2,
        "losses": result.log[-1] if result.log else {}})
