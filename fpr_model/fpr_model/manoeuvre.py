"""The generic manoeuvre of any robot, built from its description, and the trajectory a robot
flies by default.

The manoeuvre starts and ends at the description's nominal configuration and exercises every
coordinate group in turn, each motion rest-to-rest (fpr_model.trajectory's blends, degree 7:
the lowest peak jerk of the three, 52.5 against degree 9's 78.75 x amplitude / T^3; the
drones' attitude lag turns the reference's jerk into tracking error):
take-off, a translation in x and back, in y and back, a yaw turn and back, a tilt (roll) and
back, each leg's joint coordinates moved in turn and back, and the approach to landing (back
to the nominal height). `generic_short` is the CI segment: take-off, x, yaw, the first leg,
the approach (17 s).

Trajectory names (controller, director, fpr_feasibility, benchmarks): `default` is the one
config/trajectories/defaults.yaml lists for the robot's name, else the generic manoeuvre;
`generic` and `generic_short` are built; any other name is a file under config/trajectories
(or a path), loaded with the robot's joint names and nominal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import yaml

from fpr_model.description import RobotDescription, config_dir
from fpr_model.trajectory import Trajectory, TrajectoryError, Waypoint, load_trajectory

BUILT = ("generic", "generic_short")


@dataclass(frozen=True)
class ManoeuvreSizes:
    """Amplitudes and durations of the generic manoeuvre: small enough for any robot that
    hovers with some margin (the director's feasibility check has the last word)."""

    climb_m: float = 0.5
    translation_m: float = 0.3
    yaw_deg: float = 30.0
    tilt_deg: float = 8.0
    joint_deg: float = 8.0  # revolute and universal coordinates [deg]
    joint_m: float = 0.05  # prismatic coordinates [m]
    climb_s: float = 4.0
    move_s: float = 3.0
    turn_s: float = 3.0  # the yaw turn and the tilt, each way
    joint_s: float = 2.5


#: the CI segment's: the same amplitudes, faster (17 s in all). Slow enough that the ideal
#: profile tracks to 1 mm / 0.1 deg mean on every shipped robot (benchmarks/results/
#: bench_robots.md: with 2 s climbs, 1.5 s moves and turns and degree 9 the 3-DSR's z error
#: was 2.3 mm from the filter's input lag and its yaw 0.14 deg from the drones' attitude lag)
SHORT = ManoeuvreSizes(climb_s=3.0, move_s=2.0, turn_s=2.0, joint_s=1.5)

#: the blend of every motion of the manoeuvre (fpr_model.trajectory: 5, 7 or 9)
BLEND_DEGREE = 7


def generic_manoeuvre(
    desc: RobotDescription, short: bool = False, sizes: ManoeuvreSizes | None = None
) -> Trajectory:
    """The manoeuvre of the module docstring for `desc` (short: the CI segment)."""
    z = sizes or (SHORT if short else ManoeuvreSizes())
    p0 = np.array(desc.nominal_platform_position_m, dtype=float)
    rpy0 = np.array(desc.nominal_platform_rpy_rad, dtype=float)
    j0 = np.array(desc.nominal_joint_positions, dtype=float)
    up = p0 + [0.0, 0.0, z.climb_m]
    wps = [Waypoint(0.0, p0, rpy0, j0)]

    def go(dt: float, pos=None, rpy=None, joints=None) -> None:
        w = wps[-1]
        wps.append(
            Waypoint(
                w.t_s + dt,
                up if pos is None else pos,
                rpy0 if rpy is None else rpy,
                j0 if joints is None else joints,
            )
        )

    go(z.climb_s)
    go(z.move_s, pos=up + [z.translation_m, 0.0, 0.0])
    go(z.move_s)
    if not short:
        go(z.move_s, pos=up + [0.0, z.translation_m, 0.0])
        go(z.move_s)
    go(z.turn_s, rpy=rpy0 + [0.0, 0.0, math.radians(z.yaw_deg)])
    go(z.turn_s)
    if not short:
        go(z.turn_s, rpy=rpy0 + [math.radians(z.tilt_deg), 0.0, 0.0])
        go(z.turn_s)
    k = 0
    for leg in desc.legs[: 1 if short else None]:
        j = j0.copy()
        for el in leg.chain:
            step = z.joint_m if el.joint.linear else math.radians(z.joint_deg)
            for _ in el.joint.coordinate_names:
                j[k] += step
                k += 1
        go(z.joint_s, joints=j)
        go(z.joint_s)
    go(z.climb_s, pos=p0)
    return Trajectory(
        wps,
        degree=BLEND_DEGREE,
        name="generic_short" if short else "generic",
        joint_names=list(desc.joint_names),
    )


def default_trajectory_name(desc: RobotDescription) -> str:
    """config/trajectories/defaults.yaml's entry for the robot's name, else `generic`."""
    path = config_dir() / "trajectories" / "defaults.yaml"
    table = yaml.safe_load(path.read_text()) if path.is_file() else {}
    if not isinstance(table, dict) or not all(isinstance(v, str) for v in table.values()):
        raise TrajectoryError(f"{path}: expected a mapping robot name -> trajectory name")
    return str(table.get(desc.name, "generic"))


def robot_trajectory(spec: str, desc: RobotDescription) -> Trajectory:
    """The trajectory `spec` names, for the robot `desc` (see the module docstring)."""
    name = default_trajectory_name(desc) if str(spec) == "default" else str(spec)
    if name in BUILT:
        return generic_manoeuvre(desc, short=name == "generic_short")
    return load_trajectory(
        name, joint_names=desc.joint_names, nominal_joints=desc.nominal_joint_positions
    )
