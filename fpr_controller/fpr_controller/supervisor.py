"""The controller's safety supervisor (state machine) around one control law. No rclpy.

The law (fpr_controller.laws: the paper's cascade, the baseline) maps the state and the
reference to the drones' forces alpha_f; the supervisor owns everything else: the trajectory
clock, input checks, block 3 (fpr_controller.blocks, eq. 31-34, shared by every law), the
attitude lead, and the safety states (`State` = fpr_msgs/ControllerDiagnostics STATE_*):
  IDLE      before start: attitude of the hover force at the trajectory's first sample, minimum
            thrust (or hover thrust with idle_output="hover"); armed on the ground, ready to go.
  TRACKING  the law along the trajectory (clock started by :meth:`Controller.start`).
  FINISHED  after the last waypoint or after :meth:`Controller.stop`: the law, holding the
            reference sample.
  HOLD      no fresh valid state for hold_after_s (or estimator says stale, or J singular):
            each drone flies its hover force of the last valid configuration (attitude and
            thrust: static equilibrium there). A fresh valid state returns to TRACKING/FINISHED.
  DESCEND   HOLD for longer than descend_after_s: open-loop controlled descent, latched until
            :meth:`Controller.reset`. Attitudes of the hover forces at the last valid
            configuration; all hover thrusts scaled by (1 - a/g) for v/a seconds (accelerate
            down to descent_speed_m_s), then hover thrust (constant-speed descent) until the
            estimated touchdown at ground_z_m (+1 s), then minimum thrust.
Anti-windup (documented policy): the law's integral state is not accumulated on a step that
follows a step where any drone's thrust was saturated (conditional integration), so saturation
never charges it; each law clamps it.
Disturbance compensation (beyond the paper): the estimator's disturbance acceleration b is
turned into W b here (W = diag(disturbance_compensation), each component clamped to
+-disturbance_limit) and handed to the law. A disturbance that is missing, of the wrong size or
not finite is not used (flagged once per state); the law then runs alone.
Invalid input (wrong size, NaN/Inf, quaternion norm off by > 1e-3) is rejected in
:meth:`Controller.set_state` with a message, never used; it therefore ages the last valid state
like a missing one. Outputs are checked finite before they leave :meth:`Controller.step`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np

from fpr_controller.blocks import FORCE_EPS_N, DroneSetpoints, block3, mount_headings
from fpr_controller.config import ConfigurationError, ControllerConfig
from fpr_model.model import FprModel, InvalidStateError, SingularConfigurationError
from fpr_model.trajectory import Trajectory, TrajectorySample

if TYPE_CHECKING:
    from fpr_controller.laws import ControlLaw


class State(IntEnum):
    """The supervisor's states: the values of ControllerDiagnostics.STATE_*."""

    IDLE = 0
    TRACKING = 1
    HOLD = 2
    DESCEND = 3
    FINISHED = 4


class Mode(IntEnum):
    """What a drone is told to do: the values of DroneCommand.MODE_*."""

    TRACKING = 0
    HOLD = 1
    DESCEND = 2
    IDLE = 3


# the message constants' names, for the node and the tests (the core needs no msgs)
STATE_IDLE, STATE_TRACKING, STATE_HOLD, STATE_DESCEND, STATE_FINISHED = (
    State.IDLE,
    State.TRACKING,
    State.HOLD,
    State.DESCEND,
    State.FINISHED,
)
MODE_TRACKING, MODE_HOLD, MODE_DESCEND, MODE_IDLE = (
    Mode.TRACKING,
    Mode.HOLD,
    Mode.DESCEND,
    Mode.IDLE,
)
STATE_NAMES = {s: s.name for s in State}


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


class Controller:
    """One robot's controller along one trajectory: the supervisor around `law`. Times are on
    one clock (the node's, sim time in simulation) in seconds. Not thread-safe."""

    def __init__(
        self, model: FprModel, trajectory: Trajectory, config: ControllerConfig, law: ControlLaw
    ):
        if trajectory.n_q != model.n_q:
            raise ConfigurationError(
                f"trajectory has n_q = {trajectory.n_q}, robot {model.description.name!r} has "
                f"{model.n_q}"
            )
        config.validate(model.n_q)
        self.model = model
        self.trajectory = trajectory
        self.config = config
        self.law = law
        self.n = model.n
        self._min = model.min_thrust_n.astype(float)
        self._max = model.max_thrust_n.astype(float)
        self._min_l, self._max_l = self._min.tolist(), self._max.tolist()
        self._nqc, self._nq = model.nq_config, model.n_q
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
        self._integral = self.law.zero_integral()
        self.law.reset()
        self._last_step_s: float | None = None
        self._last_saturated = False
        self._last_att = self._idle_att.copy()
        self._last_thrust = self._idle_thrust.copy()
        self._last_z = None
        self._lead_z: list | None = None  # last unit alpha_f,i (n x 3) and its filtered rate
        self._lead_dz: list | None = None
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
        self._integral = self.law.zero_integral()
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
        x_des = mount_headings(
            [float(v) for v in q[3:7]], self._mounts, xi.tolist(), float(q[0]), float(q[1]), c, s
        )
        thrust, att, zs, sat, deg = block3(
            alpha_f.reshape(self.n, 3).tolist(), x_des, self._min_l, self._max_l, self._last_z
        )
        return DroneSetpoints(
            np.array(thrust), np.array(att), np.array(zs), np.array(sat), np.array(deg)
        )

    def _track(
        self, now: float, t_traj: float, ref: TrajectorySample, msgs: list[str]
    ) -> ControllerOutput:
        q = self._q
        dt = 0.0 if self._last_step_s is None else min(max(now - self._last_step_s, 0.0), 0.05)
        integrate = not self._last_saturated  # conditional integration (anti-windup)
        alpha_f, xi, e, ve, integral, cond = self.law.step(
            dt, ref, q, self._v, self._ql, self._vl, self._integral, integrate, self._wb
        )
        self._integral = integral
        self._last_step_s = now
        c, s = self._heading_cs
        forces = alpha_f.reshape(self.n, 3).tolist()
        if self.law.leads_attitude and self.config.attitude_lead_s > 0.0:
            forces = self._lead_forces(forces, dt)
        thrust, att, zs, sat, deg = block3(  # block 3, eq. 31-34, shared by every law
            forces,
            mount_headings(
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
