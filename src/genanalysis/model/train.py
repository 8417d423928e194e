"""Auto-decoder training of Stage I (DESIGN §4.3, §10).

Loss per step, on a batch of B training shapes with codes z_S:

    mean_S l_data(g(., z_S), samples of S)
    + train.kl_weight * prior(z_batch)                        (see :mod:`.losses`)
    + regularizer.weight * r(decoder, latents, generator)     (optional hook)

Adam with separate learning rates for the network and the codes, step decay,
checkpoints with every RNG state so ``resume=True`` continues exactly, and
multi-process data parallelism under ``torchrun`` (DistributedDataParallel; gloo on
CPU, nccl on CUDA): rank r trains the training shapes ``r, r + W, r + 2W, ...`` and
only their codes; only rank 0 writes to the workspace.
"""

from __future__ import annotations

import csv
import io
import math
import os
import random
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, NamedTuple

import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor

from genanalysis.aaap.regularizer import make_training_regularizer
from genanalysis.config import Config
from genanalysis.errors import ConfigError, TrainingError, WorkspaceError
from genanalysis.model.checkpoint import FORMAT, config_hash, load_checkpoint, save_checkpoint
from genanalysis.model.data import ShapeSamples, draw_batch, load_samples, select_shapes
from genanalysis.model.decoder import Decoder
from genanalysis.model.device import resolve_device
from genanalysis.model.losses import data_loss, init_latents, latent_prior
from genanalysis.progress import tqdm
from genanalysis.stage_report import StageReport
from genanalysis.workspace import Workspace, atomic_save_npy, atomic_write_text

Regularizer = Callable[[Decoder, Tensor, torch.Generator], Tensor]
"""``regularizer(decoder, latents (S, q), generator) -> 0-d tensor``: the unweighted term r."""

LOG_FIELDS = ("step", "data", "kl", "reg", "total", "lr")


class DistInfo(NamedTuple):
    rank: int
    world: int
    local_rank: int


@contextmanager
def distributed(cfg: Config) -> Iterator[DistInfo]:
    """Join the ``torchrun`` process group when WORLD_SIZE > 1 (gloo on CPU, nccl on CUDA).

    A process group that already exists is used as it is and left open.
    """
    if dist.is_available() and dist.is_initialized():
        yield DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", 0)))
        return
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        yield DistInfo(0, 1, 0)
        return
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    backend = "nccl" if torch.device(cfg.device).type == "cuda" else "gloo"
    if backend == "nccl":
        torch.cuda.set_device(resolve_device(cfg.device, local_rank))
    dist.init_process_group(backend)
    try:
        yield DistInfo(dist.get_rank(), dist.get_world_size(), local_rank)
    finally:
        dist.destroy_process_group()


def learning_rate(base: float, step: int, every: int, factor: float) -> float:
    """Step decay: ``base * factor ** ((step - 1) // every)`` for the 1-based ``step``."""
    return base * factor ** ((step - 1) // max(every, 1))


def _rng_state(gen: torch.Generator) -> dict[str, Any]:
    state = {"generator": gen.get_state(), "torch": torch.get_rng_state(),
             "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(gen: torch.Generator, state: dict[str, Any]) -> None:
    gen.set_state(state["generator"])
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _to_cpu(obj: Any) -> Any:
    if isinstance(obj, Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: _to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_to_cpu(v) for v in obj)
    return obj


def _gather(obj: Any, info: DistInfo) -> list[Any]:
    if info.world == 1:
        return [obj]
    out: list[Any] = [None] * info.world
    dist.all_gather_object(out, obj)
    return out


def build_regularizer(cfg: Config, surface: Tensor) -> Regularizer:
    """The AAAP training regulariser (``genanalysis.aaap.regularizer.make_training_regularizer``)."""
    return make_training_regularizer(cfg, surface)


def _surface_tensor(samples: list[ShapeSamples], ids: list[str], ws: Workspace) -> Tensor:
    counts = [len(s.surface) for s in samples]
    if min(counts) == 0:
        bad = ids[counts.index(0)]
        raise WorkspaceError("samples hold no surface_points, which the regulariser needs", ws.samples(bad))
    n = min(counts)
    return torch.stack([s.surface[:n] for s in samples])


def _read_log(path: Path, upto: int) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [row for row in csv.DictReader(f) if row.get("step", "").isdigit() and int(row["step"]) <= upto]


def _write_log(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=LOG_FIELDS)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def train_stage(ws: Workspace | str | Path, cfg: Config, max_steps: int | None = None, resume: bool = False,
                regularizer: Regularizer | None = None, force: bool = False) -> StageReport:
    """Train the decoder and the codes of the "train" split of a workspace.

    Parameters
    ----------
    ws : workspace (or its folder) with shapes.json and samples/ from ``prepare``.
    cfg : full config; ``cfg.model``, ``cfg.train``, ``cfg.regularizer``, ``cfg.device`` are used.
    max_steps : total number of steps to reach (default ``cfg.train.steps``).
    resume : continue from ``WS/checkpoints/last.pt`` (same config and world size), or from the
        newest ``step_<k>.pt`` that loads when last.pt is missing or damaged.
    force : start from step 0 although checkpoints exist (they are removed first, so the
        checkpoints of two runs never mix); without it, or ``resume``, existing checkpoints
        make this a WorkspaceError.
    regularizer : a callable term r to use instead of the AAAP regulariser that
        ``cfg.regularizer.enabled`` builds; applied every ``cfg.regularizer.every``
        steps from ``cfg.regularizer.start_step``, weighted by ``cfg.regularizer.weight``.

    Returns
    -------
    StageReport: ``done`` the checkpoint; ``details`` ``step`` (the last step), ``checkpoint``
    (path), ``losses`` (last row), ``world_size``, ``rank`` (of this process) and ``seconds``.

    Writes WS/config.json, WS/checkpoints/step_<k>.pt and last.pt every
    ``cfg.train.checkpoint_every`` steps and at the end, and WS/logs/train.csv.
    A non-finite loss raises TrainingError; the last checkpoint written stays.
    """
    ws = Workspace(ws)
    tc = cfg.train
    total_steps = tc.steps if max_steps is None else int(max_steps)
    if total_steps <= 0:
        raise ConfigError(f"--max-steps must be positive, got {total_steps}")
    with distributed(cfg) as info:
        return _train(ws, cfg, total_steps, resume, regularizer, info, force)


def training_checkpoints(ws: Workspace) -> list[Path]:
    """last.pt (if present) and the step_<k>.pt files, newest step first."""
    steps = []
    for path in ws.checkpoints_dir.glob("step_*.pt"):
        try:
            steps.append((int(path.stem.split("_", 1)[1]), path))
        except ValueError:
            continue
    return ([ws.last_checkpoint] if ws.last_checkpoint.exists() else []) + [p for _, p in sorted(steps, reverse=True)]


def _resume_state(ws: Workspace, cfg: Config) -> tuple[dict[str, Any], Path]:
    """The state to resume from: last.pt, else the newest step_<k>.pt that loads."""
    candidates = training_checkpoints(ws)
    if not candidates:
        raise WorkspaceError("no checkpoint (run `genanalysis train` first)", ws.last_checkpoint)
    problems = []
    for path in candidates:
        try:
            state = load_checkpoint(path, cfg)
        except WorkspaceError as err:
            if "another model config" in err.problem:
                raise
            problems.append(str(err))
            continue
        if problems:
            print(f"genanalysis: {'; '.join(problems)}; resuming from {path.name} (step {state['step']})")
        return state, path
    raise WorkspaceError(f"no checkpoint loads: {'; '.join(problems)}", ws.checkpoints_dir)


@dataclass
class _Run:
    """What one training process works on: its shapes, the decoder, its codes, the optimisers."""

    ids: list[str]           # every training shape (all processes)
    local_ids: list[str]     # this process's shapes
    samples: list[ShapeSamples]
    decoder: Decoder
    latents: torch.nn.Parameter
    opt_net: torch.optim.Optimizer
    opt_lat: torch.optim.Optimizer
    gen: torch.Generator     # batch, sample and regulariser draws of this process
    start: int = 0           # the last step already done


def _set_up(ws: Workspace, cfg: Config, info: DistInfo, device: torch.device) -> _Run:
    """Shapes, a freshly initialised decoder and codes, their optimisers (seeded by train.seed)."""
    tc = cfg.train
    ids = [str(r["id"]) for r in select_shapes(ws, split="train")]
    if len(ids) < info.world:
        raise WorkspaceError(f"{len(ids)} training shapes cannot be shared by {info.world} processes", ws.shapes_json)
    local_ids = ids[info.rank::info.world]
    samples = [load_samples(ws.samples(i)) for i in local_ids]
    torch.manual_seed(tc.seed)
    decoder = Decoder.from_config(cfg.model).to(device)
    init_gen = torch.Generator().manual_seed(tc.seed)
    all_codes = init_latents(len(ids), cfg.model.latent_size, tc.latent_init_std, init_gen)
    latents = torch.nn.Parameter(all_codes[info.rank::info.world].clone().to(device))
    gen = torch.Generator().manual_seed(tc.seed + 7919 * (info.rank + 1))
    return _Run(ids, local_ids, samples, decoder, latents, torch.optim.Adam(decoder.parameters(), lr=tc.lr_net),
                torch.optim.Adam([latents], lr=tc.lr_latent), gen)


def _resume(run: _Run, ws: Workspace, cfg: Config, info: DistInfo, device: torch.device) -> None:
    """Load the newest checkpoint that loads into ``run`` (the same shapes and processes only)."""
    state, source = _resume_state(ws, cfg)
    if list(state["train_ids"]) != run.ids:
        raise WorkspaceError("checkpoint was made with another list of training shapes", source)
    if state["world_size"] != info.world:
        raise WorkspaceError(f"checkpoint was made by {state['world_size']} processes, resume with as many "
                             f"(this run has {info.world})", source)
    run.decoder.load_state_dict(state["decoder"])
    with torch.no_grad():
        run.latents.copy_(state["latents"][info.rank::info.world].to(device))
    run.opt_net.load_state_dict(state["opt_net"])
    run.opt_lat.load_state_dict(state["opt_latent"][info.rank])
    _set_rng_state(run.gen, state["rng"][info.rank])
    run.start = int(state["step"])


def _gradients(run: _Run, model: torch.nn.Module, step: int, batch: int, regularizer: Regularizer | None,
               cfg: Config, info: DistInfo, device: torch.device) -> tuple[list[float], bool, float]:
    """One step's losses and gradients (the optimisers are not stepped yet).

    Returns
    -------
    ([data, kl, reg, total, squared gradient norm] averaged over the processes, whether the
    regulariser was computed, the decoder's learning rate)
    """
    tc, rc = cfg.train, cfg.regularizer
    lr_net = learning_rate(tc.lr_net, step, tc.lr_decay_every, tc.lr_decay_factor)
    lr_lat = learning_rate(tc.lr_latent, step, tc.lr_decay_every, tc.lr_decay_factor)
    for group in run.opt_net.param_groups:
        group["lr"] = lr_net
    for group in run.opt_lat.param_groups:
        group["lr"] = lr_lat
    idx = torch.randperm(len(run.local_ids), generator=run.gen)[:batch]
    pts, sdf = draw_batch(run.samples, idx, tc.samples_per_shape, run.gen)
    pts, sdf = pts.to(device), sdf.to(device)
    z = run.latents[idx.to(device)]
    pred = model(pts, z[:, None, :])
    l_data = data_loss(pred, sdf, tc.loss, tc.clamp)
    l_kl = latent_prior(z, tc.latent_prior)
    total = l_data + tc.kl_weight * l_kl
    l_reg = torch.zeros((), device=device)
    reg_step = regularizer is not None and step >= rc.start_step and (step - rc.start_step) % rc.every == 0
    if reg_step:
        l_reg = regularizer(run.decoder, run.latents.detach(), run.gen)
        total = total + rc.weight * l_reg
    run.opt_net.zero_grad(set_to_none=True)
    run.opt_lat.zero_grad(set_to_none=True)
    total.backward()
    params = [*run.decoder.parameters(), run.latents]
    grad_sq = sum(p.grad.detach().double().square().sum() for p in params if p.grad is not None)
    stats = torch.stack([l_data.detach().double(), l_kl.detach().double(), l_reg.detach().double(),
                         total.detach().double(), torch.as_tensor(grad_sq, device=device).double()])
    if info.world > 1:
        dist.all_reduce(stats)
        stats /= info.world
    return stats.tolist(), reg_step, lr_net


def _train(ws: Workspace, cfg: Config, total_steps: int, resume: bool, regularizer: Regularizer | None,
           info: DistInfo, force: bool = False) -> StageReport:
    tc, rc = cfg.train, cfg.regularizer
    device = resolve_device(cfg.device, info.local_rank)
    run = _set_up(ws, cfg, info, device)
    log_path = ws.logs_dir / "train.csv"
    if resume:
        _resume(run, ws, cfg, info, device)
    start = run.start
    log_rows: list[dict[str, Any]] = _read_log(log_path, start) if resume else []

    if regularizer is None and rc.enabled:
        regularizer = build_regularizer(cfg, _surface_tensor(run.samples, run.local_ids, ws).to(device))

    model: torch.nn.Module = run.decoder
    if info.world > 1:
        model = torch.nn.parallel.DistributedDataParallel(
            run.decoder, device_ids=[device.index] if device.type == "cuda" else None)

    if not resume and training_checkpoints(ws):
        if not force:
            raise WorkspaceError("checkpoints of an earlier training run are here: continue it with --resume, "
                                 "or start again with --force (which removes them)", ws.checkpoints_dir)
        if info.rank == 0:
            for path in training_checkpoints(ws):
                path.unlink()
    if info.rank == 0:
        ws.write_config(cfg)
        _write_log(log_path, log_rows)

    batch = max(1, min(len(run.local_ids), math.ceil(tc.shapes_per_batch / info.world)))
    last_path = ws.last_checkpoint if start > 0 else None
    row: dict[str, Any] = log_rows[-1] if log_rows else {}
    t0 = time.perf_counter()
    bar = tqdm(range(start + 1, total_steps + 1), initial=start, total=total_steps, desc="train",
               disable=info.rank != 0, dynamic_ncols=True, mininterval=1.0)
    for step in bar:
        stats_list, reg_step, lr_net = _gradients(run, model, step, batch, regularizer, cfg, info, device)
        if not all(math.isfinite(v) for v in stats_list):
            bar.close()
            where = last_path if last_path is not None else ws.checkpoints_dir
            keep = "the last good checkpoint is kept" if last_path is not None else "no checkpoint was written yet"
            if info.rank == 0:
                _write_log(log_path, log_rows)
            what = "loss" if not math.isfinite(stats_list[3]) else "gradient"
            raise TrainingError(f"{what} became non-finite at step {step} (data={stats_list[0]:.4g}, "
                                f"kl={stats_list[1]:.4g}, reg={stats_list[2]:.4g}); {keep}; lower the learning "
                                "rates or check the samples", where)
        run.opt_net.step()
        run.opt_lat.step()
        # reg is left empty in the log on the steps where the regulariser is not computed
        row = {"step": step, "data": stats_list[0], "kl": stats_list[1], "reg": stats_list[2] if reg_step else None,
               "total": stats_list[3], "lr": lr_net}
        log_rows.append(row)
        if info.rank == 0 and step % max(tc.log_every, 1) == 0:
            bar.set_postfix(data=f"{stats_list[0]:.3e}", kl=f"{stats_list[1]:.3e}")
        if step % tc.checkpoint_every == 0 or step == total_steps:
            last_path = _checkpoint(ws, cfg, step, run.ids, info, run.decoder, run.latents, run.opt_net, run.opt_lat,
                                    run.gen, row, export=step == total_steps)
            if info.rank == 0:
                _write_log(log_path, log_rows)
    bar.close()
    if info.rank == 0:
        _write_log(log_path, log_rows)
    return StageReport("train", done=[str(ws.last_checkpoint)],
                       details={"step": max(start, total_steps), "checkpoint": str(ws.last_checkpoint), "losses": row,
                                "world_size": info.world, "rank": info.rank, "seconds": time.perf_counter() - t0})


def _checkpoint(ws: Workspace, cfg: Config, step: int, ids: list[str], info: DistInfo, decoder: Decoder,
                latents: Tensor, opt_net: torch.optim.Optimizer, opt_lat: torch.optim.Optimizer,
                gen: torch.Generator, row: dict[str, Any], export: bool = False) -> Path:
    """Gather every rank's codes, Adam state and RNG state; rank 0 writes step_<k>.pt and last.pt,
    and at the last step (or with ``export``) the codes to WS/latents/<id>.npy."""
    parts = _gather((_to_cpu(latents), _to_cpu(opt_lat.state_dict()), _rng_state(gen)), info)
    if info.rank == 0:
        codes = torch.empty(len(ids), latents.shape[1], dtype=latents.dtype)
        for r, (part, _, _) in enumerate(parts):
            codes[r::info.world] = part
        state = {"format": FORMAT, "step": step, "config_hash": config_hash(cfg), "config": cfg.to_dict(),
                 "train_ids": ids, "world_size": info.world, "decoder": _to_cpu(decoder.state_dict()),
                 "latents": codes, "opt_net": _to_cpu(opt_net.state_dict()),
                 "opt_latent": [p[1] for p in parts], "rng": [p[2] for p in parts], "losses": row}
        save_checkpoint(ws.checkpoint(step), state)
        save_checkpoint(ws.last_checkpoint, state)
        if export:  # the trained codes, where fit, reconstruct and analyze read them
            for shape_id, code in zip(ids, codes):
                atomic_save_npy(ws.latent(shape_id), code.float().numpy())
    if info.world > 1:
        dist.barrier()
    return ws.last_checkpoint
