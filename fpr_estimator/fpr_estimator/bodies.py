"""Rigid-body poses from motion capture -> measured configuration q of the passive architecture
(paper eq. 1), with its covariance in the tangent space. Pure core: no rclpy.

Body frames, as the MOCAP rigid bodies must be defined (the simulator publishes the same):
- the platform body is the platform frame F_p (origin P), world ENU;
- a leg body is the frame of its joint (the Pinocchio joint frame of the body's last joint
  coordinate): origin at the joint, the body extending along its +x, as in the description;
- a drone body: only its position is used, the drone CoM O_i = leg tip (eq. 2-3).

Joint coordinates come, per leg, from
1. the leg bodies' orientations relative to their parent (exact for a revolute joint: the angle
   about its axis that best fits the relative rotation), or
2. the tip position (the last leg body's pose, or the tracked drone position) through
   FprModel.direct_geometric_model (eq. 4) with the platform pose known, or
3. when the platform itself is not tracked but every drone is, the full direct geometric model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fpr_model import quaternion as quat
from fpr_model.description import RobotDescription, rpy_to_matrix
from fpr_model.model import FprModel

# Same values as fpr_msgs/Configuration (checked by a test); the core does not import messages.
FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL = 1
FLAG_BODY_MISSING = 2
FLAG_JUMP = 4


@dataclass(frozen=True)
class BodyPose:
    """A tracked rigid body: position [m] and unit quaternion (x, y, z, w), world ENU."""

    position_m: np.ndarray
    quat_xyzw: np.ndarray


def check_pose(
    position_m: np.ndarray, quat_xyzw: np.ndarray, quat_norm_tol: float = 0.01
) -> tuple[BodyPose | None, str | None]:
    """Validate one MOCAP pose. Returns (pose, None) with the quaternion renormalised, or
    (None, reason) with reason "nan" (untracked / NaN / Inf) or "non_unit_quaternion"."""
    p = np.asarray(position_m, dtype=float).reshape(-1)
    h = np.asarray(quat_xyzw, dtype=float).reshape(-1)
    if p.shape != (3,) or h.shape != (4,):
        return None, "nan"
    # scalar maths: seven bodies a frame at 200 Hz, on the latency path; numpy's reductions
    # cost ~15 us a pose here, these ~2 us
    values = (*p.tolist(), *h.tolist())
    if not all(map(math.isfinite, values)):
        return None, "nan"
    x, y, z, w = values[3:]
    nrm = math.sqrt(x * x + y * y + z * z + w * w)
    if abs(nrm - 1.0) > quat_norm_tol:
        return None, "non_unit_quaternion"
    return BodyPose(p, h / nrm), None


@dataclass(frozen=True)
class BodyMap:
    """Which MOCAP body is which robot part.

    platform: body name of the platform; legs[i][k]: body name of leg i's k-th chain body (None:
    not tracked); drones[i]: body name of drone i (None: not tracked)."""

    platform: str
    legs: tuple[tuple[str | None, ...], ...]
    drones: tuple[str | None, ...]

    @classmethod
    def from_description(
        cls, desc: RobotDescription, overrides: dict[str, str] | None = None
    ) -> BodyMap:
        """Defaults from the description's names (`platform`, `leg1_link`, `drone1`, ...).
        `overrides` maps a description name to the MOCAP body name; an empty value means the
        part is not tracked. Unknown keys raise ValueError naming them."""
        ov = dict(overrides or {})
        known = {"platform"}
        known |= {el.body.name for leg in desc.legs for el in leg.chain}
        known |= {d.name for d in desc.drones}
        unknown = sorted(set(ov) - known)
        if unknown:
            raise ValueError(
                f"body_names: unknown robot part(s) {unknown} (known: {sorted(known)})"
            )

        def name(part: str) -> str | None:
            v = ov.get(part, part)
            return v if v else None

        return cls(
            platform=name("platform") or "platform",
            legs=tuple(tuple(name(el.body.name) for el in leg.chain) for leg in desc.legs),
            drones=tuple(name(d.name) for d in desc.drones),
        )

    def all_bodies(self) -> list[str]:
        out = [self.platform]
        out += [b for leg in self.legs for b in leg if b]
        out += [d for d in self.drones if d]
        return out


@dataclass
class SolveResult:
    """q (n_q + 1) or None, covariance (n_q x n_q, tangent space of Configuration.covariance),
    Configuration flags, names of configured bodies that were missing, per-leg source
    ("bodies", "tip", "drone", "dgm_full"), and a message when q is None."""

    q: np.ndarray | None
    covariance: np.ndarray | None
    flags: int
    missing: list[str] = field(default_factory=list)
    leg_sources: list[str] = field(default_factory=list)
    message: str = ""


def _revolute_angle(r_rel: np.ndarray, axis: np.ndarray) -> float:
    """Angle theta about `axis` whose rotation is closest (Frobenius) to r_rel:
    maximises tr(R(theta)^T r_rel) = cos(theta) (tr r_rel - a^T r_rel a) + sin(theta) a.vee."""
    vee = np.array(
        [r_rel[2, 1] - r_rel[1, 2], r_rel[0, 2] - r_rel[2, 0], r_rel[1, 0] - r_rel[0, 1]]
    )
    return math.atan2(float(axis @ vee), float(np.trace(r_rel) - axis @ r_rel @ axis))


class ConfigurationSolver:
    """Rigid-body poses -> q for one robot (see the module docstring).

    sigma_position_m, sigma_rotation_rad: MOCAP noise of one body (1 sigma);
    sigma_joint_from_bodies_rad: joint angle noise from two bodies' relative rotation;
    accept_residual_m: rms tip residual accepted from the direct geometric model (MOCAP noise
    makes a revolute leg's 3 measured tip coordinates inconsistent at the mm level)."""

    def __init__(
        self,
        model: FprModel,
        body_map: BodyMap | None = None,
        *,
        sigma_position_m: float = 1e-3,
        sigma_rotation_rad: float = math.radians(0.5),
        sigma_joint_from_bodies_rad: float | None = None,
        accept_residual_m: float = 0.03,
    ):
        self.model = model
        desc = model.description
        self.desc = desc
        self.body_map = body_map or BodyMap.from_description(desc)
        if len(self.body_map.legs) != desc.n_drones or len(self.body_map.drones) != desc.n_drones:
            raise ValueError("body map does not match the robot's number of legs")
        self.sigma_p = sigma_position_m
        self.sigma_r = sigma_rotation_rad
        self.sigma_j = (
            math.sqrt(2.0) * sigma_rotation_rad
            if sigma_joint_from_bodies_rad is None
            else sigma_joint_from_bodies_rad
        )
        self.accept_residual_m = accept_residual_m
        # joint coordinate slice of each leg in q[7:], and the Pinocchio joint of each leg body
        self._leg_slices: list[slice] = []
        k = 0
        pm = model.model
        self._body_joint_ids: list[list[int]] = []
        for leg in desc.legs:
            n_leg = len(leg.coordinate_names)
            self._leg_slices.append(slice(k, k + n_leg))
            k += n_leg
            self._body_joint_ids.append(
                [pm.getJointId(el.joint.coordinate_names[-1]) for el in leg.chain]
            )
        self._analytic = [all(el.joint.type == "revolute" for el in leg.chain) for leg in desc.legs]
        # constant per chain element: the joint frame's placement in its parent's
        self._placement_rot = [
            [rpy_to_matrix(el.placement_rpy_rad) for el in leg.chain] for leg in desc.legs
        ]
        self._tip_local = [np.asarray(t) for t in model._tip_local]

    # --------------------------------------------------------------------- ground-truth poses
    def body_poses(self, q: np.ndarray) -> dict[str, BodyPose]:
        """The poses a MOCAP system would report at q (for tests, the simulator, replays):
        platform, every leg body (its joint frame) and every drone (position only, identity
        orientation)."""
        import pinocchio as pin

        m, d = self.model.model, self.model.data
        pin.forwardKinematics(m, d, q)
        bm = self.body_map
        out = {bm.platform: BodyPose(np.array(q[0:3]), np.array(q[3:7]))}
        tips = self.model.tip_positions(q)
        for i, leg in enumerate(bm.legs):
            for k, name in enumerate(leg):
                if name:
                    oMi = d.oMi[self._body_joint_ids[i][k]]
                    out[name] = BodyPose(
                        np.array(oMi.translation), quat.from_matrix(np.array(oMi.rotation))
                    )
            if bm.drones[i]:
                out[bm.drones[i]] = BodyPose(tips[i].copy(), quat.IDENTITY_XYZW.copy())
        return out

    # --------------------------------------------------------------------------------- solve
    def _leg_from_bodies(
        self, i: int, r_platform: np.ndarray, poses: dict[str, BodyPose]
    ) -> np.ndarray | None:
        """Joint angles of an all-revolute leg from its bodies' world orientations."""
        leg = self.desc.legs[i]
        names = self.body_map.legs[i]
        angles = []
        r_parent = r_platform @ leg.mount_rotation
        for k, el in enumerate(leg.chain):
            name = names[k]
            if not name or name not in poses:
                return None
            r_joint = r_parent @ self._placement_rot[i][k]
            r_body = quat.to_matrix(poses[name].quat_xyzw)
            theta = _revolute_angle(r_joint.T @ r_body, el.joint.axes[0])
            angles.append(theta)
            # continue the chain from the measured body (its tip frame is rotation-free)
            r_parent = r_body
        return np.array(angles)

    def _tip_from_last_body(self, i: int, poses: dict[str, BodyPose]) -> np.ndarray | None:
        name = self.body_map.legs[i][-1]
        if not name or name not in poses:
            return None
        p = poses[name]
        return p.position_m + quat.rotate(p.quat_xyzw, self._tip_local[i])

    def solve(self, poses: dict[str, BodyPose], q_guess: np.ndarray) -> SolveResult:
        """q from the tracked bodies (already validated with :func:`check_pose`; absent = not
        tracked). `q_guess`: the last configuration (start of the Newton iterations and of
        angle continuity). Never raises on missing data: returns q None and a message."""
        bm = self.body_map
        model = self.model
        n_q = model.n_q
        missing = [b for b in bm.all_bodies() if b not in poses]
        flags = FLAG_BODY_MISSING if missing else 0
        q = np.array(q_guess, dtype=float)
        cov = np.zeros((n_q, n_q))
        sources: list[str] = []
        platform = poses.get(bm.platform)

        if platform is None:
            xi = [poses.get(d).position_m if d and d in poses else None for d in bm.drones]
            if any(x is None for x in xi):
                return SolveResult(
                    None,
                    None,
                    flags,
                    missing,
                    [],
                    "platform not tracked and not every drone tracked: q is not observable",
                )
            res = model.direct_geometric_model(
                np.concatenate(xi), q, accept_residual_m=self.accept_residual_m
            )
            if not res.converged:
                return SolveResult(None, None, flags, missing, [], res.message)
            J = model.jacobian(res.q)
            try:
                cov = self.sigma_p**2 * np.linalg.inv(J.T @ J)
            except np.linalg.LinAlgError:
                # a singular configuration (seen: the landed robot, drones down beside it): the
                # drones alone do not determine q; the frame is unsolved, fpr_mocap goes on
                return SolveResult(
                    None,
                    None,
                    flags,
                    missing,
                    [],
                    "platform not tracked and J^T J singular: q is not observable from the drones",
                )
            return SolveResult(
                res.q,
                cov,
                flags | FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL,
                missing,
                ["dgm_full"] * model.n,
                "",
            )

        q[0:3] = platform.position_m
        q[3:7] = platform.quat_xyzw
        cov[0:3, 0:3] = self.sigma_p**2 * np.eye(3)
        cov[3:6, 3:6] = self.sigma_r**2 * np.eye(3)
        r_platform = quat.to_matrix(platform.quat_xyzw)
        tip_targets: list[np.ndarray | None] = [None] * model.n
        need_dgm = False
        for i in range(model.n):
            sl = self._leg_slices[i]
            angles = self._leg_from_bodies(i, r_platform, poses) if self._analytic[i] else None
            if angles is not None:
                # keep angle continuity with the guess (atan2 wraps at +-pi)
                guess = q[7:][sl]
                angles = guess + np.angle(np.exp(1j * (angles - guess)))
                q[7 + sl.start : 7 + sl.stop] = angles
                cov[6 + sl.start : 6 + sl.stop, 6 + sl.start : 6 + sl.stop] = self.sigma_j**2 * (
                    np.eye(sl.stop - sl.start)
                )
                sources.append("bodies")
                continue
            tip = self._tip_from_last_body(i, poses)
            src = "tip"
            if tip is None and bm.drones[i] and bm.drones[i] in poses:
                tip = poses[bm.drones[i]].position_m
                src = "drone"
            if tip is None:
                return SolveResult(
                    None,
                    None,
                    flags,
                    missing,
                    sources,
                    f"leg {self.desc.legs[i].name}: neither its bodies nor its drone are tracked",
                )
            tip_targets[i] = tip
            sources.append(src)
            need_dgm = True

        if need_dgm:
            current = model.tip_positions(q)
            target = np.concatenate(
                [t if t is not None else current[i] for i, t in enumerate(tip_targets)]
            )
            res = model.direct_geometric_model(
                target, q, platform_known=True, accept_residual_m=self.accept_residual_m
            )
            if not res.converged:
                return SolveResult(None, None, flags, missing, sources, res.message)
            q = res.q
            J = model.jacobian(q)
            for i, t in enumerate(tip_targets):
                if t is None:
                    continue
                sl = self._leg_slices[i]
                cols = slice(6 + sl.start, 6 + sl.stop)
                Jl = J[3 * i : 3 * i + 3, cols]
                # tip noise: the tracked point's own noise (leg-body tips also carry rotation
                # noise times the leg length); the platform pose error is ignored here
                s2 = self.sigma_p**2
                if sources[i] == "tip":
                    s2 += (self.sigma_r * float(np.linalg.norm(self._tip_local[i]))) ** 2
                cov[cols, cols] = s2 * np.linalg.inv(Jl.T @ Jl)
            flags |= FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL
        return SolveResult(q, cov, flags, missing, sources, "")
