"""The law-independent blocks of Fig. 3 (paper section 4): block 1's error e_q (eq. 25-27) and
block 3's per-drone set-points (eq. 31-34), written on plain floats for the 1 kHz path. No rclpy.

Sign of the orientation error: eq. 25 is linear in h, so delta_epsilon(h_d, -h) =
-delta_epsilon(h_d, h) although h and -h are the same rotation. We use the vector part of
delta_h = h_d o h_bar taken with a non-negative scalar part, which equals eq. 25 whenever the
error is below 180 deg on the paper's side and makes h and -h give the same command.

Saturation: each drone's thrust is clamped to [min_thrust_n, max_thrust_n] of the robot
description keeping the direction of alpha_f,i; the clamp is flagged per drone (diagnostics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fpr_model.model import FprModel

#: below this |alpha_f,i| [N] the direction of eq. 31 is undefined: keep the previous z_i
FORCE_EPS_N = 1e-3
#: below this norm of the projected heading, x_i is (nearly) parallel to z_i
HEADING_EPS = 1e-3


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


def error_floats(d: list[float], c: list[float]) -> list[float]:
    return [
        d[0] - c[0],
        d[1] - c[1],
        d[2] - c[2],
        *_orientation_error_floats(*d[3:7], *c[3:7]),
        *[a - b for a, b in zip(d[7:], c[7:], strict=True)],
    ]


def error_vector(q_desired: np.ndarray, q: np.ndarray) -> np.ndarray:
    """e_q of eq. 27 (n_q): [d xi_p - xi_p (world, m), delta_epsilon (-), d q_i - q_i]."""
    return np.array(error_floats(q_desired.tolist(), q.tolist()))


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


def block3(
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
    thrust, att, zs, sat, deg = block3(f, xl, lo, hi, zf)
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


def mount_headings(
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
    """The controller's default desired x_i (n, 3), world (see mount_headings)."""
    mounts = [tuple(map(float, leg.mount_position_m)) for leg in model.description.legs]
    xi = np.asarray(xi_drones, dtype=float).tolist()
    return np.array(
        mount_headings(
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
