"""`genanalysis run`: every stage in order, skipping what the workspace already holds.

Each stage is the same function its own command calls; each one is resumable on
its own (per-shape outputs that exist are skipped, training resumes from
``last.pt``), so ``run`` after an interruption continues where it stopped.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from genanalysis.config import Config
from genanalysis.workspace import Workspace, read_json


@dataclass(frozen=True)
class StageResult:
    name: str
    seconds: float
    skipped: bool
    failed: tuple[str, ...] = ()


def _training_done(ws: Workspace, cfg: Config) -> bool:
    if not ws.last_checkpoint.exists():
        return False
    import torch

    state = torch.load(ws.last_checkpoint, map_location="cpu", weights_only=False)
    return int(state.get("step", 0)) >= cfg.train.steps


def run_pipeline(data: str, workspace: str | Path, cfg: Config, *, log: Callable[[str], None] = print,
                 force: bool = False) -> list[StageResult]:
    """Run prepare → train → fit → reconstruct → evaluate on ``data`` into ``workspace``."""
    from genanalysis.evaluation.stage import evaluate_stage
    from genanalysis.model.fit import fit_stage
    from genanalysis.model.reconstruct import reconstruct_stage
    from genanalysis.model.train import train_stage
    from genanalysis.sdf.prepare import prepare_stage

    ws = Workspace(workspace)
    results: list[StageResult] = []

    def stage(name: str, fn: Callable[[], dict | None], skip: bool = False) -> None:
        if skip:
            log(f"[{name}] already complete, skipped")
            results.append(StageResult(name, 0.0, True))
            return
        log(f"[{name}] ...")
        t0 = time.perf_counter()
        report = fn() or {}
        failed = tuple(str(f) for f in report.get("failed", ()) or ())
        results.append(StageResult(name, time.perf_counter() - t0, False, failed))
        log(f"[{name}] done in {results[-1].seconds:.1f} s" + (f", {len(failed)} failed" if failed else ""))

    stage("prepare", lambda: prepare_stage(data, ws.root, cfg, force=force))
    stage("train", lambda: train_stage(ws.root, cfg, resume=ws.last_checkpoint.exists() and not force),
          skip=not force and _training_done(ws, cfg))
    stage("fit", lambda: fit_stage(ws.root, cfg, force=force))
    stage("reconstruct", lambda: reconstruct_stage(ws.root, cfg, force=force))
    stage("evaluate", lambda: evaluate_stage(ws.root, cfg, protocol="chamfer-l2"))
    return results


def summarize_metrics(workspace: str | Path) -> str:
    """A few lines with the headline numbers of WS/metrics.json."""
    ws = Workspace(workspace)
    if not ws.metrics_json.exists():
        return "no metrics yet"
    metrics = read_json(ws.metrics_json)
    lines = []
    for name, entry in metrics.items():
        value = entry.get("mean", entry.get("value")) if isinstance(entry, dict) else entry
        if isinstance(value, float):
            lines.append(f"{name:<28} {value:.6g}")
    return "\n".join(lines) if lines else "no scalar metrics yet"
