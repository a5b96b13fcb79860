"""Emulated PX4 multicopter (pure Python, no rclpy, no MuJoCo): the inner attitude/rate loop and
the offboard state machine, as PX4 runs them on each drone's Pixhawk (paper section 5.2).

Inner loop (PX4 mc_att_control + mc_rate_control + quad-X mixer), frames ENU world / FLU body:
  attitude P on the quaternion error  q_e = q^-1 o q_sp,  rate_sp = 2 sign(w_e) K_att eps_e
  body-rate PID (integral clamped, D on the measured rate) -> normalized torques (roll, pitch
  within +-sqrt(2), yaw +-1: no more than the motors' full range; PX4 does not clamp them)
  mixer: motor_i = thrust + roll c_r,i + pitch c_p,i + yaw c_y,i with PX4's allocation scale
  (ControlAllocationPseudoInverse: a quad X's unit roll or pitch torque moves each motor by
  1/sqrt(2) of its range, a unit yaw torque by all of it), roll/pitch kept first when a
  motor saturates (PX4 "airmode off" desaturation: collective thrust gives way) -> [0, 1]
  motor thrust [N] = (max_thrust_n / 4) * rel(motor_i), with rel() the shared thrust curve of
  fpr_mavlink_bridge.thrust_curve, so a level drone with equal motors gives exactly
  ThrustCurve.newtons_from_normalized(thrust).
The motors' first-order lag and saturation are MuJoCo actuator dynamics (see mjcf.py).

Offboard state machine (PX4 commander, the subset the relay uses): arming, main/sub modes in
HEARTBEAT.custom_mode, OFFBOARD only after set-points streamed for `offboard_min_stream_s`, and the
offboard-loss failsafe after COM_OF_LOSS_T with action land or hold. All times are simulated
seconds, so lockstep runs are deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from fpr_mavlink_bridge import px4
from fpr_mavlink_bridge.thrust_curve import ThrustCurve
from fpr_model import quaternion as quat
from fpr_sim.mjcf import ROTOR_AZIMUTHS_RAD, ROTOR_SPIN

# MAV_RESULT values (restated: this module needs no pymavlink)
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3


#: |roll|, |pitch| normalized torque that moves a motor by its full range (PX4's allocation gives
#: a unit torque 1/sqrt(2) of it); beyond it the motors saturate anyway
ROLL_PITCH_TORQUE_LIMIT = math.sqrt(2.0)


class ConfigError(ValueError):
    """A simulator parameter is out of range; the message names it."""


@dataclass(frozen=True)
class InnerLoopGains:
    """PX4 multicopter gains (parameter names in comments; PX4 defaults unless noted).

    Rate gains act on normalized torque per rad/s, as PX4's. Angles/rates in rad, rad/s.
    """

    roll_p: float = 6.5  # MC_ROLL_P [1/s]
    pitch_p: float = 6.5  # MC_PITCH_P
    yaw_p: float = 2.8  # MC_YAW_P
    # roll/pitch rate: sqrt(2) x PX4's defaults, this airframe's tuning (sim.yaml says why)
    rollrate_p: float = 0.212132  # MC_ROLLRATE_P
    rollrate_i: float = 0.282843  # MC_ROLLRATE_I
    rollrate_d: float = 0.004243  # MC_ROLLRATE_D
    pitchrate_p: float = 0.212132  # MC_PITCHRATE_P
    pitchrate_i: float = 0.282843  # MC_PITCHRATE_I
    pitchrate_d: float = 0.004243  # MC_PITCHRATE_D
    yawrate_p: float = 0.2  # MC_YAWRATE_P
    yawrate_i: float = 0.1  # MC_YAWRATE_I
    yawrate_d: float = 0.0  # MC_YAWRATE_D
    rate_integrator_limit: float = 0.424264  # MC_RR_INT_LIM, MC_PR_INT_LIM (normalized torque)
    yaw_rate_integrator_limit: float = 0.3  # MC_YR_INT_LIM
    max_roll_rate_rad_s: float = math.radians(220.0)  # MC_ROLLRATE_MAX
    max_pitch_rate_rad_s: float = math.radians(220.0)  # MC_PITCHRATE_MAX
    max_yaw_rate_rad_s: float = math.radians(200.0)  # MC_YAWRATE_MAX
    idle_thrust_normalized: float = 0.05  # armed, not flying (PX4 spins motors at idle)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"autopilot.{f.name} = {v!r}: must be a finite number >= 0")
        if self.idle_thrust_normalized >= 1.0:
            raise ConfigError("autopilot.idle_thrust_normalized: must be < 1")

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> InnerLoopGains:
        known = {f.name for f in fields(cls)}
        kw = {}
        for k, v in values.items():
            key = k
            if k.endswith("_deg_s"):
                key = k[: -len("_deg_s")] + "_rad_s"
                v = math.radians(float(v))
            if key not in known:
                raise ConfigError(f"autopilot.{k}: unknown inner-loop parameter")
            kw[key] = float(v)
        return cls(**kw)


@dataclass
class Setpoint:
    """What the inner loop tracks. Attitude (x y z w) of body FLU in world ENU, body rates FLU
    [rad/s] (used when `attitude` is None) and PX4 normalized thrust [0, 1]."""

    thrust_normalized: float
    attitude_xyzw: tuple[float, float, float, float] | None = (0.0, 0.0, 0.0, 1.0)
    body_rates_flu: tuple[float, float, float] = (0.0, 0.0, 0.0)


class InnerLoop:
    """PX4-like attitude + rate controller and quad-X mixer of one drone (pure floats: it runs at
    the inner-loop rate for every drone, so it is written for speed)."""

    def __init__(
        self,
        gains: InnerLoopGains,
        curve: ThrustCurve,
        arm_length_m: float,
    ) -> None:
        self.g = gains
        self.curve = curve
        self.motor_max_n = curve.max_thrust_n / 4.0
        # Mixer columns: +roll (about +x FLU) lifts the +y rotors, +pitch (about +y) the -x
        # rotors, +yaw (about +z) speeds up the rotors whose drag moment points +z (spin -1).
        # PX4's scale (ControlAllocationPseudoInverse::updateControlAllocationMatrixScale): the
        # roll and pitch columns of the pseudo-inverse divided by sqrt(|col|^2 / (n / 2)), which
        # for rotors at 45 + 90 j deg leaves sin / cos of the azimuth (1/sqrt(2)); yaw by its
        # largest entry (1).
        self.mix = [
            (math.sin(az), -math.cos(az), -spin)
            for az, spin in zip(ROTOR_AZIMUTHS_RAD, ROTOR_SPIN, strict=True)
        ]
        self.arm_length_m = arm_length_m
        # rel(u) = a u^2 + b u of the shared thrust curve (ThrustCurve.relative_thrust), as floats
        self._rel_a, self._rel_b = curve.mdl_fac, 1.0 - curve.mdl_fac
        self.reset()

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self.prev_rates: tuple[float, float, float] | None = None
        self.rate_sp = (0.0, 0.0, 0.0)
        self.torque_normalized = (0.0, 0.0, 0.0)

    def rate_setpoint(self, q_xyzw, q_sp_xyzw) -> tuple[float, float, float]:
        """PX4 quaternion attitude P law: body rates [rad/s] towards q_sp (both body->world)."""
        g = self.g
        x, y, z, w = q_xyzw
        ex, ey, ez, ew = quat.hamilton_xyzw((-x, -y, -z, w), q_sp_xyzw)
        sgn = 2.0 if ew >= 0.0 else -2.0
        lr, lp, ly = g.max_roll_rate_rad_s, g.max_pitch_rate_rad_s, g.max_yaw_rate_rad_s
        # conditional expressions, not min/max: this runs for every drone at the inner-loop rate
        rx = sgn * g.roll_p * ex
        rx = lr if rx > lr else (-lr if rx < -lr else rx)
        ry = sgn * g.pitch_p * ey
        ry = lp if ry > lp else (-lp if ry < -lp else ry)
        rz = sgn * g.yaw_p * ez
        rz = ly if rz > ly else (-ly if rz < -ly else rz)
        return rx, ry, rz

    def update(
        self, sp: Setpoint, q_xyzw, omega_body_flu, dt_s: float
    ) -> tuple[float, float, float, float]:
        """One inner-loop tick: motor thrust commands [N] (4) from the set-point and the drone's
        attitude (x y z w, body FLU -> world ENU) and body rates (FLU, rad/s): `rate_setpoint`,
        the rate PID, then `mix_motors`. Written on Python floats: it runs for every drone at the
        inner-loop rate and is most of the simulator's Python time (bench_sim_rtf)."""
        g = self.g
        if sp.attitude_xyzw is not None:
            rx, ry, rz = self.rate_setpoint(q_xyzw, sp.attitude_xyzw)
        else:
            rx, ry, rz = sp.body_rates_flu
        self.rate_sp = (rx, ry, rz)
        wx, wy, wz = omega_body_flu
        ex, ey, ez = rx - wx, ry - wy, rz - wz
        prev = self.prev_rates
        if prev is None or dt_s <= 0.0:
            dx = dy = dz = 0.0
        else:
            dx, dy, dz = (wx - prev[0]) / dt_s, (wy - prev[1]) / dt_s, (wz - prev[2]) / dt_s
        self.prev_rates = (wx, wy, wz)
        lim, ylim = g.rate_integrator_limit, g.yaw_rate_integrator_limit
        it = self.integral
        i0 = it[0] + g.rollrate_i * ex * dt_s
        i1 = it[1] + g.pitchrate_i * ey * dt_s
        i2 = it[2] + g.yawrate_i * ez * dt_s
        i0 = lim if i0 > lim else (-lim if i0 < -lim else i0)
        i1 = lim if i1 > lim else (-lim if i1 < -lim else i1)
        i2 = ylim if i2 > ylim else (-ylim if i2 < -ylim else i2)
        it[0], it[1], it[2] = i0, i1, i2
        tr = g.rollrate_p * ex + i0 - g.rollrate_d * dx
        tp = g.pitchrate_p * ey + i1 - g.pitchrate_d * dy
        ty = g.yawrate_p * ez + i2 - g.yawrate_d * dz
        lt = ROLL_PITCH_TORQUE_LIMIT
        tr = lt if tr > lt else (-lt if tr < -lt else tr)
        tp = lt if tp > lt else (-lt if tp < -lt else tp)
        ty = 1.0 if ty > 1.0 else (-1.0 if ty < -1.0 else ty)
        self.torque_normalized = (tr, tp, ty)
        return self.mix_motors(sp.thrust_normalized, tr, tp, ty)

    def mix_motors(
        self, thrust: float, tr: float, tp: float, ty: float
    ) -> tuple[float, float, float, float]:
        """Quad-X mixer with PX4-like desaturation -> four motor thrusts [N]; thrust and the
        torques normalized ([0, 1], [-1, 1]). Collective thrust gives way first, so that
        roll/pitch authority is kept; motor thrust = (max/4) rel(u) of the shared curve."""
        (c0r, c0p, c0y), (c1r, c1p, c1y), (c2r, c2p, c2y), (c3r, c3p, c3y) = self.mix
        r0, r1 = c0r * tr + c0p * tp, c1r * tr + c1p * tp
        r2, r3 = c2r * tr + c2p * tp, c3r * tr + c3p * tp
        hi = max(r0, r1, r2, r3)
        lo = min(r0, r1, r2, r3)
        t = 0.0 if thrust < 0.0 else (1.0 if thrust > 1.0 else thrust)
        if t + hi > 1.0:
            t = 1.0 - hi if hi < 1.0 else 0.0
        if t + lo < 0.0:
            t = -lo if lo > -1.0 else 1.0
        fa, fb, fmax = self._rel_a, self._rel_b, self.motor_max_n
        u0, u1, u2, u3 = t + r0 + c0y * ty, t + r1 + c1y * ty, t + r2 + c2y * ty, t + r3 + c3y * ty
        u0 = 0.0 if u0 < 0.0 else (1.0 if u0 > 1.0 else u0)
        u1 = 0.0 if u1 < 0.0 else (1.0 if u1 > 1.0 else u1)
        u2 = 0.0 if u2 < 0.0 else (1.0 if u2 > 1.0 else u2)
        u3 = 0.0 if u3 < 0.0 else (1.0 if u3 > 1.0 else u3)
        return (
            fmax * (fa * u0 * u0 + fb * u0),
            fmax * (fa * u1 * u1 + fb * u1),
            fmax * (fa * u2 * u2 + fb * u2),
            fmax * (fa * u3 * u3 + fb * u3),
        )


# --------------------------------------------------------------------------------------------
# offboard state machine


@dataclass(frozen=True)
class OffboardConfig:
    """PX4 commander behaviour for offboard flight (times in seconds)."""

    com_of_loss_t_s: float = 1.0  # COM_OF_LOSS_T: set-point silence before the failsafe
    #: COM_OBL_RC_ACT: "position" (0, PX4's default: Position mode, which without RC descends
    #: blind while reporting POSCTL, measured on PX4 SITL), "land" (4: AUTO.LAND), "hold" (5)
    failsafe_action: str = "position"
    #: COM_DISARM_PRFLT: PX4 disarms an armed drone that has not taken off after this [s]
    #: (< 0: never)
    com_disarm_prflt_s: float = 10.0
    #: COM_DISARM_LAND: PX4 disarms this long after its landing touched down [s] (< 0: never)
    com_disarm_land_s: float = 2.0
    #: taken off: this far above the height at arming [m] (PX4's land detector, simplified)
    takeoff_height_m: float = 0.1
    offboard_min_stream_s: float = 0.5  # set-points must have streamed this long for OFFBOARD
    land_thrust_fraction: float = 0.9  # land failsafe: this fraction of the last thrust, level
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED: the land failsafe's descent rate
    #: land failsafe: relative thrust change per m/s of vertical speed error (PX4 lands on its
    #: velocity controller; a fixed fraction of the last thrust climbed after a transient peak)
    land_speed_gain_s_m: float = 1.0
    initial_main_mode: int = px4.MAIN_MODE_POSCTL
    #: the estimate's heading minus the true one at start, about down [deg]: what ATTITUDE,
    #: ATTITUDE_QUATERNION and the attitude loop use; only fed vision (ODOMETRY) removes it
    initial_heading_error_deg: float = 0.0

    def __post_init__(self) -> None:
        if (
            not (math.isfinite(self.initial_heading_error_deg))
            or abs(self.initial_heading_error_deg) > 180.0
        ):
            raise ConfigError(
                f"initial_heading_error_deg = {self.initial_heading_error_deg!r}: must be in "
                "[-180, 180]"
            )
        if not (math.isfinite(self.com_of_loss_t_s) and self.com_of_loss_t_s > 0):
            raise ConfigError(f"com_of_loss_t_s = {self.com_of_loss_t_s!r}: must be > 0")
        if self.failsafe_action not in ("position", "land", "hold"):
            raise ConfigError(
                f"failsafe_action = {self.failsafe_action!r}: must be 'position' (COM_OBL_RC_ACT"
                " 0), 'land' (4) or 'hold' (5)"
            )
        if not (
            math.isfinite(self.com_disarm_prflt_s + self.com_disarm_land_s)
            and 0.0 < self.takeoff_height_m < 1.0
        ):
            raise ConfigError(
                "com_disarm_prflt_s and com_disarm_land_s must be finite, takeoff_height_m in "
                "(0, 1) m"
            )
        if not (0.0 <= self.offboard_min_stream_s < 60.0):
            raise ConfigError("offboard_min_stream_s: must be in [0, 60) s")
        if not (0.0 <= self.land_thrust_fraction <= 1.0):
            raise ConfigError("land_thrust_fraction: must be in [0, 1]")
        if not (0.0 < self.land_speed_m_s <= 5.0 and 0.0 <= self.land_speed_gain_s_m <= 10.0):
            raise ConfigError("land_speed_m_s must be in (0, 5], land_speed_gain_s_m in [0, 10]")


#: time constant [s] of the heading estimate's pull to fed vision: real PX4 SIH's EKF2 took a
#: 25 deg error to 0.009 deg within 2.2 s (fpr_mavlink_bridge's test_px4_sitl vision test),
#: so tau <= 2.2 s / ln(25 / 0.009) = 0.28 s
VISION_TIME_CONSTANT_S = 0.25
#: a longer gap between two vision poses counts as this much pull [s]
VISION_MAX_STEP_S = 0.1


def _wrap_rad(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class Px4StateMachine:
    """Arming, modes and the offboard failsafe of one emulated PX4, driven by simulated time."""

    def __init__(self, config: OffboardConfig) -> None:
        self.cfg = config
        self.armed = False
        self.main_mode = config.initial_main_mode
        self.sub_mode = 0
        self.last_setpoint: Setpoint | None = None
        self.last_setpoint_t = -math.inf
        self.stream_start_t = math.inf
        self.failsafe_t: float | None = None
        self.failsafe_setpoint: Setpoint | None = None
        self.rejected_setpoints = 0
        # land detection (observe_height): height at arming, taken off since, in the air now
        self._z_arm: float | None = None
        self._z: float | None = None
        self.armed_t = -math.inf
        self.taken_off = False
        #: the mode PX4 returns to when a landing ends in a disarm (its user mode intention;
        #: measured on PX4 SITL: OFFBOARD again, disarmed)
        self._mode_before_landing: tuple[int, int] | None = None
        #: why the last command was refused or the last automatic disarm happened ("" none)
        self.last_reason = ""
        self._landed_since: float | None = None
        self._z_still, self._still_since, self._t_last = math.nan, math.inf, -math.inf
        self._thrust_since = math.inf
        #: the estimate's heading minus the true one, about down [rad] (NED)
        self.heading_error_rad = math.radians(config.initial_heading_error_deg)
        self._vision_t = -math.inf

    def estimated_q_enu_flu_xyzw(self, q_xyzw):
        """The attitude PX4 believes (body FLU -> world ENU, x y z w): the true one turned by
        heading_error_rad about down, i.e. by minus that about up."""
        if self.heading_error_rad == 0.0:
            return q_xyzw
        h = -0.5 * self.heading_error_rad
        return quat.hamilton_xyzw((0.0, 0.0, math.sin(h), math.cos(h)), q_xyzw)

    def on_vision_heading(self, t: float, yaw_vision_ned_rad: float, yaw_true_ned_rad: float):
        """External vision (EKF2_EV_CTRL yaw): the heading error decays toward the fed pose's,
        first order with VISION_TIME_CONSTANT_S of simulated time."""
        dt = min(max(t - self._vision_t, 0.0), VISION_MAX_STEP_S)
        self._vision_t = t
        gain = 1.0 - math.exp(-dt / VISION_TIME_CONSTANT_S)
        target = _wrap_rad(yaw_vision_ned_rad - yaw_true_ned_rad)
        self.heading_error_rad = _wrap_rad(
            self.heading_error_rad + gain * _wrap_rad(target - self.heading_error_rad)
        )

    # -- inputs ---------------------------------------------------------------------------
    def stream_alive(self, t: float) -> bool:
        return t - self.last_setpoint_t <= self.cfg.com_of_loss_t_s

    def on_setpoint(self, t: float, sp: Setpoint) -> bool:
        """A set-point arrived (SET_ATTITUDE_TARGET or, in direct mode, a DroneCommand)."""
        a = sp.attitude_xyzw
        if a is not None:
            x, y, z, w = a
            # NaN and inf fail the comparison too
            if not abs(math.sqrt(x * x + y * y + z * z + w * w) - 1.0) <= 1e-3:
                self.rejected_setpoints += 1
                return False
        r0, r1, r2 = sp.body_rates_flu
        # a NaN or an infinity in any of them makes the sum non-finite
        if not math.isfinite(sp.thrust_normalized + r0 + r1 + r2):
            self.rejected_setpoints += 1
            return False
        if not self.stream_alive(t):
            self.stream_start_t = t
        self.last_setpoint = sp
        self.last_setpoint_t = t
        return True

    def observe_height(self, t: float, z_m: float) -> None:
        """The drone's height [m] at time t (PX4's land detector sees it through its EKF):
        taken off once 0.1 m above the height at arming or after 0.5 s of more than 0.3
        normalized thrust (a robot held on a stand hovers without rising: PX4 sees the thrust);
        landed when its height has not changed by 2 cm for 0.5 s with low thrust or in a landing
        (PX4: no vertical motion, low thrust)."""
        if self._z is None or abs(z_m - self._z_still) > 0.02:
            self._z_still, self._still_since = z_m, t
        self._z = z_m
        sp = self.last_setpoint
        if not (self.armed and sp is not None and sp.thrust_normalized > 0.3):
            self._thrust_since = math.inf
        elif self._thrust_since == math.inf:
            self._thrust_since = t
        rose = self._z_arm is not None and z_m > self._z_arm + self.cfg.takeoff_height_m
        if self.armed and (rose or t - self._thrust_since > 0.5):
            self.taken_off = True

    @property
    def landed(self) -> bool:
        """PX4's land detector, simplified (observe_height)."""
        low = self.last_setpoint is None or self.last_setpoint.thrust_normalized < 0.2
        return self._t_last - self._still_since > 0.5 and (low or self.landing)

    @property
    def in_air(self) -> bool:
        """Armed, taken off since arming and more than takeoff_height_m above the height at
        arming (a robot back on the ground is not, even before its land detector says so: the
        director disarms at its own touchdown)."""
        return (
            self.armed
            and self.taken_off
            and self._z is not None
            and self._z_arm is not None
            and self._z > self._z_arm + self.cfg.takeoff_height_m
        )

    def command_arm(self, t: float, arm: bool, forced: bool = False) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM. Arming needs a live offboard set-point stream
        (refused TEMPORARILY_REJECTED, as PX4's arming checks do). Disarming in the air is DENIED
        unless forced (param2 = 21196), as PX4's Commander::disarm: "Disarming denied: not
        landed"."""
        if not arm:
            if self.armed and self.in_air and not forced:
                self.last_reason = "Disarming denied: not landed"
                return MAV_RESULT_DENIED
            self._disarm()
            return MAV_RESULT_ACCEPTED
        if self.armed:
            return MAV_RESULT_ACCEPTED
        if not self.stream_alive(t):
            self.last_reason = "No offboard signal"
            return MAV_RESULT_TEMPORARILY_REJECTED
        self.armed = True
        self.armed_t = t
        self.taken_off = False
        self._z_arm = self._z
        return MAV_RESULT_ACCEPTED

    def _disarm(self) -> None:
        self.armed = False
        self.taken_off = False
        self._landed_since = None
        if self._mode_before_landing is not None:
            # PX4 goes back to the user's intended mode (Commander: _user_mode_intention)
            self.main_mode, self.sub_mode = self._mode_before_landing
            self._mode_before_landing = None
            self.failsafe_t = None

    def command_set_mode(self, t: float, main_mode: int, sub_mode: int = 0) -> int:
        """MAV_CMD_DO_SET_MODE with PX4 custom main/sub mode. AUTO.LAND commanded while armed
        lands as the offboard-loss failsafe does, from now (the last set-point is not held)."""
        if (main_mode, sub_mode) == (px4.MAIN_MODE_AUTO, px4.AUTO_SUB_MODE_LAND) and self.armed:
            if not self.landing:
                self._enter_auto_mode(t, "land")
            return MAV_RESULT_ACCEPTED
        if main_mode == px4.MAIN_MODE_OFFBOARD:
            streamed = t - self.stream_start_t
            if not self.stream_alive(t) or streamed < self.cfg.offboard_min_stream_s - 1e-9:
                return MAV_RESULT_TEMPORARILY_REJECTED
        elif main_mode not in (
            px4.MAIN_MODE_MANUAL,
            px4.MAIN_MODE_ALTCTL,
            px4.MAIN_MODE_POSCTL,
            px4.MAIN_MODE_AUTO,
            px4.MAIN_MODE_STABILIZED,
        ):
            return MAV_RESULT_UNSUPPORTED
        self.main_mode = main_mode
        self.sub_mode = sub_mode if main_mode == px4.MAIN_MODE_AUTO else 0
        self.failsafe_t = None
        self._mode_before_landing = None  # the user chose a mode: that is the intention now
        return MAV_RESULT_ACCEPTED

    def force_offboard(self, t: float) -> None:
        """Direct (ROS-topic) mode: the first command arms and enters OFFBOARD at once (a
        shortcut with no PX4 behind it: no preflight auto-disarm either)."""
        if not self.armed:
            self.armed_t, self._z_arm, self.taken_off = t, self._z, True
        self.armed = True
        if self.main_mode != px4.MAIN_MODE_OFFBOARD and self.failsafe_t is None:
            self.main_mode = px4.MAIN_MODE_OFFBOARD
            self.sub_mode = 0

    # -- outputs ----------------------------------------------------------------------------
    @property
    def custom_mode(self) -> int:
        return px4.custom_mode(self.main_mode, self.sub_mode)

    @property
    def mode_name(self) -> str:
        return px4.mode_name(px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.custom_mode)

    @property
    def offboard(self) -> bool:
        return self.main_mode == px4.MAIN_MODE_OFFBOARD

    @property
    def landing(self) -> bool:
        """Landing: AUTO.LAND after an offboard loss (the failsafe) or commanded, or the blind
        descent of the Position-mode failsafe (no RC)."""
        return self.failsafe_t is not None and (self.main_mode, self.sub_mode) in (
            (px4.MAIN_MODE_AUTO, px4.AUTO_SUB_MODE_LAND),
            (px4.MAIN_MODE_POSCTL, 0),
        )

    def land_thrust(self, thrust_normalized: float, vz_m_s: float) -> float:
        """The land failsafe's thrust for a vertical speed vz [m/s, up +]: the held fraction of
        the last thrust, corrected towards a descent at land_speed_m_s, in [0, 1]."""
        c = self.cfg
        k = 1.0 + c.land_speed_gain_s_m * (-c.land_speed_m_s - vz_m_s)
        # between half and 1.5 x the held thrust: a cut to zero after a climb fell freely, to
        # -3 m/s in a flight, before the motors caught it
        return min(1.0, max(0.0, thrust_normalized * min(1.5, max(0.5, k))))

    def _enter_auto_mode(self, t: float, action: str) -> None:
        """The offboard-loss failsafe, or a commanded AUTO.LAND (failsafe_t is then the time
        the landing began): AUTO.LAND ("land": level, keeping the heading, a fraction of the
        last thrust that land_thrust then steers to a descent) or AUTO.LOITER ("hold": the last
        set-point)."""
        self.failsafe_t = t
        if self._mode_before_landing is None:
            self._mode_before_landing = (self.main_mode, self.sub_mode)
        last = self.last_setpoint or Setpoint(0.0)
        if action in ("land", "position"):
            # "position" without RC: PX4 reports POSCTL and descends blind; modelled as the
            # land descent (no position hold either way)
            self.main_mode, self.sub_mode = (
                (px4.MAIN_MODE_AUTO, px4.AUTO_SUB_MODE_LAND)
                if action == "land"
                else (px4.MAIN_MODE_POSCTL, 0)
            )
            q_xyzw = last.attitude_xyzw or (0.0, 0.0, 0.0, 1.0)
            # level, keeping the heading: the yaw-only part of the last attitude
            yaw = float(quat.quat_to_rpy(np.asarray(q_xyzw, dtype=float))[2])
            lvl = (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))
            self.failsafe_setpoint = Setpoint(
                last.thrust_normalized * self.cfg.land_thrust_fraction, lvl
            )
        else:
            self.main_mode, self.sub_mode = px4.MAIN_MODE_AUTO, px4.AUTO_SUB_MODE_LOITER
            self.failsafe_setpoint = Setpoint(
                last.thrust_normalized, last.attitude_xyzw, last.body_rates_flu
            )

    def update(self, t: float) -> Setpoint | None:
        """Active set-point at time t (None: motors stopped). Fires the offboard failsafe."""
        if self.offboard and self.armed and not self.stream_alive(t):
            self._enter_auto_mode(t, self.cfg.failsafe_action)
        prflt = self.cfg.com_disarm_prflt_s
        if self.armed and not self.taken_off and prflt >= 0 and t - self.armed_t > prflt:
            self.last_reason = "Disarmed by auto preflight disarming"
            self._disarm()
        # a landing (failsafe or commanded) on the ground: disarmed COM_DISARM_LAND later
        self._t_last = t
        on_ground = self.landing and self.armed and self.landed
        if not on_ground:
            self._landed_since = None
        elif self._landed_since is None:
            self._landed_since = t
        elif 0 <= self.cfg.com_disarm_land_s < t - self._landed_since:
            self.last_reason = "Disarmed by auto disarm on land"
            self._disarm()
        if not self.armed:
            return None
        if self.offboard:
            return self.last_setpoint
        if self.failsafe_t is not None and self.failsafe_setpoint is not None:
            return self.failsafe_setpoint
        # armed in a mode we do not emulate (no position controller): idle, level
        return Setpoint(0.0)
