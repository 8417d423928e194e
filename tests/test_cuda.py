"""Every stage on CUDA: the tiny pipeline with --device cuda (skipped on a machine without CUDA)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from genanalysis.cli import main

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA not available")


def test_tiny_pipeline_runs_every_stage_on_cuda(tmp_path):
    ws = tmp_path / "ws"
    assert main(["run", "--data", "builtin:chair:4", "--workspace", str(ws), "--preset", "tiny",
                 "--device", "cuda", "--set", "train.steps=4", "--set", "data.test_count=1"]) == 0
    metrics = json.loads((ws / "metrics.json").read_text())
    assert np.isfinite(metrics["procedural-gt"]["mean_error"])
    state = torch.load(ws / "checkpoints" / "last.pt", map_location="cpu", weights_only=False)
    assert state["step"] == 4
