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
        message = f"benchmark data not found at {DATA} (set GENANALYSIS_DATA)"
        if os.environ.get("GENANALYSIS_REQUIRE_DATA"):
            pytest.fail(message)  # CI: the data tests must run
        pytest.skip(message)
    return DATA


def pytest_terminal_summary(terminalreporter):
    """One line saying how many tests skipped for want of the benchmark data."""
    skipped = [r for r in terminalreporter.stats.get("skipped", []) if "benchmark data not found" in str(r.longrepr)]
    if skipped:
        terminalreporter.write_line(
            f"{len(skipped)} tests skipped: benchmark data not found at {DATA}; "
            "point GENANALYSIS_DATA at a copy of the benchmark subsets to run them")


@pytest.fixture(autouse=True, scope="session")
def _few_threads():
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
