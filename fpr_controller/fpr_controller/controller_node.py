"""Controller node `fpr_controller` (lifecycle): the supervisor of fpr_controller.supervisor
around one law of fpr_controller.laws (`law`: the paper's cascade, or the per-drone
position-control baseline) between the estimator and the drones' relays.

Subscribes  /fpr/state (fpr_msgs/State).
Publishes   /fpr/drone<k>/command (fpr_msgs/DroneCommand, k = drone index + 1), /fpr/reference,
            /fpr/controller/diagnostics (fpr_msgs/ControllerDiagnostics), /diagnostics.
Services    ~/start_trajectory, ~/stop_trajectory (std_srvs/Trigger): the trajectory clock starts
            at the start call (refused when the pre-flight feasibility check failed, or when not
            IDLE); stop freezes the reference where it is (the robot holds there).
Trigger     `trigger = timer`: one step every 1/rate_hz from the latest state; `trigger = state`:
            one step per received state (lockstep simulation, deterministic). Commands and
            diagnostics are stamped with the stamp of the state they were computed from.
Lifecycle   configure: parameters validated (errors name the parameter), model + trajectory
            loaded, feasibility checked; activate: streaming (IDLE output until started);
            deactivate: back to IDLE. `autostart` (default true) configures and activates at
            start-up, for runners without a lifecycle manager.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    ParameterType,
)
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import State, TransitionCallbackReturn
from std_srvs.srv import Trigger

from fpr_common import params
from fpr_common.lifecycle import ConfigureOrFail, refuse_invalid_transitions
from fpr_common.node_main import run_node
from fpr_common.qos import COMMAND_QOS, LOG_QOS, STATE_READER_QOS
from fpr_common.ros import publishers_of, take_queued
from fpr_common.stamp_window import stamp_s as _stamp_s
from fpr_common.stamp_window import time_msg
from fpr_controller import gains
from fpr_controller.config import ConfigurationError, ControllerConfig, make_gains
from fpr_controller.feasibility import FeasibilityReport, check_trajectory
from fpr_controller.laws import LAWS, make_controller
from fpr_controller.laws.baseline import make_baseline_config
from fpr_controller.supervisor import (
    STATE_DESCEND,
    STATE_HOLD,
    STATE_NAMES,
    Controller,
    ControllerOutput,
)
from fpr_model.description import load_description
from fpr_model.manoeuvre import robot_trajectory
from fpr_model.model import FprModel
from fpr_model.stamp_trace import StampTrace
from fpr_msgs.msg import ControllerDiagnostics, DroneCommand, Reference
from fpr_msgs.msg import State as StateMsg

NODE_NAME = "fpr_controller"
_F, _S, _B, _FA, _I = (
    ParameterType.PARAMETER_DOUBLE,
    ParameterType.PARAMETER_STRING,
    ParameterType.PARAMETER_BOOL,
    ParameterType.PARAMETER_DOUBLE_ARRAY,
    ParameterType.PARAMETER_INTEGER,
)

# name: (default, type, description, range or None)
PARAMETERS: dict[str, tuple[Any, int, str, tuple[float, float] | None]] = {
    "law": (
        "cascade",
        _S,
        "control law: 'cascade' (the paper's, eq. 27-34) or 'baseline' "
        "(per-drone position PID to f_i(q_d), no FPR model)",
        None,
    ),
    "robot": ("3dsr", _S, "robot description: name under config/robots or a path", None),
    "trajectory": (
        "default",
        _S,
        "trajectory: default (the robot's, config/trajectories/defaults.yaml), generic, "
        "generic_short (built from the description), a name under config/trajectories or a path",
        None,
    ),
    "rate_hz": (200.0, _F, "control rate with trigger=timer [Hz]", (1.0, 2000.0)),
    "trigger": ("timer", _S, "'timer' (rate_hz) or 'state' (one step per received state)", None),
    # per coordinate group (fpr_controller.gains): kp_position, kp_orientation, kp_joints, ...
    **{
        gains.parameter_name(p, g): (
            [gains.PAPER_DEFAULTS[p]],
            _FA,
            f"{p} {gains.UNITS[p]} of the {g} coordinates: 1 value, or "
            + ("one per joint coordinate" if g == "joints" else "3 (x, y, z)")
            + " (eq. 28; K_i < K_p K_d)",
            None,
        )
        for p in gains.PER_COORDINATE
        for g in gains.GROUPS
    },
    "joint_overrides": (
        "",
        _S,
        "per-joint values over the joints group, by coordinate name: "
        "'leg2_rev: kp=20 kd=6; leg3_rev: ki=12'",
        None,
    ),
    "baseline_kp": ([6.0], _FA, "baseline K_p per world axis [1/s^2], 1 or 3 values", None),
    "baseline_kd": ([4.5], _FA, "baseline K_d per world axis [1/s], 1 or 3 values", None),
    "baseline_ki": ([0.5], _FA, "baseline K_i per world axis [1/s^3], 1 or 3 values", None),
    "baseline_integral_limit": (
        [4.0],
        _FA,
        "baseline clamp of each drone position integral [m s], 1 or 3 values",
        None,
    ),
    "hold_after_s": (0.1, _F, "no fresh valid state for this long -> HOLD [s]", (0.005, 10.0)),
    "descend_after_s": (1.0, _F, "HOLD for this long -> controlled DESCEND [s]", (0.01, 60.0)),
    "descent_speed_m_s": (0.3, _F, "open-loop descent speed [m/s]", (0.05, 2.0)),
    "descent_accel_m_s2": (0.5, _F, "open-loop descent acceleration [m/s^2]", (0.05, 4.9)),
    "ground_z_m": (math.nan, _F, "platform z on the ground [m]; NaN: trajectory start", None),
    "max_cond": (1.0e4, _F, "cond(J) above this is treated as singular", (2.0, 1.0e12)),
    "cond_refresh_steps": (
        200,
        _I,
        "exact cond(J) (SVD) for diagnostics every this many steps; the singular-J guard "
        "itself runs every step",
        (1, 100000),
    ),
    "attitude_lead_s": (
        0.0,
        _F,
        "block 3 lead on each drone's force direction [s] (0: off); 1 / MC_ROLL_P undoes PX4's "
        "attitude lag; the cascade law's only (the baseline ignores it)",
        (0.0, 1.0),
    ),
    "attitude_lead_filter_s": (
        0.02,
        _F,
        "low-pass time constant of the force-direction rate the lead uses [s]",
        (0.0, 1.0),
    ),
    "disturbance_limit": (
        5.0,
        _F,
        "clamp of each compensated disturbance component [m/s^2 | rad/s^2]",
        (0.0, 100.0),
    ),
    "start_time_s": (
        0.0,
        _F,
        "earliest time on this node's clock (simulated time with use_sim_time) at which the "
        "trajectory clock starts [s]; a start_trajectory request before it holds the first "
        "sample until then; 0: at the request",
        (0.0, 1.0e12),
    ),
    "heading_offset_deg": (0.0, _F, "drone x vs leg direction [deg]; 0: X-quad", (-180.0, 180.0)),
    "idle_output": (
        "min_thrust",
        _S,
        "IDLE output: 'min_thrust', 'hover' (open loop) or 'hold' (closed loop, first sample)",
        None,
    ),
    "feasibility_margin_n": (0.0, _F, "thrust margin the check requires [N]", (0.0, 100.0)),
    "frame_id": ("world", _S, "frame_id of published headers", None),
    "autostart": (True, _B, "configure and activate at start-up", None),
    "trace_file": (
        "",
        _S,
        "write a wall-clock trace of the set-point publications (fpr_model.stamp_trace) to this "
        "JSON file at exit; empty = off",
        None,
    ),
}


class ControllerNode(ConfigureOrFail, LifecycleNode):
    """Lifecycle controller node; see the module docstring."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        refuse_invalid_transitions(self)  # a wrong-state request: an error, not a crash
        self.declare_checked_parameters(PARAMETERS)  # bad ones are refused at configure
        # publishers on /fpr/state, polled off the control path (a graph query is ~100 us)
        self._state_publishers: list[str] = []
        self._pub_timer = self.create_timer(
            1.0, self._poll_publishers, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.controller: Controller | None = None
        self.feasibility: FeasibilityReport | None = None
        self._entities: list[Any] = []
        self._state_sub: Any = None
        self._timer = None
        self._active = False
        self._last_diag_state = -1
        self._diag_count = 0
        self.last_error = ""
        trace_file = str(self.get_parameter("trace_file").value)
        self._trace = StampTrace(self.get_name(), trace_file) if trace_file else None

    def _poll_publishers(self) -> None:
        self._state_publishers = publishers_of(self, "/fpr/state")

    def _p(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ---------------------------------------------------------------------------- lifecycle
    def _configure(self) -> None:
        if self._param_errors:
            raise ValueError("; ".join(self._param_errors))
        trigger = str(self._p("trigger"))
        if trigger not in ("timer", "state"):
            raise ValueError(f"parameter trigger: {trigger!r} is not 'timer' or 'state'")
        law = str(self._p("law"))
        if law not in LAWS:
            raise ValueError(f"parameter law: {law!r} is not one of {', '.join(LAWS)}")
        try:
            model = FprModel(load_description(str(self._p("robot"))))
        except (ValueError, FileNotFoundError) as exc:
            raise ValueError(f"parameter robot: {exc}") from exc
        try:
            traj = robot_trajectory(str(self._p("trajectory")), model.description)
        except (ValueError, FileNotFoundError) as exc:
            raise ValueError(f"parameter trajectory: {exc}") from exc
        n_q = model.n_q
        try:
            per = gains.resolve(
                model.joint_names,
                {name: self._p(name) for name in gains.parameter_names()},
                str(self._p("joint_overrides")),
                model.description.controller_joint_overrides,
            )
            law_gains = make_gains(n_q, per["kp"], per["kd"], per["ki"])
        except (ConfigurationError, gains.GainError) as exc:
            raise ValueError(f"parameter {exc}") from exc
        cfg = self._controller_config(law_gains, per)
        try:
            options = {}
            if law == "baseline":
                options["baseline"] = make_baseline_config(
                    self._p("baseline_kp"),
                    self._p("baseline_kd"),
                    self._p("baseline_ki"),
                    self._p("baseline_integral_limit"),
                )
            self.controller = make_controller(law, model, traj, cfg, **options)
        except ConfigurationError as exc:
            raise ValueError(f"parameter {exc}") from exc
        self.model = model
        self.feasibility = check_trajectory(
            model, traj, dt_s=0.05, required_margin_n=float(self._p("feasibility_margin_n"))
        )
        log = self.get_logger()
        if self.feasibility.feasible:
            log.info(self.feasibility.message())
        else:
            log.error(self.feasibility.message())
        self._trigger = trigger
        self._frame = str(self._p("frame_id"))
        self._names = [d.name for d in model.description.drones]
        self._cmd_pubs = [
            self.create_lifecycle_publisher(DroneCommand, f"/fpr/drone{k + 1}/command", COMMAND_QOS)
            for k in range(model.n)
        ]
        # one message per drone, built once; a step fills its stamp, thrust, attitude and mode
        self._cmd_msgs = []
        for k, name in enumerate(self._names):
            c = DroneCommand()
            c.header.frame_id = self._frame
            c.drone_index = k
            c.drone_name = name
            self._cmd_msgs.append(c)
        self._ref_pub = self.create_lifecycle_publisher(Reference, "/fpr/reference", LOG_QOS)
        self._cdiag_pub = self.create_lifecycle_publisher(
            ControllerDiagnostics, "/fpr/controller/diagnostics", LOG_QOS
        )
        self._diag_pub = self.create_lifecycle_publisher(DiagnosticArray, "/diagnostics", LOG_QOS)
        self._entities = [*self._cmd_pubs, self._ref_pub, self._cdiag_pub, self._diag_pub]
        # a queue: a second publisher's state cannot displace the estimator's (_on_state)
        self._state_sub = self.create_subscription(
            StateMsg, "/fpr/state", self._on_state, STATE_READER_QOS
        )
        self._entities.append(self._state_sub)
        self._entities.append(self.create_service(Trigger, "~/start_trajectory", self._on_start))
        self._entities.append(self.create_service(Trigger, "~/stop_trajectory", self._on_stop))
        log.info(
            f"configured: law {law}, robot {model.description.name!r}, trajectory "
            f"{traj.name!r} ({traj.duration_s:.1f} s), trigger {trigger}, {model.n} drones"
        )

    def _controller_config(self, law_gains, per: dict) -> ControllerConfig:
        """The supervisor's and the laws' settings from the parameters (gains resolved)."""
        gz = float(self._p("ground_z_m"))
        return ControllerConfig(
            gains=law_gains,
            integral_limit=per["integral_limit"],
            hold_after_s=float(self._p("hold_after_s")),
            descend_after_s=float(self._p("descend_after_s")),
            descent_speed_m_s=float(self._p("descent_speed_m_s")),
            descent_accel_m_s2=float(self._p("descent_accel_m_s2")),
            ground_z_m=None if math.isnan(gz) else gz,
            max_cond=float(self._p("max_cond")),
            cond_refresh_steps=int(self._p("cond_refresh_steps")),
            heading_offset_rad=math.radians(float(self._p("heading_offset_deg"))),
            attitude_lead_s=float(self._p("attitude_lead_s")),
            attitude_lead_filter_s=float(self._p("attitude_lead_filter_s")),
            idle_output=str(self._p("idle_output")),
            disturbance_compensation=per["disturbance_compensation"],
            disturbance_limit=float(self._p("disturbance_limit")),
        )

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        try:
            self.controller.reset()
            if self._trigger == "timer":
                self._timer = self.create_timer(1.0 / float(self._p("rate_hz")), self._on_timer)
            self._active = True
        except Exception as exc:
            self.get_logger().error(f"activate failed: {exc!r}")
            return TransitionCallbackReturn.ERROR
        return super().on_activate(state)

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self._active = False
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        if self.controller is not None:
            self.controller.reset()
        return super().on_deactivate(state)

    def _teardown(self) -> None:
        self._active = False
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        for e in self._entities:
            try:  # lifecycle publishers, the subscription and the services
                if hasattr(e, "publish"):
                    self.destroy_lifecycle_publisher(e)
                elif hasattr(e, "srv_type"):
                    self.destroy_service(e)
                else:
                    self.destroy_subscription(e)
            except Exception:  # already gone at shutdown
                pass
        self._entities = []

    def close(self) -> None:
        """What the process does before destroying the node (its main, or fpr_container)."""
        self._teardown()
        if self._trace is not None:
            self._trace.write()

    # ---------------------------------------------------------------------------- callbacks
    def _on_state(self, msg: StateMsg) -> None:
        """Every state queued is judged on its stamp in order (cheap); one step on the newest
        whose stamp passes (a keep-last-1 reader's state, without a stranger's taking its
        place). Only that one is converted, an older one only when its content is refused."""
        if self.controller is None:
            return
        # one clock read for the callback: its states are judged, received and answered at it
        now = self._now()
        passed = []
        for m in (msg, *take_queued(self._state_sub)):
            if self.stamp_window.check(_stamp_s(m.header.stamp), now):
                # never cached, and no step: its commands would carry the bad stamp to the drones
                reason = self.stamp_window.last_rejection
                self.controller.note_rejection(f"state rejected: {reason}")
            else:
                passed.append(m)
        if not passed:
            return
        for m in reversed(passed):
            if self._take_state(m, now):
                break
        if self._active and self._trigger == "state":
            self._compute_and_publish(now, passed[-1].header.stamp)

    def _take_state(self, msg: StateMsg, now: float) -> bool:
        """Convert one state whose stamp passed, received at now [s, this node's clock], and
        cache it; False when its content is refused (said in the next step's diagnostics)."""
        m = self.model
        q = np.empty(m.nq_config)
        p, o = msg.platform.position, msg.platform.orientation
        q[0:7] = (p.x, p.y, p.z, o.x, o.y, o.z, o.w)
        v = np.empty(m.n_q)
        lv, av = msg.platform_velocity.linear, msg.platform_velocity.angular
        v[0:6] = (lv.x, lv.y, lv.z, av.x, av.y, av.z)
        if len(msg.joint_positions) != m.n_q - 6 or len(msg.joint_velocities) != m.n_q - 6:
            self.controller.note_rejection(
                f"state rejected: {len(msg.joint_positions)} joint positions / "
                f"{len(msg.joint_velocities)} velocities, robot has {m.n_q - 6} joints"
            )
            return False
        q[7:] = msg.joint_positions
        v[6:] = msg.joint_velocities
        refused = self.controller.set_state(
            now,
            q,
            v,
            stamp_s=_stamp_s(msg.header.stamp),
            stale=bool(msg.stale),
            disturbance=msg.disturbance_acceleration,
        )
        return refused is None

    def _on_timer(self) -> None:
        if self._active:
            self._compute_and_publish(self._now(), None)

    def _on_start(self, request: Trigger.Request, response: Trigger.Response):
        if not self._active or self.controller is None:
            response.success, response.message = False, "controller is not active"
        elif self.feasibility is not None and not self.feasibility.feasible:
            response.success = False
            response.message = "refused: " + self.feasibility.message()
        else:
            at = float(self._p("start_time_s"))
            response.success, response.message = self.controller.start(
                self._now(), at_s=at if at > 0.0 else None
            )
        # one call site per severity: rclpy refuses a second severity from the same line
        if response.success:
            self.get_logger().info(f"start_trajectory: {response.message}")
        else:
            self.get_logger().warning(f"start_trajectory: {response.message}")
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response):
        if self.controller is None:
            response.success, response.message = False, "controller is not configured"
        else:
            response.success, response.message = self.controller.stop(self._now())
        self.get_logger().info(f"stop_trajectory: {response.message}")
        return response

    # ---------------------------------------------------------------------------- publishing
    def _compute_and_publish(self, now: float, stamp: Time | None) -> None:
        out = self.controller.step(now)
        if stamp is None:
            stamp = time_msg(out.stamp_s if math.isfinite(out.stamp_s) else now)
        # the commands first: everything else this step publishes is for logs
        mode = out.mode
        for pub, c, t, h in zip(
            self._cmd_pubs,
            self._cmd_msgs,
            out.thrust_n.tolist(),
            out.attitude_xyzw.tolist(),
            strict=True,
        ):
            c.header.stamp = stamp
            c.thrust_n = t
            a = c.attitude
            a.x, a.y, a.z, a.w = h
            c.mode = mode
            pub.publish(c)  # copied out at the call: the message is refilled next step
        if self._trace is not None:
            self._trace.record(_stamp_s(stamp))
        self._ref_pub.publish(self._reference_msg(out, stamp))
        d = ControllerDiagnostics()
        d.header.stamp = stamp
        d.header.frame_id = self._frame
        d.state = out.state
        d.trajectory_time_s = float(out.trajectory_time_s)
        d.error = out.error.tolist()
        d.velocity_error = out.velocity_error.tolist()
        d.integral = out.integral.tolist()
        d.alpha_f = out.alpha_f.tolist()
        d.thrust_n = out.thrust_n.tolist()
        d.thrust_saturated = [bool(x) for x in out.saturated] or [False] * len(out.thrust_n)
        d.cond_j = float(out.cond_j)
        d.compute_time_us = float(out.compute_time_us)
        d.message = out.message
        self._cdiag_pub.publish(d)
        self._diag_count += 1
        if out.state != self._last_diag_state or out.message or self._diag_count % 100 == 0:
            self._diag_pub.publish(self._diagnostic_array(out, stamp))
            self._last_diag_state = out.state

    def _reference_msg(self, out: ControllerOutput, stamp: Time) -> Reference:
        r = Reference()
        r.header.stamp = stamp
        r.header.frame_id = self._frame
        r.trajectory_time_s = float(out.trajectory_time_s)
        s = out.reference
        p, o = r.platform.position, r.platform.orientation
        p.x, p.y, p.z = (float(x) for x in s.q[0:3])
        o.x, o.y, o.z, o.w = (float(x) for x in s.q[3:7])
        r.joint_positions = s.q[7:].tolist()
        lv, av = r.platform_velocity.linear, r.platform_velocity.angular
        lv.x, lv.y, lv.z = (float(x) for x in s.v[0:3])
        av.x, av.y, av.z = (float(x) for x in s.v[3:6])
        r.joint_velocities = s.v[6:].tolist()
        la, aa = r.platform_acceleration.linear, r.platform_acceleration.angular
        la.x, la.y, la.z = (float(x) for x in s.dv[0:3])
        aa.x, aa.y, aa.z = (float(x) for x in s.dv[3:6])
        r.joint_accelerations = s.dv[6:].tolist()
        return r

    def _diagnostic_array(self, out: ControllerOutput, stamp: Time) -> DiagnosticArray:
        st = DiagnosticStatus()
        st.name = f"{self.get_name()}: {self.controller.law.name} controller"
        st.hardware_id = self.model.description.name
        if out.state == STATE_DESCEND:
            st.level = DiagnosticStatus.ERROR
        elif out.state == STATE_HOLD or out.saturated.any() or "rejected" in out.message:
            st.level = DiagnosticStatus.WARN
        else:
            st.level = DiagnosticStatus.OK
        st.message = f"{STATE_NAMES[out.state]}" + (f": {out.message}" if out.message else "")
        st.values = [
            KeyValue(key="law", value=self.controller.law.name),
            KeyValue(key="state", value=STATE_NAMES[out.state]),
            KeyValue(key="trajectory_time_s", value=f"{out.trajectory_time_s:.3f}"),
            KeyValue(key="thrust_n", value=" ".join(f"{t:.2f}" for t in out.thrust_n)),
            KeyValue(key="cond_j", value=f"{out.cond_j:.3g}"),
            KeyValue(key="compute_time_us", value=f"{out.compute_time_us:.1f}"),
        ]
        if self.feasibility is not None:
            st.values.append(KeyValue(key="feasibility", value=self.feasibility.message()))
        st.values.extend(
            KeyValue(key=k, value=v) for k, v in self.stamp_window.diagnostics().items()
        )
        # a second publisher on /fpr/state (a stranger, a second graph) is reported
        pubs = self._state_publishers
        st.values.append(KeyValue(key="state_publishers", value=", ".join(pubs)))
        if len(pubs) > 1:
            st.level = max(st.level, DiagnosticStatus.WARN)
            st.message = f"{len(pubs)} publishers on /fpr/state; " + st.message
        a = DiagnosticArray()
        # /diagnostics has one time base, the wall clock (the state's stamp is in the values)
        a.header.stamp = Clock(clock_type=ClockType.SYSTEM_TIME).now().to_msg()
        st.values.append(KeyValue(key="state_stamp_s", value=f"{_stamp_s(stamp):.6f}"))
        a.status = [st]
        return a


def create_node(**node_kwargs: Any) -> ControllerNode:
    """For fpr_container (fpr_bringup.container): the node, built with its own arguments."""
    return ControllerNode(**node_kwargs)


def main(args: list[str] | None = None) -> int:
    """Entry point: `ros2 run fpr_controller fpr_controller --ros-args --params-file ...`."""
    return run_node("fpr_controller", ControllerNode, args, __doc__, params.from_table(PARAMETERS))


if __name__ == "__main__":
    sys.exit(main())
