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
import os
import time
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseStamped, WrenchStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from fpr_common import params
from fpr_common.node_main import answer_help, purpose_of, stop_on_signals
from fpr_common.qos import CLOCK_QOS, COMMAND_QOS, SENSOR_QOS, TRUTH_QOS
from fpr_common.ros import refuse_unknown_parameters
from fpr_model import quaternion as quat
from fpr_model.description import load_description
from fpr_model.stamp_trace import StampTrace
from fpr_msgs.msg import DroneCommand, MocapFrame, State
from fpr_sim.autopilot import ConfigError, InnerLoopGains, OffboardConfig
from fpr_sim.core import (
    LockstepGate,
    SimulationError,
    Simulator,
    drones_not_waited_for,
    lockstep_action,
    sim_config_from_parameters,
)
from fpr_sim.realism import FaultSchedule, MocapSample, load_realism


def _pose_msg(position_m, quat_xyzw) -> Pose:
    """geometry_msgs/Pose from a position [m] and a quaternion (x, y, z, w)."""
    m = Pose()
    m.position.x, m.position.y, m.position.z = (float(x) for x in position_m)
    o = m.orientation
    o.x, o.y, o.z, o.w = (float(x) for x in quat_xyzw)
    return m


def _time_msg(t_s: float) -> Time:
    ns = round(t_s * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _fr(lo: float, hi: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]


# name -> (default, description, range or None)
_PARAMS: dict[str, tuple] = {
    "robot": ("3dsr", "robot description: name under config/robots or a path", None),
    "realism_file": ("realism.yaml", "realism profiles file (config/params name or path)", None),
    "realism_profile": ("ideal", "realism profile name in realism_file (ideal | paper)", None),
    "seed": (0, "seed of every random effect (reproducible runs)", (0, 2**31 - 1)),
    "thrust_curve_file": ("thrust_curve.yaml", "shared thrust curve (normalized <-> N)", None),
    "physics_rate_hz": (1000.0, "MuJoCo physics rate [Hz]", (100.0, 20000.0)),
    "control_period_s": (0.005, "control period [s], a multiple of the physics step", (1e-4, 1.0)),
    "inner_loop_rate_hz": (250.0, "emulated PX4 attitude/rate loop rate [Hz]", (10.0, 20000.0)),
    "mocap_rate_hz": (200.0, "MOCAP sample rate [Hz] (100-200 typical)", (10.0, 1000.0)),
    "clock_mode": ("lockstep", "lockstep | realtime", None),
    "command_source": ("direct", "direct (DroneCommand topics) | mavlink (UDP per drone)", None),
    "mavlink_base_port": (14600, "drone k listens on UDP base_port + k", (1, 65000)),
    "mavlink_bind_address": ("127.0.0.1", "address the MAVLink endpoints bind", None),
    "mavlink_signing_key_file": (
        "",
        "MAVLink 2 signing key file ({k} in the path: the drone's number); empty = signing off",
        None,
    ),
    "telemetry_rate_hz": (
        50.0,
        "ATTITUDE/ATTITUDE_QUATERNION/LOCAL_POSITION_NED rate [Hz]",
        (1.0, 500.0),
    ),
    "heartbeat_rate_hz": (
        1.0,
        "emulated autopilot HEARTBEAT rate [Hz] (PX4: 1), in simulated time and at least in wall "
        "time (the relay's link monitor runs on the wall clock)",
        (0.2, 50.0),
    ),
    "lockstep_wait_warn_s": (
        2.0,
        "wall time waiting for commands before a warning [s]",
        (0.01, 3600.0),
    ),
    "lockstep_max_wait_s": (
        0.0,
        "> 0: stop waiting after this wall time and step with the last commands (tests only) [s]",
        (0.0, 3600.0),
    ),
    "lockstep_gate": (
        "clock",
        "lockstep waits for commands stamped >= the period start (clock) or, when MOCAP samples "
        "were delivered at the period start, for commands stamped >= that delivery time (mocap: "
        "the graph's commands answer each MOCAP frame; none delivered: no wait)",
        None,
    ),
    "stamp_window_s": (
        0.05,
        "lockstep: command stamps (MAVLink time_boot_ms) more than this ahead of the simulated "
        "time are dropped and counted, never taken as answers (a few control periods) [s]",
        (1e-3, 3600.0),
    ),
    "lockstep_command_delay_periods": (
        0,
        "lockstep with MAVLink commands: 0 = each period's set-points answer that period's MOCAP "
        "frame (the sim waits for them before stepping); 1 = they answer the previous frame and "
        "take effect one control period later (a period of computing and link delay), so the "
        "sim steps while the graph computes (pipelined)",
        (0, 1),
    ),
    "initial_drone_yaw": (
        "zero",
        "drones start level facing world x (zero) or facing away from the platform along their "
        "leg (along_leg: as they sit on a stand, and as the controller's default heading)",
        None,
    ),
    "before_first_commands": (
        "hold",
        "lockstep, before every drone's first command: hold t = 0 (reproducible from t = 0) or "
        "run at real time on the stand (nodes on simulated time can start)",
        None,
    ),
    "mocap_output": (
        "pose_topics",
        "MOCAP output: pose_topics (geometry_msgs/PoseStamped on /mocap/<body>/pose, as VRPN-like "
        "drivers) | frame (one fpr_msgs/MocapFrame per frame on /mocap/frame, as QTM delivers it)",
        None,
    ),
    "mocap_dropped_as_nan": (
        False,
        "publish a dropped body as a NaN pose (as QTM reports untracked bodies) instead of "
        "leaving it out, so a receiver knows the frame is complete",
        None,
    ),
    "ground_truth_rate_hz": (
        100.0,
        "ground-truth publication rate, simulated time [Hz]",
        (1.0, 1000.0),
    ),
    "battery_voltage_v": (12.6, "battery voltage reported in SYS_STATUS [V]", (1.0, 60.0)),
    "latency_file": (
        "",
        "MAVLink mode: write each drone's end-to-end latencies (wall time from the MOCAP frame's "
        "publication to the first SET_ATTITUDE_TARGET stamped with its time) to this JSON file "
        "at exit; empty = off",
        None,
    ),
    "trace_file": (
        "",
        "write a wall-clock trace of the MOCAP frame publications (fpr_model.stamp_trace; "
        "frame topic only) to this JSON file at exit; empty = off",
        None,
    ),
}


def along_leg_attitudes(fpr, q: np.ndarray) -> list[np.ndarray]:
    """Level attitudes (x, y, z, w), each drone's x axis along the horizontal direction from the
    platform centre to the drone."""
    out = []
    for xi in fpr.tip_positions(q):
        yaw = math.atan2(xi[1] - q[1], xi[0] - q[0])
        out.append(np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]))
    return out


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
        params.declare(self, params.from_table(_PARAMS))
        self.declare_parameter(
            "initial_configuration",
            Parameter.Type.DOUBLE_ARRAY,
            ParameterDescriptor(
                description="q (n_q + 1) = [xi_p, h_p x y z w, joints] at start; unset = the "
                "description's nominal configuration"
            ),
        )
        for name, desc in (
            (
                "mocap_dropout_windows",
                "fault injection: [start_s, duration_s, ...] in flight time (simulated s since the "
                "stand let go): every MOCAP body missing in each window; unset = none",
            ),
            (
                "mavlink_blackout",
                "fault injection: [drone_index, start_s, duration_s, ...] in flight time: that "
                "drone's MAVLink endpoint ignores everything and sends nothing; unset = none",
            ),
            (
                "thrust_limit_n",
                "fault injection: per drone, the collective thrust its motors really give [N] "
                "(0 = the description's); the autopilot and controller are not told; unset = none",
            ),
        ):
            self.declare_parameter(
                name, Parameter.Type.DOUBLE_ARRAY, ParameterDescriptor(description=desc)
            )
        g = InnerLoopGains()
        for f in g.__dataclass_fields__:
            key = f[: -len("_rad_s")] + "_deg_s" if f.endswith("_rad_s") else f
            val = getattr(g, f)
            val = math.degrees(val) if f.endswith("_rad_s") else float(val)
            self.declare_parameter(
                f"autopilot.{key}",
                val,
                ParameterDescriptor(
                    description=f"emulated PX4 inner loop: {key} (config/params/sim.yaml)",
                    floating_point_range=_fr(0.0, 1e4),
                ),
            )
        ob = OffboardConfig()
        for f in ob.__dataclass_fields__:
            if f == "initial_main_mode":
                continue
            val = getattr(ob, f)
            self.declare_parameter(
                f"autopilot.{f}",
                val,
                ParameterDescriptor(description=f"emulated PX4 commander: {f} (sim.yaml)"),
            )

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
        params = {k: self._p(k) for k in _PARAMS}
        params["autopilot"] = {
            n: p.value for n, p in self.get_parameters_by_prefix("autopilot").items()
        }
        for k in ("clock_mode", "command_source"):
            allowed = {
                "clock_mode": ("lockstep", "realtime"),
                "command_source": ("direct", "mavlink"),
            }[k]
            if params[k] not in allowed:
                raise ConfigError(f"parameter {k} = {params[k]!r}: must be one of {allowed}")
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
        self._fault_state: dict[str, bool] = {}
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
        if params["initial_drone_yaw"] not in ("zero", "along_leg"):
            raise ConfigError(
                f"initial_drone_yaw = {params['initial_drone_yaw']!r}: must be 'zero' or "
                "'along_leg'"
            )
        if params["initial_drone_yaw"] == "along_leg":
            q_start = np.array(q0) if q0 else self.sim.fpr.nominal_configuration()
            self.sim.reset(q_start, drone_attitudes_xyzw=along_leg_attitudes(self.sim.fpr, q_start))
        self.lockstep = params["clock_mode"] == "lockstep"
        self.direct = params["command_source"] == "direct"
        self.max_wait_s = float(params["lockstep_max_wait_s"])
        if params["lockstep_gate"] not in ("clock", "mocap"):
            raise ConfigError(
                f"lockstep_gate = {params['lockstep_gate']!r}: must be 'clock' or 'mocap'"
            )
        self.gate_on_mocap = params["lockstep_gate"] == "mocap"
        self.command_delay = int(params["lockstep_command_delay_periods"])
        if self.command_delay and params["command_source"] != "mavlink":
            raise ConfigError(
                "lockstep_command_delay_periods = 1 needs command_source = mavlink (the emulated "
                "autopilots hold the set-points for a period)"
            )
        # the MOCAP delivery times the lockstep waits on, newest last (delay + 1 of them)
        self._await_history: list[float | None] = [None] * (self.command_delay + 1)
        self.dropped_as_nan = bool(params["mocap_dropped_as_nan"])
        if params["mocap_output"] not in ("pose_topics", "frame"):
            raise ConfigError(
                f"mocap_output = {params['mocap_output']!r}: must be 'pose_topics' or 'frame'"
            )
        self.mocap_as_frame = params["mocap_output"] == "frame"
        if params["before_first_commands"] not in ("hold", "realtime"):
            raise ConfigError(
                f"before_first_commands = {params['before_first_commands']!r}: "
                "must be 'hold' or 'realtime'"
            )
        self.before_first_commands = params["before_first_commands"]
        self._last_hold_pub = -math.inf
        self._reject_logged: dict[int, float] = {}
        self._future_logged: dict[int, float] = {}
        self.warn_wait_s = float(params["lockstep_wait_warn_s"])
        self.truth_period_s = 1.0 / float(params["ground_truth_rate_hz"])
        n = self.sim.n
        self.stamp_window_s = float(params["stamp_window_s"])
        self.gate = LockstepGate(n, self.stamp_window_s if self.lockstep else math.inf)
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
        self.pending: list[DroneCommand | None] = [None] * n
        self.endpoints = []
        if self.direct:
            for k in range(n):
                self.create_subscription(
                    DroneCommand,
                    f"/fpr/drone{k + 1}/command",
                    lambda msg, k=k: self._on_command(k, msg),
                    COMMAND_QOS,
                )
        else:
            from fpr_sim.mavlink_endpoint import MavlinkEndpoint, read_signing_key

            keyfile = params["mavlink_signing_key_file"]
            for k in range(n):
                # "{k}" in the path: drone k's own key (the flight graph's default)
                key = read_signing_key(keyfile.replace("{k}", str(k + 1))) if keyfile else None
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
        self.rejected = 0
        self.failed: str | None = None
        # end-to-end latency: wall time [s, monotonic] each MOCAP frame went out, by its
        # simulated time [ms], and per drone the latencies [s] of the set-points answering them
        self.latency_file = str(params["latency_file"])
        trace_file = str(params["trace_file"])
        self._trace = StampTrace(self.get_name(), trace_file) if trace_file else None
        self._frame_wall: dict[int, float] = {}
        self._answered_ms = [-1] * n
        self.latencies_s: list[list[float]] = [[] for _ in range(n)]
        self._next_truth_s = 0.0
        self._wall0 = time.monotonic()
        self._sim0 = 0.0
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
        self.get_logger().info(
            f"fpr_sim: {self.desc.name}, {n} drones, profile {profile.name}, seed "
            f"{params['seed']}, {params['clock_mode']}, commands via {params['command_source']}"
            + (f" (UDP {[e.port for e in self.endpoints]})" if self.endpoints else "")
        )
        self._publish_outputs(force_truth=True)

    # -------------------------------------------------------------------------- inputs
    def _on_command(self, k: int, msg: DroneCommand) -> None:
        self.pending[k] = msg  # applied at the current simulated time by tick()

    def _apply_inputs(self) -> None:
        for k, msg in enumerate(self.pending):
            if msg is None:
                continue
            self.pending[k] = None
            a = msg.attitude
            if self.lockstep and _stamp_s(msg.header.stamp) > self.sim.time_s + self.stamp_window_s:
                self.rejected += 1  # counted in gate.future_rejected too; never applied
                self.gate.on_command(k, _stamp_s(msg.header.stamp), self.sim.time_s)
                self._warn_future(k, _stamp_s(msg.header.stamp))
            elif self.sim.set_command(k, msg.thrust_n, (a.x, a.y, a.z, a.w)):
                self.gate.on_command(k, _stamp_s(msg.header.stamp), self.sim.time_s)
            else:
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
                self._record_latency(k, ep.last_setpoint_stamp_s)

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

    def _record_latency(self, k: int, stamp_s: float) -> None:
        """The first set-point of drone k stamped with a published frame's time answers it."""
        ms = round(stamp_s * 1000.0)
        if ms <= self._answered_ms[k]:
            return
        self._answered_ms[k] = ms
        wall = self._frame_wall.get(ms)
        if wall is not None:
            self.latencies_s[k].append(time.monotonic() - wall)

    # ---------------------------------------------------------------------------- outputs
    def _publish_outputs(self, force_truth: bool = False) -> None:
        t = self.sim.time_s
        stamp = _time_msg(t)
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
            self._frame_wall[round(t * 1000.0)] = time.monotonic()
            if len(self._frame_wall) > 400:  # keep the last second or two
                for key in sorted(self._frame_wall)[:200]:
                    del self._frame_wall[key]

    def _publish_mocap(self, body, stamp_s, p, q) -> None:
        m = PoseStamped()
        m.header.stamp = _time_msg(stamp_s)
        m.header.frame_id = "world"
        m.pose = _pose_msg(p, q)
        self.mocap_pubs[body].publish(m)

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
        frames: dict[float, MocapFrame] = {}
        for s in samples:
            m = frames.get(s.stamp_s)
            if m is None:
                m = frames[s.stamp_s] = MocapFrame()
                m.header.stamp = _time_msg(s.stamp_s)
                m.header.frame_id = "world"
            m.body_names.append(s.body)
            m.poses.append(_pose_msg(s.position_m, s.quat_xyzw))
        for stamp_s in sorted(frames):
            self.frame_pub.publish(frames[stamp_s])
            if self._trace is not None:
                self._trace.record(stamp_s)

    def _publish_truth(self, stamp: Time) -> None:
        q = self.sim.configuration()
        v = self.sim.velocity()
        s = State()
        s.header.stamp = stamp
        s.header.frame_id = "world"
        s.platform.position.x, s.platform.position.y, s.platform.position.z = map(float, q[0:3])
        o = s.platform.orientation
        o.x, o.y, o.z, o.w = map(float, q[3:7])
        s.joint_positions = [float(x) for x in q[7:]]
        tw = s.platform_velocity
        tw.linear.x, tw.linear.y, tw.linear.z = map(float, v[0:3])
        tw.angular.x, tw.angular.y, tw.angular.z = map(float, v[3:6])
        s.joint_velocities = [float(x) for x in v[6:]]
        s.measurement_age_s = 0.0
        s.stale = False
        self.state_pub.publish(s)
        # the drones' poses and wrenches only when someone listens: nothing in a flight does,
        # and each publish costs the lockstep loop ~50-100 us (6 every truth period)
        if not any(
            pub.get_subscription_count() for pub in (*self.drone_pose_pubs, *self.drone_wrench_pubs)
        ):
            return
        for k, d in enumerate(self.sim.drone_states()):
            p = PoseStamped()
            p.header.stamp = stamp
            p.header.frame_id = "world"
            p.pose.position.x, p.pose.position.y, p.pose.position.z = map(float, d.position_m)
            po = p.pose.orientation
            po.x, po.y, po.z, po.w = map(float, d.quat_xyzw)
            self.drone_pose_pubs[k].publish(p)
            w = WrenchStamped()
            w.header.stamp = stamp
            w.header.frame_id = self.desc.drones[k].name
            w.wrench.force.z = float(d.thrust_n)
            w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z = map(float, d.moment_body_n_m)
            self.drone_wrench_pubs[k].publish(w)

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
        except SimulationError as exc:
            self.failed = str(exc)
            self.get_logger().fatal(f"simulation failed: {exc}")
            raise
        if self._fault_state or self.faults != FaultSchedule():
            self._log_faults()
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
        if self.lockstep:
            t_k = self.sim.time_s
            if not self.gate.engaged:
                if self.before_first_commands == "realtime":
                    # time runs at the wall clock's pace while the robot sits on its stand,
                    # disarmed: /clock, MOCAP and the autopilots' heartbeats keep coming, so a
                    # graph whose nodes run on simulated time can start; lockstep engages with
                    # every drone's first command
                    self._realtime_steps(now)
                    return False
                # hold t = 0 and keep /clock and the MOCAP poses of t = 0 coming (late
                # subscribers), so that a run is reproducible from t = 0
                if now - self._last_hold_pub > 0.1:
                    self._last_hold_pub = now
                    self.clock_pub.publish(Clock(clock=_time_msg(t_k)))
                    self._republish_current_poses()
                    for ep in self.endpoints:
                        ep.send_due()
                return False
            m = len(self.endpoints)  # 0 with commands on topics: every drone is waited for
            flying = [sm.armed and sm.offboard for sm in self.sim.px4[:m]]
            for k in range(m):
                self._flown[k] = self._flown[k] or flying[k]
            released = drones_not_waited_for(
                [ep.blacked_out for ep in self.endpoints],
                self._flown[:m],
                flying,
                self._silent[:m],
            )
            for k, r in enumerate(released):
                if r:  # the gate does not wait for that drone
                    self.gate.on_command(k, max(t_k, self._mocap_await_s or t_k))
            none_left = bool(self.endpoints) and all(released)
            # with no drone to wait for, or one that stopped sending, simulated time runs no
            # faster than the wall clock: waiting would stall the world, racing would run it
            # ahead of what the silent drone's autopilot would live through
            paced = none_left or any(self._silent)
            if paced != self._paced:
                self._paced = paced
                if paced:
                    self._wall0, self._sim0 = now, t_k
                    why = (
                        "no autopilot takes set-points (all disarmed or out of OFFBOARD)"
                        if none_left
                        else f"drone(s) {[k + 1 for k, x in enumerate(self._silent) if x]} "
                        "stopped sending set-points"
                    )
                    self.get_logger().info(
                        f"lockstep: at t = {t_k:.3f} s {why}: time runs no faster than the "
                        "wall clock"
                    )
                else:
                    self.get_logger().info(
                        f"lockstep: at t = {t_k:.3f} s every drone sends set-points again"
                    )
            if none_left:
                self._wait_since = None
                return self._realtime_steps(now)
            if paced:
                if now < self._wall0 + (t_k - self._sim0):
                    return False
            else:
                self._wall0, self._sim0 = now, self.sim.time_s
            # Pipelined, the period already stepped goes out (its /clock with it) only once the
            # answer to the frame published last is in (lockstep_action): publishing at once let
            # the estimator stamp that answer with the next period's clock, and the gate took it
            # for the next frame's answer too: the sim ran ahead of the graph by 1 to 13 periods.
            # The commands of a period answer the MOCAP sample just delivered (stamped earlier
            # by the MOCAP latency), or with lockstep_command_delay_periods the one delivered
            # that many periods ago; without one there is nothing to wait for.
            if self.gate_on_mocap:
                held_wait, next_wait = self._await_history[-1], self._await_history[0]
            else:
                held_wait = next_wait = t_k - self._delay_s
            act = lockstep_action(self.gate, self._held, held_wait, next_wait)
            if act.publish_held:
                self._wait_since = None
                self._publish_held()
            if act.step:
                self._wait_since = None
                self._step(hold=self.command_delay > 0)
                return True
            return self._wait_or_give_up(t_k, act.waiting_for_s, now)
        return self._realtime_steps(now)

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
        out = {}
        for k, lat in enumerate(self.latencies_s):
            a = np.asarray(lat) * 1e3
            out[f"drone{k + 1}"] = {
                "count": len(lat),
                "median_ms": float(np.median(a)) if len(a) else None,
                "p99_ms": float(np.percentile(a, 99)) if len(a) else None,
                "samples_ms": [round(float(x), 4) for x in a],
            }
        return out

    def destroy_node(self) -> None:
        if self._trace is not None:
            self._trace.write()
        if self.latency_file and self.endpoints:
            import json

            summary = self.latency_summary()
            Path(self.latency_file).parent.mkdir(parents=True, exist_ok=True)
            Path(self.latency_file).write_text(json.dumps(summary))
            for name, r in summary.items():
                if r["count"]:
                    self.get_logger().info(
                        f"{name}: MOCAP -> SET_ATTITUDE_TARGET latency median "
                        f"{r['median_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms ({r['count']} frames)"
                    )
        for name, seconds in self.sim.realism_activity().items():
            # whether the profile's geometry-dependent effects ever acted in this run
            names = (dr.name for dr in self.sim.desc.drones)
            per_drone = ", ".join(f"{n} {v:.2f} s" for n, v in zip(names, seconds, strict=True))
            self.get_logger().info(f"realism {self.sim.profile.name}: {name} acted on {per_drone}")
        for ep in self.endpoints:
            report = ep.garbage_report()
            if report:
                self.get_logger().warning(report)
            ep.close()
        super().destroy_node()


def _on_fifo() -> bool:
    """This process runs under SCHED_FIFO (fpr_bringup.scheduling, graph variable rt_priority)."""
    return hasattr(os, "sched_getscheduler") and os.sched_getscheduler(0) == os.SCHED_FIFO


#: with MAVLink commands, how often the stepping loop serves ROS callbacks [s] (parameter services)
ROS_SPIN_PERIOD_S = 0.02


def spin(node: SimNode, executor, duration_wall_s: float | None = None, stop=None) -> None:
    """The stepping loop: handle callbacks, then advance the simulation (until `stop` is set,
    a threading.Event, when given).

    It sleeps while nothing can happen instead of polling: with MAVLink commands it blocks in
    select() on the drones' UDP sockets (at most `IDLE_WAIT_S`, so ROS services still run), with
    ROS commands in the executor's wait. A polling simulator took most of a CPU from the nodes
    whose answers it was waiting for (2-core machine, 9 processes)."""
    import select

    end = None if duration_wall_s is None else time.monotonic() + duration_wall_s
    socks = [ep.conn.port for ep in node.endpoints]
    drain = 1 if socks else 4  # ROS commands (direct mode) arrive as callbacks: take them all
    next_spin = -math.inf
    while (
        rclpy.ok(context=executor.context)
        and (end is None or time.monotonic() < end)
        and (stop is None or not stop.is_set())
    ):
        now = time.monotonic()
        if not socks or now >= next_spin:
            # with MAVLink commands, ROS brings only parameter requests: serving them every
            # ROS_SPIN_PERIOD_S keeps the executor (~0.1-0.3 ms a call, even idle) off the
            # path from a set-point's arrival to the step it releases
            next_spin = now + ROS_SPIN_PERIOD_S
            for _ in range(drain):
                executor.spin_once(timeout_sec=0.0)
        if node.tick():
            continue
        wait = node.idle_wait_s()
        if socks:
            select.select(socks, [], [], wait)
        else:
            executor.spin_once(timeout_sec=wait)


def main(args=None) -> None:
    from rclpy.signals import SignalHandlerOptions

    if answer_help(args, "sim_node", purpose_of(__doc__), params.from_table(_PARAMS)):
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
