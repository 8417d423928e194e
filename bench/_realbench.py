"""Shared driver of bench/coseg.py, bench/bsrc.py and bench/shapenetpart.py (not a benchmark itself).

Each run is one workspace per (collection, variant) under ``--out``, made by
``pipeline.run_pipeline`` (resumable: a rerun skips what is done), followed by
``evaluate`` protocols. Variants: ``full``; ``NR`` (``regularizer.enabled=false``,
its own generator); ``No-TanAnal`` (``segment.tangent_cue=false``: a copy of the
full workspace with Stage IV redone). The data subset of a run (``--limit N``) is a
folder of symbolic links under ``--out`` to the read-only benchmark files.
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path
from typing import Any, Callable

from genanalysis.config import Config, apply_overrides, preset
from genanalysis.errors import GenAnalysisError
from genanalysis.evaluation.stage import evaluate_stage
from genanalysis.evaluation.table import format_table
from genanalysis.pipeline import run_pipeline
from genanalysis.workspace import Workspace, read_json

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
VARIANTS = ("full", "NR", "No-TanAnal")


def parser(doc: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--out", required=True, help="folder of the run's workspaces (resumable)")
    p.add_argument("--preset", default="cpu", choices=["tiny", "cpu", "paper"])
    p.add_argument("--limit", type=int, help="at most N shapes per collection (a quick end-to-end check)")
    p.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, of {', '.join(VARIANTS)}")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="config override (repeatable)")
    p.add_argument("--device", help="torch device of every stage (default: the preset's, cpu)")
    p.add_argument("--quiet", action="store_true", help="only the tables")
    return p


def link(src: Path, dst: Path) -> None:
    """A symbolic link dst -> src (parents made; an existing link is kept)."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if not dst.exists() and not dst.is_symlink():
        dst.symlink_to(src.resolve())


def variant_config(base: Config, variant: str) -> Config:
    if variant == "NR":
        return apply_overrides(base, ["regularizer.enabled=false"])
    if variant == "No-TanAnal":
        return apply_overrides(base, ["segment.tangent_cue=false"])
    if variant != "full":
        raise SystemExit(f"unknown variant {variant!r} (choose from {', '.join(VARIANTS)})")
    return base


def base_config(args: argparse.Namespace) -> Config:
    cfg = apply_overrides(preset(args.preset), args.set)
    if getattr(args, "device", None):
        cfg.device = args.device
    if args.preset == "tiny":  # a few-step generator: analyse detached blobs, accept rough projections
        cfg = apply_overrides(cfg, [s for s in ("analysis.max_components=20", "match.max_residual=1.0")
                                    if s.split("=")[0] not in " ".join(args.set or [])])
    return cfg


def run_collection(data: Path, out: Path, name: str, args: argparse.Namespace,
                   protocols: list[tuple[str, Any]]) -> dict[str, dict[str, Any]]:
    """Run every variant of one collection; returns variant -> {"metrics", "train", "test", "seconds"}."""
    log: Callable[[str], None] = (lambda s: None) if args.quiet else print
    base = base_config(args)
    results = {}
    for variant in [v for v in args.variants.split(",") if v]:
        cfg = variant_config(base, variant)
        ws = Workspace(out / name / variant)
        full = out / name / "full"
        if variant == "No-TanAnal" and not ws.root.exists() and (full / "config.json").exists():
            shutil.copytree(full, ws.root, ignore=shutil.ignore_patterns("metrics.json", "segmentation"))
        t0 = time.perf_counter()
        log(f"== {name} / {variant} ({cfg.preset}) -> {ws.root}")
        try:
            run_pipeline(str(data), ws.root, cfg, log=log)
        except GenAnalysisError as err:  # the table reports the collection; the other variants still run
            print(f"{name}/{variant}: stopped: {err}")
            results[variant] = {"metrics": {}, "train": None, "test": None, "note": f"stopped: {err.problem}",
                                "seconds": time.perf_counter() - t0}
            continue
        for protocol, gt in protocols:
            try:
                evaluate_stage(ws, cfg, protocol=protocol, gt=gt)
            except GenAnalysisError as err:  # report and go on: one protocol failing must not hide the others
                print(f"{name}/{variant}: {protocol} failed: {err}")
        records = ws.read_shapes()
        missing = [str(r["id"]) for r in records if not ws.analysis(str(r["id"])).exists()]
        results[variant] = {"metrics": read_json(ws.metrics_json) if ws.metrics_json.exists() else {},
                            "train": sum(r.get("split") != "test" for r in records),
                            "test": sum(r.get("split") == "test" for r in records),
                            "seconds": time.perf_counter() - t0,
                            "note": f"not analysed: {', '.join(missing)}" if missing else ""}
    return results


def metric(entry: Any, key: str = "mean", scale: float = 100.0) -> float | None:
    if not isinstance(entry, dict) or not isinstance(entry.get(key), (int, float)):
        return None
    return float(entry[key]) * scale


def print_table(title: str, rows: list[dict[str, Any]], floatfmt: str = ".1f") -> None:
    print(f"\n{title}")
    print(format_table(rows, floatfmt=floatfmt) if rows else "(no rows)")
