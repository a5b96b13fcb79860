"""Robot description -> MuJoCo MJCF (never hand-copied numbers).

Tree: world -- free joint -- platform -- (passive joints, one MuJoCo joint per coordinate, in the
description's order) -- leg bodies -- ball joint at the leg tip O_i -- drone rigid body (own mass
and inertia, CoM at `com_offset_m` from O_i in the drone's FLU frame). Each drone carries four
motor actuators on sites at its rotor hubs: force along the drone's body +z and the rotor's drag
moment about +z (gear), with first-order lag (`filterexact`, the motor time constant) and
saturation (ctrlrange = thrust limit / 4) computed by MuJoCo in C.

MuJoCo applies several joints of one body in order, each about an axis of the frame already
rotated by the previous ones, exactly as fpr_model chains its revolute joints: so the joint part
of MuJoCo's qpos equals fpr_model's joint coordinates (indices in :class:`MjcfLayout`).

The drone body's frame is rotated (body quat) so that the drone is level when the ball joint is at
identity and the robot is at the description's nominal configuration (a ball joint otherwise
starts at its parent's, i.e. the tilted leg's, orientation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np

from fpr_model import quaternion as quat
from fpr_model.description import LegSpec, RobotDescription, rpy_to_matrix

#: rotor hubs of an X quadrotor, azimuths in the drone FLU frame (front-left first, going CCW)
ROTOR_AZIMUTHS_RAD = (math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4)
#: rotor spin seen from above (+1 counter-clockwise): diagonal pairs turn the same way
ROTOR_SPIN = (1.0, -1.0, 1.0, -1.0)


@dataclass(frozen=True)
class BodyInertia:
    """Mass [kg], CoM [m] and inertia about the CoM [kg m^2] (body frame) used in the MJCF."""

    mass_kg: float
    com_m: np.ndarray
    inertia_kg_m2: np.ndarray


@dataclass
class MjcfOptions:
    """What the realism profile may change relative to the nominal description."""

    timestep_s: float = 0.001
    #: per body name -> inertia; missing bodies use the description's numbers
    inertia_overrides: dict[str, BodyInertia] = field(default_factory=dict)
    #: per drone index -> CoM offset from the spherical-joint centre, drone FLU [m]
    drone_com_offsets_m: dict[int, np.ndarray] = field(default_factory=dict)
    #: motor first-order time constant [s]; 0 = instantaneous motors
    motor_time_constant_s: float = 0.0
    #: collective thrust limit per drone [N] (None: the description's max_thrust_n)
    thrust_limit_n: float | None = None
    ground: bool = True


@dataclass
class MjcfLayout:
    """Where fpr_model's quantities live in MuJoCo's arrays (filled by :func:`build_model`)."""

    platform_body: int
    joint_qpos_adr: np.ndarray  # (n_q - 6,) qpos index of each fpr_model joint coordinate
    joint_dof_adr: np.ndarray  # (n_q - 6,) qvel index
    drone_bodies: list[int]
    drone_ball_qpos_adr: list[int]  # start of each drone's ball quaternion (w x y z)
    drone_ball_dof_adr: list[int]
    leg_bodies: list[list[int]]  # per leg, its chain bodies (platform outwards)
    motor_actuators: list[list[int]]  # per drone, its four motor actuator ids
    motor_sites: list[list[int]]
    mocap_bodies: dict[str, int]  # MOCAP rigid-body name -> body id (platform, legs, drones)


def _fmt(v) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.ravel(v))


def _quat_wxyz_of(r: np.ndarray) -> np.ndarray:
    return quat.xyzw_to_wxyz(quat.from_matrix(r))


def _inertial(b: BodyInertia) -> str:
    i = b.inertia_kg_m2
    full = [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]
    return f'<inertial pos="{_fmt(b.com_m)}" mass="{b.mass_kg:.17g}" fullinertia="{_fmt(full)}"/>'


def _default_inertia(name: str, mass: float, com: np.ndarray, inertia: np.ndarray, opts):
    return opts.inertia_overrides.get(name, BodyInertia(mass, np.asarray(com), np.asarray(inertia)))


def _platform_lines(desc: RobotDescription, o: MjcfOptions) -> list[str]:
    """The platform body's opening tag, its free joint, inertia and geom (level 2 indent)."""
    p = desc.platform
    h0 = quat.from_matrix(rpy_to_matrix(desc.nominal_platform_rpy_rad))
    radius = max(float(np.linalg.norm(leg.mount_position_m)) for leg in desc.legs)
    return [
        f'    <body name="platform" pos="{_fmt(desc.nominal_platform_position_m)}" '
        f'quat="{_fmt(quat.xyzw_to_wxyz(h0))}">',
        '      <freejoint name="platform_free"/>',
        "      " + _inertial(_default_inertia("platform", p.mass_kg, p.com_m, p.inertia_kg_m2, o)),
        f'      <geom name="platform_geom" type="cylinder" size="{max(radius, 0.02):.6g} 0.005" '
        'contype="1" conaffinity="0" mass="0"/>',
    ]


def _chain_lines(leg: LegSpec, o: MjcfOptions, indent: str) -> tuple[list[str], list[str], str]:
    """A leg's chain bodies, nested from the platform mount outwards: (lines, their closing
    tags innermost last, the indent inside the last body)."""
    lines: list[str] = []
    closers: list[str] = []
    for k, el in enumerate(leg.chain):
        if k == 0:
            pos = leg.mount_position_m
            rot = leg.mount_rotation @ rpy_to_matrix(el.placement_rpy_rad)
        else:
            pos = np.array([leg.chain[k - 1].body.length_m, 0.0, 0.0])
            rot = rpy_to_matrix(el.placement_rpy_rad)
        b = el.body
        lines.append(
            f'{indent}<body name={quoteattr(b.name)} pos="{_fmt(pos)}" '
            f'quat="{_fmt(_quat_wxyz_of(rot))}">'
        )
        names = el.joint.coordinate_names
        jt = "slide" if el.joint.linear else "hinge"
        for n, axis in zip(names, el.joint.axes, strict=True):
            lines.append(f'{indent}  <joint name={quoteattr(n)} type="{jt}" axis="{_fmt(axis)}"/>')
        lines.append(
            f"{indent}  "
            + _inertial(_default_inertia(b.name, b.mass_kg, b.com_m, b.inertia_kg_m2, o))
        )
        if b.length_m > 0:
            lines.append(
                f'{indent}  <geom type="capsule" fromto="0 0 0 {b.length_m:.17g} 0 0" '
                'size="0.01" contype="1" conaffinity="0" mass="0"/>'
            )
        closers.append(f"{indent}</body>")
        indent += "  "
    return lines, closers, indent


def _drone_lines(
    leg: LegSpec, i: int, o: MjcfOptions, indent: str, qd: np.ndarray
) -> tuple[list[str], list[str]]:
    """Drone i's body at its leg's tip (ball joint, inertia, box geom, four rotor sites) and its
    four motor actuators: (body lines, actuator lines)."""
    d = leg.drone
    tip = np.array([leg.chain[-1].body.length_m, 0.0, 0.0])
    com = np.asarray(o.drone_com_offsets_m.get(i, d.com_offset_m), dtype=float)
    a = d.arm_length_m
    lines = [
        f'{indent}<body name={quoteattr(d.name)} pos="{_fmt(tip)}" quat="{_fmt(qd)}">',
        f'{indent}  <joint name={quoteattr(d.name + "_ball")} type="ball"/>',
        f"{indent}  " + _inertial(_default_inertia(d.name, d.mass_kg, com, d.inertia_kg_m2, o)),
        f'{indent}  <geom type="box" pos="{_fmt(com)}" size="{a * 0.7:.6g} {a * 0.7:.6g} 0.02" '
        'contype="1" conaffinity="0" mass="0"/>',
    ]
    actuators: list[str] = []
    limit = d.max_thrust_n if o.thrust_limit_n is None else float(o.thrust_limit_n)
    for r, (az, spin) in enumerate(zip(ROTOR_AZIMUTHS_RAD, ROTOR_SPIN, strict=True)):
        site = f"{d.name}_rotor{r}"
        spos = com + np.array([a * math.cos(az), a * math.sin(az), 0.0])
        lines.append(f'{indent}  <site name="{site}" pos="{_fmt(spos)}" size="0.01"/>')
        # force along site +z, reaction (drag) moment opposite to the rotor's spin
        gear = [0, 0, 1, 0, 0, -spin * d.yaw_moment_coefficient_m]
        dyn = (
            f'dyntype="filterexact" dynprm="{o.motor_time_constant_s:.17g}" '
            if o.motor_time_constant_s > 0
            else ""
        )
        actuators.append(
            f'    <general name="{site}" site="{site}" gear="{_fmt(gear)}" {dyn}'
            f'ctrlrange="0 {limit / 4.0:.17g}" ctrllimited="true"/>'
        )
    lines.append(f"{indent}</body>")
    return lines, actuators


def generate_mjcf(
    desc: RobotDescription,
    options: MjcfOptions | None = None,
    drone_level_quats_wxyz: list[np.ndarray] | None = None,
) -> str:
    """MJCF text of the robot. `drone_level_quats_wxyz` are the drone bodies' rotations relative
    to their leg tip frames (see :func:`build_model`, which computes them); identity if None."""
    o = options or MjcfOptions()
    g = desc.gravity_m_s2
    lines = [
        f"<mujoco model={quoteattr(desc.name)}>",
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{o.timestep_s:.17g}" gravity="0 0 {-g:.17g}"/>',
        "  <worldbody>",
    ]
    if o.ground:
        # the robot's geoms collide with the ground only (contype/conaffinity), never each other
        lines.append(
            '    <geom name="ground" type="plane" size="0 0 1" contype="0" conaffinity="1"/>'
        )
    lines.extend(_platform_lines(desc, o))
    actuators: list[str] = []
    for i, leg in enumerate(desc.legs):
        chain, closers, indent = _chain_lines(leg, o, "      ")
        qd = (
            np.array([1.0, 0.0, 0.0, 0.0])
            if drone_level_quats_wxyz is None
            else drone_level_quats_wxyz[i]
        )
        drone, motors = _drone_lines(leg, i, o, indent, qd)
        lines.extend(chain)
        lines.extend(drone)
        lines.extend(reversed(closers))
        actuators.extend(motors)
    lines.append("    </body>")
    lines.append("  </worldbody>")
    lines.append("  <actuator>")
    lines.extend(actuators)
    lines.append("  </actuator>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def _layout(m: mujoco.MjModel, desc: RobotDescription) -> MjcfLayout:
    def jid(name: str) -> int:
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

    def bid(name: str) -> int:
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)

    names = desc.joint_names
    qadr = np.array([m.jnt_qposadr[jid(n)] for n in names], dtype=int)
    dadr = np.array([m.jnt_dofadr[jid(n)] for n in names], dtype=int)
    drones = [bid(d.name) for d in desc.drones]
    balls = [jid(d.name + "_ball") for d in desc.drones]
    mocap = {"platform": bid("platform")}
    legs = []
    for leg in desc.legs:
        ids = [bid(el.body.name) for el in leg.chain]
        legs.append(ids)
        for el, b in zip(leg.chain, ids, strict=True):
            mocap[el.body.name] = b
    for d, b in zip(desc.drones, drones, strict=True):
        mocap[d.name] = b
    act = [
        [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{d.name}_rotor{r}") for r in range(4)]
        for d in desc.drones
    ]
    sites = [
        [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{d.name}_rotor{r}") for r in range(4)]
        for d in desc.drones
    ]
    return MjcfLayout(
        platform_body=bid("platform"),
        joint_qpos_adr=qadr,
        joint_dof_adr=dadr,
        drone_bodies=drones,
        drone_ball_qpos_adr=[int(m.jnt_qposadr[j]) for j in balls],
        drone_ball_dof_adr=[int(m.jnt_dofadr[j]) for j in balls],
        leg_bodies=legs,
        motor_actuators=act,
        motor_sites=sites,
        mocap_bodies=mocap,
    )


def set_configuration(
    m: mujoco.MjModel, d: mujoco.MjData, layout: MjcfLayout, q: np.ndarray
) -> None:
    """Write fpr_model's q = [xi_p, h_p (x y z w), joints] into qpos; ball joints untouched."""
    d.qpos[0:3] = q[0:3]
    d.qpos[3:7] = quat.xyzw_to_wxyz(q[3:7])
    d.qpos[layout.joint_qpos_adr] = q[7:]


def build_model(
    desc: RobotDescription, options: MjcfOptions | None = None
) -> tuple[mujoco.MjModel, MjcfLayout, str]:
    """Compile the robot: (model, layout, mjcf text). Two passes: the first finds each leg tip's
    world orientation at the nominal configuration, the second levels the drones there."""
    from fpr_model.model import FprModel  # noqa: PLC0415 - only for the nominal q

    o = options or MjcfOptions()
    q_nom = FprModel(desc, check_rank=False).nominal_configuration()
    xml0 = generate_mjcf(desc, o)
    m0 = mujoco.MjModel.from_xml_string(xml0)
    d0 = mujoco.MjData(m0)
    lay0 = _layout(m0, desc)
    set_configuration(m0, d0, lay0, q_nom)
    mujoco.mj_kinematics(m0, d0)
    level = []
    for b in lay0.drone_bodies:
        parent = m0.body_parentid[b]
        r_parent = d0.xmat[parent].reshape(3, 3)
        level.append(_quat_wxyz_of(r_parent.T))  # drone frame = world orientation at nominal
    xml = generate_mjcf(desc, o, level)
    m = mujoco.MjModel.from_xml_string(xml)
    return m, _layout(m, desc), xml
