"""BSRC surface-region transfer (region-transfer-bsrc) with the full method, NR and No-TanAnal.

    python bench/bsrc.py --out /tmp/bench_bsrc --preset cpu [--data ../shared/data/bsrc/dataset]
    python bench/bsrc.py --out /tmp/bench_bsrc_tiny --preset tiny --limit 2      # quick check

One generator per category (Chair, Car, plane), trained on all of its objects (BSRC
has no split), then Stages II-III; every object's 8 regions are carried to every other
object of the category through the matches and scored by IoU with its own regions.
``frame-nn`` is the non-learned baseline: the same vote from the source's points in
the common normalised frame, no correspondence. No-TanAnal changes only Stage IV, so
its region figures equal the full method's (listed for completeness). Resumable.
"""

from __future__ import annotations

from pathlib import Path

import _realbench as rb

CATEGORIES = ("Chair", "Car", "plane")


def main() -> None:
    p = rb.parser(__doc__)
    p.add_argument("--data", default=str(rb.DATA / "bsrc" / "dataset"), help="BSRC dataset/ folder")
    p.add_argument("--categories", default=",".join(CATEGORIES))
    args = p.parse_args()
    out = Path(args.out)
    rows = []
    for cat in [c for c in args.categories.split(",") if c]:
        objects = sorted(d for d in (Path(args.data) / cat).iterdir() if (d / "obj_pcd.ply").is_file())
        objects = objects[: args.limit] if args.limit else objects
        subset = out / "data" / cat
        for d in objects:
            rb.link(d, subset / cat / d.name)
        results = rb.run_collection(subset, out, cat, args, [("region-transfer-bsrc", None)])
        for variant, res in results.items():
            entry = res["metrics"].get("region-transfer-bsrc", {})
            rows.append({"category": cat, "variant": variant, "preset": args.preset, "objects": res["train"],
                         "test": res["test"], "pairs": len(entry.get("per_pair", {})),
                         "region mIoU": rb.metric(entry), "frame-nn": rb.metric(entry, "baseline"),
                         "minutes": res["seconds"] / 60, "note": res.get("note", "")})
    rb.print_table("region-transfer-bsrc (IoU x 100; objects = shapes the generator was trained on)", rows)


if __name__ == "__main__":
    main()
