"""ShapeNetPart: co-segmentation, 5-shot label transfer and Chamfer distance, beside the paper's numbers.

    python bench/shapenetpart.py --out /tmp/bench_snp --preset cpu            # the copy in ../shared/data
    python bench/shapenetpart.py --root DIR --out /tmp/bench_snp --preset cpu \\
        --categories Chair,Table,Airplane --keypoints KEYPOINTNET/annotations/chair.json   # a full copy
    python bench/shapenetpart.py --out /tmp/bench_snp_tiny --preset tiny --limit 2 --categories Table  # quick check

``--root`` is a ShapeNetPart folder in either layout (benchmark_v0 ``<synset>/points/*.pts``
+ ``points_label/*.seg``, or v0_normal ``<synset>/*.txt``) with its
``synsetoffset2category.txt`` and ``train_test_split/``; the default is the v0_normal copy
in ../shared/data (2 Table and 2 Skateboard shapes: the other categories have fewer than
2 shapes there and are skipped with a line saying so). One generator per category,
trained on the category's official train (+val) shapes, the test shapes fitted; all
analysed, matched and co-segmented. Tables per category and variant (full, NR,
No-TanAnal), with the paper's figures (DESIGN §9) beside ours:
- coseg-daenet / coseg-vote mIoU x 100 (paper: GenAnalysis, coseg-daenet protocol);
- label-transfer-pdc mIoU x 100 (5 sources, greedy part cover; paper: Ours, Ours-NR);
  ``frame-nn``: the non-learned baseline (votes in the common normalised frame);
- chamfer-l2 x 1e3 (reconstructions against the input points, normalised frame;
  the paper reports DIF-Net's variant, so compare with care);
- with ``--keypoints annotations/<cat>.json`` (KeypointNet), pck-keypointnet at 0.01 and
  0.02 for the category whose synset the annotations name (paper: chair 34.9/58.6,
  table 43.1/64.2, airplane 40.5/67.8); its shapes are matched by model id.
``--limit N``: first N shapes of each category (id order). Resumable.
"""

from __future__ import annotations

from pathlib import Path

import _realbench as rb

COSEG_PAPER = {"Chair": 88.4, "Table": 82.6, "Airplane": 79.1}
TRANSFER_PAPER = {"Chair": (82.6, 80.3), "Table": (73.0, 70.0), "Airplane": (73.3, 70.7)}  # (Ours, Ours-NR)
CHAMFER_PAPER = {"Chair": 0.865, "Table": 1.246, "Airplane": 0.235}
PCK_PAPER = {"Chair": (34.9, 58.6), "Table": (43.1, 64.2), "Airplane": (40.5, 67.8)}  # PCK x100 at 0.01, 0.02


def synsets(root: Path) -> dict[str, str]:
    """Category name -> synset, from synsetoffset2category.txt."""
    path = root / "synsetoffset2category.txt"
    if not path.is_file():
        raise SystemExit(f"{path}: missing (is --root a ShapeNetPart folder?)")
    return dict(line.split()[:2] for line in path.read_text().splitlines() if line.strip())


def keypoint_synset(path: Path) -> str:
    """The one class_id of a KeypointNet annotation file."""
    from genanalysis.io.keypointnet import read_annotations

    classes = {str(a["class_id"]) for a in read_annotations(path)}
    if len(classes) != 1:
        raise SystemExit(f"{path}: expected annotations of one category, found class ids {sorted(classes)}")
    return classes.pop()


def subset(root: Path, dst: Path, synset: str, limit: int | None) -> int:
    """Links to one category's first ``limit`` shapes (either layout) and the split files; returns the count."""
    rb.link(root / "synsetoffset2category.txt", dst / "synsetoffset2category.txt")
    rb.link(root / "train_test_split", dst / "train_test_split")
    folder = root / synset
    if (folder / "points").is_dir():
        shapes = sorted((folder / "points").glob("*.pts"))[:limit] if limit else sorted((folder / "points").glob("*.pts"))
        for pts in shapes:
            rb.link(pts, dst / synset / "points" / pts.name)
            seg = folder / "points_label" / f"{pts.stem}.seg"
            if seg.is_file():
                rb.link(seg, dst / synset / "points_label" / seg.name)
    else:
        shapes = sorted(folder.glob("*.txt"))[:limit] if limit else sorted(folder.glob("*.txt"))
        for txt in shapes:
            rb.link(txt, dst / synset / txt.name)
    return len(shapes)


def main() -> None:
    p = rb.parser(__doc__)
    p.add_argument("--root", help="ShapeNetPart folder (either layout; default: the v0_normal copy in ../shared/data)",
                   default=str(rb.DATA / "shapenetpart" / "shapenetcore_partanno_segmentation_benchmark_v0_normal"))
    p.add_argument("--categories", default="all", help="comma-separated names, or all (the paper: Chair,Table,Airplane)")
    p.add_argument("--keypoints", help="KeypointNet annotations/<category>.json: adds pck-keypointnet for its category")
    args = p.parse_args()
    root, out = Path(args.root), Path(args.out)
    names = synsets(root)
    kp_synset = keypoint_synset(Path(args.keypoints)) if args.keypoints else None
    rows, pck_rows = [], []
    for cat in names if args.categories == "all" else [c for c in args.categories.split(",") if c]:
        if cat not in names:
            raise SystemExit(f"unknown category {cat!r} (known: {', '.join(names)})")
        data = out / "data" / cat
        if subset(root, data, names[cat], args.limit) < 2:
            print(f"{cat}: fewer than 2 shapes under {root / names[cat]}, skipped")
            continue
        protocols = [("label-transfer-pdc", None)]
        if kp_synset == names[cat]:
            protocols.append(("pck-keypointnet", args.keypoints))
        results = rb.run_collection(data, out, cat, args, protocols)
        for variant, res in results.items():
            m = res["metrics"]
            if kp_synset == names[cat]:
                pck = m.get("pck-keypointnet", {})
                paper_pck = PCK_PAPER.get(cat, (None, None)) if variant == "full" else (None, None)
                pck_rows.append({"category": cat, "variant": variant, "preset": args.preset, "train": res["train"],
                                 "test": res["test"], "PCK@0.01": rb.metric(pck, "pck_01"),
                                 "PCK@0.02": rb.metric(pck, "pck_02"), "paper @0.01": paper_pck[0],
                                 "paper @0.02": paper_pck[1]})
            lt = m.get("label-transfer-pdc", {})
            paper_lt = TRANSFER_PAPER.get(cat, (None, None))
            rows.append({"category": cat, "variant": variant, "preset": args.preset, "train": res["train"],
                         "test": res["test"], "coseg-daenet": rb.metric(m.get("coseg-daenet")),
                         "coseg-vote": rb.metric(m.get("coseg-vote")),
                         "paper coseg": COSEG_PAPER.get(cat) if variant == "full" else None,
                         "transfer": rb.metric(lt), "frame-nn": rb.metric(lt, "baseline"),
                         "paper transfer": paper_lt[1] if variant == "NR" else paper_lt[0] if variant == "full" else None,
                         "CD x1e3": rb.metric(m.get("chamfer-l2"), scale=1e3),
                         "paper CD": CHAMFER_PAPER.get(cat) if variant == "full" else None,
                         "minutes": res["seconds"] / 60, "note": res.get("note", "")})
    fmt = {k: ".1f" for k in ("coseg-daenet", "coseg-vote", "paper coseg", "transfer", "frame-nn", "paper transfer",
                              "minutes")} | {"CD x1e3": ".3f", "paper CD": ".3f"}
    rb.print_table("ShapeNetPart (mIoU x 100, CD x 1e3; train/test = the generator's split sizes; paper: DESIGN §9, "
                   "mean over 15 categories 80.1 co-seg)", rows, floatfmt=fmt)
    if args.keypoints:
        rb.print_table("pck-keypointnet (PCK x 100 at geodesic 0.01 / 0.02; paper: DESIGN §9)", pck_rows)


if __name__ == "__main__":
    main()
