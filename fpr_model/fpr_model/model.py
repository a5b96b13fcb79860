"""Kinematics and dynamics of a flying parallel robot (paper sections 2-3, eq. 2-30), built with
Pinocchio from a :class:`~fpr_model.description.RobotDescription`.

Coordinates, as the paper's (eq. 1):
  q   = [xi_p (3, world, m), h_p (4, unit quaternion x y z w), joint coordinates (n_q - 6)]
  v_q = [d(xi_p)/dt (3, world, m/s), omega_p (3, WORLD frame, rad/s), d(q_i)/dt]
The configuration vector has Pinocchio's free-flyer layout, but Pinocchio's free-flyer velocity is
expressed in the platform frame; this module converts at its boundary so that every public
quantity (J, M, c, alpha_f, dv_q) is in the paper's coordinates.

With v_pin = T v_q, T = blockdiag(R^T, R^T, 1), and Pinocchio's acceleration
a_pin = T dv_q + b, b = [-omega_b x v_b, 0, 0] (the derivative of R^T d(xi_p)/dt), we get
  M = T^T M_pin T,  c = T^T rnea(q, v_pin, b),  J = J_pin T,  Jdot v_q = tip accel at a_pin = b.
The drones enter as point masses at the leg tips O_i (section 3.2.3), so the model with those
masses gives M = M_e + J^T M_d J and c = c_e + J^T M_d (Jdot v_q - g_n) of eq. 22-23 directly;
M_e and c_e come from the passive architecture alone (eq. 11).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesdd, dgesv, dposv

from fpr_model import quaternion as quat
from fpr_model.description import RobotDescription, rpy_to_matrix

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class SingularConfigurationError(ValueError):
    """J (eq. 9) is rank deficient or too badly conditioned at this configuration."""

    def __init__(self, message: str, cond: float, sigma_min: float):
        super().__init__(message)
        self.cond = cond
        self.sigma_min = sigma_min


class InvalidStateError(ValueError):
    """A configuration or velocity is malformed: wrong size, NaN/Inf, non-unit quaternion."""


@dataclass(slots=True)
class Evaluation:
    """Everything the controller and estimator need at one (q, v_q), paper coordinates.

    xi: (n, 3) drone CoM positions O_i, world [m] (eq. 2-3); xi_dot: (3n,) [m/s] (eq. 8);
    J: (3n, n_q) (eq. 9); jdot_v: (3n,) [m/s^2]; M: (n_q, n_q); c: (n_q,) (eq. 23).
    """

    xi: np.ndarray
    xi_dot: np.ndarray
    J: np.ndarray
    jdot_v: np.ndarray
    M: np.ndarray
    c: np.ndarray


@dataclass
class Conditioning:
    rank: int
    cond: float
    sigma_min: float
    sigma_max: float


@dataclass
class DirectGeometricResult:
    """Outcome of the direct geometric model (eq. 4). `q` is None unless `converged`."""

    q: np.ndarray | None
    converged: bool
    iterations: int
    residual_m: float
    message: str


def integrate_configuration(q: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
    """q (+) v_q dt on the configuration manifold (float arrays q (n_q + 1), v_q (n_q)): additive
    for positions and joints; omega_p is world-frame, so the rotation increment multiplies from
    the left, h <- exp(omega dt) o h (eq. A.6 integrated at constant omega). On Python floats,
    one array built at the end: the estimator calls it twice per measurement, and each numpy
    call on these short vectors costs more than its arithmetic, several times more with the
    caches a shared CPU leaves cold (tested against the quaternion module's exp_map and
    Hamilton product). Raises ValueError when the result cannot be normalised."""
    ql, vl = q.tolist(), v.tolist()
    r0, r1, r2 = vl[3] * dt, vl[4] * dt, vl[5] * dt
    th2 = r0 * r0 + r1 * r1 + r2 * r2
    if th2 < 1e-12:  # Taylor: cos(th/2) and sin(th/2)/th to O(th^4), below rounding here
        c, k = 1.0 - th2 / 8.0, 0.5 - th2 / 48.0
    else:
        th = math.sqrt(th2)
        c, k = math.cos(0.5 * th), math.sin(0.5 * th) / th
    x1, y1, z1, w1 = r0 * k, r1 * k, r2 * k, c
    x2, y2, z2, w2 = ql[3:7]
    x = w1 * x2 + w2 * x1 + y1 * z2 - z1 * y2
    y = w1 * y2 + w2 * y1 + z1 * x2 - x1 * z2
    z = w1 * z2 + w2 * z1 + x1 * y2 - y1 * x2
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    nrm = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(nrm) and nrm > 1e-12):
        raise ValueError("cannot normalise the integrated quaternion")
    out = [ql[0] + vl[0] * dt, ql[1] + vl[1] * dt, ql[2] + vl[2] * dt]
    out += (x / nrm, y / nrm, z / nrm, w / nrm)
    for i in range(7, len(ql)):
        out.append(ql[i] + vl[i - 1] * dt)
    return np.array(out)


def difference_configuration(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """q1 (-) q0 in v_q coordinates (n_q): differences of positions and joints, the world-frame
    rotation vector of h1 o conj(h0) on the short way (angle in [0, pi]), so that
    integrate_configuration(q0, difference_configuration(q0, q1), 1) == q1. On floats (as
    integrate_configuration)."""
    a, b = q0.tolist(), q1.tolist()
    x1, y1, z1, w1 = b[3:7]
    x2, y2, z2, w2 = a[3:7]
    x2, y2, z2 = -x2, -y2, -z2
    x = w1 * x2 + w2 * x1 + y1 * z2 - z1 * y2
    y = w1 * y2 + w2 * y1 + z1 * x2 - x1 * z2
    z = w1 * z2 + w2 * z1 + x1 * y2 - y1 * x2
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    if w < 0.0:  # the short way (angle in [0, pi])
        x, y, z, w = -x, -y, -z, -w
    sn = math.sqrt(x * x + y * y + z * z)
    k = 2.0 if sn < 1e-12 else 2.0 * math.atan2(sn, w) / sn
    d = [b[0] - a[0], b[1] - a[1], b[2] - a[2], x * k, y * k, z * k]
    for i in range(7, len(a)):
        d.append(b[i] - a[i])
    return np.array(d)


class _EvalBuffers(NamedTuple):
    """What evaluate(), control_terms() and forward_acceleration() reuse on every call (one
    model's Pinocchio data and preallocated arrays; not thread-safe, like the data)."""

    model: pin.Model
    data: pin.Data
    T: np.ndarray  #: v_pin = T v_q, T = blockdiag(R^T, R^T, 1), refilled per call
    T_blocks: np.ndarray  #: T's two R^T blocks as one (2, 3, 3) view: one assignment fills both
    b: np.ndarray  #: [-omega_b x v_b, 0...] (module docstring)
    JM: np.ndarray  #: J_pin (3n rows) stacked on M_pin: one product with T converts both
    n3: int  #: 3n, J's rows
    M_lower: np.ndarray  #: flat indices of M's strict lower triangle
    M_upper: np.ndarray  #: ... and of their mirrors (crba fills the upper triangle)
    tip_rows: list  #: (tip frame id, J's row slice) per drone
    r_index: np.ndarray  #: flat indices in J of xi_i - xi_p: -[xi_i - xi_p]x is J's columns 3-5
    n: int  #: drones
    T_index: np.ndarray  #: flat indices in T of its two R^T blocks (set_rotation fills both)

    @classmethod
    def for_model(
        cls, model: pin.Model, data: pin.Data, tip_frames: list[int], n_q: int
    ) -> _EvalBuffers:
        n = len(tip_frames)
        T = np.eye(n_q)
        st0, st1 = T.strides
        T_blocks = np.lib.stride_tricks.as_strided(
            T, shape=(2, 3, 3), strides=(3 * (st0 + st1), st0, st1), writeable=True
        )
        blocks = [(r, c) for b in (0, 3) for r in range(b, b + 3) for c in range(b, b + 3)]
        lower = np.tril_indices(n_q, -1)
        # entries (1, 2), (2, 0), (0, 1) of each tip's 3 x 3 block -[r]x: r0, r1, r2
        rows = np.arange(n)[:, None] * 3 + np.array([1, 2, 0])
        return cls(
            model=model,
            data=data,
            T=T,
            T_blocks=T_blocks,
            b=np.zeros(n_q),
            JM=np.empty((3 * n + n_q, n_q)),
            n3=3 * n,
            M_lower=np.ravel_multi_index(lower, (n_q, n_q)),
            M_upper=np.ravel_multi_index(lower[::-1], (n_q, n_q)),
            tip_rows=[(f, slice(3 * i, 3 * i + 3)) for i, f in enumerate(tip_frames)],
            r_index=(rows * n_q + np.array([5, 3, 4])).ravel(),
            n=n,
            T_index=np.ravel_multi_index(tuple(np.array(blocks).T), (n_q, n_q)),
        )

    def set_rotation(self, h: np.ndarray) -> None:
        """T's blocks to R^T, R the rotation of the unit quaternion h (x, y, z, w; world from
        platform). On floats, in the order of Eigen's Quaternion::toRotationMatrix (equal to it
        bit for bit, tested): the Pinocchio call and its transpose cost twice as much, and
        more with cold caches (every estimator and controller step)."""
        x, y, z, w = h.tolist()
        tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
        twx, twy, twz = tx * w, ty * w, tz * w
        txx, txy, txz = tx * x, ty * x, tz * x
        tyy, tyz, tzz = ty * y, tz * y, tz * z
        rt = (
            1.0 - (tyy + tzz),
            txy + twz,
            txz - twy,
            txy - twz,
            1.0 - (txx + tzz),
            tyz + twx,
            txz + twy,
            tyz - twx,
            1.0 - (txx + tyy),
        )
        self.T.flat[self.T_index] = rt + rt


def _add_chain_joint(
    model: pin.Model, parent: int, linear: bool, axis: np.ndarray, placement: pin.SE3, name: str
) -> int:
    """One coordinate of a joint (fpr_model.joint_types): a translation along `axis` when
    `linear`, else a rotation about it."""
    if linear:
        jm = pin.JointModelPrismaticUnaligned(axis)
    else:
        jm = pin.JointModelRevoluteUnaligned(axis)
    return model.addJoint(parent, jm, placement, name)


class FprModel:
    """The FPR model of one robot description. Not thread-safe (it owns Pinocchio data)."""

    #: J is treated as singular above this condition number (typed error, never a NaN)
    MAX_COND = 1e8

    def __init__(self, description: RobotDescription, *, check_rank: bool = True):
        self.description = description
        self.n = description.n_drones
        self.n_q = description.n_q
        self.nq_config = description.n_q + 1
        self.joint_names = description.joint_names
        self.drone_masses_kg = np.array([d.mass_kg for d in description.drones])
        self.max_thrust_n = np.array([d.max_thrust_n for d in description.drones])
        self.min_thrust_n = np.array([d.min_thrust_n for d in description.drones])
        self.gravity = np.array([0.0, 0.0, -description.gravity_m_s2])
        self.model_e, self.tip_frames = self._build(with_drones=False)
        self.model, tips_full = self._build(with_drones=True)
        assert tips_full == self.tip_frames
        self.data_e = self.model_e.createData()
        self.data = self.model.createData()
        self._tip_parent = [self.model.frames[f].parentJoint for f in self.tip_frames]
        self._tip_local = [self.model.frames[f].placement.translation for f in self.tip_frames]
        self._Md = np.repeat(self.drone_masses_kg, 3)
        self._gn = np.tile(self.gravity, self.n)
        self._buf = _EvalBuffers.for_model(self.model, self.data, self.tip_frames, self.n_q)
        if check_rank:
            cnd = self.conditioning(self.nominal_configuration())
            if cnd.rank < self.n_q:
                from fpr_model.description import DescriptionError

                raise DescriptionError(
                    f"robot {description.name!r}: J is rank deficient at the nominal "
                    f"configuration (rank {cnd.rank} < n_q = {self.n_q}, cond {cnd.cond:.3g}); "
                    "the paper's model needs rank(J) = n_q"
                )

    # ---------------------------------------------------------------------------------- build
    def _build(self, with_drones: bool) -> tuple[pin.Model, list[int]]:
        d = self.description
        model = pin.Model()
        model.name = d.name
        model.gravity = pin.Motion(np.array([0.0, 0.0, -d.gravity_m_s2, 0.0, 0.0, 0.0]))
        root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "platform")
        p = d.platform
        model.appendBodyToJoint(
            root, pin.Inertia(p.mass_kg, p.com_m, p.inertia_kg_m2), pin.SE3.Identity()
        )
        tips = []
        for leg in d.legs:
            parent = root
            placement = pin.SE3(leg.mount_rotation, leg.mount_position_m)
            for el in leg.chain:
                placement = placement * pin.SE3(rpy_to_matrix(el.placement_rpy_rad), np.zeros(3))
                names = el.joint.coordinate_names
                for k, axis in enumerate(el.joint.axes):
                    parent = _add_chain_joint(
                        model, parent, el.joint.linear, axis, placement, names[k]
                    )
                    placement = pin.SE3.Identity()
                b = el.body
                model.appendBodyToJoint(
                    parent, pin.Inertia(b.mass_kg, b.com_m, b.inertia_kg_m2), pin.SE3.Identity()
                )
                placement = pin.SE3(np.eye(3), np.array([b.length_m, 0.0, 0.0]))
            tip = placement.translation.copy()
            if with_drones:
                # the drone as a point mass at O_i: its rotation is decoupled (section 3.1)
                model.appendBodyToJoint(
                    parent,
                    pin.Inertia(leg.drone.mass_kg, tip, np.zeros((3, 3))),
                    pin.SE3.Identity(),
                )
            fid = model.addFrame(
                pin.Frame(
                    f"{leg.drone.name}_tip", parent, pin.SE3(np.eye(3), tip), pin.FrameType.OP_FRAME
                )
            )
            tips.append(fid)
        return model, tips

    # --------------------------------------------------------------------------- configurations
    def make_configuration(
        self,
        platform_position_m: np.ndarray,
        platform_quat_xyzw: np.ndarray,
        joint_positions: np.ndarray,
    ) -> np.ndarray:
        """q = [xi_p, h_p (x y z w), joints] (length n_q + 1)."""
        q = np.empty(self.nq_config)
        q[0:3] = platform_position_m
        q[3:7] = quat.normalized(np.asarray(platform_quat_xyzw, dtype=float))
        q[7:] = joint_positions
        return q

    def nominal_configuration(self) -> np.ndarray:
        d = self.description
        h = quat.from_matrix(rpy_to_matrix(d.nominal_platform_rpy_rad))
        return self.make_configuration(d.nominal_platform_position_m, h, d.nominal_joint_positions)

    def validate_state(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Raise InvalidStateError naming the problem (size, NaN/Inf, quaternion norm)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq_config,):
            raise InvalidStateError(f"q has shape {q.shape}, expected ({self.nq_config},)")
        if not np.all(np.isfinite(q)):
            raise InvalidStateError("q contains NaN or Inf")
        if not quat.is_unit(q[3:7], tol=1e-3):
            raise InvalidStateError(f"platform quaternion norm {np.linalg.norm(q[3:7]):.6f} != 1")
        if v is not None:
            v = np.asarray(v, dtype=float)
            if v.shape != (self.n_q,):
                raise InvalidStateError(f"v_q has shape {v.shape}, expected ({self.n_q},)")
            if not np.all(np.isfinite(v)):
                raise InvalidStateError("v_q contains NaN or Inf")

    def integrate(self, q: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """q (+) v_q dt on the configuration manifold; omega_p is world-frame, so the rotation
        increment multiplies from the left: h <- exp(omega dt) o h."""
        return integrate_configuration(
            np.asarray(q, dtype=float), np.asarray(v, dtype=float), float(dt)
        )

    def difference(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """q1 (-) q0 in v_q coordinates: integrate(q0, difference(q0, q1), 1) == q1."""
        return difference_configuration(np.asarray(q0, dtype=float), np.asarray(q1, dtype=float))

    def random_configuration(
        self, rng: np.random.Generator, spread_rad: float = 0.3, spread_m: float = 0.5
    ) -> np.ndarray:
        """A configuration near the nominal one (for tests and benchmarks)."""
        q0 = self.nominal_configuration()
        dv = np.concatenate(
            [
                rng.uniform(-spread_m, spread_m, 3),
                rng.uniform(-spread_rad, spread_rad, 3),
                rng.uniform(-spread_rad, spread_rad, self.n_q - 6),
            ]
        )
        return self.integrate(q0, dv, 1.0)

    # -------------------------------------------------------------------------------- kinematics
    def _to_pin(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        R = quat.to_matrix(q[3:7])
        Rt = R.T
        v_pin = np.array(v, dtype=float)
        v_pin[0:3] = Rt @ v[0:3]
        v_pin[3:6] = Rt @ v[3:6]
        b = np.zeros(self.n_q)
        b[0:3] = -np.cross(v_pin[3:6], v_pin[0:3])
        return R, v_pin, b

    def tip_positions(self, q: np.ndarray) -> np.ndarray:
        """Inverse geometric model xi_i = f_i(q) (eq. 2-3): (n, 3) drone CoM positions, world."""
        pin.forwardKinematics(self.model, self.data, q)
        return np.array(
            [
                self.data.oMi[j].act(p)
                for j, p in zip(self._tip_parent, self._tip_local, strict=True)
            ]
        )

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J of eq. 9, (3n, n_q), paper coordinates."""
        pin.computeJointJacobians(self.model, self.data, q)
        J = np.vstack(
            [pin.getFrameJacobian(self.model, self.data, f, LWA)[:3] for f in self.tip_frames]
        )
        Rt = quat.to_matrix(q[3:7]).T
        J[:, 0:3] = J[:, 0:3] @ Rt
        J[:, 3:6] = J[:, 3:6] @ Rt
        return J

    def conditioning(self, q: np.ndarray, J: np.ndarray | None = None) -> Conditioning:
        """Rank and condition number of J (singular values, tolerance as numpy's matrix_rank)."""
        J = self.jacobian(q) if J is None else J
        s = np.linalg.svd(J, compute_uv=False)
        tol = s[0] * max(J.shape) * np.finfo(float).eps
        rank = int(np.sum(s > tol))
        cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
        return Conditioning(rank=rank, cond=cond, sigma_min=float(s[-1]), sigma_max=float(s[0]))

    def check_jacobian(self, J: np.ndarray, max_cond: float | None = None) -> Conditioning:
        """Raise SingularConfigurationError when J is rank deficient or cond(J) > max_cond."""
        # LAPACK directly: numpy.linalg.svd costs ~4x more in call overhead for a 9 x 9 matrix
        _, s, _, info = dgesdd(J, compute_uv=0)
        if info != 0 or not np.all(np.isfinite(s)):
            s = np.linalg.svd(J, compute_uv=False)  # raises LinAlgError on a non-finite J
        cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
        limit = self.MAX_COND if max_cond is None else max_cond
        if not cond <= limit:
            raise SingularConfigurationError(
                f"J is singular or ill-conditioned: cond(J) = {cond:.3g} > {limit:.3g}, "
                f"smallest singular value {s[-1]:.3g}",
                cond=cond,
                sigma_min=float(s[-1]),
            )
        return Conditioning(
            rank=J.shape[1], cond=cond, sigma_min=float(s[-1]), sigma_max=float(s[0])
        )

    # ---------------------------------------------------------------------------------- dynamics
    def evaluate(self, q: np.ndarray, v: np.ndarray) -> Evaluation:
        """Kinematics and dynamics at (q, v_q): xi, xi_dot, J, Jdot v_q, M, c (eq. 2-23).

        Written for speed (the controller calls it every step): preallocated buffers, few numpy
        calls; each Python-level operation costs 0.1-1 us against ~4 us of Pinocchio work.
        """
        m, d, T, _, b, JM, n3, M_lower, M_upper, tip_rows, r_index, n, _ = self._buf
        self._buf.set_rotation(q[3:7])
        v_pin = T.dot(v)  # ndarray.dot: ~0.3 us less call overhead than @ at this size
        # b = d(R^T xi_dot)/dt - R^T xi_ddot = -omega_b x v_b (see the module docstring)
        u0, u1, u2, w0, w1, w2 = v_pin[0:6].tolist()
        b[0] = w2 * u1 - w1 * u2
        b[1] = w0 * u2 - w2 * u0
        b[2] = w1 * u0 - w0 * u1
        # the WORLD convention also leaves the joint Jacobians in data.J; upper triangle only
        JM[n3:] = pin.crba(m, d, q, pin.Convention.WORLD)
        Mf = JM[n3:].reshape(-1)
        Mf[M_lower] = Mf[M_upper]
        c = pin.rnea(m, d, q, v_pin, b).dot(T)  # T^T (c_pin + M_pin b), gravity included
        # rnea keeps its accelerations (gravity included) in data.a_gf and leaves data.a as it
        # was: a kinematics pass at a_pin = b gives the tips' Jdot v_q
        pin.forwardKinematics(m, d, q, v_pin, b)
        jdv = np.empty(n3)
        for f, rows in tip_rows:
            JM[rows] = pin.getFrameJacobian(m, d, f, LWA)[:3]
            jdv[rows] = pin.getFrameClassicalAcceleration(m, d, f, LWA).linear
        JMp = JM.dot(T)
        Jp = JMp[:n3]
        # eq. 9: J's platform-rotation columns are -[xi_i - xi_p]x, which gives xi exactly
        xi = Jp.take(r_index).reshape(n, 3)
        xi += q[0:3]
        return Evaluation(xi=xi, xi_dot=Jp.dot(v), J=Jp, jdot_v=jdv, M=T.T.dot(JMp[n3:]), c=c)

    def passive_dynamics(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """M_e and c_e of eq. 11 (passive architecture without the drones), paper coordinates."""
        m, d = self.model_e, self.data_e
        _, v_pin, b = self._to_pin(q, v)
        pin.crba(m, d, q)
        Mp = np.triu(d.M) + np.triu(d.M, 1).T
        tau = pin.rnea(m, d, q, v_pin, b)
        T = np.eye(self.n_q)
        Rt = _ROT_T(q)
        T[0:3, 0:3] = Rt
        T[3:6, 3:6] = Rt
        return T.T @ Mp @ T, T.T @ tau

    def dynamics_from_parts(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """M and c assembled as eq. 22 writes them: M_e + J^T M_d J, c_e + J^T M_d (Jdot v - g_n).
        (Slower than :meth:`evaluate`; kept to check it.)"""
        ev = self.evaluate(q, v)
        Me, ce = self.passive_dynamics(q, v)
        JtMd = ev.J.T * self._Md
        return Me + JtMd @ ev.J, ce + JtMd @ (ev.jdot_v - self._gn)

    def inverse_dynamics(
        self,
        ev: Evaluation,
        dv: np.ndarray,
        *,
        max_cond: float | None = None,
        check: bool = True,
    ) -> np.ndarray:
        """Drone forces alpha_f (3n, world, N) that produce dv_q: eq. 29, J^-T (M dv + c), or for
        3n > n_q the minimum-norm solution of eq. 30, (J^T)^+ (M dv + c).
        Raises SingularConfigurationError near a singularity (cond(J) > max_cond). `check=False`
        skips that test (an SVD) for callers that already checked J at this configuration."""
        if check:
            self.check_jacobian(ev.J, max_cond)
        tau = ev.M.dot(dv) + ev.c
        # LAPACK directly (dgesv / dposv): numpy.linalg.solve's overhead is 4 us of a 9 x 9 solve
        if ev.J.shape[0] == ev.J.shape[1]:
            _, _, x, info = dgesv(ev.J.T, tau)
        else:
            _, y, info = dposv(ev.J.T @ ev.J, tau)
            x = ev.J @ y
        if info != 0:
            raise SingularConfigurationError(
                "J is singular: the drone forces of eq. 29/30 are undefined",
                cond=math.inf,
                sigma_min=0.0,
            )
        return x

    def forward_dynamics(self, ev: Evaluation, f: np.ndarray) -> np.ndarray:
        """dv_q = M^-1 (J^T f - c) (eq. 23) for drone forces f (3n, world, N)."""
        _, x, info = dposv(ev.M, ev.J.T @ f - ev.c)
        if info != 0:
            return np.linalg.solve(ev.M, ev.J.T @ f - ev.c)  # raises LinAlgError if singular
        return x

    def hover_forces(self, q: np.ndarray) -> np.ndarray:
        """alpha_f (3n) holding the robot still at q (v_q = 0, dv_q = 0)."""
        ev = self.evaluate(q, np.zeros(self.n_q))
        return self.inverse_dynamics(ev, np.zeros(self.n_q))

    # ---------------------------------------------------------------- direct geometric model
    def direct_geometric_model(
        self,
        xi_world: np.ndarray,
        q_guess: np.ndarray,
        *,
        platform_known: bool = False,
        tol_m: float = 1e-9,
        max_iterations: int = 50,
        accept_residual_m: float = 1e-6,
    ) -> DirectGeometricResult:
        """q from measured drone positions (eq. 4) by damped Newton-Raphson from `q_guess`.

        With `platform_known`, the platform pose of `q_guess` is kept and only the joint
        coordinates are solved (the paper's setup: the platform is measured). Converged means the
        rms tip residual fell below `accept_residual_m`; otherwise `q` is None and `message` says
        why (unreachable positions, singular configuration, too many iterations).
        """
        target = np.asarray(xi_world, dtype=float).reshape(-1)
        if target.shape != (3 * self.n,) or not np.all(np.isfinite(target)):
            return DirectGeometricResult(None, False, 0, math.inf, "drone positions malformed")
        q = np.array(q_guess, dtype=float)
        cols = slice(6, self.n_q) if platform_known else slice(0, self.n_q)
        lam = 1e-6
        res = target - self.tip_positions(q).reshape(-1)
        err = float(np.sqrt(res @ res / self.n))
        it = 0
        for it in range(1, max_iterations + 1):  # noqa: B007 - reported after the loop
            if err < tol_m:
                break
            Jc = self.jacobian(q)[:, cols]
            H = Jc.T @ Jc
            g = Jc.T @ res
            step = np.linalg.solve(
                H + lam * np.eye(H.shape[0]) * max(1.0, np.trace(H) / H.shape[0]), g
            )
            dv = np.zeros(self.n_q)
            dv[cols] = step
            q_new = self.integrate(q, dv, 1.0)
            res_new = target - self.tip_positions(q_new).reshape(-1)
            err_new = float(np.sqrt(res_new @ res_new / self.n))
            if err_new < err:
                q, res, err = q_new, res_new, err_new
                lam = max(lam * 0.3, 1e-12)
            else:
                lam *= 10.0
                if lam > 1e6:
                    break
        if err <= accept_residual_m:
            return DirectGeometricResult(q, True, it, err, "converged")
        return DirectGeometricResult(
            None,
            False,
            it,
            err,
            f"did not converge: rms drone position residual {err:.3g} m after {it} iterations "
            "(positions not reachable by this robot, or a start too far away)",
        )


def _ROT_T(q: np.ndarray) -> np.ndarray:  # noqa: N802 - the paper's R^T
    return quat.to_matrix(q[3:7]).T


def load_model(path: str) -> FprModel:
    """FprModel of a description path or name under config/robots (e.g. "3dsr")."""
    from fpr_model.description import load_description

    return FprModel(load_description(path))
