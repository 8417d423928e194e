"""COSEG (MeshCNN's copy: chairs, vases, aliens): co-segmentation and 5-shot label transfer.

    python bench/coseg.py --out /tmp/bench_coseg --preset cpu [--data ../shared/data/coseg/meshcnn]
    python bench/coseg.py --out /tmp/bench_coseg --sets coseg_vases --set segment.num_parts=4   # K fixed
    python bench/coseg.py --out /tmp/bench_coseg_tiny --preset tiny --limit 3     # quick check

One generator per set, trained on its official train meshes (codes of the test meshes
fitted, then TTO); every mesh is analysed, matched and co-segmented. Tables, per set
and variant (full, NR, No-TanAnal):
- coseg-vote / coseg-daenet: exported per-face labels against the per-face ground
  truth (MeshCNN's edge labels converted by the reader), mIoU x 100;
- label-transfer-pdc: 5 labelled sources (a greedy part cover), labels carried to every
  other mesh through the matches, per-shape mIoU over present parts; ``frame-nn``, the
  non-learned baseline, votes from the sources' faces in the common normalised frame.
``--limit N`` keeps the first N meshes of each set (train first, then test). Resumable: a
rerun with another ``segment.*`` setting redoes only Stage IV and the evaluation (the
ground-truth part counts are 3 for chairs, 4 for vases and aliens).
"""

from __future__ import annotations

from pathlib import Path

import _realbench as rb

SETS = ("coseg_chairs", "coseg_vases", "coseg_aliens")


def subset(src: Path, dst: Path, limit: int | None) -> None:
    """Links to the set's train/test meshes (the first ``limit`` overall) and its label folders."""
    meshes = [m for split in ("train", "test") for m in sorted((src / split).glob("*.obj"))]
    for m in meshes[:limit] if limit else meshes:
        rb.link(m, dst / m.parent.name / m.name)
    for folder in ("seg", "sseg"):
        if (src / folder).is_dir():
            rb.link(src / folder, dst / folder)


def main() -> None:
    p = rb.parser(__doc__)
    p.add_argument("--data", default=str(rb.DATA / "coseg" / "meshcnn"), help="folder holding coseg_<set>/")
    p.add_argument("--sets", default=",".join(SETS))
    args = p.parse_args()
    out = Path(args.out)
    rows = []
    for name in [s for s in args.sets.split(",") if s]:
        data = out / "data" / name
        subset(Path(args.data) / name, data, args.limit)
        results = rb.run_collection(data, out, name, args, [("label-transfer-pdc", None)])
        for variant, res in results.items():
            m = res["metrics"]
            lt = m.get("label-transfer-pdc", {})
            rows.append({"set": name, "variant": variant, "preset": args.preset, "train": res["train"],
                         "test": res["test"], "coseg-vote": rb.metric(m.get("coseg-vote")),
                         "coseg-daenet": rb.metric(m.get("coseg-daenet")),
                         "transfer (5-shot)": rb.metric(lt), "frame-nn": rb.metric(lt, "baseline"),
                         "CD x1e3": rb.metric(m.get("chamfer-l2"), scale=1e3), "minutes": res["seconds"] / 60,
                         "note": res.get("note", "")})
    rb.print_table("COSEG MeshCNN (mIoU x 100; train/test = shapes in the generator's train and test splits)", rows,
                   floatfmt={"CD x1e3": ".3f"} | {k: ".1f" for k in ("coseg-vote", "coseg-daenet",
                                                                     "transfer (5-shot)", "frame-nn", "minutes")})


if __name__ == "__main__":
    main()
