"""ROS 2 lifecycle node around RelayCore: one per drone, on that drone's onboard computer.

Lifecycle: configure opens the MAVLink link (heartbeats start, telemetry flows, status is
published); activate allows set-points to stream; deactivate stops them (PX4's offboard-loss
failsafe then acts). Arming and OFFBOARD are explicit service calls, never implied by commands.

Topics (k = drone_index + 1; remap as usual):
  sub  /fpr/drone<k>/command  fpr_msgs/DroneCommand     (qos.COMMAND_QOS)
  pub  /fpr/drone<k>/status   fpr_msgs/DroneStatus      (qos.STATUS_QOS, status_rate_hz)
  pub  /diagnostics           diagnostic_msgs/DiagnosticArray (1 Hz)
Services: <node>/arm (std_srvs/SetBool: true arm, false disarm), <node>/set_offboard
(std_srvs/Trigger). Each answers after PX4's COMMAND_ACK, a refusal, or the last retry.

Threads: commands, timers and the lifecycle run on the executor main() spins (rclpy's
EventsExecutor: a quarter of the SingleThreadedExecutor's overhead a callback, and the relay is on
every set-point's path). The two services block until PX4 answers, so they live on a companion
node (`<node>_services`, same names as before for clients) spun by a thread of the relay's own;
commands keep streaming while a service waits. The core is shared under one lock.
A valid command is sent to PX4 straight from its callback (latency); the tick timer re-sends it at
setpoint_rate_hz while it is fresh and never after command_timeout_s (see relay_core).
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported (by relay_core)

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.executors import (  # noqa: E402
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
)
from rclpy.lifecycle import Node as LifecycleNode  # noqa: E402
from rclpy.lifecycle import State, TransitionCallbackReturn  # noqa: E402
from rosgraph_msgs.msg import Clock as ClockMsg  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from fpr_common import params  # noqa: E402
from fpr_common.lifecycle import ConfigureOrFail, refuse_invalid_transitions  # noqa: E402
from fpr_common.node_main import run_node  # noqa: E402
from fpr_common.qos import (  # noqa: E402
    CLOCK_READER_QOS,
    COMMAND_READER_QOS,
    DIAGNOSTICS_QOS,
    PX4_HOLDS_QOS,
    SENSOR_QOS,
    STATUS_QOS,
)
from fpr_common.ros import publishers_of, take_queued  # noqa: E402
from fpr_common.stamp_window import stamp_s  # noqa: E402
from fpr_mavlink_bridge.clock_offset import ClockOffsetEstimator, arm_refusal  # noqa: E402
from fpr_mavlink_bridge.px4_barrier import SetpointBarrier  # noqa: E402
from fpr_mavlink_bridge.px4_events import EventCatalog  # noqa: E402
from fpr_mavlink_bridge.relay_core import (  # noqa: E402
    LINK_NAMES,
    PX4_REQUIREMENTS,
    VISION_REQUIREMENTS,
    Command,
    CommandRequest,
    ConfigError,
    MavlinkLink,
    RelayConfig,
    RelayCore,
    RelayStatus,
    px4_param_problems,
    read_signing_key,
    relay_health,
)
from fpr_mavlink_bridge.relay_params import (  # noqa: E402
    PARAMETERS,
    load_relay_thrust_curve,
)
from fpr_mavlink_bridge.thrust_curve import ThrustCurve  # noqa: E402
from fpr_msgs.msg import DroneCommand, DroneStatus, MocapFrame  # noqa: E402

#: timesync_clock's values (relay_params)
TIMESYNC_CLOCKS = ("system", "sim")
#: px4_setpoint_barrier: how long a command's callback waits for PX4's echo of its marker [s]
#: (PX4's receive thread answers within a millisecond or so; a later echo is read by the tick)
BARRIER_WAIT_S = 0.05

NODE_NAME = "mavlink_relay"
#: vision_topic_type -> (message type, the callback's name)
VISION_TOPIC_TYPES = {
    "MocapFrame": (MocapFrame, "_on_mocap"),
    "PoseStamped": (PoseStamped, "_on_vision_pose"),
}


class RelayNode(ConfigureOrFail, LifecycleNode):
    """Lifecycle relay node; see the module docstring for topics, services and behaviour."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_checked_parameters(PARAMETERS)  # bad ones are refused at configure
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._command_publishers: list[str] = []
        self._core: RelayCore | None = None
        self._cfg: RelayConfig | None = None
        self._active = False
        self._entities: list[Any] = []
        self._timesync_clock = "system"  # timesync_clock, set at configure
        self._sim_clock_ns = 0  # the newest /clock [ns] (timesync_clock "sim")
        self._holds_pub = None  # px4_setpoint_barrier: /fpr/drone<k>/px4_holds
        self._status_pub = None
        #: DroneStatus published while active: count, first and last header stamps [ns]
        self._active_statuses = (0, 0, 0)
        self._diag_pub = None
        self._rejection_logged: dict[str, float] = {}
        self._clock_offset = ClockOffsetEstimator()  # wall clock (time.time) vs command stamps
        self._px4_param_problems: list[str] = []
        self.last_error = ""
        # the core is used by the executor's thread and by the services' thread
        self._lock = threading.RLock()
        self._trace_file = str(self.get_parameter("trace_file").value)
        self._trace_rows: list[tuple[float, int]] = []
        self._px4_services: list[Any] = []
        # a node of its own (not the process's --ros-args: its name must not be remapped to ours)
        self._service_node = rclpy.create_node(
            f"{self.get_name()}_services",
            namespace=self.get_namespace(),
            context=self.context,
            use_global_arguments=False,
            start_parameter_services=False,
        )
        self._service_executor = SingleThreadedExecutor(context=self.context)
        self._service_executor.add_node(self._service_node)
        self._service_stop = threading.Event()
        self._service_thread = threading.Thread(
            target=self._spin_services, name=f"{self.get_name()}_services", daemon=True
        )
        self._service_thread.start()
        refuse_invalid_transitions(self)  # a wrong-state request: an error, not a crash

    def _spin_services(self) -> None:
        while not self._service_stop.is_set() and self.context.ok():
            try:
                self._service_executor.spin_once(timeout_sec=0.1)
            except (ExternalShutdownException, ShutdownException):
                return
            except Exception as exc:  # keep serving: one bad call must not end the services
                self.get_logger().error(f"service thread: {exc!r}", throttle_duration_sec=1.0)

    def destroy_node(self) -> None:
        self._service_stop.set()
        if (
            self._service_thread.is_alive()
            and self._service_thread is not threading.current_thread()
        ):
            self._service_thread.join(timeout=2.0)
        self._service_executor.shutdown(timeout_sec=1.0)
        self._service_node.destroy_node()
        super().destroy_node()

    def _p(self, name: str) -> Any:
        return self.get_parameter(name).value

    # --- lifecycle ------------------------------------------------------------------------------
    def _configure(self) -> None:
        if self._param_errors:
            raise ConfigError("; ".join(self._param_errors))
        kind = str(self._p("vision_topic_type"))
        if kind not in VISION_TOPIC_TYPES:
            raise ConfigError(
                f"vision_topic_type = {kind!r}: must be one of {list(VISION_TOPIC_TYPES)}"
            )
        cfg = self._relay_config()
        index, name = cfg.drone_index, cfg.drone_name
        cfg.validate()
        curve = self._load_curve()
        # "{k}": the drone's number (one key per drone, the flight graph's default)
        key_file = str(self._p("signing_key_file")).replace("{k}", str(cfg.drone_index + 1))
        key = read_signing_key(key_file) if key_file else None
        link = MavlinkLink(
            str(self._p("connection")),
            int(self._p("source_system")),
            int(self._p("source_component")),
            signing_key=key,
        )
        self._cfg = cfg
        events_file = str(self._p("px4_events_file"))
        try:
            catalog = EventCatalog.load(events_file) if events_file else None
        except ValueError as exc:
            link.close()
            raise ConfigError(f"px4_events_file = {events_file!r}: {exc}") from None
        timesync_clock = str(self._p("timesync_clock"))
        if timesync_clock not in TIMESYNC_CLOCKS:
            link.close()
            raise ConfigError(
                f"timesync_clock = {timesync_clock!r}: expected one of {list(TIMESYNC_CLOCKS)}"
            )
        with self._lock:
            self._core = RelayCore(cfg, curve, link, self._now(), events=catalog)
            if self._trace_file:
                self._core.on_setpoint_sent = self._trace_sent
            if timesync_clock == "sim":
                # TIMESYNC on the simulated time the MOCAP frames are stamped with (and PX4
                # SITL's clock in lockstep); the node itself stays on the wall clock
                self._sim_clock_ns = 0
                self._core.clock_ns = lambda: self._sim_clock_ns
            if self._p("px4_setpoint_barrier"):
                self._core.barrier = SetpointBarrier()
        self._timesync_clock = timesync_clock
        self._px4_param_problems = self._check_px4_params(str(self._p("px4_params")))
        # a service waits at most for every retry's ACK timeout, and a little more
        self._request_timeout_s = (cfg.max_retries + 1) * cfg.ack_timeout_s + 1.0
        self._create_interfaces(cfg)
        self.get_logger().info(
            f"configured {name} (index {index}): {link.connection}, "
            f"signing {'on' if key else 'off'}, thrust curve max {curve.max_thrust_n:.2f} N "
            f"(hover {curve.hover_thrust_n:.2f} N at {curve.hover_thrust_normalized:.3f}), "
            f"commands on {self._command_topic}, status on {self._status_topic}"
        )

    def _relay_config(self) -> RelayConfig:
        """The core's configuration from the parameters (validated by the caller)."""
        index = int(self._p("drone_index"))
        name = str(self._p("drone_name")) or f"drone{index + 1}"
        return RelayConfig(
            drone_index=index,
            drone_name=name,
            target_system=int(self._p("target_system")),
            target_component=int(self._p("target_component")),
            command_timeout_s=float(self._p("command_timeout_s")),
            setpoint_rate_hz=float(self._p("setpoint_rate_hz")),
            heartbeat_rate_hz=float(self._p("heartbeat_rate_hz")),
            ack_timeout_s=float(self._p("ack_timeout_s")),
            max_retries=int(self._p("max_retries")),
            link_degraded_after_s=float(self._p("link_degraded_after_s")),
            link_lost_after_s=float(self._p("link_lost_after_s")),
            offboard_min_stream_s=float(self._p("offboard_min_stream_s")),
            max_command_thrust_n=float(self._p("max_command_thrust_n")),
            quaternion_norm_tolerance=float(self._p("quaternion_norm_tolerance")),
            setpoint_time_source=str(self._p("setpoint_time_source")),
        )

    def _create_interfaces(self, cfg: RelayConfig) -> None:
        """Topics, timers and services of an active relay (made at configure, as rclpy's
        lifecycle publishers are)."""
        index = cfg.drone_index
        k = index + 1
        self._command_topic = f"/fpr/drone{k}/command"
        self._status_topic = f"/fpr/drone{k}/status"
        # a queue: a second publisher's command cannot displace the controller's (_on_command)
        self._command_sub = self.create_subscription(
            DroneCommand, self._command_topic, self._on_command, COMMAND_READER_QOS
        )
        self._entities = [
            self._command_sub,
            self.create_timer(1.0 / cfg.setpoint_rate_hz, self._on_tick, clock=self._steady),
            self.create_timer(
                1.0 / float(self._p("status_rate_hz")), self._on_status, clock=self._steady
            ),
            self.create_timer(1.0, self._on_diagnostics, clock=self._steady),
        ]
        base = self.get_fully_qualified_name()
        self._px4_services = [
            self._service_node.create_service(SetBool, f"{base}/arm", self._on_arm),
            self._service_node.create_service(
                Trigger, f"{base}/set_offboard", self._on_set_offboard
            ),
            self._service_node.create_service(Trigger, f"{base}/land", self._on_land),
        ]
        if self._timesync_clock == "sim":
            self._entities.append(
                self.create_subscription(ClockMsg, "/clock", self._on_clock, CLOCK_READER_QOS)
            )
        self._vision_body = str(self._p("vision_body"))
        if self._vision_body:
            kind = str(self._p("vision_topic_type"))
            msg_type, on_msg = VISION_TOPIC_TYPES[kind]
            self._entities.append(
                self.create_subscription(
                    msg_type, str(self._p("vision_topic")), getattr(self, on_msg), SENSOR_QOS
                )
            )
        self._status_pub = self.create_publisher(DroneStatus, self._status_topic, STATUS_QOS)
        if self._core.barrier is not None:
            self._holds_pub = self.create_publisher(
                Header, f"/fpr/drone{k}/px4_holds", PX4_HOLDS_QOS
            )
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)

    def _check_px4_params(
        self, mode: str, timeout_s: float = 5.0, unheard_limit_s: float = 30.0
    ) -> list[str]:
        """Read (and with "set", set) PX4_REQUIREMENTS; the problems left, [] when all good.
        PX4 gets `timeout_s` from when it is first heard, at most `unheard_limit_s` after the
        call: a PX4 SITL still booting on the simulator's stand (several seconds under load) is
        not called unreadable."""
        if mode == "skip":
            return []
        if mode not in ("check", "set"):
            raise ConfigError(f'px4_params = {mode!r}: must be "check", "set" or "skip"')
        core = self._core
        reqs = PX4_REQUIREMENTS + (VISION_REQUIREMENTS if self._p("vision_body") else ())
        names = [r.name for r in reqs]
        start = time.monotonic()
        deadline = start + timeout_s
        asked_s, set_done = -math.inf, False
        while time.monotonic() < deadline:
            now = time.monotonic()
            with self._lock:
                core.tick(now)
                if core.ap_received == 0:  # nothing from PX4 yet: its time starts when it speaks
                    deadline = min(now + timeout_s, start + unheard_limit_s)
                missing = [n for n in names if n not in core.px4_params]
                if missing and now - asked_s > 0.5:
                    core.request_params(missing)
                    asked_s = now
                if not missing:
                    bad = [r for r in reqs if not r.ok(core.px4_params[r.name])]
                    if not bad or mode == "check" or set_done:
                        break
                    for r in bad:
                        self.get_logger().warn(
                            f"setting PX4 {r.name} {core.px4_params[r.name]:g} -> {r.wanted:g}"
                            f" ({r.why})"
                        )
                        core.set_param(r)
                    set_done, asked_s = True, now
            time.sleep(0.02)
        with self._lock:
            self._log_events()
            problems = px4_param_problems(core.px4_params, reqs)
        for p in problems:
            self.get_logger().error(f"PX4 parameter: {p}")
        return problems

    def _load_curve(self) -> ThrustCurve:
        return load_relay_thrust_curve(str(self._p("thrust_curve_file")))

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        if self._px4_param_problems:
            text = "activate refused: PX4 parameters: " + "; ".join(self._px4_param_problems)
            self.last_error = text
            self.get_logger().error(text + ' (set them, or px4_params: "set")')
            return TransitionCallbackReturn.FAILURE
        try:
            with self._lock:
                self._active = True
                self._core.set_streaming_enabled(True, self._now())
                self._log_events()
            self.get_logger().info("active: fresh commands are streamed to PX4")
        except Exception as exc:
            return self._fail(f"activate failed: {exc!r}")
        return super().on_activate(state)

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        try:
            with self._lock:
                self._active = False
                self._core.set_streaming_enabled(False, self._now())
                self._log_events()
        except Exception as exc:
            self.get_logger().error(f"deactivate failed: {exc!r}")
            return TransitionCallbackReturn.ERROR
        return super().on_deactivate(state)

    def on_error(self, state: State) -> TransitionCallbackReturn:
        self.get_logger().error("error processing: closing the MAVLink link")
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        with self._lock:
            self._teardown_locked()

    def _teardown_locked(self) -> None:
        self._active = False
        for srv in self._px4_services:
            try:
                self._service_node.destroy_service(srv)
            except Exception as exc:
                self.get_logger().warn(f"cleanup: {exc!r}")
        self._px4_services = []
        for e in self._entities:
            try:
                if hasattr(e, "cancel"):
                    e.cancel()
                    self.destroy_timer(e)
                elif hasattr(e, "srv_type"):
                    self.destroy_service(e)
                else:
                    self.destroy_subscription(e)
            except Exception as exc:
                self.get_logger().warn(f"cleanup: {exc!r}")
        self._entities = []
        for attr in ("_status_pub", "_diag_pub", "_holds_pub"):
            pub = getattr(self, attr, None)
            if pub is not None:
                self.destroy_publisher(pub)
                setattr(self, attr, None)
        if self._core is not None:
            self._core.close()
            self._core = None

    # --- callbacks ------------------------------------------------------------------------------
    def _now(self) -> float:
        return time.monotonic()

    def _on_command(self, msg: DroneCommand) -> None:
        """Every command queued is judged in order; the newest accepted is forwarded, never one
        stamped before the last forwarded (a keep-last-1 reader's command, without a stranger's
        taking its place)."""
        self._handle_commands([msg, *take_queued(self._command_sub)])

    def _handle_commands(self, msgs: list[DroneCommand]) -> None:
        """The commands taken from the queue, oldest first: judged, the newest accepted
        forwarded, and with px4_setpoint_barrier the stamps PX4 holds reported."""
        with self._lock:
            sent = self._core.setpoints_sent if self._core is not None else 0
            passed_ns = self._on_commands_locked(msgs)
            if self._core is not None and self._core.barrier is not None:
                self._barrier_after_commands(passed_ns, sent)

    def _barrier_after_commands(self, passed_ns: list[int], sent_before: int) -> None:
        """px4_setpoint_barrier: the commands whose stamps [ns] passed the stamp window
        (`passed_ns`) have sent PX4 a set-point (a marker follows it; PX4's echo is awaited here,
        at most BARRIER_WAIT_S) or nothing (their stamp is reported at once); the stamps PX4 now
        holds go out on px4_holds. A rejected stamp (a stranger's, one from the future) is never
        reported: the lockstep would take it for the graph's answer."""
        core = self._core
        if not passed_ns:
            self._publish_holds()
            return
        stamp_ns = max(passed_ns)
        if core.setpoints_sent > sent_before:
            core.send_barrier_marker(stamp_ns)
            deadline = time.monotonic() + BARRIER_WAIT_S
            while core.barrier.pending:
                left = deadline - time.monotonic()
                if left <= 0 or not core.link.wait_readable(left):
                    break
                core.receive(self._now())
        else:
            core.barrier_unsent(stamp_ns)
        self._publish_holds()

    def _publish_holds(self) -> None:
        """Each command stamp PX4 holds, reported by the barrier since the last call."""
        for stamp_ns in self._core.drain_barrier_reports():
            if self._holds_pub is not None:
                h = Header()
                h.stamp.sec, h.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
                self._holds_pub.publish(h)

    def _on_commands_locked(self, msgs: list[DroneCommand]) -> list[int]:
        """Judge and forward (RelayCore.on_commands); the stamps [ns] that passed the stamp
        window (and a tracked stream's first, which have no reference yet)."""
        core = self._core
        if core is None:
            return []
        judged: list[tuple[Command, str]] = []
        passed_ns: list[int] = []
        reanchored = self.stamp_window.counts["stamp_reanchored"]
        for msg in msgs:
            q = msg.attitude
            cmd = Command(
                int(msg.drone_index),
                str(msg.drone_name),
                float(msg.thrust_n),
                (float(q.x), float(q.y), float(q.z), float(q.w)),
                int(msg.mode),
                stamp_s(msg.header.stamp),
            )
            # every stamp feeds the offset, rejected ones too: a clock beyond the stamp window
            # must still be reported as the reason; a stranger's far-off stamp can only refuse
            # arming
            self._clock_offset.add(cmd.stamp_s, time.time())
            # the stamp against this node's ROS clock (not _now's monotonic one); counted apart
            why = self.stamp_window.check(cmd.stamp_s, self.get_clock().now().nanoseconds * 1e-9)
            # the first commands of a tracked stream: counted in count_stamp_* only
            if why != "stamp_no_reference":
                judged.append((cmd, self.stamp_window.last_rejection if why else ""))
            if why in ("", "stamp_no_reference"):
                passed_ns.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        # the newest accepted is forwarded, in order (the core decides; a re-anchored window is
        # a new time base: a restarted simulator)
        new_base = self.stamp_window.counts["stamp_reanchored"] != reanchored
        core.on_commands(judged, self._now(), new_time_base=new_base)
        # Log from here too, or a stream of rejects would wait a tick to be seen.
        self._log_events()
        return passed_ns

    def _on_clock(self, msg: ClockMsg) -> None:
        self._sim_clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def _on_mocap(self, msg: MocapFrame) -> None:
        """Forward vision_body's pose; an untracked body (absent or NaN) sends nothing."""
        try:
            i = list(msg.body_names).index(self._vision_body)
        except ValueError:
            return
        pose = msg.poses[i]
        p, q = pose.position, pose.orientation
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self._lock:
            if self._core is not None:
                self._core.on_vision_pose((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), stamp_ns)

    def _on_vision_pose(self, msg: PoseStamped) -> None:
        """Forward vision_body's own pose (a lab driver's PoseStamped, stamped at exposure)."""
        p, q = msg.pose.position, msg.pose.orientation
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self._lock:
            if self._core is not None:
                self._core.on_vision_pose((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), stamp_ns)

    def _trace_sent(self, stamp_s: float) -> None:
        self._trace_rows.append((stamp_s, time.monotonic_ns()))

    def close(self) -> None:
        """What the process does before destroying the node: the link closed, the trace
        written."""
        self._teardown()
        self.write_trace()

    def write_trace(self) -> None:
        """The set-points sent, as fpr_model.stamp_trace writes them (no fpr_model onboard)."""
        if not self._trace_file:
            return
        import json

        stamps = [r[0] for r in self._trace_rows]
        doc = {
            "format": "fpr_stamp_trace/1",
            "node": self.get_name(),
            "clock": "CLOCK_MONOTONIC",
            "stamp_s": stamps,
            "answers_s": stamps,
            "wall_ns": [r[1] for r in self._trace_rows],
        }
        path = Path(self._trace_file)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(doc))

    def _on_tick(self) -> None:
        with self._lock:
            if self._core is None:
                return
            try:
                self._core.tick(self._now())
                if self._core.barrier is not None:
                    self._publish_holds()  # an echo later than BARRIER_WAIT_S
            except Exception as exc:  # never let the stream's timer die silently
                self.get_logger().error(f"tick failed: {exc!r}", throttle_duration_sec=1.0)
            self._log_events()

    def _log_events(self) -> None:
        if self._core is None:
            return
        log = self.get_logger()
        for level, text in self._core.drain_events():
            if text.startswith("command rejected"):
                # A controller gone bad (or a stranger) may send hundreds a second: each distinct
                # reason at most once a second (all are counted in status and diagnostics); the
                # reason is the text up to its numbers ("command rejected: stamp_too_old: ...")
                now = self._now()
                reason = ":".join(text.split(":")[:2])
                if now - self._rejection_logged.get(reason, -math.inf) >= 1.0:
                    if len(self._rejection_logged) > 100:
                        self._rejection_logged.clear()
                    self._rejection_logged[reason] = now
                    log.warn(text)
            elif level == "error":
                log.error(text)
            elif level == "warn":
                log.warn(text)
            else:
                log.info(text)

    def _on_status(self) -> None:
        with self._lock:
            if self._core is None or self._status_pub is None:
                return
            st = self._core.status(self._now())
            msg = self._status_msg(st)
            self._status_pub.publish(msg)
            if self._active:  # in /diagnostics: a bag can be checked for every one of them
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                n, first, _ = self._active_statuses
                self._active_statuses = (n + 1, first if n else stamp, stamp)

    def _status_msg(self, st: RelayStatus) -> DroneStatus:
        m = DroneStatus()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = "world"
        m.drone_index = self._cfg.drone_index
        m.drone_name = self._cfg.drone_name
        m.armed = st.armed
        m.flight_mode = st.flight_mode
        m.px4_custom_mode = st.px4_custom_mode
        m.offboard_active = st.offboard_active
        m.ready_to_arm = st.ready_to_arm
        m.attitude.x, m.attitude.y, m.attitude.z, m.attitude.w = st.q_enu_flu_xyzw
        p, v = m.local_position_enu_m, m.local_velocity_enu_m_s
        p.x, p.y, p.z = st.local_position_enu_m
        v.x, v.y, v.z = st.local_velocity_enu_m_s
        m.local_position_age_s = st.local_position_age_s
        m.battery_voltage_v = st.battery_voltage_v
        m.battery_remaining = st.battery_remaining
        m.link = st.link
        m.heartbeat_age_s = st.heartbeat_age_s
        m.packet_loss_percent = st.packet_loss_percent
        m.signature_rejected_count = st.signature_rejected_count
        m.last_command_age_s = st.last_command_age_s
        m.streaming = st.streaming
        m.last_thrust_normalized = st.last_thrust_normalized
        m.rejected_command_count = st.rejected_command_count
        with self._lock:
            m.clock_offset_s = self._clock_offset.offset_s(time.time())
        m.autopilot_message = st.autopilot_message
        m.command_publisher_count = min(len(self._command_publishers), 255)
        return m

    def _on_diagnostics(self) -> None:
        # a second publisher on the command topic (a stranger, a second graph) is reported
        self._command_publishers = publishers_of(self, self._command_topic)
        with self._lock:
            if self._core is None or self._diag_pub is None:
                return
            st = self._core.status(self._now())
            arr = DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            d = self._diagnostic(st)
            offset_s = self._clock_offset.offset_s(time.time())
            d.values.append(KeyValue(key="clock_offset_s", value=f"{offset_s:.4f}"))
            b = self._core.barrier
            if b is not None:  # px4_setpoint_barrier: markers sent, echoes, unanswered now
                d.values.append(
                    KeyValue(
                        key="setpoint_barrier",
                        value=f"{b.markers_sent} {b.echoes} {b.pending} {b.dropped}",
                    )
                )
            n, first, last = self._active_statuses
            d.values.append(KeyValue(key="statuses_published_active", value=str(n)))
            d.values.append(
                KeyValue(key="statuses_published_active_stamps_ns", value=f"{first} {last}")
            )
            arr.status.append(d)
            self._diag_pub.publish(arr)

    def _diagnostic(self, st: RelayStatus) -> DiagnosticStatus:
        health = relay_health(st, self._active)
        d = DiagnosticStatus()
        d.name = f"fpr_mavlink_bridge: {self._cfg.drone_name} relay"
        d.hardware_id = self._core.link.connection
        d.level = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN}.get(
            health.level, DiagnosticStatus.ERROR
        )
        d.message = health.message
        pubs = self._command_publishers
        if len(pubs) > 1:
            d.level = max(d.level, DiagnosticStatus.WARN)
            d.message = f"{len(pubs)} publishers on {self._command_topic}; " + d.message

        def fmt(v: Any) -> str:
            return f"{v:.3f}" if isinstance(v, float) and math.isfinite(v) else str(v)

        values = {
            "active": self._active,
            "link": LINK_NAMES[st.link],
            "heartbeat_age_s": st.heartbeat_age_s,
            "flight_mode": st.flight_mode,
            "armed": st.armed,
            "offboard_active": st.offboard_active,
            "ready_to_arm": st.ready_to_arm,
            "streaming": st.streaming,
            "last_command_age_s": st.last_command_age_s,
            "last_thrust_normalized": st.last_thrust_normalized,
            "setpoints_sent": st.setpoints_sent,
            "watchdog_trips": st.watchdog_trip_count,
            "relay_stalls": st.stall_count,
            "rejected_commands": st.rejected_command_count,
            "last_rejection": st.last_rejection,
            "packet_loss_percent": st.packet_loss_percent,
            "bad_data_packets": st.bad_data_count,
            "last_bad_data": st.last_bad_data_reason,
            "truncated_frames": st.truncated_frame_count,
            "signature_rejected": st.signature_rejected_count,
            "io_errors": st.io_error_count,
            "device_lost": st.device_lost,
            "device_reopens": st.device_reopen_count,
            "last_io_error": st.last_io_error,
            "pending_commands": ",".join(st.pending_commands),
            "last_command_result": st.last_command_result,
            "autopilot_message": st.autopilot_message,
            "vision_sent": st.vision_sent,
            "vision_dropped": st.vision_dropped,
            "last_vision_problem": st.last_vision_problem,
            "timesync_rtt_ms": st.timesync_rtt_ms,
            "battery_voltage_v": st.battery_voltage_v,
            **self.stamp_window.diagnostics(),
            "command_publishers": ", ".join(pubs),
        }
        d.values = [KeyValue(key=k, value=fmt(v)) for k, v in values.items()]
        return d

    # --- services (on the service thread) ------------------------------------------------------
    def _serve(self, text: str, make_request) -> tuple[bool, str]:
        """Start make_request(core) when active, then wait (outside the lock: commands keep
        flowing) until PX4 answered it, at most _request_timeout_s."""
        with self._lock:
            if not self._active or self._core is None:
                return False, "relay not active: activate it first"
            self.get_logger().info(text)
            req: CommandRequest = make_request(self._core)
            done = threading.Event()
            req.add_done_callback(lambda _r: done.set())
        if not done.wait(self._request_timeout_s):
            return False, f"no answer from the autopilot within {self._request_timeout_s:.1f} s"
        with self._lock:
            self._log_events()
        return req.success, req.message

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        arm = bool(request.data)
        if arm:
            with self._lock:
                offset_s = self._clock_offset.offset_s(time.time())
            refusal = arm_refusal(offset_s, float(self._p("max_clock_offset_s")))
            if refusal is not None:
                self.get_logger().error(refusal)
                response.success, response.message = False, refusal
                return response
        response.success, response.message = self._serve(
            "arm requested" if arm else "disarm requested",
            lambda core: core.request_arm(arm, self._now()),
        )
        return response

    def _on_set_offboard(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        response.success, response.message = self._serve(
            "OFFBOARD requested", lambda core: core.request_offboard(self._now())
        )
        return response

    def _on_land(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self._serve(
            "AUTO.LAND requested", lambda core: core.request_land(self._now())
        )
        return response


def main(args: list[str] | None = None) -> int:
    """Entry point: `ros2 run fpr_mavlink_bridge relay --ros-args -p drone_index:=0 ...`."""
    return run_node("relay", RelayNode, args, __doc__, params.from_table(PARAMETERS))


if __name__ == "__main__":
    sys.exit(main())
