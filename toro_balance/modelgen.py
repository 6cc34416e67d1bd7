"""Generate the TORO SDFormat model ``models/toro/toro.sdf`` from ``parameters.json``.

Run ``python -m toro_balance.modelgen`` after editing ``models/toro/parameters.json``;
a test checks that the committed model equals what this script writes.

The numbers (joints, masses, COMs, inertias, frames) come from ``parameters.json``
(see ``models/toro/README.md`` for their provenance). What this script adds:

* the foot split: each ``*_foot`` body (child of the ankle pitch joint) is cut at the
  ankle force/torque sensor frame into the upper foot and a ``*_sole_plate`` welded
  below it (joint ``*_ankle_ft_weld``), so the sensor wrench is the weld's reaction.
  The split keeps the foot's total mass, COM and inertia exactly;
* visual and collision geometry in the robot's proportions;
* the knee's lower limit 0 (it only flexes; ``shared/toro/README.md``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

# Contact rectangles of the paper (Table 1) in the sole / hand contact frames [m].
SOLE_X = (-0.07, 0.13)
SOLE_Y = (-0.045, 0.045)
HAND_PAD = 0.06  # 6 cm square pad
SOLE_PLATE_MASS = 0.30  # [kg] estimate: aluminium plate below the ankle sensor
CORNER_SPHERE_RADIUS = 0.005  # [m]
KNEE_LOWER = 0.0  # knees only flex

FEET = ("r_foot", "l_foot")
HANDS = ("r_hand", "l_hand")

# Coarse shapes: (link, kind, size, xyz, rgba). Capsule size = (radius, length).
_SKIN = "0.85 0.85 0.88 1"
_DARK = "0.25 0.27 0.30 1"
_ACCENT = "0.15 0.35 0.65 1"
_SHAPES: list[tuple[str, str, tuple[float, ...], tuple[float, float, float], str]] = [
    ("pelvis", "box", (0.16, 0.30, 0.12), (-0.02, 0.0, -0.08), _DARK),
    ("torso", "box", (0.22, 0.34, 0.40), (-0.06, 0.0, 0.17), _SKIN),
    ("head", "sphere", (0.11,), (0.01, 0.0, 0.0747), _SKIN),
    ("neck_link", "cylinder", (0.035, 0.06), (0.0, 0.0, 0.03), _DARK),
]
for _s in ("r", "l"):
    _sy = -1.0 if _s == "r" else 1.0
    _SHAPES += [
        (f"{_s}_hip_roll_link", "sphere", (0.06,), (0.0, 0.0, -0.09), _DARK),
        (f"{_s}_thigh", "capsule", (0.06, 0.26), (0.0, 0.0, -0.20), _ACCENT),
        (f"{_s}_shank", "capsule", (0.055, 0.26), (0.0, 0.0, -0.20), _ACCENT),
        (f"{_s}_ankle_cross", "sphere", (0.035,), (0.0, 0.0, 0.0), _DARK),
        (f"{_s}_foot", "box", (0.10, 0.08, 0.06), (0.0, 0.0, -0.04), _DARK),
        (f"{_s}_shoulder_link1", "sphere", (0.06,), (0.0, 0.0, 0.0), _DARK),
        (f"{_s}_upper_arm", "capsule", (0.045, 0.22), (0.0, 0.0, -0.16), _SKIN),
        (f"{_s}_elbow_link", "sphere", (0.045,), (0.0, 0.0, 0.0), _DARK),
        (f"{_s}_forearm", "capsule", (0.04, 0.22), (0.0, 0.0, 0.15), _SKIN),
        (f"{_s}_hand", "box", (0.06, 0.08, 0.10), (0.0, 0.0, -0.07), _DARK),
    ]
    del _sy


def _fmt(v: Any) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.atleast_1d(v))


def _inertia_matrix(d: dict[str, float]) -> np.ndarray:
    return np.array(
        [
            [d["ixx"], d["ixy"], d["ixz"]],
            [d["ixy"], d["iyy"], d["iyz"]],
            [d["ixz"], d["iyz"], d["izz"]],
        ]
    )


def _shift(m: float, r: np.ndarray) -> np.ndarray:
    """Parallel-axis term m (|r|^2 I - r r^T)."""
    return m * (float(r @ r) * np.eye(3) - np.outer(r, r))


def split_foot(link: dict[str, Any], z_cut: float, z_sole: float) -> tuple[dict, dict]:
    """Split a foot link at height ``z_cut`` (foot frame) into upper foot and sole plate.

    The plate is a uniform box over the sole rectangle between ``z_sole`` and ``z_cut``.
    Total mass, COM and inertia about the COM are preserved exactly.
    """
    m = float(link["mass"])
    c = np.array(link["com"], dtype=float)
    I_c = _inertia_matrix(link["inertia"])
    ms = SOLE_PLATE_MASS
    lx, ly, lz = SOLE_X[1] - SOLE_X[0], SOLE_Y[1] - SOLE_Y[0], z_cut - z_sole
    cs = np.array([0.5 * sum(SOLE_X), 0.5 * sum(SOLE_Y), 0.5 * (z_cut + z_sole)])
    Is = ms / 12.0 * np.diag([ly**2 + lz**2, lx**2 + lz**2, lx**2 + ly**2])
    mu = m - ms
    cu = (m * c - ms * cs) / mu
    Iu = I_c - (Is + _shift(ms, cs - c)) - _shift(mu, cu - c)
    ev = np.linalg.eigvalsh(Iu)
    if ev.min() <= 0 or 2 * ev.max() > ev.sum():
        raise ValueError(f"foot split of {link['name']} gives an invalid inertia {ev}")
    upper = {"mass": mu, "com": cu, "I": Iu}
    plate = {"mass": ms, "com": cs - np.array([0, 0, z_cut]), "I": Is}
    return upper, plate


def _inertial(mass: float, com: np.ndarray, I: np.ndarray) -> str:
    return (
        f"      <inertial>\n"
        f"        <pose>{_fmt(com)} 0 0 0</pose>\n"
        f"        <mass>{mass:.9g}</mass>\n"
        f"        <inertia><ixx>{I[0, 0]:.9g}</ixx><ixy>{I[0, 1]:.9g}</ixy>"
        f"<ixz>{I[0, 2]:.9g}</ixz><iyy>{I[1, 1]:.9g}</iyy><iyz>{I[1, 2]:.9g}</iyz>"
        f"<izz>{I[2, 2]:.9g}</izz></inertia>\n"
        f"      </inertial>\n"
    )


def _geometry(kind: str, size: tuple[float, ...]) -> str:
    if kind == "box":
        return f"<box><size>{_fmt(size)}</size></box>"
    if kind == "sphere":
        return f"<sphere><radius>{size[0]:.9g}</radius></sphere>"
    if kind == "cylinder":
        return f"<cylinder><radius>{size[0]:.9g}</radius><length>{size[1]:.9g}</length></cylinder>"
    if kind == "capsule":
        return f"<capsule><radius>{size[0]:.9g}</radius><length>{size[1]:.9g}</length></capsule>"
    raise ValueError(kind)


_PROXIMITY = (
    "<drake:proximity_properties><drake:mu_dynamic>{mu}</drake:mu_dynamic>"
    "<drake:mu_static>{mu}</drake:mu_static>"
    "<drake:point_contact_stiffness>{k:.6g}</drake:point_contact_stiffness>"
    "<drake:hunt_crossley_dissipation>{d}</drake:hunt_crossley_dissipation>"
    "<drake:relaxation_time>{tau}</drake:relaxation_time>"
    "</drake:proximity_properties>"
)


def _visual(name: str, kind: str, size: tuple[float, ...], xyz: Any, rgba: str) -> str:
    return (
        f'      <visual name="{name}">\n'
        f"        <pose>{_fmt(xyz)} 0 0 0</pose>\n"
        f"        <geometry>{_geometry(kind, size)}</geometry>\n"
        f"        <material><diffuse>{rgba}</diffuse></material>\n"
        f"      </visual>\n"
    )


def _collision(name: str, kind: str, size: tuple[float, ...], xyz: Any, stiffness: float) -> str:
    props = _PROXIMITY.format(mu=1.0, k=stiffness, d=5.0, tau=0.002)
    return (
        f'      <collision name="{name}">\n'
        f"        <pose>{_fmt(xyz)} 0 0 0</pose>\n"
        f"        <geometry>{_geometry(kind, size)}</geometry>\n"
        f"        {props}\n"
        f"      </collision>\n"
    )


def generate(params: dict[str, Any]) -> str:
    """Return the SDFormat text of the TORO model."""
    links = {lk["name"]: lk for lk in params["links"]}
    frames = {f["name"]: f for f in params["fixed_frames"]}
    joints = params["joints"]
    parent_joint = {j["child"]: j for j in joints}
    shapes: dict[str, list] = {}
    for link, kind, size, xyz, rgba in _SHAPES:
        shapes.setdefault(link, []).append((kind, size, xyz, rgba))

    out: list[str] = []
    out.append('<?xml version="1.0"?>\n')
    out.append("<!-- Generated by `python -m toro_balance.modelgen` from parameters.json. -->\n")
    out.append('<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n')
    out.append('  <model name="toro">\n')

    body_names: list[str] = []

    def add_link(name: str, pose_rel: str, inert: str, geoms: str) -> None:
        body_names.append(name)
        out.append(f'    <link name="{name}">\n')
        out.append(f'      <pose relative_to="{pose_rel}">0 0 0 0 0 0</pose>\n')
        out.append(inert)
        out.append(geoms)
        out.append("    </link>\n")

    def link_geoms(name: str) -> str:
        g = ""
        for k, (kind, size, xyz, rgba) in enumerate(shapes.get(name, [])):
            g += _visual(f"{name}_visual_{k}", kind, size, xyz, rgba)
            if name not in FEET:  # the upper foot never touches: the sole plate does
                g += _collision(f"{name}_collision_{k}", kind, size, xyz, 3e4)
        return g

    # Root: pelvis (floating).
    pel = links["pelvis"]
    out.append('    <link name="pelvis">\n')
    body_names.append("pelvis")
    out.append(_inertial(pel["mass"], np.array(pel["com"]), _inertia_matrix(pel["inertia"])))
    out.append(link_geoms("pelvis"))
    out.append("    </link>\n")

    for j in joints:
        child = j["child"]
        lk = links[child]
        lower = KNEE_LOWER if j["name"].endswith("_knee") else j["lower"]
        out.append(f'    <joint name="{j["name"]}" type="revolute">\n')
        out.append(
            f'      <pose relative_to="{j["parent"]}">{_fmt(j["origin_xyz"])} 0 0 0</pose>\n'
        )
        out.append(f"      <parent>{j['parent']}</parent>\n      <child>{child}</child>\n")
        out.append(f"      <axis>\n        <xyz>{_fmt(j['axis'])}</xyz>\n")
        out.append(
            f"        <limit><lower>{lower:.9g}</lower><upper>{j['upper']:.9g}</upper>"
            f"<effort>{j['effort']:.9g}</effort><velocity>{j['velocity']:.9g}</velocity></limit>\n"
        )
        out.append("        <dynamics><damping>0</damping><friction>0</friction></dynamics>\n")
        out.append("      </axis>\n    </joint>\n")
        if child in FEET:
            z_cut = frames[child.replace("foot", "ankle_ft")]["origin_xyz"][2]
            z_sole = frames[child.replace("foot", "sole")]["origin_xyz"][2]
            upper, plate = split_foot(lk, z_cut, z_sole)
            add_link(
                child,
                j["name"],
                _inertial(upper["mass"], upper["com"], upper["I"]),
                link_geoms(child),
            )
            side = child[0]
            plate_name = f"{side}_sole_plate"
            ft = f"{side}_ankle_ft"
            out.append(f'    <frame name="{ft}" attached_to="{child}">\n')
            out.append(
                f'      <pose relative_to="{child}">0 0 {z_cut:.9g} 0 0 0</pose>\n    </frame>\n'
            )
            thick = z_cut - z_sole
            geoms = _visual(
                f"{plate_name}_visual",
                "box",
                (SOLE_X[1] - SOLE_X[0], SOLE_Y[1] - SOLE_Y[0], thick),
                (0.5 * sum(SOLE_X), 0.0, -0.5 * thick),
                _DARK,
            )
            r = CORNER_SPHERE_RADIUS
            for cx in SOLE_X:
                for cy in SOLE_Y:
                    geoms += _collision(
                        f"{plate_name}_corner_{'f' if cx > 0 else 'b'}{'l' if cy > 0 else 'r'}",
                        "sphere",
                        (r,),
                        (cx, cy, -thick + r),
                        1e6,
                    )
            add_link(plate_name, ft, _inertial(plate["mass"], plate["com"], plate["I"]), geoms)
            out.append(f'    <joint name="{ft}_weld" type="fixed">\n')
            out.append(f'      <pose relative_to="{ft}">0 0 0 0 0 0</pose>\n')
            out.append(
                f"      <parent>{child}</parent>\n      <child>{plate_name}</child>\n    </joint>\n"
            )
            sole = child.replace("foot", "sole")
            out.append(f'    <frame name="{sole}" attached_to="{plate_name}">\n')
            out.append(
                f'      <pose relative_to="{plate_name}">0 0 {-thick:.9g} 0 0 0</pose>\n    </frame>\n'
            )
        else:
            add_link(
                child,
                j["name"],
                _inertial(lk["mass"], np.array(lk["com"]), _inertia_matrix(lk["inertia"])),
                link_geoms(child),
            )

    # Hands: rigid bodies welded at the wrist flange, with a 6 cm contact pad.
    for hand in HANDS:
        f = frames[hand]
        lk = links[hand]
        contact = frames[f"{hand}_contact"]
        pad_z = contact["origin_xyz"][2]
        out.append(f'    <joint name="{hand}_weld" type="fixed">\n')
        out.append(
            f'      <pose relative_to="{f["parent"]}">{_fmt(f["origin_xyz"])} 0 0 0</pose>\n'
        )
        out.append(
            f"      <parent>{f['parent']}</parent>\n      <child>{hand}</child>\n    </joint>\n"
        )
        geoms = link_geoms(hand)
        pad = (HAND_PAD, HAND_PAD, 0.01)
        pad_xyz = (0.0, 0.0, pad_z + 0.005)
        geoms += _visual(f"{hand}_pad_visual", "box", pad, pad_xyz, "0.9 0.4 0.1 1")
        geoms += _collision(f"{hand}_pad", "box", pad, pad_xyz, 1e5)
        add_link(
            hand,
            f"{hand}_weld",
            _inertial(lk["mass"], np.array(lk["com"]), _inertia_matrix(lk["inertia"])),
            geoms,
        )
        out.append(f'    <frame name="{hand}_contact" attached_to="{hand}">\n')
        out.append(
            f'      <pose relative_to="{hand}">{_fmt(contact["origin_xyz"])} 0 0 0</pose>\n    </frame>\n'
        )

    imu = frames["imu"]
    out.append(f'    <frame name="imu" attached_to="{imu["parent"]}">\n')
    out.append(
        f'      <pose relative_to="{imu["parent"]}">{_fmt(imu["origin_xyz"])} 0 0 0</pose>\n    </frame>\n'
    )

    # The robot never collides with itself (coarse shapes overlap at the joints).
    out.append('    <drake:collision_filter_group name="toro_self">\n')
    for b in body_names:
        out.append(f"      <drake:member>{b}</drake:member>\n")
    out.append(
        "      <drake:ignored_collision_filter_group>toro_self</drake:ignored_collision_filter_group>\n"
    )
    out.append("    </drake:collision_filter_group>\n")
    out.append("  </model>\n</sdf>\n")
    del parent_joint
    return "".join(out)


def main(argv: list[str] | None = None) -> int:
    here = Path(__file__).resolve().parent.parent / "models" / "toro"
    params = json.loads((here / "parameters.json").read_text())
    target = here / "toro.sdf"
    target.write_text(generate(params))
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
