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
from typing import NamedTuple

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
    #: the weighted least-squares fit of the platform's pose and the drones' positions was
    #: applied (False: off, not enough rows, or refused: see ConfigurationSolver.fit_max_rms_sigma)
    refined: bool = False


class _Linearisation(NamedTuple):
    """The fit linearised at q_ref for one set of tracked bodies: weighted Jacobian H, gain
    (H^T W H)^-1 H^T W (a step is gain @ weighted residual) and covariance (H^T W H)^-1."""

    q_ref: np.ndarray
    jacobian: np.ndarray
    gain: np.ndarray
    covariance: np.ndarray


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
    makes a revolute leg's 3 measured tip coordinates inconsistent at the mm level);
    fit_platform_and_drones: fit q to the platform's pose and every drone's position at once
    (weighted least squares: :meth:`fit_converged`, done in one Gauss-Newton step from the last
    configuration, or from the direct solution when that is too far). The direct path takes
    the platform's orientation from the platform body alone and each leg from its own bodies;
    the drones, ~1 m out on the legs, fix the same coordinates several times better (3-DSR,
    1 mm / 0.5 deg per body: orientation 0.5 -> ~0.07 deg, legs 0.7 -> ~0.08 deg, 1 sigma;
    the leg bodies' orientations would add little, 0.06 deg, and cost a rotation residual
    each). The covariance is the fit's (H^T W H)^-1, with its correlations. It needs the drone
    bodies' origins at the spherical joints, where the description's leg lengths put them;
    fit_max_rms_sigma: the fit is refused (the direct solution is returned) when its residual
    rms per redundant degree, sqrt(chi^2 / (m - n_q)) in sigmas, is above this (honest noise:
    ~1, the largest of 2000 3-DSR frames 1.94): a body that disagrees with the others (a
    swapped or mis-defined MOCAP body, a description off by a centimetre) must not pull them
    all; relinearize_tol, guess_step_max, iterate_above: see :meth:`_linearisation`,
    :meth:`_solve_from_guess`, :meth:`_refine`."""

    def __init__(
        self,
        model: FprModel,
        body_map: BodyMap | None = None,
        *,
        sigma_position_m: float = 1e-3,
        sigma_rotation_rad: float = math.radians(0.5),
        sigma_joint_from_bodies_rad: float | None = None,
        accept_residual_m: float = 0.03,
        fit_platform_and_drones: bool = True,
        fit_max_rms_sigma: float = 2.5,
        relinearize_tol: float = 0.01,
        guess_step_max: float = 0.01,
        iterate_above: float = 0.01,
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
        self.fit_platform_and_drones = fit_platform_and_drones
        self.fit_max_rms_sigma = fit_max_rms_sigma
        self.relinearize_tol = relinearize_tol
        self.guess_step_max = guess_step_max
        self.iterate_above = iterate_above
        self._lin: dict[tuple[bool, tuple[int, ...]], _Linearisation] = {}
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
        if self.fit_platform_and_drones:
            res = self._solve_from_guess(poses, q_guess)
            if res is not None:
                return res
        res = self._solve_direct(poses, q_guess)
        if res.q is None or not self.fit_platform_and_drones:
            return res
        fit = self._refine(poses, res.q)
        if fit is None:
            return res
        q, cov, rms_sigma = fit
        if not rms_sigma <= self.fit_max_rms_sigma:
            return res
        res.q, res.covariance, res.refined = q, cov, True
        res.leg_sources = ["fit"] * self.model.n
        return res

    def _solve_from_guess(
        self, poses: dict[str, BodyPose], q_guess: np.ndarray
    ) -> SolveResult | None:
        """The fit in one step from the last configuration, without the direct solution: at
        200 Hz the robot moves by far less than the fit's nonlinearity matters. None when the
        fit does not apply (a drone untracked, the guess more than `guess_step_max` away, a
        residual above fit_max_rms_sigma): the direct path then solves the frame."""
        rows = self._fit_rows(poses)
        if rows is None or len(rows[1]) < self.model.n:
            return None
        # from the guess itself, not with the measured platform pose put in: that is 0.5 deg
        # off (1 sigma), the last fit ~0.07 deg plus 5 ms of motion
        fit = self._refine(poses, np.asarray(q_guess, dtype=float), max_step=self.guess_step_max)
        if fit is None:
            return None
        q, cov, rms_sigma = fit
        if not rms_sigma <= self.fit_max_rms_sigma:
            return None
        missing = [b for b in self.body_map.all_bodies() if b not in poses]
        # no FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL: that flag says a leg's bodies were missing
        # and its drone stood in (the direct path); the fit uses the drones in every frame
        flags = FLAG_BODY_MISSING if missing else 0
        return SolveResult(q, cov, flags, missing, ["fit"] * self.model.n, "", refined=True)

    def _fit_rows(self, poses: dict[str, BodyPose]) -> tuple[bool, tuple[int, ...]] | None:
        """What the fit uses: the platform's pose (when tracked) and the tracked drones; None
        when they give fewer residual rows than n_q (they cannot determine q)."""
        bm = self.body_map
        platform = bm.platform in poses
        drones = tuple(i for i, d in enumerate(bm.drones) if d and d in poses)
        if 6 * platform + 3 * len(drones) < self.model.n_q:
            return None
        return platform, drones

    def _fit_residual(
        self, q: np.ndarray, poses: dict[str, BodyPose], platform: bool, drones: tuple[int, ...]
    ) -> np.ndarray:
        """Weighted residuals, measured - predicted at q: platform position / sigma_position_m,
        its rotation log(h_meas h(q)^-1) (world side, as the noise model) / sigma_rotation_rad,
        each tracked drone's position / sigma_position_m."""
        parts = []
        if platform:
            pose = poses[self.body_map.platform]
            parts.append((pose.position_m - q[0:3]) / self.sigma_p)
            dh = quat.hamilton(pose.quat_xyzw, quat.conjugate(q[3:7]))
            parts.append(quat.log_map(dh) / self.sigma_r)
        if drones:
            tips = self.model.tip_positions(q)
            bm = self.body_map
            parts.extend((poses[bm.drones[i]].position_m - tips[i]) / self.sigma_p for i in drones)
        return np.concatenate(parts)

    def _fit_jacobian(self, q: np.ndarray, platform: bool, drones: tuple[int, ...]) -> np.ndarray:
        """d(weighted predicted measurements)/d v_q at q (paper coordinates: the platform's
        rows are the identity on its 6 coordinates, a drone's are its 3 rows of J, eq. 9)."""
        n_q = self.model.n_q
        blocks = []
        if platform:
            eye = np.zeros((6, n_q))
            eye[0:3, 0:3] = np.eye(3) / self.sigma_p
            eye[3:6, 3:6] = np.eye(3) / self.sigma_r
            blocks.append(eye)
        if drones:
            J = self.model.jacobian(q)
            blocks.extend(J[3 * i : 3 * i + 3] / self.sigma_p for i in drones)
        return np.vstack(blocks)

    def fit_converged(
        self, poses: dict[str, BodyPose], q0: np.ndarray, max_iter: int = 5, tol: float = 1e-10
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """Weighted least-squares q from the platform's pose and the drones' positions, from
        q0: Gauss-Newton on the manifold to convergence, the Jacobian re-evaluated at every
        step (the reference for :meth:`solve`'s one cached-Jacobian step). Returns (q,
        covariance (H^T W H)^-1, rms residual in sigmas), or None when these bodies do not
        determine q (fewer rows than n_q, or H^T W H singular)."""
        rows = self._fit_rows(poses)
        if rows is None:
            return None
        platform, drones = rows
        q = np.array(q0, dtype=float)
        for _ in range(max_iter):
            H = self._fit_jacobian(q, platform, drones)
            A = H.T @ H
            try:
                dv = np.linalg.solve(A, H.T @ self._fit_residual(q, poses, platform, drones))
            except np.linalg.LinAlgError:
                return None
            q = self.model.integrate(q, dv, 1.0)
            if float(np.max(np.abs(dv))) < tol:
                break
        r = self._fit_residual(q, poses, platform, drones)
        cov = np.linalg.inv(A)
        if not np.all(np.isfinite(cov)):
            return None
        return q, 0.5 * (cov + cov.T), self._rms_per_redundancy(r)

    def _linearisation(
        self, q: np.ndarray, key: tuple[bool, tuple[int, ...]], fresh: bool
    ) -> _Linearisation | None:
        """The fit linearised at q, cached per set of tracked bodies `key` (platform tracked,
        tracked drones); re-evaluated when `fresh` or when the platform orientation or a joint
        has moved by more than `relinearize_tol` since (quaternion components and rad: both
        ~rad for small motions). None when H^T W H is singular."""
        lin = self._lin.get(key)
        moved = math.inf if lin is None else float(np.max(np.abs(q[3:] - lin.q_ref[3:])))
        if fresh or moved > self.relinearize_tol:
            H = self._fit_jacobian(q, *key)
            try:
                cov = np.linalg.inv(H.T @ H)
            except np.linalg.LinAlgError:
                return None
            if not np.all(np.isfinite(cov)):
                return None
            cov = 0.5 * (cov + cov.T)
            lin = _Linearisation(q.copy(), H, cov @ H.T, cov)
            self._lin[key] = lin
        return lin

    def _refine(
        self, poses: dict[str, BodyPose], q0: np.ndarray, max_step: float = math.inf
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """:meth:`fit_converged` in one or two Gauss-Newton steps from q0 (the last
        configuration, or the direct solution), the first with a cached gain
        (:meth:`_linearisation`). A first step larger than `iterate_above` (q0 a few sigmas
        away: the direct solution, a 6-DUS's noisier legs) is followed by a second with the
        Jacobian at its end. None when the first step is larger than `max_step` or these
        bodies do not determine q. The rms residual is the last step's linear prediction."""
        key = self._fit_rows(poses)
        if key is None:
            return None
        platform, drones = key
        q = q0
        for step in range(2):
            lin = self._linearisation(q, key, fresh=step > 0)
            if lin is None:
                return None
            r = self._fit_residual(q, poses, platform, drones)
            dv = lin.gain @ r
            size = float(np.max(np.abs(dv)))
            if step == 0 and size > max_step:
                return None
            q = self.model.integrate(q, dv, 1.0)
            if size <= self.iterate_above:
                break
        return q, lin.covariance, self._rms_per_redundancy(r - lin.jacobian @ dv)

    def _rms_per_redundancy(self, r: np.ndarray) -> float:
        """sqrt(chi^2 / (m - n_q)) of the fit's weighted residuals: ~1 for honest MOCAP noise
        (chi-square with m - n_q degrees of freedom), 0 when there is no redundancy."""
        dof = r.size - self.model.n_q
        return float(np.sqrt(np.dot(r, r) / dof)) if dof > 0 else 0.0

    def _solve_direct(self, poses: dict[str, BodyPose], q_guess: np.ndarray) -> SolveResult:
        bm = self.body_map
        n_q = self.model.n_q
        missing = [b for b in bm.all_bodies() if b not in poses]
        flags = FLAG_BODY_MISSING if missing else 0
        q = np.array(q_guess, dtype=float)
        platform = poses.get(bm.platform)
        if platform is None:
            return self._solve_from_drones(poses, q, flags, missing)
        cov = np.zeros((n_q, n_q))
        sources: list[str] = []
        q[0:3] = platform.position_m
        q[3:7] = platform.quat_xyzw
        cov[0:3, 0:3] = self.sigma_p**2 * np.eye(3)
        cov[3:6, 3:6] = self.sigma_r**2 * np.eye(3)
        tip_targets, message = self._legs_from_tracked_bodies(poses, platform, q, cov, sources)
        if message:
            return SolveResult(None, None, flags, missing, sources, message)
        if any(t is not None for t in tip_targets):
            q, message = self._legs_from_tips(q, cov, tip_targets, sources)
            if q is None:
                return SolveResult(None, None, flags, missing, sources, message)
            flags |= FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL
        return SolveResult(q, cov, flags, missing, sources, "")

    def _solve_from_drones(
        self, poses: dict[str, BodyPose], q: np.ndarray, flags: int, missing: list[str]
    ) -> SolveResult:
        """The platform untracked: q from every drone's position by the direct geometric model
        (Newton from q), its covariance sigma_p^2 (J^T J)^-1."""
        model = self.model
        xi = [poses.get(d).position_m if d and d in poses else None for d in self.body_map.drones]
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

    def _legs_from_tracked_bodies(
        self,
        poses: dict[str, BodyPose],
        platform: BodyPose,
        q: np.ndarray,
        cov: np.ndarray,
        sources: list[str],
    ) -> tuple[list[np.ndarray | None], str]:
        """With the platform tracked: each analytic leg's joints from its bodies' orientations
        (written into q and cov, in place); for the others the tip point to reach, from the
        leg's last body or its drone. Appends each leg's source ("bodies", "tip", "drone").
        (tip targets, None per leg solved here; a message when a leg has neither)."""
        bm = self.body_map
        r_platform = quat.to_matrix(platform.quat_xyzw)
        tip_targets: list[np.ndarray | None] = [None] * self.model.n
        for i in range(self.model.n):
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
                return tip_targets, (
                    f"leg {self.desc.legs[i].name}: neither its bodies nor its drone are tracked"
                )
            tip_targets[i] = tip
            sources.append(src)
        return tip_targets, ""

    def _legs_from_tips(
        self,
        q: np.ndarray,
        cov: np.ndarray,
        tip_targets: list[np.ndarray | None],
        sources: list[str],
    ) -> tuple[np.ndarray | None, str]:
        """The legs with a tip target by the direct geometric model, the platform known (the
        others held at q); their covariance blocks written into cov. (q, "") or (None, the
        model's message) when it did not converge."""
        model = self.model
        current = model.tip_positions(q)
        target = np.concatenate(
            [t if t is not None else current[i] for i, t in enumerate(tip_targets)]
        )
        res = model.direct_geometric_model(
            target, q, platform_known=True, accept_residual_m=self.accept_residual_m
        )
        if not res.converged:
            return None, res.message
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
        return q, ""
