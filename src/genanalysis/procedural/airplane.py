"""Airplane family: fuselage (cylinder, ellipsoid nose, tapered up-swept tail cone),
swept tapered wings with dihedral, 0, 2 or 4 engine nacelles under the wings, and a
conventional, T- or twin-fin tail.

Parts use the ShapeNetPart airplane names body, wing, tail, engine. The nose points
to +z, y is up, the left wing is on +x.
"""

from __future__ import annotations

import numpy as np

from genanalysis.procedural.draft import Draft, KeypointSpec, choice, lifting_surface, uniform
from genanalysis.procedural.parts import PartSpec, affine, segment_frame, to_world

SIDES = (("left", 1.0), ("right", -1.0))
KEYPOINT_NAMES = (
    "nose_tip", "tail_end",
    "wing_left_tip_leading", "wing_right_tip_leading", "wing_left_tip_trailing", "wing_right_tip_trailing",
    "engine_left_inner_front", "engine_right_inner_front", "engine_left_outer_front", "engine_right_outer_front",
    "tail_fin_top", "tail_fin_left_top", "tail_fin_right_top",
    "tail_stab_left_tip", "tail_stab_right_tip",
)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def sample_airplane(rng: np.random.Generator) -> Draft:
    """Sample one airplane (see the module docstring)."""
    length, r = uniform(rng, 0.75, 0.95), uniform(rng, 0.035, 0.065)
    ln, lt = uniform(rng, 0.08, 0.15), uniform(rng, 0.18, 0.3)
    tail_taper, tail_up = uniform(rng, 0.15, 0.4), uniform(rng, 0.0, 0.6) * r
    engines = int(choice(rng, (0, 2, 4), p=(0.25, 0.5, 0.25)))
    tail = choice(rng, ("conventional", "t_tail", "twin_fin"), p=(0.5, 0.3, 0.2))
    params = {"length": length, "radius": r, "nose_length": ln, "tail_length": lt, "tail_taper": tail_taper,
              "tail_upsweep": tail_up, "engines": engines, "tail": tail}
    z0, z1 = length / 2 - ln, -length / 2 + lt
    parts = [
        PartSpec("body_mid", "body", "cylinder",
                 segment_frame((0, 0, z1 - 0.01), (0, 0, z0 + 0.15 * ln), 2 * r, 2 * r, up_hint=(0, 1, 0))),
        PartSpec("body_nose", "body", "sphere",
                 affine((0, 0, z0), [(2.08 * r, 0, 0), (0, 2.08 * r, 0), (0, 0, 2 * ln)])),
    ]
    tail_a, tail_b = np.array([0.0, 0.0, z1]), np.array([0.0, tail_up, -length / 2])
    tail_frame = segment_frame(tail_a, tail_b, 1.94 * r, 1.94 * r, up_hint=(0, 1, 0))
    parts.append(PartSpec("body_tail", "body", "cylinder", tail_frame, taper=tail_taper))
    kps = [KeypointSpec("nose_tip", "body_nose", (0.0, 0.0, 0.5)),
           KeypointSpec("tail_end", "body_tail", (0.0, 0.5, 0.0))]

    # wings
    chord, span = uniform(rng, 0.15, 0.26), uniform(rng, 0.36, 0.48)
    wtaper, wthick = uniform(rng, 0.25, 0.6), uniform(rng, 0.015, 0.03)
    sweep, dihedral = np.deg2rad(uniform(rng, 0.0, 35.0)), np.deg2rad(uniform(rng, 0.0, 7.0))
    wz, wy = uniform(rng, -0.05, 0.1), uniform(rng, -0.5, 0.3) * r
    params.update(wing_chord=chord, wing_span=span, wing_taper=wtaper, wing_thickness=wthick,
                  wing_sweep_deg=float(np.rad2deg(sweep)), wing_dihedral_deg=float(np.rad2deg(dihedral)),
                  wing_z=wz, wing_y=wy)
    wings = {}
    for side, sx in SIDES:
        m = lifting_surface((0, wy, wz), (0, 0, chord), (sx * span, span * np.tan(dihedral), -span * np.tan(sweep)),
                            (0, wthick, 0))
        wings[side] = m
        parts.append(PartSpec(f"wing_{side}", "wing", "box", m, taper=wtaper))
        kps += [KeypointSpec(f"wing_{side}_tip_leading", f"wing_{side}", (0.5, 0.5, 0.0)),
                KeypointSpec(f"wing_{side}_tip_trailing", f"wing_{side}", (-0.5, 0.5, 0.0))]

    # engines under the wings
    if engines:
        re, le = uniform(rng, 0.022, 0.04), uniform(rng, 0.1, 0.17)
        etaper, shift = uniform(rng, 0.6, 0.95), uniform(rng, 0.0, 0.3)
        stations = {"inner": uniform(rng, 0.28, 0.4), "outer": uniform(rng, 0.55, 0.7)}
        params.update(engine_radius=re, engine_length=le, engine_taper=etaper, engine_shift=shift,
                      engine_inner_station=stations["inner"], engine_outer_station=stations["outer"])
        for pos in ("inner", "outer")[: engines // 2]:
            for side, _ in SIDES:
                under = to_world(wings[side], wtaper, [(0.0, stations[pos] - 0.5, -0.5)])[0]
                centre = under + np.array([0.0, -0.5 * re, shift * chord])
                front, rear = centre + (0, 0, le / 2), centre - (0, 0, le / 2)
                key = f"engine_{side}_{pos}"
                parts.append(PartSpec(key, "engine", "cylinder", segment_frame(front, rear, 2 * re, 2 * re,
                                                                               up_hint=(0, 1, 0)), taper=etaper))
                kps.append(KeypointSpec(f"{key}_front", key, (0.0, -0.5, 0.0)))

    # tail surfaces: chords follow the tail cone axis
    back = _unit(tail_b - tail_a)
    fin_h, fin_c = uniform(rng, 0.12, 0.2), uniform(rng, 0.1, 0.16)
    fin_sweep, fin_taper = np.deg2rad(uniform(rng, 20.0, 45.0)), uniform(rng, 0.4, 0.8)
    fin_t = uniform(rng, 0.012, 0.02)
    st_span, st_c = uniform(rng, 0.1, 0.18), uniform(rng, 0.08, 0.13)
    st_sweep, st_taper = np.deg2rad(uniform(rng, 10.0, 35.0)), uniform(rng, 0.4, 0.8)
    st_dih, st_t = np.deg2rad(uniform(rng, 0.0, 8.0)), uniform(rng, 0.01, 0.018)
    params.update(fin_height=fin_h, fin_chord=fin_c, fin_sweep_deg=float(np.rad2deg(fin_sweep)), fin_taper=fin_taper,
                  stab_span=st_span, stab_chord=st_c, stab_sweep_deg=float(np.rad2deg(st_sweep)),
                  stab_taper=st_taper, stab_dihedral_deg=float(np.rad2deg(st_dih)))
    tail_len = float(np.linalg.norm(tail_b - tail_a))
    up = _unit(np.cross(np.cross(back, (0.0, 1.0, 0.0)), back))
    side_axis = np.cross(up, back)  # +x-ish

    def on_axis(chord_len: float) -> np.ndarray:
        # root centre on the tail-cone axis, trailing edge 0.01 before the cone's end
        return tail_a + back * (tail_len - 0.01 - chord_len / 2)

    def fin(root, key):
        span_v = up * fin_h + back * fin_h * np.tan(fin_sweep)
        return PartSpec(key, "tail", "box", lifting_surface(root, -back * fin_c, span_v, side_axis * fin_t),
                        taper=fin_taper)

    stab_root = on_axis(st_c)
    if tail == "t_tail":
        fin_part = fin(on_axis(fin_c), "tail_fin")
        parts.append(fin_part)
        stab_root = to_world(fin_part.matrix, fin_taper, [(0.0, 0.45, 0.0)])[0]  # the fin top is hidden
    elif tail == "conventional":
        parts.append(fin(on_axis(fin_c), "tail_fin"))
        kps.append(KeypointSpec("tail_fin_top", "tail_fin", (0.0, 0.5, 0.0)))
    for side, sx in SIDES:
        span_v = side_axis * sx * st_span + up * st_span * np.tan(st_dih) + back * st_span * np.tan(st_sweep)
        m = lifting_surface(stab_root, -back * st_c, span_v, up * st_t)
        parts.append(PartSpec(f"tail_stab_{side}", "tail", "box", m, taper=st_taper))
        kps.append(KeypointSpec(f"tail_stab_{side}_tip", f"tail_stab_{side}", (0.0, 0.5, 0.0)))
        if tail == "twin_fin":
            tip = to_world(m, st_taper, [(0.0, 0.3, 0.0)])[0]  # inboard: the stabiliser tip stays visible
            parts.append(fin(tip - up * st_t, f"tail_fin_{side}"))
            kps.append(KeypointSpec(f"tail_fin_{side}_top", f"tail_fin_{side}", (0.0, 0.5, 0.0)))
    return Draft(parts, kps, params)
