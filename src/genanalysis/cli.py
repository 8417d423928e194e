"""Command line: parses arguments and calls one stage function per command.

Every handler imports its stage lazily (so ``genanalysis info`` does not import
torch) and returns an exit code. A :class:`GenAnalysisError` becomes one line on
stderr (``genanalysis: error: <file>: <problem>``) and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from genanalysis import __version__
from genanalysis.errors import ConfigError, GenAnalysisError


PROTOCOL_NAMES = ("chamfer-l2", "procedural-gt", "coseg-vote", "coseg-daenet", "label-transfer-pdc",
                  "pck-keypointnet", "region-transfer-bsrc")
"""``evaluate --protocol`` names (evaluation.stage.PROTOCOLS, listed here so that --help loads no library)."""

EXIT_SKIPPED = 3
"""Exit code of ``run`` when it finished but skipped some shapes or pairs (2: an error stopped it)."""


# --------------------------------------------------------------------- helpers
def _resolve_config(args: argparse.Namespace, ws_path: str | Path | None):
    """Config from --config FILE, else --preset NAME, else the workspace's, else 'cpu'."""
    from genanalysis.config import load_config, preset
    from genanalysis.workspace import Workspace

    if getattr(args, "config", None):
        cfg = load_config(args.config)
    elif getattr(args, "preset", None):
        cfg = preset(args.preset)
    elif ws_path is not None and Workspace(ws_path).config_json.exists():
        cfg = Workspace(ws_path).read_config()
    else:
        cfg = preset("cpu")
    if getattr(args, "device", None):
        cfg.device = args.device
    from genanalysis.config import apply_overrides

    return apply_overrides(cfg.validate(), getattr(args, "set", None))


def _add_config_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--config", metavar="FILE", help="JSON config (partial configs are completed from their preset)")
    g.add_argument("--preset", choices=["tiny", "cpu", "paper"], help="named preset")
    p.add_argument("--device", help="torch device, e.g. cpu, cuda, cuda:1 (default: the config's)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a config value, e.g. segment.tangent_cue=false (repeatable)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bars (they are drawn only on a terminal anyway)")


def _add_shard_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--shard", metavar="i/N", help="process only shard i of N (for cluster job arrays)")
    p.add_argument("--force", action="store_true", help="redo outputs that already exist")


def _ids(text: str | None) -> list[str] | None:
    return None if not text else [s for s in text.split(",") if s]


# -------------------------------------------------------------------- commands
def cmd_info(args: argparse.Namespace) -> int:
    from genanalysis.io.info import format_summary, summarize

    try:
        summary = summarize(args.path, check=not args.no_check)
    except GenAnalysisError as err:
        if not args.json:
            raise
        print(json.dumps({"error": str(err), "path": str(args.path)}))  # --json: errors are JSON too
        return 2
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0


def cmd_make_shapes(args: argparse.Namespace) -> int:
    from genanalysis.procedural.make import make_shapes

    manifest = make_shapes(args.family, args.count, args.seed, args.out)
    print(f"wrote {len(manifest['shapes'])} {args.family} shapes to {args.out}")
    return 0


def cmd_prepare(args: argparse.Namespace) -> int:
    from genanalysis.sdf.prepare import prepare_stage
    from genanalysis.workspace import parse_shard

    cfg = _resolve_config(args, args.workspace)
    report = prepare_stage(args.data, args.workspace, cfg, shard=parse_shard(args.shard), force=args.force,
                           test_count=args.test_count, workers=args.workers)
    print(f"prepared {report['shapes']} shapes in {report['workspace']}: sampled {len(report.done)}, "
          f"already done {len(report.skipped)}, other shards {len(report['checked'])}, failed {len(report.failed)}")
    return 0 if not report.failed else 1


def cmd_train(args: argparse.Namespace) -> int:
    from genanalysis.model.train import train_stage

    cfg = _resolve_config(args, args.workspace)
    report = train_stage(args.workspace, cfg, max_steps=args.max_steps, resume=args.resume, force=args.force)
    losses = report.get("losses") or {}
    if report.get("rank", 0) == 0:
        print(f"trained to step {report['step']} (data loss {float(losses.get('data', float('nan'))):.3e}); "
              f"checkpoint {report['checkpoint']}")
    return 0


def cmd_fit(args: argparse.Namespace) -> int:
    from genanalysis.model.fit import fit_stage
    from genanalysis.workspace import parse_shard

    cfg = _resolve_config(args, args.workspace)
    report = fit_stage(args.workspace, cfg, shape_ids=_ids(args.shapes), shard=parse_shard(args.shard), force=args.force)
    return 0 if not report.failed else 1


def cmd_reconstruct(args: argparse.Namespace) -> int:
    from genanalysis.model.reconstruct import reconstruct_stage
    from genanalysis.workspace import parse_shard

    cfg = _resolve_config(args, args.workspace)
    if args.resolution:
        cfg.reconstruct.resolution = args.resolution
    report = reconstruct_stage(args.workspace, cfg, shape_ids=_ids(args.shapes), shard=parse_shard(args.shard),
                               force=args.force)
    return 0 if not report.failed else 1


def cmd_interpolate(args: argparse.Namespace) -> int:
    from genanalysis.model.reconstruct import interpolate_stage

    cfg = _resolve_config(args, args.workspace)
    paths = interpolate_stage(args.workspace, cfg, args.source, args.target, steps=args.steps, out=args.out)
    print(f"wrote {len(paths)} meshes to {Path(paths[0]).parent if paths else args.out}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from genanalysis.evaluation.stage import evaluate_stage

    cfg = _resolve_config(args, args.workspace)
    entry = evaluate_stage(args.workspace, cfg, protocol=args.protocol, gt=args.gt)
    if entry.get("rows"):
        from genanalysis.evaluation.table import format_table

        print(format_table(entry["rows"]))
    if "mean" in entry and "per_shape" in entry:
        print(f"{entry.get('protocol', args.protocol)}: mean {entry['mean']:.6g} over {len(entry['per_shape'])} shapes")
    return 0


def cmd_tto(args: argparse.Namespace) -> int:
    from genanalysis.model.tto import tto_stage

    cfg = _resolve_config(args, args.workspace)
    if args.no_weighting:
        cfg.tto.weighting = False
    report = tto_stage(args.workspace, cfg, shape_ids=_ids(args.shapes))
    if report["checkpoint"] is None:
        print(f"tto skipped: {report['reason']}")
    else:
        print(f"tto: {len(report['shapes'])} shapes, c1={report['c1']:.4g}, wrote {report['checkpoint']}")
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    from genanalysis.analysis.stage import analyze_stage
    from genanalysis.workspace import parse_shard

    cfg = _resolve_config(args, args.workspace)
    report = analyze_stage(args.workspace, cfg, shape_ids=_ids(args.shapes), shard=parse_shard(args.shard),
                           force=args.force)
    print(f"analysed {len(report['done'])} shapes, already done {len(report['skipped'])}, "
          f"failed {len(report['failed'])}")
    return 0 if not report["failed"] else 1


def cmd_match(args: argparse.Namespace) -> int:
    from genanalysis.matching.stage import match_stage, parse_pairs
    from genanalysis.workspace import parse_shard

    cfg = _resolve_config(args, args.workspace)
    pairs = parse_pairs(args.pairs) if args.pairs else None
    report = match_stage(args.workspace, cfg, pairs=pairs, shard=parse_shard(args.shard), force=args.force)
    residual = "n/a" if report["max_residual"] is None else f"{report['max_residual']:.3g}"
    print(f"matched {len(report['done'])} pairs (max |g| {residual}), already done {len(report['skipped'])}, "
          f"failed {len(report['failed'])}")
    return 0 if not report["failed"] else 1


def cmd_segment(args: argparse.Namespace) -> int:
    from genanalysis.segmentation.stage import segment_stage

    cfg = _resolve_config(args, args.workspace)
    report = segment_stage(args.workspace, cfg, num_parts=args.parts, force=args.force)
    state = "segmented" if report.worked else "already done"
    print(f"{state}: {len(report['ids'])} shapes, {report['num_parts']} parts"
          + (f", {len(report['failed'])} shapes not mapped to their input" if report["failed"] else ""))
    return 0 if not report["failed"] else 1


def cmd_export_labels(args: argparse.Namespace) -> int:
    from genanalysis.segmentation.stage import export_labels

    report = export_labels(args.workspace, args.out)
    print(f"wrote {len(report.done)} label files to {report['out']}")
    return 0


def _transfer_config(args: argparse.Namespace):
    cfg = _resolve_config(args, args.workspace)
    if args.no_match:
        cfg.transfer.run_missing = False
    return cfg


def cmd_transfer_labels(args: argparse.Namespace) -> int:
    from genanalysis.transfer.stage import transfer_labels

    cfg = _transfer_config(args)
    report = transfer_labels(args.workspace, cfg, args.source, args.labels)
    print(f"wrote labels of {len(report.done)} shapes to {report['out']}, failed {len(report.failed)}")
    return 0 if not report["failed"] else 1


def cmd_transfer_keypoints(args: argparse.Namespace) -> int:
    from genanalysis.transfer.stage import transfer_keypoints

    cfg = _transfer_config(args)
    report = transfer_keypoints(args.workspace, cfg, args.source, args.keypoints)
    print(f"wrote keypoints of {len(report.done)} shapes to {report['out']}, failed {len(report.failed)}")
    return 0 if not report["failed"] else 1


def cmd_transfer_attribute(args: argparse.Namespace) -> int:
    from genanalysis.transfer.stage import transfer_attribute

    cfg = _transfer_config(args)
    report = transfer_attribute(args.workspace, cfg, args.source, args.values, on=args.on, name=args.name)
    print(f"wrote {report['on']} values of {len(report.done)} shapes to {report['out']}, "
          f"failed {len(report.failed)}")
    return 0 if not report["failed"] else 1


def cmd_run(args: argparse.Namespace) -> int:
    from genanalysis.pipeline import run_pipeline, summarize_metrics

    cfg = _resolve_config(args, args.workspace)
    results = run_pipeline(args.data, args.workspace, cfg, force=args.force)
    print(summarize_metrics(args.workspace))
    ws = Path(args.workspace)
    print(f"results in {ws}: metrics.json, segmentation/export/<id>.txt (a part label per input face or point), "
          f"matches/ (correspondences); see them with `genanalysis report --workspace {ws}`")
    # Skipped shapes or pairs were reported one line each; the rest of the collection was processed.
    skipped = {r.name: len(r.failed) for r in results if r.failed}
    if skipped:
        print("skipped: " + ", ".join(f"{n} {name}" for name, n in skipped.items()) + " (messages above)")
        return EXIT_SKIPPED
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from genanalysis.viz.report import report_stage

    _workspace_of(args)
    result = report_stage(args.workspace, out=args.out, compare=args.compare, shape=args.shape,
                          sample=args.sample, max_shapes=args.max_shapes, size=args.size)
    print(f"wrote {result.index} ({len(result.sections)} sections, {result.images} embedded pictures, "
          f"{len(result.notes)} notes); open it in a browser")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from genanalysis.viz.figures import render_stage

    _workspace_of(args)
    out = args.out or str(Path(args.workspace) / "render" / f"{args.shape}_{args.what}.png")
    path = render_stage(args.workspace, args.shape, args.what, out, target=args.target,
                        index=args.index, size=args.size)
    print(f"wrote {path}")
    return 0


# ---------------------------------------------------------------------- parser
def _ws_command(sub, name: str, help: str, shapes: str | None = None, shard: bool = False,
                config: bool = True) -> argparse.ArgumentParser:
    """A subcommand that works on a workspace given as ``--workspace WS``; with ``shapes`` (what
    the default selection is) a ``--shapes`` list, with ``shard`` the ``--shard i/N`` option."""
    p = sub.add_parser(name, help=help)
    p.add_argument("--workspace", required=True, metavar="WS", help="the workspace folder (made by prepare or run)")
    if shapes is not None:
        p.add_argument("--shapes", help=f"comma-separated ids (default: {shapes})")
    if config:
        _add_config_args(p)
    if shard:
        _add_shard_args(p)
    return p


def _add_workspace_positional(p: argparse.ArgumentParser) -> None:
    """``--workspace WS`` like every other command, the positional WS kept as an alias."""
    p.add_argument("workspace_positional", nargs="?", metavar="WS", help="the workspace (same as --workspace)")
    p.add_argument("--workspace", metavar="WS", help="the workspace")


def _workspace_of(args: argparse.Namespace) -> None:
    given = [w for w in (args.workspace_positional, args.workspace) if w]
    if not given:
        raise ConfigError("give the workspace: --workspace WS")
    if len(given) == 2 and given[0] != given[1]:
        raise ConfigError(f"two different workspaces given: {given[0]} and {given[1]}")
    args.workspace = given[0]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="genanalysis", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"genanalysis {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("info", help="detect the format of a file or dataset folder and summarise it")
    p.add_argument("path", help="a mesh or point-cloud file, a dataset folder, or builtin:<family>[:<count>]")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-check", action="store_true", help="list a folder's shapes without reading each one")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("make-shapes", help="write a procedural shape family with exact ground truth")
    p.add_argument("--family", required=True, choices=["chair", "table", "airplane", "lamp", "mug"],
                   help="the shape family")
    p.add_argument("--count", type=int, default=16, help="number of shapes (default 16)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the shape parameters (default 0)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for the meshes, labels, keypoints and manifest.json")
    p.set_defaults(func=cmd_make_shapes)

    p = _ws_command(sub, "prepare", help="normalise shapes and sample SDF values into a workspace", shard=True)
    p.add_argument("data", help="dataset folder, file, or builtin:<family>[:<count>]")
    p.add_argument("--test-count", type=int, metavar="N",
                   help="last N shapes (id order) form the test split, unless the source has official splits")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.set_defaults(func=cmd_prepare)

    p = _ws_command(sub, "train", help="train the auto-decoder (Stage I)")
    p.add_argument("--max-steps", type=int, help="stop after this many steps in total")
    p.add_argument("--resume", action="store_true",
                   help="continue from WS/checkpoints/last.pt (or the newest step_<k>.pt that loads)")
    p.add_argument("--force", action="store_true", help="train from step 0, removing the checkpoints already there")
    p.set_defaults(func=cmd_train)

    p = _ws_command(sub, "fit", "fit latent codes of shapes with the weights frozen", shapes="the test split",
                    shard=True)
    p.set_defaults(func=cmd_fit)

    p = _ws_command(sub, "reconstruct", "marching-cubes meshes of g(., z) = 0", shapes="all with a code", shard=True)
    p.add_argument("--resolution", type=int, help="grid resolution (default: the config's)")
    p.set_defaults(func=cmd_reconstruct)

    p = _ws_command(sub, "interpolate", help="meshes along the segment between two shapes' codes")
    p.add_argument("--source", required=True, metavar="ID", help="shape id at t = 0")
    p.add_argument("--target", required=True, metavar="ID", help="shape id at t = 1")
    p.add_argument("--steps", type=int, default=5, help="meshes along the code segment, ends included (default 5)")
    p.add_argument("--out", help="folder (default: WS/interpolations/<src>__<tgt>)")
    p.set_defaults(func=cmd_interpolate)

    p = _ws_command(sub, "evaluate", help="compute a metric and add it to WS/metrics.json")
    p.add_argument("--protocol", "--metric", dest="protocol", default="chamfer-l2",
                   help=f"one of {', '.join(PROTOCOL_NAMES)} (default chamfer-l2, alias chamfer)")
    p.add_argument("--gt", help="ground-truth folder where the protocol needs one")
    p.set_defaults(func=cmd_evaluate)

    p = _ws_command(sub, "tto", "test-time optimisation around the fitted test codes", shapes="the test split")
    p.add_argument("--no-weighting", action="store_true", help="ablation: w = 1 in the ball")
    p.set_defaults(func=cmd_tto)

    p = _ws_command(sub, "analyze", "Stage II: variation fields and distance matrix D per shape",
                    shapes="all with a code", shard=True)
    p.set_defaults(func=cmd_analyze)

    p = _ws_command(sub, "match", help="Stage III: dense correspondences with confidence between shapes", shard=True)
    p.add_argument("--pairs", metavar="A:B,C:D",
                   help="ordered pairs (default: each shape's match.neighbours nearest codes, both directions)")
    p.set_defaults(func=cmd_match)

    p = _ws_command(sub, "segment", help="Stage IV: consistent part labels over the analysed collection")
    p.add_argument("--parts", type=int, metavar="K", help="number of parts (default: the config's, else automatic)")
    p.add_argument("--force", action="store_true", help="redo even if the segmentation is up to date")
    p.set_defaults(func=cmd_segment)

    p = _ws_command(sub, "export-labels", config=False, help="write <id>.txt, one part label per input point or face")
    p.add_argument("--out", metavar="DIR", help="folder (default: WS/segmentation/export)")
    p.set_defaults(func=cmd_export_labels)

    p = _ws_command(sub, "transfer-labels", help="carry part labels of source shapes to every other shape")
    p.add_argument("--source", required=True, metavar="ID[,ID...]", help="labelled source shape(s)")
    p.add_argument("--labels", required=True, metavar="DIR", help="folder of <id>.txt, one label per input point/face")
    p.add_argument("--no-match", action="store_true", help="do not run missing source->target matches (error)")
    p.set_defaults(func=cmd_transfer_labels)

    p = _ws_command(sub, "transfer-keypoints", help="carry keypoints of a source shape to every other shape")
    p.add_argument("--source", required=True, metavar="ID", help="the labelled source shape")
    p.add_argument("--keypoints", required=True, metavar="FILE.json",
                   help='{"keypoints": [{"name"/"semantic_id", "xyz"}]} or KeypointNet annotations')
    p.add_argument("--no-match", action="store_true", help="do not run missing source->target matches (error)")
    p.set_defaults(func=cmd_transfer_keypoints)

    p = _ws_command(sub, "transfer-attribute", help="carry a per-point/vertex/face array of a source to every other shape")
    p.add_argument("--source", required=True, metavar="ID", help="the labelled source shape")
    p.add_argument("--values", required=True, metavar="FILE.npy", help="one row per input point/vertex (or face)")
    p.add_argument("--on", choices=["points", "vertices", "faces"], help="what the rows are (default: by count)")
    p.add_argument("--name", help="output name (default: the file's stem)")
    p.add_argument("--no-match", action="store_true", help="do not run missing source->target matches (error)")
    p.set_defaults(func=cmd_transfer_attribute)

    p = _ws_command(sub, "run", help="all stages end to end, resuming whatever is already done")
    p.add_argument("--data", required=True, help="dataset folder or builtin:<family>[:<count>]")
    p.add_argument("--force", action="store_true", help="redo every stage")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("report", help="write one self-contained, interactive HTML file of a workspace's results "
                                      "(WS/report.html; opens offline in any browser)")
    _add_workspace_positional(p)
    p.add_argument("--out", metavar="FILE.html", help="the report file (default: WS/report.html)")
    p.add_argument("--compare", metavar="WS_NR", help="workspace trained without the regulariser, to compare")
    p.add_argument("--shape", help="shape of the vector-field section (default: the first analysed)")
    p.add_argument("--sample", type=int, default=0, help="sample index i of the distance row D(i, .)")
    p.add_argument("--max-shapes", type=int, default=48, help="shapes shown in the 3-D collection view")
    p.add_argument("--size", type=int, default=240, help="side in pixels of the interpolation pictures (2/3 of it)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("render", help="one PNG of one shape's stage output")
    _add_workspace_positional(p)
    p.add_argument("--shape", required=True, metavar="ID", help="the shape to draw")
    p.add_argument("--what", required=True, choices=["labels", "weights", "field", "recon", "distance"],
                   help="part labels, match weights, a tangent-space field, the reconstruction, or a row of D")
    p.add_argument("--out", metavar="FILE.png", help="the picture (default WS/render/<shape>_<what>.png)")
    p.add_argument("--target", metavar="ID", help="match target for --what weights (default: the best)")
    p.add_argument("--index", type=int, default=0, help="field index (field) or sample index (distance)")
    p.add_argument("--size", type=int, default=320, help="picture side in pixels")
    p.set_defaults(func=cmd_render)

    return parser


def main(argv: list[str] | None = None) -> int:
    # Idle OpenMP threads that busy-wait compete with NumPy/SciPy for the cores
    # (measured ~5x slower training on 2 cores); must be set before torch loads.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    parser = build_parser()
    args = parser.parse_args(argv)
    from genanalysis import progress

    progress.QUIET = bool(getattr(args, "quiet", False))
    try:
        return int(args.func(args) or 0)
    except GenAnalysisError as err:
        print(f"genanalysis: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("genanalysis: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed by its reader (e.g. `| head`): stop quietly
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
