"""Cascade controller core (paper section 4, Fig. 3 blocks 1-3, and section 5.3). No rclpy.

Block 1, outer loop: error e_q (eq. 27, orientation part from eq. 25) and the PID law
    alpha_dv = dv_d + K_d (v_d - v) + K_p e_q + K_i int(e_q)          (eq. 28 + section 5.3)
Block 2: alpha_f = J^-T (M alpha_dv + c) (eq. 29), or the pseudo-inverse form (eq. 30) when
3n > n_q, as :meth:`fpr_model.model.FprModel.inverse_dynamics` computes them (tested equal), with
M alpha_dv + c from one RNEA pass (:func:`fpr_model.control_terms.control_terms`).
Block 3: per drone z_i = alpha_f,i / |alpha_f,i| (eq. 31), R_i = [x_i, z_i x x_i, z_i] (eq. 32,
with x_i the desired heading projected orthogonal to z_i), alpha_h,i from R_i (eq. 33, with the
robust branches of :func:`fpr_model.quaternion.from_matrix`), thrust |alpha_f,i| (eq. 34).

Sign of the orientation error: eq. 25 is linear in h, so delta_epsilon(h_d, -h) =
-delta_epsilon(h_d, h) although h and -h are the same rotation. We use the vector part of
delta_h = h_d o h_bar taken with a non-negative scalar part, which equals eq. 25 whenever the
error is below 180 deg on the paper's side and makes h and -h give the same command.

Anti-windup (documented policy): the integral state is clamped per coordinate to
+-integral_limit, and it is not accumulated on a step that follows a step where any drone's thrust
was saturated (conditional integration), so saturation never charges it.

Saturation: each drone's thrust is clamped to [min_thrust_n, max_thrust_n] of the robot
description keeping the direction of alpha_f,i; the clamp is flagged per drone (diagnostics).

Safety state machine (states = fpr_msgs/ControllerDiagnostics STATE_*):
  IDLE      before start: attitude of the hover force at the trajectory's first sample, minimum
            thrust (or hover thrust with idle_output="hover"); armed on the ground, ready to go.
  TRACKING  the law above along the trajectory (clock started by :meth:`start`).
  FINISHED  after the last waypoint or after :meth:`stop`: the law, holding the reference sample.
  HOLD      no fresh valid state for hold_after_s (or estimator says stale, or J singular):
            each drone flies its hover force of the last valid configuration (attitude and
            thrust: static equilibrium there). A fresh valid state returns to TRACKING/FINISHED.
  DESCEND   HOLD for longer than descend_after_s: open-loop controlled descent, latched until
            :meth:`reset`. Attitudes of the hover forces at the last valid configuration; all
            hover thrusts scaled by (1 - a/g) for v/a seconds (accelerate down to
            descent_speed_m_s), then hover thrust (constant-speed descent) until the estimated
            touchdown at ground_z_m (+1 s), then minimum thrust.
Disturbance compensation (beyond the paper): the model-based estimator's disturbance acceleration
b (dv_q = M^-1 (J^T f - c) + b) is cancelled by alpha_dv - W b in block 2, W = diag(
disturbance_compensation) (0: off, the paper's law), each component of W b clamped to
+-disturbance_limit. A disturbance that is missing, of the wrong size or not finite is not used
(flagged once per state); the PID law then runs alone.
Invalid input (wrong size, NaN/Inf, quaternion norm off by > 1e-3) is rejected in
:meth:`set_state` with a message, never used; it therefore ages the last valid state like a
missing one. Outputs are checked finite before they leave :meth:`step`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import eigenpy  # Eigen's decompositions, as Pinocchio ships them
import numpy as np

from fpr_model.control_terms import control_terms
from fpr_model.model import FprModel, InvalidStateError, SingularConfigurationError
from fpr_model.trajectory import Trajectory, TrajectorySample

# ControllerDiagnostics.STATE_* and DroneCommand.MODE_* (kept numeric so the core needs no msgs)
STATE_IDLE, STATE_TRACKING, STATE_HOLD, STATE_DESCEND, STATE_FINISHED = 0, 1, 2, 3, 4
MODE_TRACKING, MODE_HOLD, MODE_DESCEND, MODE_IDLE = 0, 1, 2, 3
STATE_NAMES = {0: "IDLE", 1: "TRACKING", 2: "HOLD", 3: "DESCEND", 4: "FINISHED"}
_MODE_OF_STATE = {
    STATE_IDLE: MODE_IDLE,
    STATE_TRACKING: MODE_TRACKING,
    STATE_FINISHED: MODE_TRACKING,
    STATE_HOLD: MODE_HOLD,
    STATE_DESCEND: MODE_DESCEND,
}

#: below this |alpha_f,i| [N] the direction of eq. 31 is undefined: keep the previous z_i
FORCE_EPS_N = 1e-3
#: below this norm of the projected heading, x_i is (nearly) parallel to z_i
HEADING_EPS = 1e-3


class ConfigurationError(ValueError):
    """A controller setting is invalid; the message names it."""


# ---------------------------------------------------------------------------------- gains
@dataclass(frozen=True)
class Gains:
    """Diagonal gains (n_q each): K_p [1/s^2], K_d [1/s], K_i [1/s^3] (eq. 28, section 5.3)."""

    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray


def _vector(name: str, value, n: int) -> np.ndarray:
    a = np.atleast_1d(np.asarray(value, dtype=float))
    if a.shape == (1,):
        a = np.full(n, float(a[0]))
    if a.shape != (n,):
        raise ConfigurationError(f"{name}: expected 1 or {n} values, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ConfigurationError(f"{name}: values must be finite, got {a.tolist()}")
    return a


def make_gains(n_q: int, kp=7.0, kd=5.0, ki=1.75) -> Gains:
    """Validated gains; scalars are broadcast. K_p, K_d > 0, K_i >= 0 and K_i < K_p K_d
    elementwise (the PID computed-torque convergence condition of section 5.3)."""
    kp_, kd_, ki_ = _vector("kp", kp, n_q), _vector("kd", kd, n_q), _vector("ki", ki, n_q)
    for name, a in (("kp", kp_), ("kd", kd_)):
        bad = np.flatnonzero(a <= 0.0)
        if bad.size:
            raise ConfigurationError(f"{name}[{bad[0]}] = {a[bad[0]]}: gains must be > 0")
    bad = np.flatnonzero(ki_ < 0.0)
    if bad.size:
        raise ConfigurationError(f"ki[{bad[0]}] = {ki_[bad[0]]}: must be >= 0")
    bad = np.flatnonzero(ki_ >= kp_ * kd_)
    if bad.size:
        k = int(bad[0])
        raise ConfigurationError(
            f"ki[{k}] = {ki_[k]} violates K_i < K_p K_d (kp[{k}] * kd[{k}] = "
            f"{kp_[k] * kd_[k]}): the PID computed-torque loop would not converge"
        )
    return Gains(kp_, kd_, ki_)


@dataclass
class ControllerConfig:
    """Controller settings (node parameters map 1:1). Times [s], speeds [m/s]."""

    gains: Gains
    integral_limit: np.ndarray  # clamp of each integral state (units of e_q times s)
    hold_after_s: float = 0.1
    descend_after_s: float = 1.0
    descent_speed_m_s: float = 0.3
    descent_accel_m_s2: float = 0.5
    ground_z_m: float | None = None  # platform z on the ground; None: the trajectory's start z
    max_cond: float = 1.0e4
    heading_offset_rad: float = 0.0  # X-quad: arms at +-45/+-135 deg of the leg
    idle_output: str = "min_thrust"
    cond_refresh_steps: int = 200  # exact cond(J) (SVD) for diagnostics every this many steps
    # block 3 lead on the force direction z_i [s] (0: off) and its derivative filter [s]: see
    # _lead_forces; 1 / MC_ROLL_P (0.15 s) undoes PX4's first-order attitude lag
    attitude_lead_s: float = 0.0
    attitude_lead_filter_s: float = 0.02
    # weight W of the estimator's disturbance acceleration b subtracted from alpha_dv (one per
    # coordinate of v_q, in [0, 1]; None or zeros: off) and the clamp of each W b component
    # [m/s^2 | rad/s^2]
    disturbance_compensation: np.ndarray | None = None
    disturbance_limit: float = 5.0

    def validate(self, n_q: int) -> None:
        self.integral_limit = _vector("integral_limit", self.integral_limit, n_q)
        if self.disturbance_compensation is None:
            self.disturbance_compensation = np.zeros(n_q)
        self.disturbance_compensation = _vector(
            "disturbance_compensation", self.disturbance_compensation, n_q
        )
        w = self.disturbance_compensation
        if not (np.all(np.isfinite(w)) and np.all(w >= 0.0) and np.all(w <= 1.0)):
            raise ConfigurationError(f"disturbance_compensation: must be in [0, 1], got {w}")
        if not (math.isfinite(self.disturbance_limit) and self.disturbance_limit >= 0.0):
            raise ConfigurationError(
                f"disturbance_limit: must be finite and >= 0, got {self.disturbance_limit}"
            )
        if np.any(self.integral_limit < 0.0):
            raise ConfigurationError("integral_limit: must be >= 0")
        for name in ("hold_after_s", "descend_after_s", "descent_speed_m_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigurationError(f"{name}: must be finite and > 0, got {v}")
        if not (math.isfinite(self.descent_accel_m_s2) and 0.0 < self.descent_accel_m_s2 < 5.0):
            raise ConfigurationError(
                f"descent_accel_m_s2: must be in (0, 5) m/s^2, got {self.descent_accel_m_s2}"
            )
        if not (self.max_cond > 1.0):
            raise ConfigurationError(f"max_cond: must be > 1, got {self.max_cond}")
        if isinstance(self.cond_refresh_steps, bool) or not (
            isinstance(self.cond_refresh_steps, int) and 1 <= self.cond_refresh_steps <= 100000
        ):
            raise ConfigurationError(
                f"cond_refresh_steps: must be an integer in [1, 100000], "
                f"got {self.cond_refresh_steps!r}"
            )
        for name in ("attitude_lead_s", "attitude_lead_filter_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ConfigurationError(f"{name}: must be in [0, 1] s, got {v}")
        if self.idle_output not in ("min_thrust", "hover", "hold"):
            raise ConfigurationError(
                f"idle_output: {self.idle_output!r} is not one of 'min_thrust', 'hover', 'hold'"
            )


def default_config(n_q: int, **over) -> ControllerConfig:
    """The paper's gains (P 7.0, D 5.0, I 1.75 on every coordinate) and our safety defaults."""
    cfg = ControllerConfig(gains=make_gains(n_q), integral_limit=np.full(n_q, 0.3))
    for k, v in over.items():
        setattr(cfg, k, v)
    cfg.validate(n_q)
    return cfg


# ------------------------------------------------------------------------ block 1: error
def _orientation_error_floats(
    x1: float, y1: float, z1: float, w1: float, x2: float, y2: float, z2: float, w2: float
) -> tuple[float, float, float]:
    # eq. 25: -eta1 eps2 + eta2 eps1 - eps1 x eps2
    ex = -w1 * x2 + w2 * x1 - (y1 * z2 - z1 * y2)
    ey = -w1 * y2 + w2 * y1 - (z1 * x2 - x1 * z2)
    ez = -w1 * z2 + w2 * z1 - (x1 * y2 - y1 * x2)
    if w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2 < 0.0:  # delta_eta < 0: the other sign of delta_h
        return -ex, -ey, -ez
    return ex, ey, ez


def orientation_error(h_desired_xyzw: np.ndarray, h_xyzw: np.ndarray) -> np.ndarray:
    """delta_epsilon(h_d, h) of eq. 25, taken on the side where delta_eta >= 0 so that h and -h
    (the same rotation) give the same error. Written out in floats: it is on the 1 kHz path and
    np.cross costs ~10 us per call (equality with quaternion.delta_epsilon is tested)."""
    return np.array(_orientation_error_floats(*h_desired_xyzw.tolist(), *h_xyzw.tolist()))


def _error_floats(d: list[float], c: list[float]) -> list[float]:
    return [
        d[0] - c[0],
        d[1] - c[1],
        d[2] - c[2],
        *_orientation_error_floats(*d[3:7], *c[3:7]),
        *[a - b for a, b in zip(d[7:], c[7:], strict=True)],
    ]


def error_vector(q_desired: np.ndarray, q: np.ndarray) -> np.ndarray:
    """e_q of eq. 27 (n_q): [d xi_p - xi_p (world, m), delta_epsilon (-), d q_i - q_i]."""
    return np.array(_error_floats(q_desired.tolist(), q.tolist()))


# ------------------------------------------------------------------ block 3: set-points
@dataclass
class DroneSetpoints:
    """Per-drone outputs of block 3: thrust [N] (n), attitude (n, 4) xyzw world<-body (FLU),
    z axes (n, 3), saturation and degeneracy flags."""

    thrust_n: np.ndarray
    attitude_xyzw: np.ndarray
    z_world: np.ndarray
    saturated: np.ndarray
    degenerate: np.ndarray


def quat_from_axes(
    x0: float,
    x1: float,
    x2: float,
    y0: float,
    y1: float,
    y2: float,
    z0: float,
    z1: float,
    z2: float,
) -> list[float]:
    """(x, y, z, w) of R = [x | y | z] (columns, world), eta >= 0: the branches of
    :func:`fpr_model.quaternion.from_matrix` (eq. 33 when trace > 0) in plain floats, because
    building R as an array and indexing it cost ~8 us per drone (equality is tested)."""
    tr = x0 + y1 + z2
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)  # eq. 33
        w = 0.25 * s
        x = (y2 - z1) / s
        y = (z0 - x2) / s
        z = (x1 - y0) / s
    elif x0 >= y1 and x0 >= z2:
        s = 2.0 * math.sqrt(max(1.0 + x0 - y1 - z2, 0.0))
        x = 0.25 * s
        w = (y2 - z1) / s
        y = (y0 + x1) / s
        z = (z0 + x2) / s
    elif y1 >= z2:
        s = 2.0 * math.sqrt(max(1.0 + y1 - x0 - z2, 0.0))
        y = 0.25 * s
        w = (z0 - x2) / s
        x = (y0 + x1) / s
        z = (z1 + y2) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + z2 - x0 - y1, 0.0))
        z = 0.25 * s
        w = (x1 - y0) / s
        x = (z0 + x2) / s
        y = (z1 + y2) / s
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return [x / n, y / n, z / n, w / n]


def _block3(
    forces: list[list[float]],
    headings: list,
    min_thrust_n: list[float],
    max_thrust_n: list[float],
    z_fallback: list | None,
) -> tuple[list[float], list[list[float]], list[tuple], list[bool], list[bool]]:
    """Eq. 31-34 on plain floats (n drones): thrusts, attitudes, z axes, saturated, degenerate."""
    thrust, att, zs, sat, deg = [], [], [], [], []
    for i, (fx, fy, fz) in enumerate(forces):
        mag = math.sqrt(fx * fx + fy * fy + fz * fz)
        degenerate = False
        if mag > FORCE_EPS_N and math.isfinite(mag):
            zx, zy, zz = fx / mag, fy / mag, fz / mag  # eq. 31
        else:
            zx, zy, zz = (0.0, 0.0, 1.0) if z_fallback is None else z_fallback[i]
            degenerate = True
            mag = 0.0 if not math.isfinite(mag) else mag
        dx, dy, dz = headings[i]
        p = dx * zx + dy * zy + dz * zz
        x0, x1, x2 = dx - p * zx, dy - p * zy, dz - p * zz  # eq. 32 needs x_i _|_ z_i: project
        nx = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if nx < HEADING_EPS:  # heading parallel to z_i: world axis least aligned with z_i
            a = [abs(zx), abs(zy), abs(zz)]
            k = a.index(min(a))
            alt = [0.0, 0.0, 0.0]
            alt[k] = 1.0
            p = alt[0] * zx + alt[1] * zy + alt[2] * zz
            x0, x1, x2 = alt[0] - p * zx, alt[1] - p * zy, alt[2] - p * zz
            nx = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
            degenerate = True
        x0, x1, x2 = x0 / nx, x1 / nx, x2 / nx
        y0, y1, y2 = zy * x2 - zz * x1, zz * x0 - zx * x2, zx * x1 - zy * x0  # z_i x x_i
        tr = x0 + y1 + zz
        if tr > 0.0:  # eq. 33 inline (the usual case; quat_from_axes has every branch)
            sq = 2.0 * math.sqrt(tr + 1.0)
            hw, hx, hy, hz = 0.25 * sq, (y2 - zy) / sq, (zx - x2) / sq, (x1 - y0) / sq
            nh = math.sqrt(hx * hx + hy * hy + hz * hz + hw * hw)
            att.append([hx / nh, hy / nh, hz / nh, hw / nh])
        else:
            att.append(quat_from_axes(x0, x1, x2, y0, y1, y2, zx, zy, zz))  # eq. 32-33
        zs.append((zx, zy, zz))
        t = min(max(mag, min_thrust_n[i]), max_thrust_n[i])  # eq. 34 + limits
        thrust.append(t)
        sat.append(t != mag)
        deg.append(degenerate)
    return thrust, att, zs, sat, deg


def drone_setpoints(
    alpha_f: np.ndarray,
    x_desired: np.ndarray,
    min_thrust_n: np.ndarray,
    max_thrust_n: np.ndarray,
    z_fallback: np.ndarray | None = None,
) -> DroneSetpoints:
    """Eq. 31-34 for every drone, robust: |alpha_f,i| < FORCE_EPS_N keeps z_fallback[i] (or the
    world z), a heading parallel to z_i is replaced by the world axis least aligned with z_i.
    Thrust is clamped to [min, max] keeping the direction (flagged in `saturated`)."""
    n = len(min_thrust_n)
    f = np.asarray(alpha_f, dtype=float).reshape(n, 3).tolist()
    xl = np.asarray(x_desired, dtype=float).reshape(n, 3).tolist()
    zf = None if z_fallback is None else np.asarray(z_fallback, dtype=float).tolist()
    lo = np.asarray(min_thrust_n, dtype=float).tolist()
    hi = np.asarray(max_thrust_n, dtype=float).tolist()
    thrust, att, zs, sat, deg = _block3(f, xl, lo, hi, zf)
    return DroneSetpoints(
        np.array(thrust), np.array(att), np.array(zs), np.array(sat), np.array(deg)
    )


def _headings(
    xi: list[list[float]], px: float, py: float, c: float, s: float
) -> list[tuple[float, float, float]]:
    out = []
    for x, y, _ in xi:
        dx, dy = x - px, y - py
        nrm = math.hypot(dx, dy)
        ux, uy = (dx / nrm, dy / nrm) if nrm > 1e-6 else (1.0, 0.0)
        out.append((c * ux - s * uy, s * ux + c * uy, 0.0))
    return out


def _mount_headings(
    h: list[float],
    mounts: list[tuple[float, float, float]],
    xi: list[list[float]],
    px: float,
    py: float,
    c: float,
    s: float,
) -> list[tuple[float, float, float]]:
    """Desired x_i from each leg's mount: the horizontal direction of R(h_p) A_i (the leg's
    radial direction), turned by the offset. Unlike the drone's direction from the platform
    centre, it does not flip when a leg swings past the vertical (Table 2 at 65-70 s: platform
    pitched -30 deg, leg 1 at -71.6 deg). A leg mounted at the centre falls back to the drone's
    direction."""
    x, y, z, w = h
    r00, r01, r02 = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)
    r10, r11, r12 = 2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)
    out = []
    for k, (ax, ay, az) in enumerate(mounts):
        dx, dy = r00 * ax + r01 * ay + r02 * az, r10 * ax + r11 * ay + r12 * az
        nrm = math.hypot(dx, dy)
        if nrm < 1e-6:
            dx, dy = xi[k][0] - px, xi[k][1] - py
            nrm = math.hypot(dx, dy)
        ux, uy = (dx / nrm, dy / nrm) if nrm > 1e-6 else (1.0, 0.0)
        out.append((c * ux - s * uy, s * ux + c * uy, 0.0))
    return out


def mount_heading_vectors(
    model: FprModel, q: np.ndarray, xi_drones: np.ndarray, offset_rad: float
) -> np.ndarray:
    """The controller's default desired x_i (n, 3), world (see _mount_headings)."""
    mounts = [tuple(map(float, leg.mount_position_m)) for leg in model.description.legs]
    xi = np.asarray(xi_drones, dtype=float).tolist()
    return np.array(
        _mount_headings(
            [float(v) for v in q[3:7]],
            mounts,
            xi,
            float(q[0]),
            float(q[1]),
            math.cos(offset_rad),
            math.sin(offset_rad),
        )
    )


def heading_vectors(
    xi_drones: np.ndarray, platform_position_m: np.ndarray, offset_rad: float
) -> np.ndarray:
    """Default desired x_i (n, 3), world: the horizontal direction from the platform centre to
    drone i, turned by `offset_rad` about world z. The leg leaves the drone's centre towards the
    platform, i.e. along -x_i's horizontal projection with offset 0; an X-quadrotor's arms are at
    +-45 and +-135 deg from its x axis, so offset 0 keeps every arm 45 deg away from the leg
    (offset 45 deg would put an arm right over it; that value suits a "+" frame)."""
    px, py = float(platform_position_m[0]), float(platform_position_m[1])
    xi = np.asarray(xi_drones, dtype=float).tolist()
    return np.array(_headings(xi, px, py, math.cos(offset_rad), math.sin(offset_rad)))


# ---------------------------------------------------------------------------- controller
@dataclass(slots=True)
class ControllerOutput:
    """One step: everything the node publishes (commands, reference, diagnostics)."""

    state: int
    mode: int
    thrust_n: np.ndarray
    attitude_xyzw: np.ndarray
    trajectory_time_s: float
    reference: TrajectorySample
    stamp_s: float  # stamp of the state the step used (NaN when none)
    error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    velocity_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    integral: np.ndarray = field(default_factory=lambda: np.zeros(0))
    alpha_f: np.ndarray = field(default_factory=lambda: np.zeros(0))
    saturated: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    cond_j: float = math.nan
    compute_time_us: float = 0.0
    message: str = ""


class CascadeController:
    """The cascade controller of one robot along one trajectory. Times are on one clock (the
    node's, sim time in simulation) in seconds. Not thread-safe."""

    def __init__(self, model: FprModel, trajectory: Trajectory, config: ControllerConfig):
        if trajectory.n_q != model.n_q:
            raise ConfigurationError(
                f"trajectory has n_q = {trajectory.n_q}, robot {model.description.name!r} has "
                f"{model.n_q}"
            )
        config.validate(model.n_q)
        self.model = model
        self.trajectory = trajectory
        self.config = config
        self.n = model.n
        self._min = model.min_thrust_n.astype(float)
        self._max = model.max_thrust_n.astype(float)
        self._min_l, self._max_l = self._min.tolist(), self._max.tolist()
        self._nqc, self._nq = model.nq_config, model.n_q
        self._square = 3 * self.n == model.n_q
        self._gains_key: tuple | None = None
        self._heading_cs = (
            math.cos(config.heading_offset_rad),
            math.sin(config.heading_offset_rad),
        )
        self._mounts = [tuple(map(float, leg.mount_position_m)) for leg in model.description.legs]
        self._w_l = config.disturbance_compensation.tolist()
        self._compensating = any(w > 0.0 for w in self._w_l)
        ref0 = trajectory.sample(trajectory.start_s)
        self._ref0 = ref0
        self._traj_t0, self._traj_duration = trajectory.start_s, trajectory.duration_s
        # IDLE output: attitudes (and thrusts) of the hover forces at the first sample
        hover0 = model.hover_forces(ref0.q)
        self._last_z: list | None = None
        sp = self._setpoints(hover0, ref0.q, None)
        self._idle_att = sp.attitude_xyzw
        self._idle_thrust = self._min.copy() if config.idle_output == "min_thrust" else sp.thrust_n
        self._ground_z = ref0.q[2] if config.ground_z_m is None else float(config.ground_z_m)
        self.reset()

    # ------------------------------------------------------------------------- commands
    def reset(self) -> None:
        """Back to IDLE (e.g. on the ground, node deactivated): clears the integral and the
        latched DESCEND."""
        self.state = STATE_IDLE
        self._t_start: float | None = None
        self._t_frozen: float | None = None
        self._integral = self._zero_integral()
        self._last_step_s: float | None = None
        self._last_saturated = False
        self._last_att = self._idle_att.copy()
        self._last_thrust = self._idle_thrust.copy()
        self._last_z = None
        self._lead_z: list | None = None  # last unit alpha_f,i (n x 3) and its filtered rate
        self._lead_dz: list | None = None
        self._cond_exact = math.nan
        self._steps_since_cond = 0
        self._hold_since: float | None = None
        self._hold_thrust: np.ndarray | None = None
        self._descent: tuple[float, np.ndarray, np.ndarray, float] | None = None
        self._pending: list[str] = []
        self._q: np.ndarray | None = None
        self._v: np.ndarray | None = None
        self._wb: list[float] | None = None  # W b of the cached state (None: not compensated)
        self._stamp = math.nan
        self._received_s = -math.inf
        self._q_good: np.ndarray | None = None

    def start(self, now_s: float, at_s: float | None = None) -> tuple[bool, str]:
        """Start the trajectory clock at now_s, or at at_s [s, same clock] when that is later:
        until then the law tracks the first sample (trajectory time 0). Only from IDLE. A start
        at a fixed simulated time makes a lockstep flight's trajectory meet the simulator's
        random draws (gusts, noise) at the same moments on every run."""
        if self.state != STATE_IDLE:
            return False, f"cannot start: controller is {STATE_NAMES[self.state]}, not IDLE"
        if at_s is not None and not math.isfinite(at_s):
            return False, f"cannot start: start time {at_s} is not finite"
        self.state = STATE_TRACKING
        later = at_s is not None and at_s > now_s
        self._t_start = float(at_s if later else now_s)
        self._t_frozen = None
        self._integral = self._zero_integral()
        self._last_step_s = None
        if later:
            return True, (
                f"trajectory {self.trajectory.name!r} starts at t = {self._t_start:.3f} s "
                f"(requested at {now_s:.3f} s; holding its first sample until then)"
            )
        return True, f"trajectory {self.trajectory.name!r} started"

    def stop(self, now_s: float) -> tuple[bool, str]:
        """Freeze the reference at its current sample (the robot holds there, FINISHED)."""
        if self.state in (STATE_TRACKING, STATE_HOLD):
            self._t_frozen = self.trajectory_time(now_s)
            if self.state == STATE_TRACKING:
                self.state = STATE_FINISHED
            return True, f"trajectory stopped at t = {self._t_frozen:.2f} s, holding there"
        return False, f"nothing to stop: controller is {STATE_NAMES[self.state]}"

    def trajectory_time(self, now_s: float) -> float:
        if self._t_start is None:
            return 0.0
        if self._t_frozen is not None:
            return self._t_frozen
        return min(max(now_s - self._t_start, 0.0), self._traj_duration)

    # --------------------------------------------------------------------------- input
    def set_state(
        self,
        received_s: float,
        q: np.ndarray,
        v: np.ndarray,
        *,
        stamp_s: float | None = None,
        stale: bool = False,
        disturbance: np.ndarray | None = None,
    ) -> str | None:
        """Cache an estimated state (q, v_q) received at received_s, with the estimator's
        disturbance acceleration b (n_q, optional). Returns None when accepted, else the
        rejection message (the state is then ignored, the previous one keeps ageing). A bad
        disturbance does not reject the state: it is not used, and said in the diagnostics."""
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        # fast acceptance (~2 us): shapes, every value finite (one sum of squares is NaN/Inf iff
        # one is, or on overflow), quaternion norm as validate_state's tolerance. Anything
        # else goes through validate_state, which names the problem.
        ok = q.shape == (self._nqc,) and v.shape == (self._nq,)
        if ok:
            ql, vl = q.tolist(), v.tolist()
            x, y, z, w = ql[3:7]
            n2 = x * x + y * y + z * z + w * w
            ok = math.isfinite(sum(ql) + sum(vl)) and abs(n2 - 1.0) <= 2e-3
        if not ok:
            try:
                self.model.validate_state(q, v)
            except InvalidStateError as exc:
                msg = f"state rejected: {exc}"
                self._pending.append(msg)
                return msg
            ql, vl = q.tolist(), v.tolist()
            n2 = sum(c * c for c in ql[3:7])
        if stale:
            msg = "state rejected: the estimator flags it stale"
            self._pending.append(msg)
            return msg
        n = math.sqrt(n2)
        ql[3:7] = [c / n for c in ql[3:7]]
        # arrays for the model, float lists for the float-written parts of the law
        self._q, self._v, self._ql, self._vl = np.array(ql), np.array(vl), ql, vl
        self._received_s = float(received_s)
        self._stamp = float(received_s if stamp_s is None else stamp_s)
        self._wb = self._compensation(disturbance)
        return None

    def _compensation(self, disturbance: np.ndarray | None) -> list[float] | None:
        """W b clamped to +-disturbance_limit as floats, or None (off, missing or bad b)."""
        if not self._compensating:
            return None
        if disturbance is None or len(disturbance) == 0:
            return None  # an estimator without the disturbance state: nothing to cancel
        b = np.asarray(disturbance, dtype=float)
        if b.shape != (self._nq,):
            self._pending.append(f"disturbance not used: {b.size} values (robot n_q {self._nq})")
            return None
        if not math.isfinite(float(b @ b)):  # NaN/Inf anywhere (sum of squares, as set_state)
            self._pending.append("disturbance not used: not finite")
            return None
        lim = self.config.disturbance_limit
        return [max(min(w * x, lim), -lim) for w, x in zip(self._w_l, b.tolist(), strict=True)]

    def note_rejection(self, message: str) -> None:
        """Report an input rejected before set_state (e.g. a malformed message) in the next
        step's diagnostics."""
        self._pending.append(message)

    # ---------------------------------------------------------------------------- step
    def step(self, now_s: float) -> ControllerOutput:
        """Compute all drone commands at now_s from the latest valid state."""
        t0 = time.perf_counter()
        msgs, self._pending = self._pending, []
        out = self._step(float(now_s), msgs)
        t, h = out.thrust_n, out.attitude_xyzw.ravel()
        # a sum of squares is NaN/Inf iff an entry is (thrusts and unit quaternions cannot
        # overflow it); ~1 us instead of ~3 us for two isfinite().all()
        if not math.isfinite(float(t @ t) + float(h @ h)):
            # last line of defence: never let a NaN reach a drone
            out.thrust_n = self._safe_thrust()
            out.attitude_xyzw = self._last_att.copy()
            out.message = (out.message + "; " if out.message else "") + "non-finite output blocked"
        self._last_att = out.attitude_xyzw
        self._last_thrust = out.thrust_n
        out.compute_time_us = (time.perf_counter() - t0) * 1e6
        return out

    def _safe_thrust(self) -> np.ndarray:
        t = self._hold_thrust if self._hold_thrust is not None else self._last_thrust
        return np.clip(np.nan_to_num(t, nan=0.0), self._min, self._max)

    def _step(self, now: float, msgs: list[str]) -> ControllerOutput:
        if self.state == STATE_IDLE and self.config.idle_output == "hold":
            # closed loop on the trajectory's first sample, so that the robot released from
            # its stand is held there until the start (not open-loop hover forces)
            fresh = self._q is not None and (now - self._received_s) <= self.config.hold_after_s
            if fresh:
                try:
                    out = self._track(now, 0.0, self._ref0, msgs)
                    out.state, out.mode = STATE_IDLE, MODE_IDLE
                    return out
                except SingularConfigurationError:
                    pass  # fall back to the hover output below
        if self.state == STATE_IDLE:
            return ControllerOutput(
                STATE_IDLE,
                MODE_IDLE,
                self._idle_thrust.copy(),
                self._idle_att.copy(),
                0.0,
                self._ref0,
                self._stamp,
                message="; ".join(msgs),
            )
        if self.state == STATE_DESCEND:
            return self._descend(now, msgs)
        t_traj = self.trajectory_time(now)
        ref = self.trajectory.sample(self._traj_t0 + t_traj)
        fresh = self._q is not None and (now - self._received_s) <= self.config.hold_after_s
        if fresh:
            try:
                out = self._track(now, t_traj, ref, msgs)
            except SingularConfigurationError as exc:
                return self._hold(now, t_traj, ref, msgs + [f"singular J: {exc}"], exc.cond)
            if self.state == STATE_HOLD:
                msgs.append("fresh state again: tracking resumed")
            done = self._t_frozen is not None or t_traj >= self._traj_duration
            self.state = STATE_FINISHED if done else STATE_TRACKING
            self._hold_since = None
            self._hold_thrust = None
            out.state = self.state
            out.message = "; ".join(msgs + ([out.message] if out.message else []))
            return out
        age = now - self._received_s
        why = "no state received" if self._q is None else f"state {age:.3f} s old"
        return self._hold(now, t_traj, ref, msgs + [f"stale state: {why}"], math.nan)

    def _setpoints(self, alpha_f: np.ndarray, q: np.ndarray, xi: np.ndarray | None):
        if xi is None:
            xi = self.model.tip_positions(q)
        c, s = self._heading_cs
        x_des = _mount_headings(
            [float(v) for v in q[3:7]], self._mounts, xi.tolist(), float(q[0]), float(q[1]), c, s
        )
        thrust, att, zs, sat, deg = _block3(
            alpha_f.reshape(self.n, 3).tolist(), x_des, self._min_l, self._max_l, self._last_z
        )
        return DroneSetpoints(
            np.array(thrust), np.array(att), np.array(zs), np.array(sat), np.array(deg)
        )

    def _gain_lists(self) -> tuple[list[float], list[float], list[float], list[float]]:
        """K_p, K_d, K_i and the integral limit as float lists, rebuilt if the config changes."""
        g, lim = self.config.gains, self.config.integral_limit
        key = self._gains_key
        if key is None or key[0] is not g or key[1] is not lim:
            self._gains_key = (g, lim)  # the objects themselves: identity, not equality
            self._gains_l = (
                g.kp.tolist(),
                g.kd.tolist(),
                g.ki.tolist(),
                np.asarray(lim, dtype=float).tolist(),
            )
        return self._gains_l

    def _solve_forces(self, J: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, float]:
        """alpha_f = J^-T tau (eq. 29) or the eq. 30 form, behind the singular-J guard. Returns
        alpha_f and the exact 2-norm cond(J) when it was computed this step (else NaN).

        Square J: one LU inverse X = J^-1 (Eigen's PartialPivLU through eigenpy, ~2 us where
        np.linalg.inv costs ~6 us in wrapper overhead on a 9 x 9), and the Frobenius bound
        cond_2(J) <= ||J||_F ||X||_F <= n_q cond_2(J). When the bound is <= max_cond, J is
        certainly acceptable and no SVD is needed (a few us instead of ~14 us). Otherwise the
        exact SVD check decides (raises SingularConfigurationError above max_cond), so the guard
        triggers exactly where the SVD check did. An exactly singular J (LU failure) or a
        non-finite bound (Eigen's LU does not fail on a singular J: it returns Inf/NaN) goes to
        the SVD check too: no NaN or absurd force is ever returned."""
        cfg = self.config
        if not self._square:  # eq. 30: the SVD check every step (not the 3-DSR's case)
            cnd = self.model.check_jacobian(J, cfg.max_cond)
            return J @ np.linalg.solve(J.T @ J, tau), cnd.cond
        X = eigenpy.PartialPivLU(J).inverse()
        jf, xf = J.ravel(), X.ravel()
        bound = math.sqrt(float(jf @ jf) * float(xf @ xf))  # NaN/Inf when J is singular
        cond = math.nan
        if not bound <= cfg.max_cond or self._steps_since_cond <= 0:
            cnd = self.model.check_jacobian(J, cfg.max_cond)  # raises when singular
            cond = cnd.cond
            self._steps_since_cond = cfg.cond_refresh_steps
        self._steps_since_cond -= 1
        alpha_f = X.T @ tau
        if not math.isfinite(float(alpha_f @ alpha_f)):  # NaN/Inf anywhere (or > 1e154 N)
            raise SingularConfigurationError(
                "J^-T (M alpha_dv + c) is not finite", cond=math.inf, sigma_min=0.0
            )
        return alpha_f, cond

    # ------------------------------------------------------------------------ the law
    #: name of the control law (diagnostics); subclasses replace _law and _zero_integral
    LAW = "cascade"
    #: whether block 3 leads the force direction (attitude_lead_s): this project's, not the
    #: baseline's
    LEADS_ATTITUDE = True

    def _zero_integral(self) -> list[float]:
        return [0.0] * self.model.n_q

    def _law(
        self, dt: float, ref: TrajectorySample, q: np.ndarray, v: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, list[float], list[float], list[float], float]:
        """Blocks 1-2: (alpha_f (3n, world, N), drone positions xi (n, 3), e_q, v_d - v, new
        integral state, cond(J)). Commits nothing: on SingularConfigurationError the step is
        not taken (integral and step time unchanged)."""
        kp, kd, ki, lim = self._gain_lists()
        # eq. 27-28 on plain floats (n_q values; a dozen tiny array operations cost more)
        e = _error_floats(ref.q.tolist(), self._ql)
        ve = [a - b for a, b in zip(ref.v.tolist(), self._vl, strict=True)]
        integral = self._integral
        if not self._last_saturated:  # conditional integration (anti-windup), clamped
            integral = [
                max(min(i + x * dt, m), -m) for i, x, m in zip(integral, e, lim, strict=True)
            ]
        a = [  # eq. 28 + I
            d + gd * w + gp * x + gi * y
            for d, gd, w, gp, x, gi, y in zip(
                ref.dv.tolist(), kd, ve, kp, e, ki, integral, strict=True
            )
        ]
        if self._wb is not None:  # the estimated disturbance cancelled (module docstring)
            a = [x - y for x, y in zip(a, self._wb, strict=True)]
        # M alpha_dv + c, J and xi in one RNEA pass (fpr_model.control_terms: half the cost
        # of evaluate() + M a + c, equal to it), then eq. 29/30 behind the J check, as
        # FprModel.inverse_dynamics (equality is tested)
        ct = control_terms(self.model, q, v, np.array(a))
        alpha_f, cond = self._solve_forces(ct.J, ct.tau)
        if math.isnan(cond):
            cond = self._cond_exact
        self._cond_exact = cond
        return alpha_f, ct.xi, e, ve, integral, cond

    def _track(
        self, now: float, t_traj: float, ref: TrajectorySample, msgs: list[str]
    ) -> ControllerOutput:
        q = self._q
        dt = 0.0 if self._last_step_s is None else min(max(now - self._last_step_s, 0.0), 0.05)
        alpha_f, xi, e, ve, integral, cond = self._law(dt, ref, q, self._v)
        self._integral = integral
        self._last_step_s = now
        c, s = self._heading_cs
        forces = alpha_f.reshape(self.n, 3).tolist()
        if self.LEADS_ATTITUDE and self.config.attitude_lead_s > 0.0:
            forces = self._lead_forces(forces, dt)
        thrust, att, zs, sat, deg = _block3(  # block 3, eq. 31-34, shared by every law
            forces,
            _mount_headings(
                self._ql[3:7], self._mounts, xi.tolist(), self._ql[0], self._ql[1], c, s
            ),
            self._min_l,
            self._max_l,
            self._last_z,
        )
        self._last_saturated = any(sat)
        self._last_z = zs
        self._q_good = q
        message = ""
        if self._last_saturated:
            mags = np.linalg.norm(alpha_f.reshape(self.n, 3), axis=1)
            message = "thrust saturated: " + ", ".join(
                f"{self.model.description.drones[i].name} needs {mags[i]:.2f} N"
                for i in range(self.n)
                if sat[i]
            )
        if any(deg):
            message += ("; " if message else "") + "degenerate force/heading handled"
        return ControllerOutput(
            self.state,
            MODE_TRACKING,
            np.array(thrust),
            np.array(att),
            t_traj,
            ref,
            self._stamp,
            error=np.array(e),
            velocity_error=np.array(ve),
            integral=np.array(integral),
            alpha_f=alpha_f,
            saturated=np.array(sat),
            cond_j=cond,
            message=message,
        )

    def _lead_forces(self, forces: list[list[float]], dt: float) -> list[list[float]]:
        """Phase lead on each drone's force direction for block 3: z_cmd = unit(z + T_l dz/dt),
        |alpha_f,i| kept. Why: PX4's attitude P loop follows its set-point about like
        dz/dt = K_att (z_sp - z) (K_att = MC_ROLL_P = 6.5 1/s), so without the lead the
        drones' forces point where alpha_f pointed ~0.15 s earlier; with T_l = 1 / K_att the
        lagged response is z_sp - T_l dz_sp/dt ~ z. dz/dt of the unit alpha_f,i is a finite
        difference, low-passed (first order, attitude_lead_filter_s) against the estimate's
        noise. Not in the paper (its eq. 31-33 assume the attitude is reached at once)."""
        cfg = self.config
        z = []
        for fx, fy, fz in forces:
            m = math.sqrt(fx * fx + fy * fy + fz * fz)
            z.append((fx / m, fy / m, fz / m) if m > FORCE_EPS_N and math.isfinite(m) else None)
        prev, dz = self._lead_z, self._lead_dz
        if prev is None or dz is None or dt <= 0.0:
            dz = [(0.0, 0.0, 0.0)] * self.n
        else:
            a = dt / (cfg.attitude_lead_filter_s + dt)
            dz = [
                d
                if zi is None or pi is None
                else tuple(
                    dk + a * ((zk - pk) / dt - dk) for dk, zk, pk in zip(d, zi, pi, strict=True)
                )
                for d, zi, pi in zip(dz, z, prev, strict=True)
            ]
        self._lead_z, self._lead_dz = z, dz
        tl = cfg.attitude_lead_s
        out = []
        for f, zi, d in zip(forces, z, dz, strict=True):
            if zi is None:
                out.append(f)
                continue
            m = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
            lx, ly, lz = zi[0] + tl * d[0], zi[1] + tl * d[1], zi[2] + tl * d[2]
            nl = math.sqrt(lx * lx + ly * ly + lz * lz)
            out.append([m * lx / nl, m * ly / nl, m * lz / nl])
        return out

    def _hover_setpoints(self, q: np.ndarray | None) -> DroneSetpoints | None:
        """Block 3 set-points of the hover forces at q (static equilibrium there); None without
        q or at a singular configuration. Shared by HOLD and DESCEND."""
        if q is None:
            return None
        try:
            return self._setpoints(self.model.hover_forces(q), q, None)
        except SingularConfigurationError:
            return None

    def _hover_setpoints_at_last_good(self) -> tuple[np.ndarray, np.ndarray]:
        """HOLD's thrusts [N] and attitudes (xyzw, world): the hover forces at the last valid
        configuration (the tracking corrections of the last command, held open loop, made the
        robot drift); the last attitudes at the hover thrusts without one."""
        sp = self._hover_setpoints(self._q_good)
        if sp is None:  # only hover_forces raises: no hover thrust either
            return np.clip(self._last_thrust, self._min, self._max), self._last_att.copy()
        return np.clip(sp.thrust_n, self._min, self._max), sp.attitude_xyzw.copy()

    def _hold(
        self, now: float, t_traj: float, ref: TrajectorySample, msgs: list[str], cond: float
    ) -> ControllerOutput:
        self._lead_z = self._lead_dz = None  # no rate across a gap: the lead restarts at 0
        if self.state != STATE_HOLD:
            self.state = STATE_HOLD
            self._hold_since = now
            self._hold_thrust, self._hold_att = self._hover_setpoints_at_last_good()
        if now - self._hold_since > self.config.descend_after_s:
            self._enter_descend(now)
            return self._descend(now, msgs + ["held too long: controlled descent"])
        return ControllerOutput(
            STATE_HOLD,
            MODE_HOLD,
            self._hold_thrust.copy(),
            self._hold_att.copy(),
            t_traj,
            ref,
            self._stamp,
            saturated=np.zeros(self.n, dtype=bool),
            cond_j=cond,
            message="; ".join(msgs + ["HOLD: hover forces of the last valid state"]),
        )

    def _enter_descend(self, now: float) -> None:
        self.state = STATE_DESCEND
        q = self._q_good
        att = self._last_att.copy()
        thrust = self._hold_thrust if self._hold_thrust is not None else self._safe_thrust()
        height = 1.0
        if q is not None:
            height = max(float(q[2]) - self._ground_z, 0.0)
        sp = self._hover_setpoints(q)
        if sp is not None:
            att, thrust = sp.attitude_xyzw, sp.thrust_n
        self._descent = (now, att, np.asarray(thrust, dtype=float), height)

    def _descend(self, now: float, msgs: list[str]) -> ControllerOutput:
        t0, att, hover, height = self._descent
        cfg = self.config
        g = self.model.description.gravity_m_s2
        a, vdes = cfg.descent_accel_m_s2, cfg.descent_speed_m_s
        t_acc = vdes / a
        d_acc = 0.5 * a * t_acc * t_acc
        t_touch = t_acc + max(height - d_acc, 0.0) / vdes
        tau = now - t0
        if tau < t_acc:
            thrust, phase = hover * (1.0 - a / g), "accelerating down"
        elif tau < t_touch + 1.0:
            thrust, phase = hover.copy(), f"descending at {vdes:.2f} m/s"
        else:
            thrust, phase = self._min.copy(), "landed (open-loop estimate): minimum thrust"
        thrust = np.clip(thrust, self._min, self._max)
        ref = (
            self._ref0
            if self._t_start is None
            else self.trajectory.sample(self.trajectory.start_s + self.trajectory_time(now))
        )
        return ControllerOutput(
            STATE_DESCEND,
            MODE_DESCEND,
            thrust,
            att.copy(),
            self.trajectory_time(now),
            ref,
            self._stamp,
            saturated=np.zeros(self.n, dtype=bool),
            message="; ".join(msgs + [f"DESCEND: {phase}"]),
        )
