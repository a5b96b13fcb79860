"""Reference trajectories of the passive architecture: a waypoint table -> piecewise-polynomial
segments giving the desired q, v_q and dv_q at any time (paper section 5.4, Table 2, eq. 27-28).

Segments are rest-to-rest: between waypoints a and b every coordinate moves as
x(t) = x_a + s(tau) (x_b - x_a), tau = (t - t_a) / (t_b - t_a), with s a polynomial whose first
k derivatives vanish at both ends. The degree is configurable (5, 7 or 9; default 9 as the
caption of Table 2 says): degree 5 gives C^2 (enough for the computed-torque law, which needs
dv_q), degree 7 adds continuous jerk, degree 9 continuous jerk and snap. We default to 9 because
the drones' attitude set-points follow the direction of alpha_f, which contains dv_q: its first
and second derivatives (the drones' angular rates and accelerations) are then continuous too, so
the inner attitude loops are never asked for a rate step.

Orientation: each segment rotates about ONE fixed world axis,
h(t) = exp(s(tau) phi) o h_a with h_b = exp(phi) o h_a (phi = world rotation vector). Then
omega = ds/dt phi and domega/dt = d2s/dt2 phi exactly (world frame), which is eq. A.6 for this h(t)
(dh/dt = 1/2 [0, omega] o h), so q, v_q and dv_q are consistent by construction. Interpolating
roll/pitch/yaw as scalars would also work but needs the Euler-rate -> omega map and its
derivative, and passes near the gimbal singularity; the fixed-axis form has neither.
Shortest-path ambiguity: phi is the short rotation (|phi| <= pi) except when |phi| is within
`PI_TOL_RAD` of pi, where the waypoint table's roll/pitch/yaw difference decides the direction
(yaw 0 -> 180 deg turns +180 deg about z; 180 -> 0 turns back). Turns larger than 180 deg need an
intermediate waypoint. Each segment starts from the quaternion the previous one ended on, so
the reference quaternion never flips sign.

YAML format (angles in degrees, as the paper's Table 2; see config/trajectories/table2.yaml)::

    name: table2
    polynomial_degree: 9            # 5, 7 or 9
    joint_names: [leg1_rev, ...]    # order of joint_positions_deg lists (optional)
    waypoints:
      - {t_s: 0.0, platform_position_m: [x, y, z], platform_rpy_deg: [r, p, y],
         joint_positions_deg: [...]}      # list, or mapping {joint name: value}
         # joint_positions: [...] (SI: rad / m) instead, for prismatic joints

Without a `joint_names` list in the file, a mapping may name only the joints it moves and a
waypoint may give no joint values: the others are held at the robot description's nominal
(``nominal_joints``). fpr_model.manoeuvre builds the generic manoeuvre of any robot and
resolves the `default` trajectory of a robot.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fpr_common.keys import UnknownKeyError, check_keys
from fpr_model import quaternion as quat
from fpr_model.description import resolve_config_path

#: |phi| this close to pi is "exactly 180 deg": the waypoints' rpy difference picks the direction
PI_TOL_RAD = 1e-6

# s(tau) = sum c_k tau^k for rest-to-rest blends: first (deg-1)/2 derivatives zero at 0 and 1
_BLEND_COEFFS = {
    5: np.array([0, 0, 0, 10, -15, 6], dtype=float),
    7: np.array([0, 0, 0, 0, 35, -84, 70, -20], dtype=float),
    9: np.array([0, 0, 0, 0, 0, 126, -420, 540, -315, 70], dtype=float),
}


_BLEND_LISTS = {k: v.tolist() for k, v in _BLEND_COEFFS.items()}


class TrajectoryError(ValueError):
    """A trajectory file or table is invalid; the message names the offending field."""


@dataclass
class TrajectorySample:
    """Desired state at one time: q (n_q + 1, [xi_p, h_p xyzw, joints]), v_q (n_q, world
    linear and angular velocity), dv_q (n_q, world linear and angular acceleration)."""

    t_s: float
    q: np.ndarray
    v: np.ndarray
    dv: np.ndarray


@dataclass(frozen=True)
class Waypoint:
    t_s: float
    position_m: np.ndarray
    rpy_rad: np.ndarray
    joints: np.ndarray  # SI (rad or m)


def blend(tau: float, degree: int = 9) -> tuple[float, float, float]:
    """s, ds/dtau, d2s/dtau2 of the rest-to-rest polynomial at tau in [0, 1]."""
    c = _BLEND_LISTS[degree]
    tau = min(max(tau, 0.0), 1.0)
    s = ds = dds = 0.0
    for k in range(len(c) - 1, -1, -1):  # Horner on s, s' and s''
        dds = dds * tau + 2.0 * ds
        ds = ds * tau + s
        s = s * tau + c[k]
    return s, ds, dds


def _euler_rate_to_omega(rpy: np.ndarray, drpy: np.ndarray) -> np.ndarray:
    """World angular velocity for R = Rz(y) Ry(p) Rx(r) and rpy rates (direction test only)."""
    _, p, y = rpy
    cy, sy, cp, sp = math.cos(y), math.sin(y), math.cos(p), math.sin(p)
    return np.array(
        [
            cy * cp * drpy[0] - sy * drpy[1],
            sy * cp * drpy[0] + cy * drpy[1],
            -sp * drpy[0] + drpy[2],
        ]
    )


@dataclass
class _Segment:
    t0: float
    t1: float
    p0: np.ndarray
    dp: np.ndarray
    h0: np.ndarray
    phi: np.ndarray
    j0: np.ndarray
    dj: np.ndarray
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)  # unit phi (any when angle = 0)
    angle: float = 0.0  # |phi| [rad]


@dataclass
class Trajectory:
    """Piecewise rest-to-rest polynomial trajectory through `waypoints` (times increasing)."""

    waypoints: list[Waypoint]
    degree: int = 9
    name: str = ""
    joint_names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.degree not in _BLEND_COEFFS:
            raise TrajectoryError(
                f"polynomial_degree: {self.degree} not supported (use one of 5, 7, 9)"
            )
        if len(self.waypoints) < 2:
            raise TrajectoryError("waypoints: need at least two")
        nj = len(self.waypoints[0].joints)
        for i, w in enumerate(self.waypoints):
            if len(w.joints) != nj:
                raise TrajectoryError(
                    f"waypoints[{i}]: {len(w.joints)} joint values, waypoint 0 has {nj}"
                )
        for i in range(1, len(self.waypoints)):
            if not self.waypoints[i].t_s > self.waypoints[i - 1].t_s:
                raise TrajectoryError(
                    f"waypoints[{i}].t_s: times must increase "
                    f"({self.waypoints[i].t_s} after {self.waypoints[i - 1].t_s})"
                )
        self.n_joints = nj
        self.n_q = 6 + nj
        self._segments: list[_Segment] = []
        h = quat.rpy_to_quat(*self.waypoints[0].rpy_rad)
        for a, b in zip(self.waypoints[:-1], self.waypoints[1:], strict=True):
            hb = quat.rpy_to_quat(*b.rpy_rad)
            phi = self._rotation_vector(h, hb, a.rpy_rad, b.rpy_rad)
            angle = float(np.linalg.norm(phi))
            axis = tuple((phi / angle).tolist()) if angle > 0.0 else (0.0, 0.0, 1.0)
            self._segments.append(
                _Segment(
                    a.t_s,
                    b.t_s,
                    a.position_m,
                    b.position_m - a.position_m,
                    h,
                    phi,
                    a.joints,
                    b.joints - a.joints,
                    axis,
                    angle,
                )
            )
            # chain from where this segment ends (not from the table) so the sign never flips
            h = quat.normalized(quat.hamilton(quat.exp_map(phi), h))
        self._times = np.array([w.t_s for w in self.waypoints])
        # plain-float copies for sample(), which runs every controller step: the last segment
        # found is tried first, then a bisection (np.searchsorted and ~15 small array ops cost
        # ~6 us per sample; values are bit-identical, the same IEEE operations on the same data)
        self._times_l = self._times.tolist()
        self._seg_floats = [
            (
                sg.p0.tolist(),
                sg.dp.tolist(),
                sg.h0.tolist(),
                sg.j0.tolist(),
                sg.dj.tolist(),
                [*sg.dp.tolist(), *sg.phi.tolist(), *sg.dj.tolist()],
            )
            for sg in self._segments
        ]
        self._last_k = 0

    @staticmethod
    def _rotation_vector(
        ha: np.ndarray, hb: np.ndarray, rpy_a: np.ndarray, rpy_b: np.ndarray
    ) -> np.ndarray:
        """World rotation vector phi with hb = exp(phi) o ha; the table's rpy difference picks
        the direction of an exactly-180-deg turn."""
        phi = quat.log_map(quat.hamilton(hb, quat.conjugate(ha)))
        angle = float(np.linalg.norm(phi))
        if abs(angle - math.pi) < PI_TOL_RAD:
            intended = _euler_rate_to_omega(rpy_a, rpy_b - rpy_a)
            if float(phi @ intended) < 0.0:
                phi = -phi
        return phi

    @property
    def duration_s(self) -> float:
        return float(self.waypoints[-1].t_s - self.waypoints[0].t_s)

    @property
    def start_s(self) -> float:
        return float(self.waypoints[0].t_s)

    @property
    def waypoint_times_s(self) -> np.ndarray:
        return self._times.copy()

    def sample(self, t_s: float) -> TrajectorySample:
        """Desired (q, v_q, dv_q) at time t_s [s] on the table's clock; held constant (at rest)
        before the first and after the last waypoint."""
        t = float(t_s)
        if not math.isfinite(t):
            raise TrajectoryError(f"sample time must be finite, got {t_s!r}")
        k = self._last_k
        seg = self._segments[k]
        if not seg.t0 <= t < seg.t1:  # same segment as the searchsorted(side="right") lookup
            k = min(max(bisect.bisect_right(self._times_l, t) - 1, 0), len(self._segments) - 1)
            self._last_k = k
            seg = self._segments[k]
        T = seg.t1 - seg.t0
        s, ds, dds = blend((t - seg.t0) / T, self.degree)
        ds /= T
        dds /= T * T
        p0, dp, h0, j0, dj, rate = self._seg_floats[k]
        q = np.array(
            [
                p0[0] + s * dp[0],
                p0[1] + s * dp[1],
                p0[2] + s * dp[2],
                *_rotate_left_floats(seg.axis, s * seg.angle, *h0),
                *[a + s * b for a, b in zip(j0, dj, strict=True)],
            ]
        )
        v = np.array([ds * r for r in rate])
        dv = np.array([dds * r for r in rate])
        return TrajectorySample(t, q, v, dv)

    def waypoint_configuration(self, i: int) -> np.ndarray:
        """q of waypoint i as the table gives it (quaternion sign as rpy_to_quat makes it)."""
        w = self.waypoints[i]
        return np.concatenate([w.position_m, quat.rpy_to_quat(*w.rpy_rad), w.joints])


def _rotate_left(axis: tuple, angle: float, h: np.ndarray) -> np.ndarray:
    """exp(angle * axis) o h in floats (= quaternion.hamilton(quaternion.exp_map(...), h), which
    costs ~25 us with np.cross; this is on the controller's 1 kHz path; equality is tested)."""
    return np.array(_rotate_left_floats(axis, angle, *h.tolist()))


def _rotate_left_floats(
    axis: tuple, angle: float, x: float, y: float, z: float, w: float
) -> tuple[float, float, float, float]:
    c, s = math.cos(0.5 * angle), math.sin(0.5 * angle)
    ax, ay, az = s * axis[0], s * axis[1], s * axis[2]
    return (
        c * x + w * ax + (ay * z - az * y),
        c * y + w * ay + (az * x - ax * z),
        c * z + w * az + (ax * y - ay * x),
        c * w - (ax * x + ay * y + az * z),
    )


# ------------------------------------------------------------------------------------ loading
def _num_list(v: Any, n: int | None, path: str) -> np.ndarray:
    if not isinstance(v, list | tuple) or (n is not None and len(v) != n):
        want = f"a list of {n} numbers" if n is not None else "a list of numbers"
        raise TrajectoryError(f"{path}: expected {want}, got {v!r}")
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(float(x)):
            raise TrajectoryError(f"{path}[{i}]: expected a finite number, got {x!r}")
        out.append(float(x))
    return np.array(out)


def _joints(
    w: dict, path: str, names: list[str] | None, nominal: np.ndarray | None = None
) -> np.ndarray:
    """The waypoint's joint values [rad | m]. With the robot's `nominal` joints, a mapping may
    name only the joints it moves (the others stay at the nominal) and a waypoint without
    joint values holds every joint at the nominal."""
    if "joint_positions_deg" in w:
        raw, key, scale = w["joint_positions_deg"], "joint_positions_deg", math.pi / 180.0
    elif "joint_positions" in w:
        raw, key, scale = w["joint_positions"], "joint_positions", 1.0
    elif nominal is not None:
        return np.array(nominal, dtype=float)
    else:
        raise TrajectoryError(f"{path}: needs joint_positions_deg (or joint_positions in SI)")
    if isinstance(raw, dict):
        if not names:
            raise TrajectoryError(f"{path}.{key}: a mapping needs joint_names (file or robot)")
        missing = [n for n in names if n not in raw]
        extra = [n for n in raw if n not in names]
        if extra or (missing and nominal is None):
            raise TrajectoryError(f"{path}.{key}: missing joints {missing}, unknown {extra}")
        held = {n: float(nominal[k]) / scale for k, n in enumerate(names)} if missing else {}
        raw = [raw[n] if n in raw else held[n] for n in names]
    return _num_list(raw, len(names) if names else None, f"{path}.{key}") * scale


#: the keys a trajectory file and each of its waypoints may have (anything else is refused)
TRAJECTORY_KEYS = ("name", "polynomial_degree", "joint_names", "waypoints")
WAYPOINT_KEYS = (
    "t_s",
    "platform_position_m",
    "platform_rpy_deg",
    "joint_positions_deg",
    "joint_positions",
)


def _no_unknown_keys(mapping: dict, valid, where: str, source: str) -> None:
    try:
        check_keys(mapping, valid, where, source)
    except UnknownKeyError as exc:
        raise TrajectoryError(str(exc)) from exc


def parse_trajectory(
    data: Any,
    source: str = "<memory>",
    joint_names: list[str] | None = None,
    nominal_joints: np.ndarray | None = None,
) -> Trajectory:
    """Validate a trajectory loaded from YAML. `joint_names` (the robot description's order)
    checks the joint count and reorders mappings / lists given with the file's joint_names;
    `nominal_joints` (the description's, [rad | m], with joint_names) holds the joints a
    waypoint does not name."""
    if not isinstance(data, dict):
        raise TrajectoryError(f"{source}: a trajectory must be a YAML mapping")
    _no_unknown_keys(data, TRAJECTORY_KEYS, "", source)
    file_names = data.get("joint_names")
    if file_names is not None and (
        not isinstance(file_names, list) or not all(isinstance(n, str) for n in file_names)
    ):
        raise TrajectoryError(f"{source}: joint_names must be a list of strings")
    if file_names and joint_names and sorted(file_names) != sorted(joint_names):
        raise TrajectoryError(
            f"{source}: joint_names {file_names} do not match the robot's {joint_names}"
        )
    raw_wps = data.get("waypoints")
    if not isinstance(raw_wps, list) or len(raw_wps) < 2:
        raise TrajectoryError(f"{source}: waypoints must be a list of at least two entries")
    wps = []
    for i, w in enumerate(raw_wps):
        path = f"waypoints[{i}]"
        if not isinstance(w, dict):
            raise TrajectoryError(f"{path}: expected a mapping")
        _no_unknown_keys(w, WAYPOINT_KEYS, path, source)
        for key in ("t_s", "platform_position_m", "platform_rpy_deg"):
            if key not in w:
                raise TrajectoryError(f"{path}.{key}: missing required field")
        t = _num_list([w["t_s"]], 1, f"{path}.t_s")[0]
        pos = _num_list(w["platform_position_m"], 3, f"{path}.platform_position_m")
        rpy = np.radians(_num_list(w["platform_rpy_deg"], 3, f"{path}.platform_rpy_deg"))
        j = _joints(
            w,
            path,
            file_names or joint_names,
            nominal_joints if joint_names is not None and not file_names else None,
        )
        if file_names and joint_names:
            j = np.array([j[file_names.index(n)] for n in joint_names])
        if joint_names is not None and len(j) != len(joint_names):
            raise TrajectoryError(
                f"{path}: {len(j)} joint values but the robot has {len(joint_names)} joints"
            )
        wps.append(Waypoint(float(t), pos, rpy, j))
    degree = data.get("polynomial_degree", 9)
    if isinstance(degree, bool) or not isinstance(degree, int):
        raise TrajectoryError(f"{source}: polynomial_degree must be an integer, got {degree!r}")
    return Trajectory(
        wps,
        degree=degree,
        name=str(data.get("name", Path(source).stem)),
        joint_names=list(joint_names or file_names or []),
    )


def load_trajectory(
    path: str | Path,
    joint_names: list[str] | None = None,
    nominal_joints: np.ndarray | None = None,
) -> Trajectory:
    """Load a trajectory YAML: a path, or a name under config/trajectories (e.g. "table2")."""
    p = resolve_config_path(path, "trajectories")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise TrajectoryError(f"{p}: not valid YAML: {exc}") from exc
    return parse_trajectory(
        data, source=str(p), joint_names=joint_names, nominal_joints=nominal_joints
    )
