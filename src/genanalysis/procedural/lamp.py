"""Lamp family: a standing lamp (base and vertical pole), an arm lamp (base, pole,
elbow, arm tube, hanger) or a hanging lamp (ceiling canopy and cord), with a hollow
cone, cylinder or dome shade open at the bottom and a bulb inside.

Parts use the ShapeNetPart lamp names base, lampshade, canopy, tube (pole, arm and
cord are tubes; ShapeNetPart has no bulb part, the bulb is labelled lampshade but is
its own instance ``bulb``). The shade's inner surface comes from the subtracted
cavity parts (``lampshade_inner``; ``lampshade_dome_inner`` and ``lampshade_dome_cut``
for the dome, whose keys differ from the frustum shade's since the two do not
correspond point by point). Front is +z.
"""

from __future__ import annotations

import numpy as np

from genanalysis.procedural.draft import Draft, KeypointSpec, choice, uniform
from genanalysis.procedural.parts import PartSpec, affine, box_frame, segment_frame

KEYPOINT_NAMES = (
    "base_top_front", "base_top_back", "base_top_left", "base_top_right",
    "lampshade_rim_front", "lampshade_rim_back", "lampshade_rim_left", "lampshade_rim_right",
    "bulb_front", "canopy_top",
)
_DIRS = (("front", (0.0, 0.5)), ("back", (0.0, -0.5)), ("left", (0.5, 0.0)), ("right", (-0.5, 0.0)))


def sample_lamp(rng: np.random.Generator) -> Draft:
    """Sample one lamp (see the module docstring)."""
    mount = choice(rng, ("stand", "arm", "hanging"), p=(0.45, 0.3, 0.25))
    base_shape = choice(rng, ("disk", "box", "cone"))
    shade_shape = choice(rng, ("cone", "cylinder", "dome"))
    bw, bh = uniform(rng, 0.22, 0.38), uniform(rng, 0.03, 0.08)
    pd, ph = uniform(rng, 0.02, 0.04), uniform(rng, 0.45, 0.75)
    sd, sh = uniform(rng, 0.24, 0.4), uniform(rng, 0.15, 0.28)
    st, tc = uniform(rng, 0.008, 0.015), uniform(rng, 0.015, 0.03)
    params = {"mount": mount, "shade_shape": shade_shape, "shade_diameter": sd, "shade_height": sh,
              "shade_thickness": st}
    kps = []
    base = None
    if mount != "hanging":
        params.update(base_shape=base_shape, base_width=bw, base_height=bh, pole_diameter=pd, pole_height=ph)
        if base_shape == "disk":
            base = PartSpec("base", "base", "cylinder", box_frame((0, bh / 2, 0), (bw, bh, bw)),
                            taper=uniform(rng, 0.85, 1.0), op="post")
        elif base_shape == "box":
            base = PartSpec("base", "base", "box", box_frame((0, bh / 2, 0), (bw, bh, bw * uniform(rng, 0.7, 1.0))),
                            op="post")
        else:
            bh *= uniform(rng, 1.5, 2.5)
            params["base_height"] = bh
            base = PartSpec("base", "base", "cylinder", box_frame((0, bh / 2, 0), (bw, bh, bw)),
                            taper=uniform(rng, 0.3, 0.6), op="post")
        kps += [KeypointSpec(f"base_top_{n}", "base", (x, 0.5, z)) for n, (x, z) in _DIRS]

    y_pole = bh + ph
    if mount == "arm":
        ax, ay = sd / 2 + uniform(rng, 0.05, 0.15), uniform(rng, -0.05, 0.15)
        ad = pd * uniform(rng, 0.7, 1.0)
        params.update(arm_reach=ax, arm_rise=ay, arm_diameter=ad)
        top = np.array([0.0, y_pole + ay, ax])
    elif mount == "stand":
        top = np.array([0.0, y_pole, 0.0])
    else:
        top = np.array([0.0, sh, 0.0])
    y_top, y_bot = float(top[1]), float(top[1]) - sh
    cx, cz = float(top[0]), float(top[2])

    parts = []
    if shade_shape == "dome":
        wall = st
        parts.append(PartSpec("lampshade_dome", "lampshade", "sphere",
                              affine((cx, y_bot, cz), [(sd, 0, 0), (0, 2 * sh, 0), (0, 0, sd)])))
        a_in, b_in = sd / 2 - st, sh - st
        parts.append(PartSpec("lampshade_dome_inner", "lampshade", "sphere",
                              affine((cx, y_bot, cz), [(2 * a_in, 0, 0), (0, 2 * b_in, 0), (0, 0, 2 * a_in)]),
                              op="sub"))
        parts.append(PartSpec("lampshade_dome_cut", "lampshade", "box",
                              box_frame((cx, y_bot + 0.1 * st - 0.6 * sh, cz), (1.2 * sd, 1.2 * sh, 1.2 * sd)),
                              op="sub"))
        rb = min(uniform(rng, 0.03, 0.06), 0.7 * a_in ** 2 / b_in)
        kps += [KeypointSpec(f"lampshade_rim_{n}", "lampshade_dome", (x, 0.0, z)) for n, (x, z) in _DIRS]

        def outer_height(rho: float) -> float:
            return y_bot + sh * float(np.sqrt(max(0.0, 1 - (2 * rho / sd) ** 2)))
    else:
        wall = tc
        taper = uniform(rng, 0.35, 0.7) if shade_shape == "cone" else uniform(rng, 0.9, 1.1)
        params["shade_taper"] = taper
        parts.append(PartSpec("lampshade", "lampshade", "cylinder", box_frame((cx, y_bot + sh / 2, cz), (sd, sh, sd)),
                              taper=taper))

        def radius(y: float) -> float:
            return sd / 2 * (1 + (taper - 1) * (y - y_bot) / sh)

        yb, yt = y_bot - 0.01, y_top - tc
        ri_b, ri_t = radius(yb) - st, radius(yt) - st
        parts.append(PartSpec("lampshade_inner", "lampshade", "cylinder",
                              box_frame((cx, (yb + yt) / 2, cz), (2 * ri_b, yt - yb, 2 * ri_b)), taper=ri_t / ri_b,
                              op="sub"))
        rb = min(uniform(rng, 0.03, 0.06), 0.7 * ri_t)
        kps += [KeypointSpec(f"lampshade_rim_{n}", "lampshade", (x, -0.5, z)) for n, (x, z) in _DIRS]

        def outer_height(rho: float) -> float:
            return y_top

    params["bulb_radius"] = rb
    # everything else is added after the cavity is cut, so the pole may run inside the shade
    if base is not None:
        parts.append(base)
    if mount == "arm":
        elbow = np.array([0.0, y_pole, 0.0])
        parts.append(PartSpec("pole", "tube", "cylinder", segment_frame((0, bh / 2, 0), elbow, pd, pd), op="post"))
        parts.append(PartSpec("elbow", "tube", "sphere", affine(elbow, np.eye(3) * 1.5 * pd), op="post"))
        parts.append(PartSpec("arm", "tube", "cylinder", segment_frame(elbow, top, ad, ad), op="post"))
        parts.append(PartSpec("hanger", "tube", "sphere", affine(top, np.eye(3) * 1.6 * pd), op="post"))
    elif mount == "stand":
        pole_top = min(y_top - 0.5 * wall, outer_height(pd / 2) - 0.25 * wall)
        parts.append(PartSpec("pole", "tube", "cylinder", segment_frame((0, bh / 2, 0), (0, pole_top, 0), pd, pd),
                              op="post"))
    else:
        cord_d, cord_len = uniform(rng, 0.008, 0.015), uniform(rng, 0.2, 0.5)
        cd, ct = uniform(rng, 0.08, 0.15), uniform(rng, 0.02, 0.04)
        params.update(cord_diameter=cord_d, cord_length=cord_len, canopy_diameter=cd, canopy_thickness=ct)
        ceiling = y_top + cord_len
        parts.append(PartSpec("cord", "tube", "cylinder",
                              segment_frame((cx, y_top - 0.5 * wall, cz), (cx, ceiling - ct / 2, cz), cord_d, cord_d),
                              op="post"))
        parts.append(PartSpec("canopy", "canopy", "cylinder", box_frame((cx, ceiling - ct / 2, cz), (cd, ct, cd)),
                              taper=uniform(rng, 1.0, 1.4), op="post"))
        kps.append(KeypointSpec("canopy_top", "canopy", (0.0, 0.5, 0.0)))
    bulb_y = y_top - wall - rb + 0.5 * wall
    parts.append(PartSpec("bulb", "lampshade", "sphere", affine((cx, bulb_y, cz), np.eye(3) * 2 * rb), op="post"))
    kps.append(KeypointSpec("bulb_front", "bulb", (0.0, 0.0, 0.5)))
    return Draft(parts, kps, params)
