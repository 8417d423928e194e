"""Is procedural generation repeatable? Generate shapes of every family several times in one process.

    python bench/procedural_repeat.py [--repeats 5] [--count 4] [--seed 11]

Prints how many of the shapes came out with other vertices or faces on a later generation
(manifold3d's parallel union; run it beside another busy process to load the machine).
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

from genanalysis.procedural import FAMILY_NAMES, generate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--count", type=int, default=4, help="shapes per family")
    p.add_argument("--seed", type=int, default=11)
    args = p.parse_args()
    digests: dict[tuple[str, int], set[str]] = {}
    for _ in range(args.repeats):
        for family in FAMILY_NAMES:
            for i in range(args.count):
                shape = generate(family, args.seed, i)
                data = np.ascontiguousarray(shape.vertices).tobytes() + np.ascontiguousarray(shape.faces).tobytes()
                digests.setdefault((family, i), set()).add(hashlib.sha256(data).hexdigest())
    changed = sorted(f"{f}:{i}" for (f, i), d in digests.items() if len(d) > 1)
    print(f"{len(changed)} of {len(digests)} shapes changed over {args.repeats} generations"
          + (f": {', '.join(changed)}" if changed else ""))


if __name__ == "__main__":
    main()
