"""Chair family: seat, a solid back or a slat back (posts, top rail and 2-5 slats),
four legs (optional side stretchers) or a swivel base (column and a star of five
feet), optional arms.

Parts use the ShapeNetPart chair names back, seat, leg, arm; the swivel column, its
feet and the stretchers are legs. Front is +z, left is +x, y is up.
"""

from __future__ import annotations

import numpy as np

from genanalysis.procedural.draft import Draft, KeypointSpec, choice, uniform
from genanalysis.procedural.parts import PartSpec, box_frame, segment_frame

LEG_KEYS = {"front_left": (1, 1), "front_right": (-1, 1), "back_left": (1, -1), "back_right": (-1, -1)}
N_FEET = 5
KEYPOINT_NAMES = (
    "seat_front_left", "seat_front_right", "back_top_left", "back_top_right",
    "leg_front_left_tip", "leg_front_right_tip", "leg_back_left_tip", "leg_back_right_tip",
    *(f"foot_{k}_tip" for k in range(N_FEET)),
    "arm_left_front", "arm_right_front",
)


def _slat_key(k: int, n: int) -> str:
    """Key of slat ``k`` (from the right, -x) of ``n``: ``back_slat_center`` or
    ``back_slat_{left|right}_{i}``, ``i`` counted from the centre outwards."""
    offset = k - (n - 1) / 2
    if offset == 0:
        return "back_slat_center"
    i = int(np.ceil(abs(offset)))
    return f"back_slat_{'left' if offset > 0 else 'right'}_{i}"


def sample_chair(rng: np.random.Generator) -> Draft:
    """Sample one chair (see the module docstring)."""
    w, d = uniform(rng, 0.42, 0.6), uniform(rng, 0.4, 0.58)
    ts = uniform(rng, 0.03, 0.08)
    h = uniform(rng, 0.36, 0.5)
    base = choice(rng, ("four_legs", "swivel"))
    arms = bool(rng.random() < 0.45)
    hb, tb = uniform(rng, 0.35, 0.55), uniform(rng, 0.03, 0.07)
    wb = w * uniform(rng, 0.8, 1.0)
    tilt = np.deg2rad(uniform(rng, 0.0, 15.0))
    back_taper = uniform(rng, 0.75, 1.05)
    params = {"seat_width": w, "seat_depth": d, "seat_thickness": ts, "seat_height": h, "base": base,
              "arms": arms, "back_height": hb, "back_thickness": tb, "back_width": wb,
              "back_tilt_deg": float(np.rad2deg(tilt)), "back_taper": back_taper}
    seat_top = h + ts
    parts = [PartSpec("seat", "seat", "box", box_frame((0, h + ts / 2, 0), (w, ts, d)))]
    kps = [KeypointSpec("seat_front_left", "seat", (0.5, 0.5, 0.5)),
           KeypointSpec("seat_front_right", "seat", (-0.5, 0.5, 0.5))]

    up = np.array([0.0, np.cos(tilt), -np.sin(tilt)])
    across = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    a = np.array([0.0, h + ts / 2, -d / 2 + tb / 2])  # bottom centre of the back, sunk into the seat

    def in_back(x: float, t: float, width: float, height: float, thick: float) -> np.ndarray:
        # box centred at x across and t along the (tilted) back, bottom at the seat
        m = np.eye(4)
        m[:3, :3] = np.column_stack([(width, 0, 0), up * height, across * thick])
        m[:3, 3] = a + np.array([x, 0.0, 0.0]) + up * t
        return m

    back_style = choice(rng, ("solid", "slats"), p=(0.6, 0.4))
    params["back_style"] = back_style
    if back_style == "solid":
        parts.append(PartSpec("back", "back", "box", in_back(0.0, hb / 2, wb, hb, tb), taper=back_taper))
        top_key = "back"
    else:
        n_slats = int(rng.integers(2, 6))
        rail_h, post_w = uniform(rng, 0.05, 0.1), uniform(rng, 0.03, 0.05)
        slat_w = uniform(rng, 0.02, 0.045)
        params.update(back_slats=n_slats, back_rail_height=rail_h, back_post_width=post_w, back_slat_width=slat_w)
        parts.append(PartSpec("back_rail", "back", "box", in_back(0.0, hb - rail_h / 2, wb, rail_h, tb)))
        for side, sx in (("left", 1), ("right", -1)):
            parts.append(PartSpec(f"back_post_{side}", "back", "box",
                                  in_back(sx * (wb - post_w) / 2, (hb - rail_h / 2) / 2, post_w, hb - rail_h / 2, tb)))
        inner = wb - 2 * post_w
        for k in range(n_slats):
            x = -inner / 2 + inner * (k + 1) / (n_slats + 1)
            parts.append(PartSpec(_slat_key(k, n_slats), "back", "box",
                                  in_back(x, (hb - rail_h / 2) / 2, slat_w, hb - rail_h / 2, 0.6 * tb)))
        top_key = "back_rail"
    kps += [KeypointSpec("back_top_left", top_key, (0.5, 0.5, 0.5)),
            KeypointSpec("back_top_right", top_key, (-0.5, 0.5, 0.5))]

    if base == "four_legs":
        shape = choice(rng, ("box", "cylinder"))
        lb = uniform(rng, 0.03, 0.055)
        taper = uniform(rng, 1.0, 1.5)
        inset = uniform(rng, 0.0, 0.05)
        splay = uniform(rng, 0.0, 0.04)
        stretchers = bool(rng.random() < 0.4)
        params.update(leg_shape=shape, leg_width=lb, leg_taper=taper, leg_inset=inset, leg_splay=splay,
                      stretchers=stretchers)
        half = lb * taper / 2
        ends = {}
        for name, (sx, sz) in LEG_KEYS.items():
            top = np.array([sx * (w / 2 - inset - half), h + ts / 2, sz * (d / 2 - inset - half)])
            bottom = top + np.array([sx * splay, 0.0, sz * splay])
            bottom[1] = 0.0
            ends[name] = (bottom, top)
            parts.append(PartSpec(f"leg_{name}", "leg", shape, segment_frame(bottom, top, lb, lb), taper=taper))
            kps.append(KeypointSpec(f"leg_{name}_tip", f"leg_{name}", (0.0, -0.5, 0.0)))
        if stretchers:
            hs = uniform(rng, 0.08, 0.22)
            params["stretcher_height"] = hs
            for side in ("left", "right"):
                pts = []
                for fb in ("back", "front"):
                    bottom, top = ends[f"{fb}_{side}"]
                    pts.append(bottom + (top - bottom) * (hs / top[1]))
                parts.append(PartSpec(f"stretcher_{side}", "leg", "box",
                                      segment_frame(pts[0], pts[1], lb * 0.6, lb * 0.6, up_hint=(0, 1, 0))))
    else:
        rc = uniform(rng, 0.025, 0.045)
        lf, ft = uniform(rng, 0.22, 0.32), uniform(rng, 0.025, 0.04)
        droop = uniform(rng, 0.0, 0.03)
        params.update(column_radius=rc, foot_length=lf, foot_thickness=ft, foot_droop=droop)
        hub = np.array([0.0, ft / 2 + droop, 0.0])
        parts.append(PartSpec("column", "leg", "cylinder",
                              segment_frame(hub, (0.0, h + ts / 2, 0.0), 2 * rc, 2 * rc)))
        for k in range(N_FEET):
            theta = 2 * np.pi * k / N_FEET
            tip = np.array([lf * np.sin(theta), ft / 2, lf * np.cos(theta)])
            start = hub - 0.5 * rc * np.array([np.sin(theta), 0.0, np.cos(theta)])
            parts.append(PartSpec(f"foot_{k}", "leg", "box",
                                  segment_frame(start, tip, 1.2 * ft, ft, up_hint=(0, 1, 0)), taper=0.8))
            kps.append(KeypointSpec(f"foot_{k}_tip", f"foot_{k}", (0.0, 0.5, 0.0)))

    if arms:
        ha, la = uniform(rng, 0.15, 0.25), d * uniform(rng, 0.7, 1.0)
        aw, at = uniform(rng, 0.04, 0.07), uniform(rng, 0.025, 0.04)
        out = uniform(rng, 0.0, 0.03)
        sw = uniform(rng, 0.03, 0.05)
        params.update(arm_height=ha, arm_length=la, arm_width=aw, arm_thickness=at, arm_outset=out)
        for side, sx in (("left", 1), ("right", -1)):
            x = sx * (w / 2 - aw / 2 + out)
            y = seat_top + ha
            parts.append(PartSpec(f"arm_{side}_rest", "arm", "box", box_frame((x, y, -d / 2 + la / 2), (aw, at, la))))
            zs = -d / 2 + la - sw / 2 - 0.02
            parts.append(PartSpec(f"arm_{side}_support", "arm", "box",
                                  box_frame((x, (seat_top - ts / 2 + y) / 2, zs),
                                            (0.8 * aw, y - seat_top + ts / 2, sw))))
            kps.append(KeypointSpec(f"arm_{side}_front", f"arm_{side}_rest", (0.0, 0.5, 0.5)))
    return Draft(parts, kps, params)
