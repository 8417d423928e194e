"""Training checkpoints (``WS/checkpoints/step_<k>.pt``, ``last.pt``) and loading a trained model.

A checkpoint is a dict with keys ``format``, ``step``, ``config_hash`` (of the model
section), ``config``, ``train_ids``, ``world_size``, ``decoder`` (state dict),
``latents`` ((S, q) float tensor, rows in ``train_ids`` order), ``opt_net``,
``opt_latent`` (one Adam state per rank), ``rng`` (one dict per rank: the batch
generator's state and torch / numpy / python global RNG states) and ``losses``.
"""

from __future__ import annotations

import hashlib
import json
import pickle
from pathlib import Path
from typing import Any, NamedTuple

import torch
from torch import Tensor
from torch.nn.utils import parametrize

from genanalysis.config import Config
from genanalysis.errors import WorkspaceError
from genanalysis.model.decoder import Decoder
from genanalysis.workspace import Workspace, atomic_torch_save

FORMAT = 1


def config_hash(cfg: Config) -> str:
    """Hash of the model section: checkpoints are only valid for the decoder shape they were made with."""
    text = json.dumps(cfg.to_dict()["model"], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write a checkpoint dict atomically."""
    atomic_torch_save(path, state)


def load_checkpoint(path: str | Path, cfg: Config | None = None) -> dict[str, Any]:
    """Read a checkpoint; with ``cfg``, check it was made with the same model config.

    Raises WorkspaceError naming the checkpoint when it is missing, unreadable, of
    another format, or made with another model config.
    """
    path = Path(path)
    if not path.exists():
        raise WorkspaceError("no checkpoint (run `genanalysis train` first)", path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except (OSError, RuntimeError, EOFError, ValueError, pickle.UnpicklingError) as err:
        raise WorkspaceError(f"unreadable checkpoint ({str(err).splitlines()[0]})", path) from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise WorkspaceError("not a genanalysis training checkpoint of this version", path)
    if cfg is not None and state["config_hash"] != config_hash(cfg):
        theirs = state["config"]["model"]
        mine = cfg.to_dict()["model"]
        diff = ", ".join(f"{k}={theirs.get(k)!r} (config: {mine.get(k)!r})" for k in mine if theirs.get(k) != mine.get(k))
        raise WorkspaceError(f"checkpoint was made with another model config: {diff}", path)
    return state


class TrainedModel(NamedTuple):
    """A trained decoder with its training codes.

    decoder : Decoder in eval mode, parameters frozen, on the requested device.
    latents : (S, q) float32 tensor of training codes, rows in ``train_ids`` order.
    train_ids : list of S shape ids.
    step : training step of the checkpoint.
    """

    decoder: Decoder
    latents: Tensor
    train_ids: list[str]
    step: int


def load_trained(ws: Workspace | str | Path, cfg: Config, device: torch.device | str = "cpu",
                 path: str | Path | None = None) -> TrainedModel:
    """Decoder and training codes from ``WS/checkpoints/last.pt`` (or ``path``), weights frozen."""
    ws = Workspace(ws)
    path = Path(path) if path is not None else ws.last_checkpoint
    state = load_checkpoint(path, cfg)
    decoder = Decoder.from_config(cfg.model)
    try:
        decoder.load_state_dict(state["decoder"])
    except RuntimeError as err:
        raise WorkspaceError(f"checkpoint does not fit the decoder ({str(err).splitlines()[0]})", path) from None
    decoder.to(device).eval().requires_grad_(False)
    return TrainedModel(decoder, state["latents"].to(device), list(state["train_ids"]), int(state["step"]))


def stage_checkpoint(ws: Workspace) -> Path:
    """The checkpoint Stages II-IV use: ``WS/checkpoints/tto.pt`` when it exists, else ``last.pt``."""
    return ws.tto_checkpoint if ws.tto_checkpoint.exists() else ws.last_checkpoint


def load_stage_model(ws: Workspace, cfg: Config, device: torch.device | str = "cpu") -> TrainedModel:
    """The decoder of :func:`stage_checkpoint`, frozen, for Stages II-III.

    Weight-norm parametrisations are folded into plain weights (same function, no
    per-call recomputation of the normalised weights: the frozen decoder is evaluated
    thousands of times in Stages II-III).
    """
    model = load_trained(ws, cfg, device, path=stage_checkpoint(ws))
    for module in list(model.decoder.modules()):
        if parametrize.is_parametrized(module):
            for name in list(module.parametrizations.keys()):
                parametrize.remove_parametrizations(module, name, leave_parametrized=True)
    model.decoder.requires_grad_(False)
    return model
