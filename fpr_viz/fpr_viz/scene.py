"""The robot's bodies as poses, transforms and marker shapes: pure (numpy and fpr_model, no rclpy).

Frames (world ENU, REP 103; bodies as in the robot description, FLU drones):

    world -> <prefix>platform -> <prefix><leg body> ... -> <prefix><drone>   (/tf, per sample)
    <prefix>platform -> <prefix><leg>_mount                                 (/tf_static)

The platform's pose and the leg bodies come from q = [xi_p, h_p (x y z w), joints] (paper eq. 1)
through fpr_model's forward kinematics; a drone's frame sits at its leg tip O_i (eq. 2-3, the
spherical joint's centre) with the drone's own attitude when it is known (the spherical joint
makes it independent of q, section 3.1), else level (world-aligned).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fpr_model import quaternion as quat
from fpr_model.description import RobotDescription
from fpr_model.model import FprModel

WORLD_FRAME = "world"
#: frame prefix of the simulator's ground truth (the estimate's frames have none)
TRUTH_PREFIX = "truth/"
#: rotor hubs of an X quadrotor in the drone's FLU frame (as fpr_sim.mjcf places its motor sites)
ROTOR_AZIMUTHS_RAD = (math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4)
#: a thrust arrow's length per newton [m/N]: 18 N (the 3-DSR's maximum) is 0.54 m
THRUST_ARROW_M_PER_N = 0.03

# colours (r, g, b, a): the estimate blue, the ground truth orange, the reference a grey ghost
ESTIMATE_RGBA = (0.15, 0.35, 0.95, 1.0)
TRUTH_RGBA = (1.0, 0.5, 0.05, 0.85)
REFERENCE_RGBA = (0.75, 0.75, 0.75, 0.3)
COMMAND_THRUST_RGBA = (0.9, 0.1, 0.1, 1.0)
TRUTH_THRUST_RGBA = (1.0, 0.85, 0.0, 1.0)


@dataclass(frozen=True)
class Transform:
    """The pose of frame `child` in frame `parent`: translation [m] and rotation (x, y, z, w)."""

    parent: str
    child: str
    translation_m: np.ndarray
    q_xyzw: np.ndarray


@dataclass(frozen=True)
class BodyPose:
    """A body's frame in the world: origin [m] and rotation matrix (body axes as columns)."""

    name: str
    parent: str  # the body it hangs from in the tree ("" for the platform)
    position_m: np.ndarray
    rotation: np.ndarray


@dataclass(frozen=True)
class Shape:
    """One marker, independent of any message type (fpr_viz.viz_node makes a Marker of it).

    kind: "cylinder" (axis along its z), "cube" or "arrow" (from points[0] to points[1]);
    position_m / q_xyzw: its pose in the world; scale_m: its size along x, y, z [m] (for an
    arrow: shaft diameter, head diameter, head length)."""

    ns: str
    id: int
    kind: str
    position_m: np.ndarray
    q_xyzw: np.ndarray
    scale_m: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    points: tuple[np.ndarray, ...] = ()


def _finite(a: np.ndarray, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} is not finite: {a.tolist()}")
    return a


# a cylinder's axis is its z: this turns z onto the x axis of the frame it is written in
_Z_TO_X = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


class RobotScene:
    """Poses, /tf transforms and marker shapes of one robot description."""

    def __init__(self, description: RobotDescription) -> None:
        self.description = description
        self.fpr = FprModel(description, check_rank=False)
        model = self.fpr.model
        # each chain body is attached to the last joint of its chain element (fpr_model._build)
        self._body_joints = [
            [model.getJointId(el.joint.coordinate_names[-1]) for el in leg.chain]
            for leg in description.legs
        ]
        self._tip_local = [
            np.array([leg.chain[-1].body.length_m, 0.0, 0.0]) for leg in description.legs
        ]
        self.platform_radius_m = max(
            max(float(np.linalg.norm(leg.mount_position_m)) for leg in description.legs), 0.02
        )

    @property
    def drone_names(self) -> list[str]:
        return [leg.drone.name for leg in self.description.legs]

    # ---------------------------------------------------------------------------- poses
    def body_poses(
        self, q: np.ndarray, drone_q_world_xyzw: list[np.ndarray | None] | None = None
    ) -> list[BodyPose]:
        """Every body in the world at configuration q: the platform, each leg's bodies (platform
        outwards), then each drone at its tip O_i (its attitude if given, else level).
        Raises ValueError for a q of the wrong length or with a NaN."""
        q = _finite(q, "configuration q")
        if q.shape != (self.fpr.nq_config,):
            raise ValueError(f"configuration q has length {q.size}, expected {self.fpr.nq_config}")
        q = q.copy()
        q[3:7] = quat.normalized(q[3:7])
        import pinocchio as pin  # noqa: PLC0415 - fpr_model's dependency, loaded with it

        data = self.fpr.data
        pin.forwardKinematics(self.fpr.model, data, q)
        out = [BodyPose("platform", "", q[0:3].copy(), quat.to_matrix(q[3:7]))]
        n = self.description.n_drones
        attitudes = list(drone_q_world_xyzw or [None] * n)
        if len(attitudes) != n:
            raise ValueError(f"{len(attitudes)} drone attitudes for {n} drones")
        for i, leg in enumerate(self.description.legs):
            parent = "platform"
            for el, jid in zip(leg.chain, self._body_joints[i], strict=True):
                m = data.oMi[jid]
                out.append(BodyPose(el.body.name, parent, m.translation.copy(), m.rotation.copy()))
                parent = el.body.name
            last = data.oMi[self._body_joints[i][-1]]
            tip = last.act(self._tip_local[i])
            h = attitudes[i]
            r = (
                np.eye(3)
                if h is None
                else quat.to_matrix(quat.normalized(_finite(h, f"{leg.drone.name} attitude")))
            )
            out.append(BodyPose(leg.drone.name, parent, np.array(tip), r))
        return out

    def transforms(
        self,
        q: np.ndarray,
        drone_q_world_xyzw: list[np.ndarray | None] | None = None,
        prefix: str = "",
    ) -> list[Transform]:
        """The /tf tree at q: world -> platform, then each body in its parent body's frame."""
        poses = self.body_poses(q, drone_q_world_xyzw)
        by_name = {p.name: p for p in poses}
        out = []
        for p in poses:
            if not p.parent:
                out.append(
                    Transform(
                        WORLD_FRAME, prefix + p.name, p.position_m, quat.from_matrix(p.rotation)
                    )
                )
                continue
            par = by_name[p.parent]
            r = par.rotation.T @ p.rotation
            t = par.rotation.T @ (p.position_m - par.position_m)
            out.append(
                Transform(
                    prefix + p.parent, prefix + p.name, t, quat.normalized(quat.from_matrix(r))
                )
            )
        return out

    def static_transforms(self, prefix: str = "") -> list[Transform]:
        """/tf_static: each leg's mount frame A_i on the platform (fixed by the description)."""
        return [
            Transform(
                prefix + "platform",
                f"{prefix}{leg.name}_mount",
                np.asarray(leg.mount_position_m, dtype=float),
                quat.normalized(quat.from_matrix(np.asarray(leg.mount_rotation, dtype=float))),
            )
            for leg in self.description.legs
        ]

    # ---------------------------------------------------------------------------- markers
    def shapes(
        self,
        poses: list[BodyPose],
        ns: str,
        rgba: tuple[float, float, float, float],
        thrusts_n: list[float | None] | None = None,
        thrust_rgba: tuple[float, float, float, float] = COMMAND_THRUST_RGBA,
    ) -> list[Shape]:
        """Marker shapes of the robot at `poses` (from :meth:`body_poses`): the platform disc,
        each leg link as a bar, each drone as a body with four rotor discs, and, for each
        thrust given [N], an arrow along the drone's +z of THRUST_ARROW_M_PER_N per newton."""
        shapes: list[Shape] = []

        def add(kind, p, r, scale, colour, points=()):
            shapes.append(
                Shape(ns, len(shapes), kind, p, quat.from_matrix(r), scale, colour, points)
            )

        legs = self.description.legs
        lengths = {el.body.name: el.body.length_m for leg in legs for el in leg.chain}
        drones = {leg.drone.name: leg.drone for leg in self.description.legs}
        thrusts = list(thrusts_n or [])
        k = 0
        for p in poses:
            if p.name == "platform":
                d = 2.0 * self.platform_radius_m
                add("cylinder", p.position_m, p.rotation, (d, d, 0.012), rgba)
            elif p.name in lengths:
                length = lengths[p.name]
                if length > 0.0:
                    mid = p.position_m + p.rotation[:, 0] * (length / 2.0)
                    add("cylinder", mid, p.rotation @ _Z_TO_X, (0.02, 0.02, length), rgba)
            elif p.name in drones:
                dr = drones[p.name]
                a = dr.arm_length_m
                add("cube", p.position_m, p.rotation, (1.4 * a, 1.4 * a, 0.04), rgba)
                for az in ROTOR_AZIMUTHS_RAD:
                    hub = p.position_m + p.rotation @ np.array(
                        [a * math.cos(az), a * math.sin(az), 0.03]
                    )
                    dia = dr.rotor_diameter_m
                    add("cylinder", hub, p.rotation, (dia, dia, 0.005), rgba)
                f = thrusts[k] if k < len(thrusts) else None
                k += 1
                if f is not None and np.isfinite(f):
                    length = max(float(f), 0.0) * THRUST_ARROW_M_PER_N
                    end = p.position_m + p.rotation[:, 2] * length
                    add(
                        "arrow",
                        p.position_m,
                        np.eye(3),
                        (0.02, 0.045, 0.06),
                        thrust_rgba,
                        (p.position_m.copy(), end),
                    )
        return shapes
