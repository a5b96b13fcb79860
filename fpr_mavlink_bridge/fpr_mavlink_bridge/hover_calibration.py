"""Hover-thrust calibration: the normalized thrust at which one drone, flying alone, holds its
height, and the thrust curve (fpr_mavlink_bridge.thrust_curve) calibrated at that point.

Pure Python (no rclpy, no pymavlink): `fpr_calibrate_thrust` (calibrate_thrust.py) flies it.

The drone holds a fixed point with `PointHold` (a PID on position whose integral absorbs the
error of the thrust curve it starts from), and over a hold window the samples give the hover
point (`hover_point`): with u the normalized thrust sent (its full-battery equivalent when the
curve compensates the battery), theta the tilt and a_z the mean vertical acceleration,

    rel(u_hover) = mean(rel(u) * cos(theta)) * g / (g + a_z),   rel(u) = f u^2 + (1 - f) u

(f = mdl_fac: thrust_n = max_thrust_n * rel(u)). The curve's scale cancels, its shape (f) only
weighs the tilt and acceleration corrections, which vanish in a steady level hover.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from fpr_mavlink_bridge.thrust_curve import ThrustCurve

G_M_S2 = 9.80665  # standard gravity [m/s^2], as PX4's CONSTANTS_ONE_G


@dataclass(frozen=True)
class HoldGains:
    """Point hold of a drone alone. Accelerations [m/s^2] per m, per m/s, per m s."""

    # height: three poles at -1 rad/s, (s + 1)^3 = s^3 + kd s^2 + kp s + ki, settled in ~6 s
    # (a pole pair at 0.7 rad/s, the integral's, took twice that on PX4 SIH)
    kp_z: float = 3.0
    kd_z: float = 3.0
    ki_z: float = 1.0
    kp_xy: float = 1.0  # (s + 1)^2
    kd_xy: float = 2.0
    max_accel_m_s2: float = 3.0  # each axis of the acceleration demand
    max_integral_m_s2: float = 3.0  # |ki_z * integral|: a curve off by up to 30 %
    max_tilt_deg: float = 10.0


def q_from_thrust_direction(f_enu: Sequence[float], yaw_rad: float) -> tuple[float, ...]:
    """Attitude ENU/FLU (x, y, z, w) whose body z axis is along f_enu, heading yaw_rad."""
    n = math.sqrt(sum(c * c for c in f_enu))
    z = [c / n for c in f_enu]
    xc = (math.cos(yaw_rad), math.sin(yaw_rad), 0.0)
    y = _cross(z, xc)
    ny = math.sqrt(sum(c * c for c in y))
    y = [c / ny for c in y]
    x = _cross(y, z)
    # rotation matrix columns x, y, z -> quaternion (Shepperd)
    m = ((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]))
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = ((m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s, s / 4)
    else:
        i = max(range(3), key=lambda k: m[k][k])
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i][i] - m[j][j] - m[k][k])
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (m[j][i] + m[i][j]) / s
        v[k] = (m[k][i] + m[i][k]) / s
        q = (v[0], v[1], v[2], (m[k][j] - m[j][k]) / s)
    return q if q[3] >= 0.0 else tuple(-c for c in q)


def _cross(a: Sequence[float], b: Sequence[float]) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def cos_tilt(q_enu_flu_xyzw: Sequence[float]) -> float:
    """Vertical component of the body z axis, cos(tilt) = R_33 = 1 - 2 (x^2 + y^2)."""
    x, y = q_enu_flu_xyzw[0], q_enu_flu_xyzw[1]
    return 1.0 - 2.0 * (x * x + y * y)


def yaw_of(q_enu_flu_xyzw: Sequence[float]) -> float:
    """Heading [rad, ENU, about z] of an attitude (x, y, z, w)."""
    x, y, z, w = q_enu_flu_xyzw
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class PointHold:
    """PID on a drone's position (world ENU [m]) at a fixed heading: the collective thrust [N]
    and the attitude (ENU/FLU x, y, z, w) that hold it at `target_enu_m`, for mass_kg."""

    def __init__(
        self, mass_kg: float, target_enu_m: Sequence[float], yaw_rad: float, gains: HoldGains
    ) -> None:
        if not (math.isfinite(mass_kg) and mass_kg > 0.0):
            raise ValueError(f"mass_kg = {mass_kg!r}: must be a finite mass > 0 kg")
        self.mass_kg = mass_kg
        self.target_enu_m = tuple(float(c) for c in target_enu_m)
        self.yaw_rad = yaw_rad
        self.gains = gains
        self.integral_m_s = 0.0  # of the height error [m s]
        #: the target's vertical speed [m/s] (a climb's ramp): fed forward, so that the climb's
        #: lag does not wind the integral up
        self.target_vz_m_s = 0.0
        #: target - position [m] of the last step
        self.error_enu_m: tuple[float, ...] = (0.0, 0.0, 0.0)

    def step(
        self, p_enu_m: Sequence[float], v_enu_m_s: Sequence[float], cos_tilt_now: float, dt: float
    ) -> tuple[float, tuple[float, ...]]:
        """(thrust_n, q_enu_flu_xyzw) for the measured position, velocity and tilt."""
        g = self.gains
        e = [t - p for t, p in zip(self.target_enu_m, p_enu_m, strict=True)]
        self.error_enu_m = tuple(e)
        self.integral_m_s += e[2] * dt
        lim = g.max_integral_m_s2 / g.ki_z if g.ki_z > 0 else 0.0
        self.integral_m_s = min(max(self.integral_m_s, -lim), lim)

        def clamp(a: float) -> float:
            return min(max(a, -g.max_accel_m_s2), g.max_accel_m_s2)

        ax = clamp(g.kp_xy * e[0] - g.kd_xy * v_enu_m_s[0])
        ay = clamp(g.kp_xy * e[1] - g.kd_xy * v_enu_m_s[1])
        az = clamp(g.kp_z * e[2] + g.kd_z * (self.target_vz_m_s - v_enu_m_s[2]))
        az += g.ki_z * self.integral_m_s
        # the tilt that gives the horizontal demand, bounded; the thrust that gives the
        # vertical one at the tilt the drone has now
        h = math.tan(math.radians(g.max_tilt_deg)) * (G_M_S2 + az)
        scale = min(1.0, h / max(math.hypot(ax, ay), 1e-9))
        f = (ax * scale, ay * scale, G_M_S2 + az)
        thrust_n = self.mass_kg * (G_M_S2 + az) / max(cos_tilt_now, 0.8)
        return max(thrust_n, 0.0), q_from_thrust_direction(f, self.yaw_rad)


@dataclass(frozen=True)
class HoverSample:
    """One set-point in the hold window: time [s], normalized thrust sent (full-battery
    equivalent), cos(tilt), height [m, world z up], height error [m, target - height]."""

    t_s: float
    u: float
    cos_tilt: float
    z_m: float
    z_error_m: float


@dataclass(frozen=True)
class HoverMeasurement:
    u_hover: float  # normalized thrust of a level, unaccelerated hover
    n_samples: int
    duration_s: float
    accel_z_m_s2: float  # vertical acceleration over the window (quadratic fit of the height)
    vz_mean_m_s: float  # vertical speed at the window's middle (the same fit)
    z_error_rms_m: float
    u_std: float  # spread of the thrust sent (noise of the hold, not of the estimate)
    #: standard error of the hover point: the 1-s means' standard deviation / sqrt(their count)
    u_std_error: float


@dataclass(frozen=True)
class SteadyLimits:
    """What a hold window must meet to calibrate from (else the measurement is refused)."""

    min_duration_s: float = 4.0
    max_vz_mean_m_s: float = 0.05
    max_accel_m_s2: float = 0.1
    max_z_error_rms_m: float = 0.2
    max_u_std_error: float = 0.005  # ~1 % of a hover near 0.5


def hover_point(samples: Sequence[HoverSample], mdl_fac: float) -> HoverMeasurement:
    """The hover point of a hold window (module docstring); ValueError with too few samples."""
    if len(samples) < 10:
        raise ValueError(f"{len(samples)} samples in the hold window: at least 10 needed")
    import numpy as np

    shape = ThrustCurve(1.0, 0.5, mdl_fac=mdl_fac)  # rel() and its inverse only
    n = len(samples)
    t = [s.t_s - samples[0].t_s for s in samples]
    # from the heights, not the velocities: on PX4 SIH its vertical speed disagreed with its
    # (vision-fed) height by up to 0.15 m/s for seconds
    mid = t[-1] / 2.0
    c2, c1, _ = np.polyfit(np.array(t) - mid, [s.z_m for s in samples], 2)
    accel, vm = 2.0 * float(c2), float(c1)
    rel = sum(shape.relative_thrust(s.u) * s.cos_tilt for s in samples) / n
    u_hover = shape.signal_for_relative_thrust(rel * G_M_S2 / (G_M_S2 + accel))
    us = [s.u for s in samples]
    um = sum(us) / n
    seconds: dict[int, list[float]] = {}
    for ti, u in zip(t, us, strict=True):
        seconds.setdefault(int(ti), []).append(u)
    means = [sum(v) / len(v) for v in seconds.values() if len(v) >= 5]
    mm = sum(means) / len(means) if means else um
    return HoverMeasurement(
        u_hover=u_hover,
        n_samples=n,
        duration_s=t[-1],
        accel_z_m_s2=accel,
        vz_mean_m_s=vm,
        z_error_rms_m=math.sqrt(sum(s.z_error_m**2 for s in samples) / n),
        u_std=math.sqrt(sum((u - um) ** 2 for u in us) / n),
        u_std_error=(
            math.sqrt(sum((m - mm) ** 2 for m in means) / len(means) / len(means))
            if means
            else math.inf
        ),
    )


def steady_problems(m: HoverMeasurement, limits: SteadyLimits) -> list[str]:
    """Why the hold window is not a steady hover to calibrate from ([] when it is)."""
    out = []
    if m.duration_s < limits.min_duration_s:
        out.append(f"hold window {m.duration_s:.1f} s < {limits.min_duration_s} s")
    if abs(m.vz_mean_m_s) > limits.max_vz_mean_m_s:
        out.append(f"mean vertical speed {m.vz_mean_m_s:+.3f} m/s, limit {limits.max_vz_mean_m_s}")
    if abs(m.accel_z_m_s2) > limits.max_accel_m_s2:
        out.append(
            f"mean vertical accel {m.accel_z_m_s2:+.3f} m/s^2, limit {limits.max_accel_m_s2}"
        )
    if m.z_error_rms_m > limits.max_z_error_rms_m:
        out.append(f"height error rms {m.z_error_rms_m:.3f} m > {limits.max_z_error_rms_m} m")
    if not m.u_std_error <= limits.max_u_std_error:
        out.append(
            f"standard error of the hover thrust {m.u_std_error:.4f} > {limits.max_u_std_error} "
            "(its 1-s means spread)"
        )
    return out


def calibrated_curve(
    base: ThrustCurve, hover_thrust_n: float, u_hover: float, mdl_fac: float | None = None
) -> ThrustCurve:
    """`base` re-calibrated at the measured hover point (and with mdl_fac, when given)."""
    kw = {"hover_thrust_n": hover_thrust_n, "hover_thrust_normalized": u_hover}
    if mdl_fac is not None:
        kw["mdl_fac"] = mdl_fac
    return replace(base, **kw)


def thrust_curve_yaml(curve: ThrustCurve, header: Sequence[str]) -> str:
    """The thrust_curve.yaml text of `curve` (load_thrust_curve reads it), `header` as comments."""
    lines = [f"# {h}" for h in header]
    lines += [
        "thrust_curve:",
        f"  hover_thrust_n: {curve.hover_thrust_n:.4f}",
        f"  hover_thrust_normalized: {curve.hover_thrust_normalized:.4f}",
        f"  mdl_fac: {curve.mdl_fac:g}",
        f"  battery_compensation: {'true' if curve.battery_compensation else 'false'}",
        f"  battery_full_voltage_v: {curve.battery_full_voltage_v:g}",
        f"  battery_empty_voltage_v: {curve.battery_empty_voltage_v:g}",
    ]
    return "\n".join(lines) + "\n"
