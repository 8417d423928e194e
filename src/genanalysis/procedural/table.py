"""Table family: a rectangular or round top on four legs (optional apron or low
stretchers as support bars) or on a pedestal (column and base, optional flange).

Parts use the ShapeNetPart table names desktop, leg, support. Front is +z, left +x.
"""

from __future__ import annotations

import numpy as np

from genanalysis.procedural.draft import Draft, KeypointSpec, choice, uniform
from genanalysis.procedural.parts import PartSpec, box_frame, segment_frame

LEG_KEYS = {"front_left": (1, 1), "front_right": (-1, 1), "back_left": (1, -1), "back_right": (-1, -1)}
KEYPOINT_NAMES = (
    "desktop_center",
    "desktop_corner_front_left", "desktop_corner_front_right", "desktop_corner_back_left", "desktop_corner_back_right",
    "desktop_edge_front", "desktop_edge_back", "desktop_edge_left", "desktop_edge_right",
    "leg_front_left_tip", "leg_front_right_tip", "leg_back_left_tip", "leg_back_right_tip",
    "pedestal_base_front", "pedestal_base_back", "pedestal_base_left", "pedestal_base_right",
)


def sample_table(rng: np.random.Generator) -> Draft:
    """Sample one table (see the module docstring)."""
    top_shape = choice(rng, ("rect", "round"), p=(0.65, 0.35))
    tw = uniform(rng, 0.8, 1.1)
    td = tw * (uniform(rng, 0.5, 0.85) if top_shape == "rect" else uniform(rng, 0.85, 1.0))
    tt, th = uniform(rng, 0.03, 0.07), uniform(rng, 0.45, 0.75)
    base = choice(rng, ("four_legs", "pedestal"), p=(0.6, 0.4))
    params = {"top_shape": top_shape, "top_width": tw, "top_depth": td, "top_thickness": tt, "height": th,
              "base": base}
    y_mid = th - tt / 2
    prim = "box" if top_shape == "rect" else "cylinder"
    parts = [PartSpec("desktop", "desktop", prim, box_frame((0, y_mid, 0), (tw, tt, td)))]
    kps = [KeypointSpec("desktop_center", "desktop", (0.0, 0.5, 0.0))]
    if top_shape == "rect":
        kps += [KeypointSpec(f"desktop_corner_{n}", "desktop", (0.5 * sx, 0.5, 0.5 * sz))
                for n, (sx, sz) in LEG_KEYS.items()]
    else:
        kps += [KeypointSpec(f"desktop_edge_{n}", "desktop", u) for n, u in
                (("front", (0, 0.5, 0.5)), ("back", (0, 0.5, -0.5)), ("left", (0.5, 0.5, 0)),
                 ("right", (-0.5, 0.5, 0)))]

    if base == "four_legs":
        shape = choice(rng, ("box", "cylinder"))
        lb, taper = uniform(rng, 0.035, 0.07), uniform(rng, 1.0, 1.5)
        inset = uniform(rng, 0.02, 0.08)
        support = choice(rng, ("none", "apron", "stretchers"))
        params.update(leg_shape=shape, leg_width=lb, leg_taper=taper, leg_inset=inset, support=support)
        half = lb * taper / 2
        reach = (1.0 if top_shape == "rect" else 1 / np.sqrt(2))
        centers = {}
        for name, (sx, sz) in LEG_KEYS.items():
            x = sx * (reach * tw / 2 - inset - half)
            z = sz * (reach * td / 2 - inset - half)
            centers[name] = (x, z)
            parts.append(PartSpec(f"leg_{name}", "leg", shape, segment_frame((x, 0, z), (x, y_mid, z), lb, lb),
                                  taper=taper))
            kps.append(KeypointSpec(f"leg_{name}_tip", f"leg_{name}", (0.0, -0.5, 0.0)))
        if support != "none":
            if support == "apron":
                bh, bt = uniform(rng, 0.04, 0.1), uniform(rng, 0.015, 0.03)
                y = th - tt - bh / 2 + 0.005
            else:
                bh = bt = uniform(rng, 0.02, 0.035)
                y = uniform(rng, 0.08, 0.2)
            params.update(support_height=bh, support_thickness=bt, support_level=y)
            for key, (p, q) in (("front", ("front_right", "front_left")), ("back", ("back_left", "back_right")),
                                ("left", ("back_left", "front_left")), ("right", ("front_right", "back_right"))):
                a = np.array([centers[p][0], y, centers[p][1]])
                b = np.array([centers[q][0], y, centers[q][1]])
                parts.append(PartSpec(f"support_{key}", "support", "box",
                                      segment_frame(a, b, bt, bh, up_hint=(0, 1, 0))))
    else:
        cd, ctaper = uniform(rng, 0.06, 0.14), uniform(rng, 0.7, 1.3)
        bd, bh, btaper = uniform(rng, 0.35, 0.6), uniform(rng, 0.03, 0.06), uniform(rng, 0.5, 1.0)
        flange = bool(rng.random() < 0.5)
        params.update(column_diameter=cd, column_taper=ctaper, base_diameter=bd, base_height=bh, base_taper=btaper,
                      flange=flange)
        parts.append(PartSpec("column", "leg", "cylinder", segment_frame((0, bh / 2, 0), (0, y_mid, 0), cd, cd),
                              taper=ctaper))
        parts.append(PartSpec("pedestal_base", "leg", "cylinder", box_frame((0, bh / 2, 0), (bd, bh, bd)),
                              taper=btaper))
        kps += [KeypointSpec(f"pedestal_base_{n}", "pedestal_base", u) for n, u in
                (("front", (0, -0.5, 0.5)), ("back", (0, -0.5, -0.5)), ("left", (0.5, -0.5, 0)),
                 ("right", (-0.5, -0.5, 0)))]
        if flange:
            fd, ft = uniform(rng, 0.2, 0.35), uniform(rng, 0.02, 0.04)
            params.update(flange_diameter=fd, flange_thickness=ft)
            parts.append(PartSpec("flange", "support", "cylinder",
                                  box_frame((0, th - tt - ft / 2 + 0.004, 0), (fd, ft, fd))))
    return Draft(parts, kps, params)
