"""An independent MuJoCo model of the passive architecture (drones as point masses at O_i), built
straight from a RobotDescription for the cross-checks of test_model.py. Test-only: the simulator
has its own generator (fpr_sim), with full drone bodies."""

from __future__ import annotations

import numpy as np

from fpr_model import quaternion as quat
from fpr_model.description import RobotDescription, rpy_to_matrix


def _f(v) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.ravel(v))


def _inertial(mass: float, com, inertia) -> str:
    i = np.asarray(inertia)
    full = [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]
    return f'<inertial pos="{_f(com)}" mass="{mass:.17g}" fullinertia="{_f(full)}"/>'


def build_mjcf(desc: RobotDescription) -> str:
    """MJCF with the platform on a free joint, each chain element's joints in one body (MuJoCo
    applies several joints of a body in order), and each drone as a point mass welded at O_i."""
    out = [
        "<mujoco>",
        f'<option gravity="0 0 {-desc.gravity_m_s2:.17g}" integrator="RK4">'
        '<flag contact="disable"/></option>',
        "<worldbody>",
        '<body name="platform">',
        '<freejoint name="root"/>',
        _inertial(desc.platform.mass_kg, desc.platform.com_m, desc.platform.inertia_kg_m2),
    ]
    for leg in desc.legs:
        depth = 0
        pos = leg.mount_position_m
        rot = leg.mount_rotation
        for el in leg.chain:
            rot = rot @ rpy_to_matrix(el.placement_rpy_rad)
            q_wxyz = quat.xyzw_to_wxyz(quat.from_matrix(rot))
            out.append(f'<body name="{el.body.name}" pos="{_f(pos)}" quat="{_f(q_wxyz)}">')
            depth += 1
            jtype = "slide" if el.joint.type == "prismatic" else "hinge"
            for k, axis in enumerate(el.joint.axes):
                name = el.joint.coordinate_names[k]
                out.append(f'<joint name="{name}" type="{jtype}" axis="{_f(axis)}"/>')
            out.append(_inertial(el.body.mass_kg, el.body.com_m, el.body.inertia_kg_m2))
            pos = np.array([el.body.length_m, 0.0, 0.0])
            rot = np.eye(3)
        tiny = 1e-14  # MuJoCo wants a positive inertia; a point mass otherwise
        out.append(f'<body name="{leg.drone.name}" pos="{_f(pos)}">')
        out.append(_inertial(leg.drone.mass_kg, [0, 0, 0], np.eye(3) * tiny))
        out.append(f'<site name="{leg.drone.name}_tip"/>')
        out.append("</body>")
        out.extend(["</body>"] * depth)
    out.extend(["</body>", "</worldbody>", "</mujoco>"])
    return "\n".join(out)
