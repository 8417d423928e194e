"""Shared fixtures: the read-only benchmark data beside the repository."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("GENANALYSIS_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def data_root() -> Path:
    """``../shared/data`` (override with GENANALYSIS_DATA); read-only: write to tmp_path."""
    if not DATA.is_dir():
        pytest.fail(f"benchmark data not found at {DATA} (set GENANALYSIS_DATA)")
    return DATA


@pytest.fixture(autouse=True, scope="session")
def _few_threads():
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
