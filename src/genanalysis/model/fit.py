"""Latent fitting with frozen weights (DESIGN §4.4): auto-decoder inference.

For a shape's SDF samples, ``z* = argmin_z l_data(g(., z)) + fit.kl_weight * ||z||^2/2``
(DeepSDF's per-code prior: the KL of a fitted Gaussian is undefined for one code),
by Adam from z ~ N(0, train.latent_init_std^2).
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from genanalysis.config import Config
from genanalysis.errors import GenAnalysisError
from genanalysis.model.checkpoint import load_trained
from genanalysis.model.data import ShapeSamples, draw_batch, load_samples, select_shapes
from genanalysis.model.decoder import Decoder
from genanalysis.model.device import resolve_device
from genanalysis.model.losses import code_prior, data_loss
from genanalysis.progress import tqdm
from genanalysis.stage_report import StageReport
from genanalysis.workspace import Workspace, atomic_save_npy, is_readable, shard_items


class FitResult(NamedTuple):
    """latent: (q,) float32 tensor on the CPU; loss: final data term; prior: final ||z||^2/2."""

    latent: Tensor
    loss: float
    prior: float


def fit_latent(decoder: Decoder, samples: ShapeSamples, steps: int, lr: float, samples_per_step: int,
               prior_weight: float, generator: torch.Generator, init_std: float = 0.01, loss: str = "l2",
               clamp: float = 0.1) -> FitResult:
    """Optimise one code for ``samples`` with the decoder's weights untouched.

    Parameters
    ----------
    decoder : Decoder (its parameters get no gradient).
    samples : ShapeSamples (points (N, 3), sdf (N,)) in the normalised frame.
    steps, lr : Adam iterations and learning rate (halved at 3/4 of the steps).
    samples_per_step : random samples (with replacement) per iteration.
    prior_weight : weight of ||z||^2 / 2.
    generator : CPU generator for the initial code and the sample draws.

    Returns
    -------
    FitResult.
    """
    device = next(decoder.parameters()).device
    dtype = next(decoder.parameters()).dtype
    z = (torch.randn(decoder.latent_size, generator=generator) * init_std).to(device=device, dtype=dtype)
    z.requires_grad_(True)
    opt = torch.optim.Adam([z], lr=lr)
    index = torch.zeros(1, dtype=torch.long)
    l_data = l_prior = torch.zeros(())
    for it in range(steps):
        if it == (3 * steps) // 4:
            for group in opt.param_groups:
                group["lr"] = lr / 2
        pts, sdf = draw_batch([samples], index, samples_per_step, generator)
        pts, sdf = pts[0].to(device, dtype), sdf[0].to(device, dtype)
        l_data = data_loss(decoder(pts, z), sdf, loss, clamp)
        l_prior = code_prior(z)
        total = l_data + prior_weight * l_prior
        opt.zero_grad(set_to_none=True)
        # gradient only for z: the decoder's parameters stay frozen
        (grad,) = torch.autograd.grad(total, [z])
        z.grad = grad
        opt.step()
    return FitResult(z.detach().float().cpu(), float(l_data.detach()), float(l_prior.detach()))


def _seed(base: int, shape_id: str) -> int:
    return base * 1_000_003 + zlib.crc32(shape_id.encode())


def fit_stage(ws: Workspace | str | Path, cfg: Config, shape_ids: list[str] | None = None,
              shard: tuple[int, int] = (0, 1), force: bool = False) -> StageReport:
    """Write WS/latents/<id>.npy for the chosen shapes (default: every shape the decoder was not
    trained on: the "test" split, and shapes added to the collection after training).

    Training shapes (whether chosen or not) get their trained codes exported from
    the checkpoint, so WS/latents holds every code. Shapes whose file exists are
    skipped unless ``force``; ``shard = (i, N)`` fits every N-th chosen shape from i.
    Each shape's fit is seeded by ``fit.seed`` and its id, so sharding does not
    change the result. A shape whose samples are bad is reported and skipped.

    Returns
    -------
    StageReport: ``done`` the codes written now (trained codes exported to latents/, then the
    fitted ones; ``details`` ``exported`` and ``fitted`` apart), ``skipped``, ``failed`` (id -> message).
    """
    ws = Workspace(ws)
    device = resolve_device(cfg.device)
    model = load_trained(ws, cfg, device)
    report = StageReport("fit", details={"fitted": [], "exported": []})

    for i, shape_id in enumerate(model.train_ids):
        if shard[1] > 1 and i % shard[1] != shard[0]:
            continue
        if is_readable(ws.latent(shape_id)) and not force:
            continue
        atomic_save_npy(ws.latent(shape_id), model.latents[i].float().cpu().numpy())
        report.details["exported"].append(shape_id)
        report.done.append(shape_id)

    train_set = set(model.train_ids)
    if shape_ids is None:
        records = ws.read_shapes()
    else:
        records = select_shapes(ws, ids=shape_ids)
    chosen = [str(r["id"]) for r in records if str(r["id"]) not in train_set]
    chosen = shard_items(chosen, shard)
    fc = cfg.fit
    for shape_id in tqdm(chosen, desc="fit", disable=not chosen):
        if is_readable(ws.latent(shape_id)) and not force:
            report.skipped.append(shape_id)
            continue
        try:
            samples = load_samples(ws.samples(shape_id))
        except GenAnalysisError as err:
            report.failed[shape_id] = str(err)
            tqdm.write(f"genanalysis: skipped {shape_id}: {err}")
            continue
        gen = torch.Generator().manual_seed(_seed(fc.seed, shape_id))
        result = fit_latent(model.decoder, samples, fc.steps, fc.lr, fc.samples_per_step, fc.kl_weight, gen,
                            cfg.train.latent_init_std, cfg.train.loss, cfg.train.clamp)
        atomic_save_npy(ws.latent(shape_id), result.latent.numpy().astype(np.float32))
        report.details["fitted"].append(shape_id)
        report.done.append(shape_id)
    return report
