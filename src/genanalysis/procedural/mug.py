"""Mug family: a hollow, possibly tapered cylindrical body with a bottom, and a ring
(half torus) or square (three bars) handle on the +x side.

Parts use the ShapeNetPart mug names handle, body. The inner wall and the inner
bottom are the faces of the subtracted cavity ``body_inner`` (label body); the handle
is added before the cavity is cut, so nothing of it shows inside the mug.
"""

from __future__ import annotations

import numpy as np

from genanalysis.procedural.draft import Draft, KeypointSpec, choice, uniform
from genanalysis.procedural.parts import PartSpec, TORUS_MAJOR, affine, box_frame

KEYPOINT_NAMES = (
    "rim_front", "rim_back", "rim_left", "rim_right", "bottom_center", "inner_bottom_center",
    "handle_outer", "handle_upper", "handle_lower",
)


def sample_mug(rng: np.random.Generator) -> Draft:
    """Sample one mug (see the module docstring)."""
    r, height = uniform(rng, 0.22, 0.32), uniform(rng, 0.45, 0.75)
    taper = uniform(rng, 0.8, 1.2)
    wall, bottom = uniform(rng, 0.02, 0.045), uniform(rng, 0.03, 0.07)
    handle = choice(rng, ("ring", "square"), p=(0.65, 0.35))
    y_hi, y_lo = height * uniform(rng, 0.7, 0.85), height * uniform(rng, 0.15, 0.35)
    reach, depth = uniform(rng, 0.1, 0.2), uniform(rng, 0.035, 0.07)
    params = {"radius": r, "height": height, "taper": taper, "wall": wall, "bottom": bottom, "handle": handle,
              "handle_top": y_hi, "handle_bottom": y_lo, "handle_reach": reach, "handle_depth": depth}

    def radius(y: float) -> float:
        return r * (1 + (taper - 1) * y / height)

    parts = [PartSpec("body", "body", "cylinder", box_frame((0, height / 2, 0), (2 * r, height, 2 * r)), taper=taper)]
    yb, yt = bottom, height + 0.01
    rb, rt = radius(yb) - wall, radius(yt) - wall
    parts.append(PartSpec("body_inner", "body", "cylinder", box_frame((0, (yb + yt) / 2, 0), (2 * rb, yt - yb, 2 * rb)),
                          taper=rt / rb, op="sub"))
    kps = [KeypointSpec(f"rim_{n}", "body", (x, 0.5, z)) for n, (x, z) in
           (("front", (0, 0.5)), ("back", (0, -0.5)), ("left", (0.5, 0)), ("right", (-0.5, 0)))]
    kps += [KeypointSpec("bottom_center", "body", (0.0, -0.5, 0.0)),
            KeypointSpec("inner_bottom_center", "body_inner", (0.0, -0.5, 0.0))]

    r_span = (radius(y_lo), radius(y_hi))
    x_in, x_out = 0.5 * min(r_span), max(r_span) + reach
    if handle == "ring":
        sx, sy, sz = (x_out - x_in) / 0.5, (y_hi - y_lo) / (2 * TORUS_MAJOR), depth / 0.12
        parts.append(PartSpec("handle", "handle", "half_torus",
                              affine((x_in, (y_hi + y_lo) / 2, 0), [(sx, 0, 0), (0, sy, 0), (0, 0, sz)])))
        c30, s30 = 0.5 * np.cos(np.pi / 6), 0.5 * np.sin(np.pi / 6)
        kps += [KeypointSpec("handle_outer", "handle", (0.5, 0.0, 0.0)),
                KeypointSpec("handle_upper", "handle", (c30, s30, 0.0)),
                KeypointSpec("handle_lower", "handle", (c30, -s30, 0.0))]
    else:
        ht = uniform(rng, 0.03, 0.06)
        params["handle_thickness"] = ht
        for key, y in (("handle_top", y_hi), ("handle_bottom", y_lo)):
            frame = box_frame(((x_in + x_out) / 2, y, 0), (x_out - x_in, ht, depth))
            parts.append(PartSpec(key, "handle", "box", frame))
        parts.append(PartSpec("handle_side", "handle", "box",
                              box_frame((x_out - ht / 2, (y_hi + y_lo) / 2, 0), (ht, y_hi - y_lo + ht, depth))))
        kps += [KeypointSpec("handle_outer", "handle_side", (0.5, 0.0, 0.0)),
                KeypointSpec("handle_upper", "handle_side", (0.5, 0.3, 0.0)),
                KeypointSpec("handle_lower", "handle_side", (0.5, -0.3, 0.0))]
    return Draft(parts, kps, params)
