"""`genanalysis run`: every stage in order, skipping what the workspace already holds.

Each stage is the same function its own command calls; each one is resumable on
its own (per-shape outputs that exist are skipped, training resumes from
``last.pt``), so ``run`` after an interruption continues where it stopped. The
chain: prepare → train → fit → tto → reconstruct → analyze → match → segment →
export labels → evaluate (chamfer-l2; procedural-gt for procedural sources;
coseg-vote / coseg-daenet for sources with part labels).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from genanalysis.analysis.stage import analyze_stage
from genanalysis.config import Config
from genanalysis.errors import ConfigError, WorkspaceError
from genanalysis.evaluation.stage import evaluate_stage
from genanalysis.matching.stage import match_stage
from genanalysis.model.checkpoint import load_checkpoint
from genanalysis.model.fit import fit_stage
from genanalysis.model.reconstruct import reconstruct_stage
from genanalysis.model.train import train_stage, training_checkpoints
from genanalysis.model.tto import tto_done, tto_stage
from genanalysis.sdf.prepare import prepare_stage
from genanalysis.segmentation.stage import export_labels, segment_stage
from genanalysis.stage_report import StageReport
from genanalysis.workspace import Workspace, read_json


@dataclass(frozen=True)
class StageResult:
    name: str
    seconds: float
    skipped: bool
    failed: tuple[str, ...] = ()


def _training_done(ws: Workspace, cfg: Config) -> bool:
    """last.pt loads and has reached train.steps (a damaged or missing one is trained on)."""
    if not ws.last_checkpoint.exists():
        return False
    try:
        return int(load_checkpoint(ws.last_checkpoint).get("step", 0)) >= cfg.train.steps
    except WorkspaceError:
        return False


def _has_test_shapes(ws: Workspace) -> bool:
    return any(r.get("split") == "test" for r in ws.read_shapes())


def _is_procedural(ws: Workspace) -> bool:
    records = ws.read_shapes()
    return bool(records) and all(r.get("format") == "procedural" for r in records)


def _has_labels(ws: Workspace) -> bool:
    return any(r.get("labels") for r in ws.read_shapes())


def run_pipeline(data: str, workspace: str | Path, cfg: Config, *, log: Callable[[str], None] = print,
                 force: bool = False) -> list[StageResult]:
    """Run every stage on ``data`` into ``workspace`` (see the module docstring)."""
    ws = Workspace(workspace)
    results: list[StageResult] = []

    def stage(name: str, fn: Callable[[], StageReport], skip: bool = False) -> StageReport:
        if skip:
            log(f"[{name}] already complete, skipped")
            results.append(StageResult(name, 0.0, True))
            return StageReport(name)
        log(f"[{name}] ...")
        t0 = time.perf_counter()
        report = fn()
        failed = tuple(report.failed.values())
        results.append(StageResult(name, time.perf_counter() - t0, not report.worked, failed))
        state = f"done in {results[-1].seconds:.1f} s ({report.summary()})" if report.worked else \
            "nothing to do" + (f" ({report.summary()})" if failed else "")
        log(f"[{name}] {state}")
        return report

    stage("prepare", lambda: prepare_stage(data, ws.root, cfg, force=force))
    stage("train", lambda: train_stage(ws.root, cfg, resume=bool(training_checkpoints(ws)) and not force,
                                       force=force),
          skip=not force and _training_done(ws, cfg))
    stage("fit", lambda: fit_stage(ws.root, cfg, force=force))
    stage("tto", lambda: tto_stage(ws.root, cfg),
          skip=not cfg.tto.enabled or not _has_test_shapes(ws) or (not force and tto_done(ws, cfg)))
    stage("reconstruct", lambda: reconstruct_stage(ws.root, cfg, force=force))
    stage("analyze", lambda: analyze_stage(ws.root, cfg, force=force))
    match = stage("match", lambda: match_stage(ws.root, cfg, force=force))
    if match.get("max_residual") is not None:
        log(f"[match] max |g| over all pairs: {match['max_residual']:.3g}")
    seg = stage("segment", lambda: segment_stage(ws.root, cfg, force=force))
    stage("export-labels", lambda: export_labels(ws.root),
          skip=not force and not seg.worked and ws.exported_labels_dir.is_dir())
    protocols = ["chamfer-l2"]
    if _is_procedural(ws):
        protocols.append("procedural-gt")
    if _has_labels(ws):
        protocols += ["coseg-vote", "coseg-daenet"]
    upstream_changed = any(not r.skipped for r in results if r.name != "prepare") or force
    metrics = read_json(ws.metrics_json) if ws.metrics_json.exists() else {}
    for protocol in protocols:
        stage(f"evaluate {protocol}", lambda p=protocol: evaluate_stage(ws.root, cfg, protocol=p),
              skip=not upstream_changed and protocol in metrics)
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
            lines.append(f"{name:<40} {value:.6g}")
    cd = metrics.get("chamfer-l2")
    if isinstance(cd, dict) and isinstance(cd.get("median"), float):
        lines.append(f"{'chamfer-l2 median':<40} {cd['median']:.6g}")
        far = cd.get("far") or {}
        if far:
            shown = ", ".join(f"{i} ({d:.3g})" for i, d in list(far.items())[:3]) + (", ..." if len(far) > 3 else "")
            lines.append(f"{'':<40} far from their inputs, surface lost: {len(far)} of {len(cd.get('per_shape', {}))} "
                         f"shapes ({shown})")
    gt = metrics.get("procedural-gt")
    if isinstance(gt, dict):
        if isinstance(gt.get("mean_error"), float):
            line = f"{'procedural-gt correspondence error':<40} {gt['mean_error']:.4f} of the diagonal"
            if isinstance(gt.get("frame_nn_error"), float):
                line += f" (frame-nn {gt['frame_nn_error']:.4f}"
                if isinstance(gt.get("closer_fraction"), float):
                    line += f"; ours closer on {100 * gt['closer_fraction']:.1f} % of samples"
                line += ")"
            lines.append(line)
            worse = gt.get("worse_than_frame_nn")
            if worse:
                shown = ", ".join(worse[:3]) + (", ..." if len(worse) > 3 else "")
                lines.append(f"{'':<40} worse than frame-nn on {len(worse)} of {gt.get('pairs')} pairs ({shown})")
        for key, label in (("confident_shared", "confident (shared parts)"),
                           ("confident_absent", "confident (absent parts)"), ("coseg_vote", "co-seg mIoU (vote)"),
                           ("coseg_daenet", "co-seg mIoU (daenet)")):
            if isinstance(gt.get(key), float):
                lines.append(f"{'procedural-gt ' + label:<40} {gt[key]:.6g}")
    return "\n".join(lines) if lines else "no scalar metrics yet"
