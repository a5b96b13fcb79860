"""fpr_sim node: the simulator in the ROS graph (thin: parameters, messages, the stepping loop).

Publishes /clock, MOCAP-like /mocap/<body>/pose (PoseStamped per rigid body) or /mocap/frame (one
fpr_msgs/MocapFrame per frame, parameter mocap_output), ground truth
/fpr/ground_truth/state (fpr_msgs/State, v_q with world-frame angular velocity),
/fpr/ground_truth/drone<k>/pose (CoM pose) and /fpr/ground_truth/drone<k>/wrench (actual thrust
and body moments, drone FLU frame). Takes drone commands from /fpr/drone<k>/command
(command_source = direct) or serves one emulated PX4 per drone on UDP port mavlink_base_port + k
(command_source = mavlink). Clock modes and the stand are described in docs/sim.md.
"""

from __future__ import annotations

import math
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

from fpr_common import params
from fpr_common.node_main import answer_help, purpose_of, stop_on_signals
from fpr_common.qos import (
    CLOCK_QOS,
    COMMAND_READER_QOS,
    PX4_HOLDS_READER_QOS,
    SENSOR_QOS,
    TRUTH_QOS,
)
from fpr_common.ros import refuse_unknown_parameters
from fpr_common.stamp_window import stamp_s as _stamp_s
from fpr_common.stamp_window import time_msg
from fpr_model import quaternion as quat
from fpr_model.description import load_description
from fpr_model.stamp_trace import StampTrace
from fpr_msgs.msg import DroneCommand, MocapFrame, State
from fpr_sim import messages
from fpr_sim.autopilot import ConfigError
from fpr_sim.autopilots.px4_sitl import Px4SitlError, start_on_stand
from fpr_sim.core import SimulationError, Simulator, along_leg_attitudes, sim_config_from_parameters
from fpr_sim.latency import LatencyLog
from fpr_sim.lockstep import (
    LockstepGate,
    Pacing,
    lockstep_action,
    lockstep_pacing,
    lockstep_waits,
    pacing_message,
)
from fpr_sim.realism import FaultSchedule, MocapSample, load_realism
from fpr_sim.sim_params import (
    FAULT_ARRAYS,
    INITIAL_CONFIGURATION_HELP,
    PARAMS,
    autopilot_parameters,
    check_choices,
)
from fpr_sim.stepping import spin


def _fr(lo: float, hi: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]


class SimNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("fpr_sim", **kwargs)
        self._declare()
        try:
            refuse_unknown_parameters(self)  # a misspelt parameter would run on its default
            self._configure()
        except (ConfigError, ValueError, FileNotFoundError) as exc:
            self.get_logger().fatal(f"configuration rejected: {exc}")
            raise

    # ------------------------------------------------------------------------- parameters
    def _declare(self) -> None:
        params.declare(self, params.from_table(PARAMS))
        self.declare_parameter(
            "initial_configuration",
            Parameter.Type.DOUBLE_ARRAY,
            ParameterDescriptor(description=INITIAL_CONFIGURATION_HELP),
        )
        for name, desc in FAULT_ARRAYS.items():
            self.declare_parameter(
                name, Parameter.Type.DOUBLE_ARRAY, ParameterDescriptor(description=desc)
            )
        for name, val, desc, ranged in autopilot_parameters():
            descriptor = ParameterDescriptor(description=desc)
            if ranged:
                descriptor.floating_point_range = _fr(0.0, 1e4)
            self.declare_parameter(name, val, descriptor)

    def _p(self, name: str):
        return self.get_parameter(name).value

    def _array(self, name: str) -> list[float]:
        try:
            v = self._p(name)
        except ParameterUninitializedException:
            return []
        return [] if v is None else [float(x) for x in v]

    def _log_faults(self) -> None:
        """One log line when each scripted fault starts and ends (the test reads them)."""
        t = self.sim.flight_time_s
        now = {"mocap dropout": self.faults.mocap_dropped(t)}
        for k in range(self.sim.n):
            now[f"drone{k + 1} MAVLink blackout"] = self.faults.link_blacked_out(k, t)
        for what, on in now.items():
            if on != self._fault_state.get(what, False):
                self.get_logger().warning(
                    f"fault injection: {what} {'starts' if on else 'ends'} at flight time "
                    f"{t:.3f} s (sim time {self.sim.time_s:.3f} s)"
                )
            self._fault_state[what] = on

    def _configure(self) -> None:
        params = {k: self._p(k) for k in PARAMS}
        params["autopilot"] = {
            n: p.value for n, p in self.get_parameters_by_prefix("autopilot").items()
        }
        check_choices(params)
        self.cfg = sim_config_from_parameters(params)
        self.desc = load_description(params["robot"])
        profile = load_realism(params["realism_profile"], params["realism_file"])
        self.faults = FaultSchedule.from_flat(
            self._array("mocap_dropout_windows"),
            self._array("mavlink_blackout"),
            self._array("thrust_limit_n"),
            n_drones=self.desc.n_drones,
        )
        self.sim = Simulator(
            self.desc, self.cfg, profile, seed=int(params["seed"]), faults=self.faults
        )
        if self.faults != FaultSchedule():
            self.get_logger().warning(f"FAULT INJECTION active: {self.faults}")
        self.px4_sitl = params["autopilot_backend"] == "px4_sitl"
        self._fault_state: dict[str, bool] = {}
        self._release_logged = False
        self._reset_to_initial_state(params)
        if self.px4_sitl:  # after the last reset: PX4's clock is the simulator's from here on
            self.px4_backend = start_on_stand(self.sim, params, profile, self.get_logger().info)
        self._take_settings(params)
        self._create_publishers()
        self._create_command_inputs(params)
        self._init_loop_state(params)
        self.get_logger().info(
            f"fpr_sim: {self.desc.name}, {self.sim.n} drones, profile {profile.name}, seed "
            f"{params['seed']}, {params['clock_mode']}, "
            + (
                f"PX4 SITL instances {[p.instance for p in self.px4_backend.procs]}"
                if self.px4_sitl
                else f"commands via {params['command_source']}"
            )
            + (f" (UDP {[e.port for e in self.endpoints]})" if self.endpoints else "")
        )
        self._publish_outputs(force_truth=True)

    def _reset_to_initial_state(self, params: dict) -> None:
        """Parameters initial_configuration and initial_drone_yaw."""
        try:
            q0 = [float(x) for x in self._p("initial_configuration")]
        except ParameterUninitializedException:
            q0 = []
        if q0:
            if len(q0) != self.sim.fpr.nq_config:
                raise ConfigError(
                    f"parameter initial_configuration: {len(q0)} values, expected "
                    f"{self.sim.fpr.nq_config} (q = [xi_p, h_p xyzw, joints]) or []"
                )
            self.sim.reset(np.array(q0))
        if params["initial_drone_yaw"] == "along_leg":
            q_start = np.array(q0) if q0 else self.sim.fpr.nominal_configuration()
            self.sim.reset(q_start, drone_attitudes_xyzw=along_leg_attitudes(self.sim.fpr, q_start))

    def _take_settings(self, params: dict) -> None:
        """The clock mode, lockstep and MOCAP output settings (checked by check_choices)."""
        self.lockstep = params["clock_mode"] == "lockstep"
        self.direct = params["command_source"] == "direct" and not self.px4_sitl
        self.max_wait_s = float(params["lockstep_max_wait_s"])
        self.gate_on_mocap = params["lockstep_gate"] == "mocap"
        self.command_delay = int(params["lockstep_command_delay_periods"])
        # the MOCAP delivery times the lockstep waits on, newest last (delay + 1 of them)
        self._await_history: list[float | None] = [None] * (self.command_delay + 1)
        self.dropped_as_nan = bool(params["mocap_dropped_as_nan"])
        self.mocap_as_frame = params["mocap_output"] == "frame"
        self.before_first_commands = params["before_first_commands"]
        self._last_hold_pub = -math.inf
        self._reject_logged: dict[int, float] = {}
        self._future_logged: dict[int, float] = {}
        self.warn_wait_s = float(params["lockstep_wait_warn_s"])
        self.truth_period_s = 1.0 / float(params["ground_truth_rate_hz"])
        self.stamp_window_s = float(params["stamp_window_s"])
        self.gate = LockstepGate(self.sim.n, self.stamp_window_s if self.lockstep else math.inf)

    def _create_publishers(self) -> None:
        n = self.sim.n
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.mocap_pubs = (
            {}
            if self.mocap_as_frame
            else {
                b: self.create_publisher(PoseStamped, f"/mocap/{b}/pose", SENSOR_QOS)
                for b in self.sim.mocap_body_names
            }
        )
        self.frame_pub = (
            self.create_publisher(MocapFrame, "/mocap/frame", SENSOR_QOS)
            if self.mocap_as_frame
            else None
        )
        self.state_pub = self.create_publisher(State, "/fpr/ground_truth/state", TRUTH_QOS)
        self.drone_pose_pubs = [
            self.create_publisher(PoseStamped, f"/fpr/ground_truth/drone{k + 1}/pose", TRUTH_QOS)
            for k in range(n)
        ]
        self.drone_wrench_pubs = [
            self.create_publisher(
                WrenchStamped, f"/fpr/ground_truth/drone{k + 1}/wrench", TRUTH_QOS
            )
            for k in range(n)
        ]

    def _create_command_inputs(self, params: dict) -> None:
        """DroneCommand subscriptions (direct; px4_sitl: their stamps only) or one emulated
        MAVLink endpoint per drone."""
        n = self.sim.n
        #: direct: the DroneCommands queued per drone since the last step, oldest first
        self.pending: list[list[DroneCommand]] = [[] for _ in range(n)]
        self.endpoints = []
        #: px4_sitl: the DroneCommand (or px4_holds) stamps per drone since the last step [s]
        #: (the lockstep's answers)
        self._command_stamps: list[list[float]] = [[] for _ in range(n)]
        # readers of READER_DEPTH, each message judged: a second publisher's cannot take the
        # place of the graph's own before the step reads it (docs/operations.md, "Senders")
        if self.px4_sitl and params["px4_setpoint_barrier"]:
            # each relay reports the command stamp PX4 has taken (px4_barrier): the next HIL
            # step goes out only once every PX4 holds its set-point
            for k in range(n):
                self.create_subscription(
                    Header,
                    f"/fpr/drone{k + 1}/px4_holds",
                    lambda msg, k=k: self._command_stamps[k].append(_stamp_s(msg.stamp)),
                    PX4_HOLDS_READER_QOS,
                )
        elif self.px4_sitl:
            # the controller's commands go to the relays, the relays' set-points to PX4: the
            # lockstep only reads their stamps (the relay forwards within a fraction of a ms)
            for k in range(n):
                self.create_subscription(
                    DroneCommand,
                    f"/fpr/drone{k + 1}/command",
                    lambda msg, k=k: self._command_stamps[k].append(_stamp_s(msg.header.stamp)),
                    COMMAND_READER_QOS,
                )
        elif self.direct:
            for k in range(n):
                self.create_subscription(
                    DroneCommand,
                    f"/fpr/drone{k + 1}/command",
                    lambda msg, k=k: self.pending[k].append(msg),
                    COMMAND_READER_QOS,
                )
        else:
            from fpr_mavlink_bridge.relay_config import read_signing_key
            from fpr_sim.mavlink_endpoint import MavlinkEndpoint

            keyfile = params["mavlink_signing_key_file"]
            for k in range(n):
                # "{k}" in the path: drone k's own key (the flight graph's default); the relay's
                # reader: one key file format for both ends
                path = keyfile.replace("{k}", str(k + 1))
                key = read_signing_key(path, "mavlink_signing_key_file") if keyfile else None
                self.endpoints.append(
                    MavlinkEndpoint(
                        self.sim,
                        k,
                        bind_address=params["mavlink_bind_address"],
                        port=int(params["mavlink_base_port"]) + k,
                        signing_key=key,
                        telemetry_rate_hz=float(params["telemetry_rate_hz"]),
                        heartbeat_rate_hz=float(params["heartbeat_rate_hz"]),
                        hold_setpoints=self.command_delay > 0,
                    )
                )
                if self.lockstep:
                    self.endpoints[-1].stamp_window_s = self.stamp_window_s

    def _init_loop_state(self, params: dict) -> None:
        n = self.sim.n
        self.rejected = 0
        self.failed: str | None = None
        # end-to-end latency: wall time each MOCAP frame went out and per drone the latencies of
        # the set-points answering them
        self.latency_file = str(params["latency_file"])
        trace_file = str(params["trace_file"])
        self._trace = StampTrace(self.get_name(), trace_file) if trace_file else None
        self.latency = LatencyLog(n)
        self._next_truth_s = 0.0
        self._wall0 = time.monotonic()
        self._sim0 = self.sim.time_s  # 0, or after PX4 SITL booted on the stand
        self._wait_since: float | None = None
        # pipelined lockstep: the period last stepped is not published yet (_step(hold=True))
        self._held = False
        # per drone: its autopilot has been armed in OFFBOARD (lockstep waits for it only while
        # it still is); _paced: no autopilot takes set-points, time follows the wall clock
        self._flown = [False] * n
        self._paced = False
        # per drone: its set-points stopped (the lockstep gave up on it, lockstep_max_wait_s)
        # and no new one has come since: not waited for (its relay stopped streaming, or died)
        self._silent = [False] * n
        self._last_setpoint_s = [-math.inf] * n

    # -------------------------------------------------------------------------- inputs
    def _apply_inputs(self) -> None:
        for k, stamps in enumerate(self._command_stamps):
            for stamp_s in stamps:
                if self.gate.on_command(k, stamp_s, self.sim.time_s):
                    if stamp_s > self._last_setpoint_s[k]:
                        self._last_setpoint_s[k] = stamp_s
                        self._silent[k] = False  # it streams again: the lockstep waits for it
                else:
                    self._warn_future(k, stamp_s)
            stamps.clear()
        for k, queued in enumerate(self.pending):
            if queued:
                self._apply_command(k, queued)
                queued.clear()
        for k, ep in enumerate(self.endpoints):
            n_future = ep.future_stamp_count
            ep.poll()
            if ep.future_stamp_count > n_future:
                self._warn_future(k, math.nan)
            if math.isfinite(ep.last_setpoint_stamp_s):
                if ep.last_setpoint_stamp_s > self._last_setpoint_s[k]:
                    self._last_setpoint_s[k] = ep.last_setpoint_stamp_s
                    self._silent[k] = False  # it streams again: the lockstep waits for it
                self.gate.on_command(k, ep.last_setpoint_stamp_s, self.sim.time_s)
                self.latency.setpoint(k, ep.last_setpoint_stamp_s, time.monotonic())

    def _apply_command(self, k: int, queued: list[DroneCommand]) -> None:
        """direct: drone k's queued commands (oldest first) judged as a keep-last-1 reader
        would use them without a stranger's taking their place: from the future (lockstep)
        refused, then the newest by stamp acts, an older one only when the newer's content is
        refused (non-finite, not a unit quaternion); each refusal counted and said."""
        candidates = []
        for msg in queued:
            stamp_s = _stamp_s(msg.header.stamp)
            if self.lockstep and stamp_s > self.sim.time_s + self.stamp_window_s:
                self.rejected += 1  # counted in gate.future_rejected too; never applied
                self.gate.on_command(k, stamp_s, self.sim.time_s)
                self._warn_future(k, stamp_s)
            else:
                candidates.append((stamp_s, msg))
        # stable: of equal stamps the later received acts, as keep-last-1
        for stamp_s, msg in sorted(reversed(candidates), key=lambda c: c[0], reverse=True):
            a = msg.attitude
            if self.sim.set_command(k, msg.thrust_n, (a.x, a.y, a.z, a.w)):
                self.gate.on_command(k, stamp_s, self.sim.time_s)
                return
            self.rejected += 1
            # throttled per drone (rclpy throttles per call site: it would hide drone 2's
            # rejection behind drone 1's)
            now_w = time.monotonic()
            if now_w - self._reject_logged.get(k, -math.inf) >= 1.0:
                self._reject_logged[k] = now_w
                self.get_logger().warning(
                    f"drone{k + 1}: command rejected (thrust {msg.thrust_n}, attitude "
                    f"{(a.x, a.y, a.z, a.w)}): non-finite or not a unit quaternion"
                )

    def _warn_future(self, k: int, stamp_s: float) -> None:
        now_w = time.monotonic()
        if now_w - self._future_logged.get(k, -math.inf) >= 1.0:
            self._future_logged[k] = now_w
            ep = self.endpoints[k] if self.endpoints else None
            self.get_logger().warning(
                f"drone{k + 1}: command stamped beyond simulated time {self.sim.time_s:.3f} s + "
                f"stamp_window_s {self.stamp_window_s} s dropped"
                + (f" (stamp {stamp_s:.3f} s)" if math.isfinite(stamp_s) else "")
                + (f"; {ep.future_stamp_count} so far" if ep is not None else "")
            )

    # ---------------------------------------------------------------------------- outputs
    def _publish_outputs(self, force_truth: bool = False) -> None:
        t = self.sim.time_s
        stamp = time_msg(t)
        self.clock_pub.publish(Clock(clock=stamp))
        # The simulator's own outputs before the frame: the nodes woken by /clock handle it while
        # the truth and telemetry go out, and none of this competes with the frame's path (it
        # would not exist on the real system; docs/operations.md, "Where the latency goes")
        for ep in self.endpoints:
            ep.send_due()
        if force_truth or t + 1e-9 >= self._next_truth_s:
            self._next_truth_s = (
                math.floor(t / self.truth_period_s + 1e-9) + 1
            ) * self.truth_period_s
            self._publish_truth(stamp)
        newest = None
        samples = self.sim.pop_mocap(self.dropped_as_nan)
        self._publish_samples(samples)
        for s in samples:
            newest = s.stamp_s if newest is None else max(newest, s.stamp_s)
        # The answer to a frame is stamped when it was delivered (now, t): the estimator's state
        # is predicted to its clock's time of arrival, the controller and relay keep that stamp.
        # Waiting for >= the frame's exposure stamp instead (t minus the MOCAP latency) let the
        # previous frame's answer through, so which answer a period used depended on CPU load.
        self._await_history = [*self._await_history[1:], None if newest is None else t]
        if newest is not None and self.endpoints:
            self.latency.frame_published(t, time.monotonic())

    def _publish_mocap(self, body, stamp_s, p, q) -> None:
        self.mocap_pubs[body].publish(messages.mocap_pose_msg(stamp_s, p, q))

    @property
    def _mocap_await_s(self) -> float | None:
        """Delivery time of the MOCAP frame published at the current period start (None: none)."""
        return self._await_history[-1]

    def _publish_samples(self, samples: list[MocapSample]) -> None:
        if self.frame_pub is not None:
            self._publish_frames(samples)
        else:
            for s in samples:
                self._publish_mocap(s.body, s.stamp_s, s.position_m, s.quat_xyzw)

    def _publish_frames(self, samples: list[MocapSample]) -> None:
        """One MocapFrame per exposure time among `samples` (oldest first, as delivered)."""
        for stamp_s, frame in messages.mocap_frames(samples):
            self.frame_pub.publish(frame)
            if self._trace is not None:
                self._trace.record(stamp_s)

    def _publish_truth(self, stamp: Time) -> None:
        self.state_pub.publish(
            messages.state_msg(self.sim.configuration(), self.sim.velocity(), stamp)
        )
        # the drones' poses and wrenches only when someone listens: nothing in a flight does,
        # and each publish costs the lockstep loop ~50-100 us (6 every truth period)
        if not any(
            pub.get_subscription_count() for pub in (*self.drone_pose_pubs, *self.drone_wrench_pubs)
        ):
            return
        for k, d in enumerate(self.sim.drone_states()):
            self.drone_pose_pubs[k].publish(messages.drone_pose_msg(d, stamp))
            name = self.desc.drones[k].name
            self.drone_wrench_pubs[k].publish(messages.drone_wrench_msg(d, name, stamp))

    # ------------------------------------------------------------------------------ loop
    def _step(self, hold: bool = False) -> None:
        """One control period. hold: keep the new period's outputs (its /clock, MOCAP frame,
        telemetry) back until _publish_held() (the pipelined lockstep)."""
        self._publish_held()  # never two periods stepped and unpublished
        if self.command_delay:
            # the set-points answering frames up to `delay` periods ago take effect now (stamps
            # are whole milliseconds: half a millisecond of slack)
            up_to = self.sim.time_s - self.command_delay * self.cfg.control_period_s + 5e-4
            for ep in self.endpoints:
                ep.release(up_to)
        try:
            self.sim.step_control_period()
        except (SimulationError, Px4SitlError) as exc:
            self.failed = str(exc)
            self.get_logger().fatal(f"simulation failed: {exc}")
            raise
        if self._fault_state or self.faults != FaultSchedule():
            self._log_faults()
        if self.sim.release_time_s is not None and not self._release_logged:
            self._release_logged = True
            self.get_logger().info(
                f"the stand let go at t = {self.sim.release_time_s:.3f} s (every drone armed)"
            )
        if hold:
            self._held = True
        else:
            self._publish_outputs()

    def _publish_held(self) -> None:
        if self._held:
            self._held = False
            self._publish_outputs()

    def tick(self) -> bool:
        """Advance as far as the clock mode allows right now; True when a period was stepped."""
        if self.failed:
            return False
        self._apply_inputs()
        now = time.monotonic()
        if not self.lockstep:
            return self._realtime_steps(now)
        if not self.gate.engaged:
            return self._before_first_commands(now)
        return self._lockstep_tick(now)

    def _before_first_commands(self, now: float) -> bool:
        """Lockstep before every drone's first command (parameter before_first_commands)."""
        if self.before_first_commands == "realtime":
            # time runs at the wall clock's pace while the robot sits on its stand, disarmed:
            # /clock, MOCAP and the autopilots' heartbeats keep coming, so a graph whose nodes
            # run on simulated time can start; lockstep engages with every drone's first command
            self._realtime_steps(now)
            return False
        # hold t = 0 and keep /clock and the MOCAP poses of t = 0 coming (late subscribers), so
        # that a run is reproducible from t = 0
        if now - self._last_hold_pub > 0.1:
            self._last_hold_pub = now
            self.clock_pub.publish(Clock(clock=time_msg(self.sim.time_s)))
            self._republish_current_poses()
            for ep in self.endpoints:
                ep.send_due()
        return False

    def _lockstep_tick(self, now: float) -> bool:
        """The engaged lockstep: step once the drones waited for have answered (lockstep_action),
        paced by the wall clock when none is left to wait for or one went silent."""
        t_k = self.sim.time_s
        pacing = self._update_pacing(t_k, now)
        if pacing.none_left:
            self._wait_since = None
            return self._realtime_steps(now)
        if pacing.paced:
            if now < self._wall0 + (t_k - self._sim0):
                return False
        else:
            self._wall0, self._sim0 = now, self.sim.time_s
        # Pipelined, the period already stepped goes out (its /clock with it) only once the
        # answer to the frame published last is in (lockstep_action): publishing at once let
        # the estimator stamp that answer with the next period's clock, and the gate took it
        # for the next frame's answer too: the sim ran ahead of the graph by 1 to 13 periods.
        held_wait, next_wait = lockstep_waits(
            self.gate_on_mocap, self._await_history, t_k, self._delay_s
        )
        act = lockstep_action(self.gate, self._held, held_wait, next_wait)
        if act.publish_held:
            self._wait_since = None
            self._publish_held()
        if act.step:
            self._wait_since = None
            self._step(hold=self.command_delay > 0)
            return True
        return self._wait_or_give_up(t_k, act.waiting_for_s, now)

    def _update_pacing(self, t_k: float, now: float) -> Pacing:
        """Which autopilots take set-points now (each emulated endpoint's or every PX4 SITL; none
        with commands on topics: every drone is waited for); the released ones are not waited
        for; a change of pacing restarts the wall-clock reference and is logged."""
        m = self.sim.n if self.px4_sitl else len(self.endpoints)
        flying = [self.sim.backend.flying(k) for k in range(m)]
        for k in range(m):
            self._flown[k] = self._flown[k] or flying[k]
        pacing = lockstep_pacing(
            [ep.blacked_out for ep in self.endpoints], self._flown, flying, self._silent
        )
        for k, r in enumerate(pacing.released):
            if r:  # the gate does not wait for that drone
                self.gate.on_command(k, max(t_k, self._mocap_await_s or t_k))
        if pacing.paced != self._paced:
            self._paced = pacing.paced
            if pacing.paced:
                self._wall0, self._sim0 = now, t_k
            self.get_logger().info(pacing_message(t_k, pacing, self._silent))
        return pacing

    @property
    def _delay_s(self) -> float:
        return self.command_delay * self.cfg.control_period_s

    def _wait_or_give_up(self, t_k: float, t_wait: float, now: float) -> bool:
        """Lockstep without every answer stamped >= t_wait: warn after lockstep_wait_warn_s; after
        lockstep_max_wait_s (> 0) step on (True) without the missing drones until they send."""
        if self._wait_since is None:
            self._wait_since = now
        waited = now - self._wait_since
        if waited > self.warn_wait_s:
            self.get_logger().warning(
                f"lockstep: t = {t_k:.3f} s, waiting for commands stamped >= {t_wait:.3f} s "
                "from "
                f"drone(s) {[k + 1 for k in self.gate.missing(t_wait)]} ({waited:.1f} s)",
                throttle_duration_sec=self.warn_wait_s,
            )
        if self.max_wait_s > 0 and waited > self.max_wait_s:
            missing = self.gate.missing(t_wait)
            self.get_logger().error(
                f"lockstep: gave up waiting after {waited:.2f} s at t = {t_k:.3f} s "
                f"(lockstep_max_wait_s) for drone(s) {[k + 1 for k in missing]}: stepping "
                "with the last commands, not waiting for them until they send again",
                throttle_duration_sec=1.0,
            )
            for k in missing:
                self._silent[k] = True
            self._wait_since = None
            self._step(hold=self.command_delay > 0)
            return True
        return False

    #: longest sleep of the stepping loop when nothing is due [s] (services, parameter calls)
    IDLE_WAIT_S = 0.002

    def idle_wait_s(self) -> float:
        """How long the stepping loop may sleep [s]: until the next real-time period is due, at
        most IDLE_WAIT_S (in lockstep an arriving command wakes it earlier)."""
        if self.lockstep and (self.gate.engaged or self.before_first_commands != "realtime"):
            return self.IDLE_WAIT_S
        due = self._wall0 + (self.sim.time_s + self.cfg.control_period_s - self._sim0)
        return min(self.IDLE_WAIT_S, max(0.0, due - time.monotonic()))

    def _realtime_steps(self, now: float) -> bool:
        """Simulated time follows the wall clock (catching up at most 10 periods at once)."""
        target = self._sim0 + (now - self._wall0)
        stepped = 0
        while self.sim.time_s + self.cfg.control_period_s <= target + 1e-9 and stepped < 10:
            self._apply_inputs()
            self._step()
            stepped += 1
        if stepped == 10:
            if self.lockstep:
                # before the first commands of a lockstep run (the graph still starting up, its
                # interpreters taking the CPU): simulated time only slows, nothing is late
                self.get_logger().info(
                    "before lockstep: simulated time runs slower than the wall clock",
                    throttle_duration_sec=5.0,
                )
            else:
                self.get_logger().warning(
                    "realtime: the simulation cannot keep up with the wall clock",
                    throttle_duration_sec=5.0,
                )
            self._wall0 = now
            self._sim0 = self.sim.time_s
        return stepped > 0

    def _republish_current_poses(self) -> None:
        d = self.sim.data
        t = self.sim.time_s
        self._publish_samples(
            [
                MocapSample(t, name, d.xpos[b], quat.wxyz_to_xyzw(d.xquat[b]))
                for name, b in self.sim.layout.mocap_bodies.items()
            ]
        )

    def latency_summary(self) -> dict:
        """Per drone: count, median and p99 [ms] of the end-to-end latencies, and the samples."""
        return self.latency.summary()

    def destroy_node(self) -> None:
        if self._trace is not None:
            self._trace.write()
        if self.latency_file and self.endpoints:
            for line in self.latency.write(self.latency_file):
                self.get_logger().info(line)
        for name, seconds in self.sim.realism_activity().items():
            # whether the profile's geometry-dependent effects ever acted in this run
            names = (dr.name for dr in self.sim.desc.drones)
            per_drone = ", ".join(f"{n} {v:.2f} s" for n, v in zip(names, seconds, strict=True))
            self.get_logger().info(f"realism {self.sim.profile.name}: {name} acted on {per_drone}")
        if self.px4_sitl:
            self.get_logger().info(f"PX4 SITL: {self.px4_backend.status()}; stopping PX4")
            self.px4_backend.close()
        for ep in self.endpoints:
            report = ep.garbage_report()
            if report:
                self.get_logger().warning(report)
            ep.close()
        super().destroy_node()


def main(args=None) -> None:
    from rclpy.signals import SignalHandlerOptions

    if answer_help(args, "sim_node", purpose_of(__doc__), params.from_table(PARAMS)):
        return
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()
    node = None
    try:
        node = SimNode()
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor()  # spin_once(0) ~4x cheaper than the SingleThreadedExecutor's
        ex.add_node(node)
        spin(node, ex, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # SIGINT/SIGTERM: a clean stop (rclpy turns the signal into either)
    except SimulationError:
        raise SystemExit(1) from None
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
