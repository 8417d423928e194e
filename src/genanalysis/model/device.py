"""The torch device a config asks for, checked against what this machine has."""

from __future__ import annotations

import torch

from genanalysis.errors import ConfigError


def resolve_device(name: str, local_rank: int | None = None) -> torch.device:
    """``cfg.device`` as a torch.device.

    ``"cpu"`` is always available; ``"cuda"`` / ``"cuda:k"`` need CUDA (ConfigError
    otherwise). Under ``torchrun`` a bare ``"cuda"`` becomes ``cuda:<local_rank>``.
    """
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ConfigError(f"'device' {name!r} is not a torch device (e.g. cpu, cuda, cuda:1)") from None
    if device.type == "cpu":
        return device
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"'device' is {name!r} but CUDA is not available on this machine (use --device cpu)")
        if device.index is None:
            device = torch.device("cuda", local_rank or 0)
        if device.index >= torch.cuda.device_count():
            raise ConfigError(f"'device' {name!r}: only {torch.cuda.device_count()} CUDA device(s) here")
        return device
    raise ConfigError(f"'device' {name!r}: only cpu and cuda devices are supported")
