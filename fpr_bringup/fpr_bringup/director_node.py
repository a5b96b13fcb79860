"""Flight director (`fpr_director`): brings a graph up in a defined order and flies one trajectory.

Sequence (each step bounded by a wall-clock timeout; any failure lands first, then exits 1):
  1. configure, then activate, every managed (lifecycle) node of the graph in its startup_order
     (simulator/autopilots, MOCAP, estimator, relays, controller);
  2. wait until every part reports healthy: a fresh, non-stale state estimate and every relay
     linked to its autopilot;
  3. with set-points already streaming (controller active, relays active), switch every
     autopilot to OFFBOARD, then arm them;
  4. with `wait_for_go`, hover on the trajectory's first sample until `~/go` (std_srvs/Trigger)
     is called: an operator's go, or a test making two graphs overlap; the parts are watched
     meanwhile as in flight. Then start the trajectory; print progress (simulated time,
     current errors) every few seconds;
  5. when the controller reports the trajectory finished: land as in abort step b below (the
     trajectory's end is not the ground: in simulation the stand it started from is gone, and a
     drone disarmed in the air falls), then disarm, then deactivate the managed nodes in
     reverse order (the relays).
The director reads the same graph description as the runner and the launch file.

In flight it tolerates the controller's HOLD (a short MOCAP gap is bridged; logged on entry and
exit) and aborts on: the controller's DESCEND, no controller diagnostics for
`part_timeout_s`, a drone that leaves OFFBOARD or disarms (its failsafe fired), or a drone
whose status stops for `part_timeout_s` (its relay or link is gone). Abort = land first:
  a. controller in DESCEND (still alive): wait until its controlled descent has reached minimum
     thrust (touchdown), at most `landing_timeout_s` of simulated time;
  b. otherwise: command every autopilot to AUTO.LAND through its relay (`~/land`), wait until
     those that confirmed it report having left OFFBOARD (at most 3 s simulated), then
     deactivate the controller, so every relay's watchdog stops streaming; a drone whose relay
     or link did not confirm the AUTO.LAND lands on its offboard-loss failsafe (COM_OF_LOSS_T,
     then AUTO.LAND): all drones land together; wait until none is in OFFBOARD, then for the
     touchdown: the estimated platform's mean speed below `touchdown_speed_m_s` over
     `touchdown_hold_s` (simulated time; it stays within their product of where it came to
     rest), no higher than `touchdown_height_margin_m` above its bring-up height
     (fpr_bringup.touchdown), at most `landing_timeout_s`. Without a fresh estimate
     (estimator or MOCAP gone) the same test on the drones' own position estimates (their
     autopilots' LOCAL_POSITION_NED, in DroneStatus): the mean of each drone's offset from its
     bring-up position (fpr_bringup.touchdown.mean_offset_m). Only when no drone reports one
     it waits `landing_wait_s` (a drone disarmed in the air falls);
  c. any relay found unconfigured (restarted) is configured and activated again first (it
     streams nothing without fresh commands), then every drone is disarmed and the managed nodes
     deactivated in reverse order. Exit code 1. See docs/operations.md.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import (
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import SetBool, Trigger

from fpr_bringup.arming import arm_refusal
from fpr_bringup.graph import load_graph
from fpr_bringup.touchdown import TouchdownDetector, mean_offset_m
from fpr_common.node_main import answer_help, interrupt_on_signals, purpose_of
from fpr_common.ros import refuse_unknown_parameters
from fpr_msgs.msg import ControllerDiagnostics, DroneStatus, State

#: the state a lifecycle transition ends in, by the director's label for it
_GOAL = {"configure": "inactive", "activate": "active", "deactivate": "inactive"}


class FlightError(RuntimeError):
    pass


class Director(Node):
    def __init__(self) -> None:
        super().__init__("fpr_director")
        d = ParameterDescriptor
        self.declare_parameter("graph", "flight", d(description="graph description name/path"))
        self.declare_parameter("robot", "3dsr", d(description="robot description (graph var)"))
        self.declare_parameter(
            "trajectory", "default", d(description="trajectory the controller flies (graph var)")
        )
        self.declare_parameter(
            "feasibility_margin_n",
            0.0,
            d(description="thrust margin the pre-arm feasibility check requires [N]"),
        )
        self.declare_parameter("controller_node", "fpr_controller", d(description="node name"))
        self.declare_parameter("relay_node_prefix", "relay", d(description="relay k: <prefix><k>"))
        # dynamic typing: a graph variable typed as YAML gives an int for "240"
        self.declare_parameter(
            "step_timeout_s",
            60.0,
            d(description="wall-clock timeout of each bring-up step [s]", dynamic_typing=True),
        )
        self.declare_parameter("flight_timeout_s", 900.0, d(description="wall-clock limit [s]"))
        self.declare_parameter("progress_period_s", 5.0, d(description="sim time between prints"))
        self.declare_parameter("arm", True, d(description="arm and fly (false: bring-up only)"))
        self.declare_parameter(
            "settle_s", 2.0, d(description="simulated time between arming and the start [s]")
        )
        self.declare_parameter(
            "wait_for_go",
            False,
            d(
                description="after settling, hover on the first sample until ~/go is called "
                "(at most flight_timeout_s wall)"
            ),
        )
        self.declare_parameter(
            "part_timeout_s",
            2.0,
            d(description="wall time without a drone's status or controller output -> abort [s]"),
        )
        self.declare_parameter(
            "landing_timeout_s",
            20.0,
            d(description="abort: simulated time allowed for the landing until touchdown [s]"),
        )
        self.declare_parameter(
            "landing_wait_s",
            4.0,
            d(
                description="abort, neither a fresh state estimate nor the drones' own position "
                "estimates to see the touchdown: simulated time after the failsafes fired before "
                "disarming [s]"
            ),
        )
        self.declare_parameter(
            "touchdown_speed_m_s",
            0.05,
            d(
                description="touchdown: estimated platform's mean speed over the hold below "
                "this (it stays within speed x hold of where it came to rest) [m/s]"
            ),
        )
        self.declare_parameter(
            "touchdown_hold_s",
            0.5,
            d(description="touchdown: ... for this long (simulated time) [s]"),
        )
        self.declare_parameter(
            "touchdown_height_margin_m",
            0.2,
            d(
                description="touchdown: ... and the estimated platform no higher than this above "
                "its height at the bring-up (on the ground or its stand) [m]: a climb's apex is "
                "at rest for a moment too"
            ),
        )
        refuse_unknown_parameters(self)  # ValueError: a misspelt parameter is not ignored
        self.landing = False
        self.graph = load_graph(
            self.get_parameter("graph").value, {"robot": self.get_parameter("robot").value}
        )
        self.timeout = positive_seconds(
            "step_timeout_s", self.get_parameter("step_timeout_s").value
        )
        self.lock = threading.Lock()
        self.state: State | None = None
        #: platform height at the bring-up [m]; inf until then (no height condition)
        self.bringup_z_m = math.inf
        #: each drone's own position estimate at the bring-up (its autopilot's, ENU about its
        #: local origin) [m]: the touchdown's reference without a state estimate
        self.bringup_drone_m: dict[int, tuple[float, float, float]] = {}
        self.state_wall = -math.inf
        self.diag: ControllerDiagnostics | None = None
        self.status: dict[int, DroneStatus] = {}
        self.status_wall: dict[int, float] = {}
        self.diag_wall = -math.inf
        #: the last check of the parts, and the end of the director's last stall (no check for
        #: more than STALL_S: starved of CPU, stopped) [s, monotonic]: after a stall every part
        #: has part_timeout_s again to be heard, its messages may still be on their way in
        self._checked_wall = -math.inf
        self._resumed_wall = -math.inf
        self.aborted = False
        #: the go gate (wait_for_go): "before" the hover on the first sample, "waiting" in it,
        #: "given" once ~/go was called, "started" once the trajectory runs
        self.go_phase = "before"
        self._go = threading.Event()
        self.create_service(Trigger, "~/go", self._on_go)
        from fpr_model.description import load_description

        self.min_thrust_n = max(
            dr.min_thrust_n for dr in load_description(self.get_parameter("robot").value).drones
        )
        self.relays = [n for n in self.graph.nodes if n.drone_index is not None]
        rel = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        # the 200 Hz streams: only the newest sample matters to a 20 Hz watcher, and with the
        # paced spin (spin_paced) the older ones are dropped by DDS, never deserialised here
        newest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._state_needed = True
        self.spin_thread: threading.Thread | None = None  # set by main()
        self._state_sub = self.create_subscription(State, "/fpr/state", self._on_state, newest)
        self.create_subscription(
            ControllerDiagnostics, "/fpr/controller/diagnostics", self._on_diag, newest
        )
        for r in self.relays:
            self.create_subscription(
                DroneStatus,
                f"/fpr/drone{r.drone_index + 1}/status",
                lambda m, i=r.drone_index: self._on_status(i, m),
                rel,
            )

    # ----------------------------------------------------------------------------- callbacks
    def _on_state(self, m: State) -> None:
        with self.lock:
            if not self._state_needed:
                # destroyed here, in the executor's thread: destroyed from the main thread, its
                # QoS event handlers could vanish while the executor builds its wait set, and
                # rclpy's executor then dies with InvalidHandle ("destruction was requested");
                # under the lock: wait_touchdown() subscribes again
                if self._state_sub is not None:
                    self.destroy_subscription(self._state_sub)
                    self._state_sub = None
                return
            self.state = m
            self.state_wall = time.monotonic()

    def _on_diag(self, m: ControllerDiagnostics) -> None:
        with self.lock:
            self.diag = m
            self.diag_wall = time.monotonic()

    def _on_status(self, i: int, m: DroneStatus) -> None:
        with self.lock:
            self.status[i] = m
            self.status_wall[i] = time.monotonic()

    def _on_go(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        with self.lock:
            res.success, res.message = go_answer(
                bool(self.get_parameter("wait_for_go").value), self.go_phase
            )
            if res.success:
                self.go_phase = "given"
                self._go.set()
        self.say(f"go requested: {res.message}")
        return res

    # ------------------------------------------------------------------------------- helpers
    def say(self, text: str) -> None:
        print(f"[director] {text}", flush=True)

    def call(self, srv_type, name: str, request, timeout: float | None = None):
        cli = self.create_client(srv_type, name)
        t = self.timeout if timeout is None else timeout
        if not cli.wait_for_service(timeout_sec=t):
            raise FlightError(f"service {name} not available after {t:.0f} s")
        fut = cli.call_async(request)
        end = time.monotonic() + t
        while not fut.done():
            self.check_executor()
            if time.monotonic() > end:
                raise FlightError(f"service {name} did not answer within {t:.0f} s")
            time.sleep(0.01)
        self.destroy_client(cli)
        return fut.result()

    def check_executor(self) -> None:
        """Fail at once, not on a timeout, when the spinning thread has died or the runner said
        (SIGUSR1) that a process of the graph died; the latter once, so the landing goes on."""
        if self.spin_thread is not None and not self.spin_thread.is_alive():
            raise FlightError("the director's executor thread died (its traceback is above)")
        if PROCESS_LOST.is_set() and not self.landing:
            self.landing = True
            raise FlightError("a process of the graph died (fpr_fly names it above)")

    def wait_for(self, what: str, pred, timeout: float | None = None) -> None:
        t = self.timeout if timeout is None else timeout
        end = time.monotonic() + t
        while not pred():
            self.check_executor()
            if time.monotonic() > end:
                raise FlightError(f"timed out after {t:.0f} s waiting for {what}")
            time.sleep(0.02)

    def transition(self, node: str, tid: int, label: str) -> None:
        req = ChangeState.Request()
        req.transition = Transition(id=tid)
        try:
            res = self.call(ChangeState, f"/{node}/change_state", req)
        except FlightError as exc:
            # a service response can be lost while DDS still matches our new client's reader
            # ("failed to send response (timeout)" in the node's log): the state tells
            if (
                "did not answer" in str(exc)
                and _GOAL.get(label)
                and (self.lifecycle_state_retry(node, 10.0) == _GOAL[label])
            ):
                self.say(f"{node}: {label} ok (its answer was lost; the state says so)")
                return
            raise
        if not res.success:
            raise FlightError(f"{node}: transition {label} refused (see that node's log)")
        self.say(f"{node}: {label} ok")

    def lifecycle_state(self, node: str, timeout: float | None = None) -> str:
        req = GetState.Request()
        return self.call(GetState, f"/{node}/get_state", req, timeout).current_state.label

    def lifecycle_state_retry(self, node: str, total_s: float) -> str:
        """get_state, retried: after a node was killed and restarted, DDS keeps the dead
        server's endpoints until their lease expires and a first request can go to it and be
        lost; a new request a moment later reaches the restarted node."""
        end = time.monotonic() + total_s
        while True:
            try:
                return self.lifecycle_state(node, timeout=2.0)
            except FlightError:
                if time.monotonic() > end:
                    raise

    def sim_time(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # --------------------------------------------------------------------------------- flight
    def bring_up(self) -> None:
        for n in self.graph.lifecycle_nodes():
            # retried with a new client every 2 s: a first answer can be lost while DDS matches
            label = self.lifecycle_state_retry(n.name, self.timeout)
            if label == "unconfigured":
                self.transition(n.name, Transition.TRANSITION_CONFIGURE, "configure")
                label = "inactive"
            if label == "inactive":
                self.transition(n.name, Transition.TRANSITION_ACTIVATE, "activate")
            elif label != "active":
                raise FlightError(f"{n.name} is {label!r}, cannot bring it up")

    def healthy(self) -> None:
        def state_ok():
            with self.lock:
                return self.state is not None and not self.state.stale

        self.wait_for("a fresh state estimate on /fpr/state", state_ok)
        with self.lock:
            #: platform height at the bring-up [m, world z]: the touchdown is no higher up
            self.bringup_z_m = float(self.state.platform.position.z)
        # only the bring-up needs the state: at 200 Hz, with its covariance, it cost the director
        # a tenth of a CPU for the whole flight, on a machine the lockstep chain shares
        self._state_needed = False
        for r in self.relays:
            i = r.drone_index

            def linked(i=i):
                with self.lock:
                    s = self.status.get(i)
                    return s is not None and s.link == DroneStatus.LINK_OK

            self.wait_for(f"drone {i + 1} linked to its autopilot", linked)
        self.bringup_drone_m = self._drone_positions()
        self.say("all parts healthy")

    def check_feasibility(self) -> None:
        """Before arming: the model's thrusts along the whole trajectory (fpr_controller's
        check) within every drone's limits, else refuse naming the drone, time and margin."""
        from fpr_controller.feasibility import preflight

        rep = preflight(
            self.get_parameter("robot").value,
            self.get_parameter("trajectory").value,
            float(self.get_parameter("feasibility_margin_n").value),
        )
        why = rep.refusal()
        if why is not None:
            raise FlightError(f"refusing to arm: {why}")
        self.say("pre-arm feasibility: " + rep.message())

    def arm_all(self) -> None:
        def streaming():
            with self.lock:
                return all(
                    (s := self.status.get(r.drone_index)) is not None and s.streaming
                    for r in self.relays
                )

        self.wait_for("every relay streaming set-points", streaming)
        for r in self.relays:
            # PX4 takes OFFBOARD only after set-points have streamed for a while: retry until
            # the relay (which knows PX4's rule) accepts, within the step timeout
            end = time.monotonic() + self.timeout
            while True:
                res = self.call(Trigger, f"/{r.name}/set_offboard", Trigger.Request())
                if res.success:
                    break
                if time.monotonic() > end:
                    raise FlightError(f"{r.name}: OFFBOARD refused: {res.message}")
                time.sleep(0.5)
        t_out = float(self.get_parameter("part_timeout_s").value)
        for r in self.relays:
            with self.lock:
                s = self.status.get(r.drone_index)
                age_s = time.monotonic() - self.status_wall.get(r.drone_index, -math.inf)
            why = arm_refusal(s, age_s, t_out)
            if why is not None:
                raise FlightError(f"{r.name}: not armed: {why}")
            res = self.call(SetBool, f"/{r.name}/arm", SetBool.Request(data=True))
            if not res.success:
                raise FlightError(f"{r.name}: arming refused: {res.message}")

        def all_armed():
            with self.lock:
                return all(
                    (s := self.status.get(r.drone_index)) is not None
                    and s.armed
                    and s.offboard_active
                    for r in self.relays
                )

        self.wait_for("every drone armed in OFFBOARD", all_armed)
        self.say("all drones armed in OFFBOARD")

    def fly(self) -> None:
        ctrl = self.get_parameter("controller_node").value
        # let the drones settle on their hover attitude after the release (simulated time)
        t_arm = self.sim_time()
        settle = float(self.get_parameter("settle_s").value)
        self.wait_for(f"{settle} s of settling", lambda: self.sim_time() >= t_arm + settle)
        if self.get_parameter("wait_for_go").value:
            self.wait_go()
        with self.lock:
            self.go_phase = "started"
        res = self.call(Trigger, f"/{ctrl}/start_trajectory", Trigger.Request())
        if not res.success:
            raise FlightError(f"trajectory refused: {res.message}")
        self.say(f"trajectory started: {res.message}")
        period = float(self.get_parameter("progress_period_s").value)
        limit = time.monotonic() + float(self.get_parameter("flight_timeout_s").value)
        next_print = -math.inf
        wall0 = time.monotonic()
        holding = False
        while True:
            with self.lock:
                diag = self.diag
            if diag is not None and diag.trajectory_time_s >= next_print:
                next_print = diag.trajectory_time_s + period
                e = list(diag.error)
                pos_mm = [1000 * x for x in e[:3]] if len(e) >= 3 else []
                thr = ", ".join(f"{t:.1f}" for t in diag.thrust_n)
                self.say(
                    f"t = {diag.trajectory_time_s:6.2f} s (wall {time.monotonic() - wall0:5.1f} s)"
                    f" | e_xyz = {', '.join(f'{x:+.1f}' for x in pos_mm)} mm | thrust = {thr} N"
                )
            if diag is not None and diag.state == ControllerDiagnostics.STATE_FINISHED:
                self.say(
                    f"trajectory finished: {diag.trajectory_time_s:.2f} s of trajectory in "
                    f"{time.monotonic() - wall0:.1f} s wall time"
                )
                self.say(
                    "landing: the trajectory's end is not known to be the ground; landing "
                    "before disarming"
                )
                self.land()
                return
            in_hold = diag is not None and diag.state == ControllerDiagnostics.STATE_HOLD
            if in_hold and not holding:
                self.say(
                    f"controller in HOLD at t = {diag.trajectory_time_s:.2f} s: {diag.message}"
                )
            elif holding and not in_hold and diag.state == ControllerDiagnostics.STATE_TRACKING:
                self.say(f"controller back to tracking at t = {diag.trajectory_time_s:.2f} s")
            holding = in_hold
            if diag is not None and diag.state == ControllerDiagnostics.STATE_DESCEND:
                raise FlightError(f"controller in DESCEND (controlled descent): {diag.message}")
            self.check_parts()
            if time.monotonic() > limit:
                raise FlightError("flight did not finish within flight_timeout_s")
            time.sleep(0.05)

    def wait_go(self) -> None:
        """Hover on the first sample until ~/go, watching the parts as in flight."""
        with self.lock:
            if self.go_phase == "before":
                self.go_phase = "waiting"
        self.say(
            f"armed and hovering on the first sample: waiting for {self._go_name()} (wait_for_go)"
        )
        limit = time.monotonic() + float(self.get_parameter("flight_timeout_s").value)
        while not self._go.is_set():
            self.check_parts()
            if time.monotonic() > limit:
                raise FlightError(f"no call of {self._go_name()} within flight_timeout_s")
            time.sleep(0.05)
        self.say("go given: starting the trajectory")

    def _go_name(self) -> str:
        return f"{self.get_fully_qualified_name()}/go"

    def check_parts(self) -> None:
        """Abort when a part of the flight is gone: see the module docstring."""
        self.check_executor()
        now = time.monotonic()
        t_out = float(self.get_parameter("part_timeout_s").value)
        if now - self._checked_wall > STALL_S and self._checked_wall > -math.inf:
            self._resumed_wall = now  # the director itself was not running, not its parts
        self._checked_wall = now
        since = self._resumed_wall
        with self.lock:
            diag_age = now - max(self.diag_wall, since)
            status = dict(self.status)
            ages = {i: now - max(self.status_wall.get(i, -math.inf), since) for i in status}
        if diag_age > t_out:
            raise FlightError(f"no controller output for {diag_age:.1f} s (controller lost)")
        for r in self.relays:
            i = r.drone_index
            s = status.get(i)
            if s is None or ages[i] > t_out:
                every = ", ".join(f"{k + 1}: {a:.2f}" for k, a in sorted(ages.items()))
                raise FlightError(
                    f"drone {i + 1}: no status for {ages.get(i, math.inf):.1f} s "
                    f"({r.name} or its link lost; status ages [s] {every})"
                )
            if not s.armed or not s.offboard_active:
                raise FlightError(
                    f"drone {i + 1}: autopilot left OFFBOARD (mode {s.flight_mode}, "
                    f"armed {s.armed}): its failsafe fired"
                )

    def _wait_sim(self, what: str, pred, sim_s: float, wall_s: float) -> bool:
        """Wait for `pred` at most sim_s of simulated time and wall_s of wall time."""
        t0 = self.sim_time()
        end = time.monotonic() + wall_s
        while not pred():
            if self.sim_time() > t0 + sim_s or time.monotonic() > end:
                self.say(f"warning: {what}: not reached, going on")
                return False
            time.sleep(0.02)
        return True

    def land(self) -> None:
        """Abort path, before disarming: land first (module docstring, steps a and b)."""
        ctrl = self.get_parameter("controller_node").value
        with self.lock:
            diag = self.diag
            alive = time.monotonic() - self.diag_wall < float(
                self.get_parameter("part_timeout_s").value
            )
        if alive and diag is not None and diag.state == ControllerDiagnostics.STATE_DESCEND:
            self.say("landing: controller's controlled descent in progress, waiting for touchdown")

            def touched_down():
                with self.lock:
                    d = self.diag
                return d is not None and max(d.thrust_n, default=0.0) <= self.min_thrust_n + 1e-6

            if self._wait_sim(
                "touchdown", touched_down, float(self.get_parameter("landing_timeout_s").value), 120
            ):
                self.say("landing: touchdown (controller at minimum thrust)")
            return
        # every autopilot to AUTO.LAND now: left to its offboard-loss failsafe, each would fly
        # the last set-point for COM_OF_LOSS_T more (seen: 18 N on every drone after a link
        # loss, a climb from 1.3 to 3 m, then a fall at 3 m/s)
        landing = []
        for r in self.relays:
            try:
                res = self.call(Trigger, f"/{r.name}/land", Trigger.Request(), timeout=5.0)
                ok, why = res.success, res.message
            except FlightError as exc:
                ok, why = False, str(exc)
            if ok:
                landing.append(r.name)
            else:
                self.say(
                    f"landing: {r.name}: AUTO.LAND not confirmed ({why}): its failsafe lands it"
                )
        if landing:
            # the relays stop streaming once the controller is gone; when their autopilot has
            # reported leaving OFFBOARD by then (its next HEARTBEAT, <= 1 s), they know it is
            # landing as commanded, not falling back on its offboard-loss failsafe (otherwise
            # each relay logged that failsafe as an ERROR at the end of every flight)
            names = set(landing)

            def confirmed_left_offboard():
                return self._left_offboard(r for r in self.relays if r.name in names)

            self._wait_sim("AUTO.LAND reported by every autopilot", confirmed_left_offboard, 3.0, 5)
        self.say(
            f"landing: AUTO.LAND commanded to {landing or 'no drone'}; deactivating the "
            "controller: every relay stops streaming (a drone not landing yet lands on its "
            "offboard-loss failsafe)"
        )
        try:
            # short timeout: a crashed controller does not answer (and then streams nothing)
            if self.lifecycle_state(ctrl, timeout=5.0) == "active":
                self.transition(ctrl, Transition.TRANSITION_DEACTIVATE, "deactivate")
        except FlightError as exc:
            self.say(f"warning: {exc} (controller gone: nothing to stop)")

        def none_offboard():
            return self._left_offboard(self.relays)

        if self._wait_sim("every autopilot in its failsafe", none_offboard, 10.0, 120):
            self.say("landing: every autopilot left OFFBOARD (landing)")
        self.wait_touchdown()

    def _left_offboard(self, relays) -> bool:
        """Every one of these relays' autopilots reports not being in OFFBOARD. Only fresh
        statuses count: a drone whose relay is gone (no status for part_timeout_s) cannot be
        confirmed, its autopilot's failsafe acts alone (it gets no set-points either)."""
        t_out = float(self.get_parameter("part_timeout_s").value)
        now = time.monotonic()
        with self.lock:
            return all(
                now - self.status_wall.get(r.drone_index, -math.inf) > t_out
                or not self.status[r.drone_index].offboard_active
                for r in relays
            )

    def _drone_positions(self) -> dict[int, tuple[float, float, float]]:
        """Each relay's drone's own position estimate (DroneStatus.local_position_enu_m) [m],
        when its status and the estimate in it are fresh (part_timeout_s) and finite."""
        t_out = float(self.get_parameter("part_timeout_s").value)
        now = time.monotonic()
        out = {}
        with self.lock:
            for i, s in self.status.items():
                p = s.local_position_enu_m
                xyz = (float(p.x), float(p.y), float(p.z))
                if (
                    now - self.status_wall.get(i, -math.inf) <= t_out
                    and s.local_position_age_s <= t_out
                    and all(math.isfinite(c) for c in xyz)
                ):
                    out[i] = xyz
        return out

    def _fresh_state(self) -> State | None:
        """The newest state estimate, if it is recent (part_timeout_s wall) and not stale."""
        t_out = float(self.get_parameter("part_timeout_s").value)
        with self.lock:
            m, age = self.state, time.monotonic() - self.state_wall
        return m if m is not None and age <= t_out and not m.stale else None

    def _watch_state(self) -> bool:
        """Subscribe to the state estimate again (the subscription ended after the bring-up, for
        its cost) and wait for a fresh one; False when none comes (1 s simulated, 5 s wall)."""
        newest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        with self.lock:
            self.state, self.state_wall = None, -math.inf
            self._state_needed = True
            if self._state_sub is None:
                self._state_sub = self.create_subscription(
                    State, "/fpr/state", self._on_state, newest
                )
        return self._wait_sim(
            "a fresh state estimate", lambda: self._fresh_state() is not None, 1.0, 5.0
        )

    def wait_touchdown(self) -> None:
        """Abort step b's end: until the estimated platform is at rest (module docstring)."""
        t0 = self.sim_time()
        got_one = self._watch_state()
        if not got_one and self._drones_touchdown(t0):
            return
        if not got_one:
            wait = float(self.get_parameter("landing_wait_s").value)
            end = time.monotonic() + 60.0
            while self.sim_time() < t0 + wait and time.monotonic() < end:
                time.sleep(0.02)
            self.say(
                f"landing: no fresh state estimate, touchdown not seen: waited "
                f"{self.sim_time() - t0:.1f} s (simulated, landing_wait_s)"
            )
            return
        detector = self._touchdown_detector(self.bringup_z_m)
        drones = self._touchdown_detector(0.0)  # offsets: the bring-up is at 0
        lost = [False]

        def at_rest() -> bool:
            m = self._fresh_state()
            if m is None:  # the estimate gone mid-landing: the drones' own, as without one
                lost[0] = True
                offset = mean_offset_m(self._drone_positions(), self.bringup_drone_m)
                return drones.update(self.sim_time(), offset)
            p = m.platform.position  # world frame [m]
            return detector.update(self.sim_time(), (p.x, p.y, p.z))

        timeout = float(self.get_parameter("landing_timeout_s").value)
        if self._wait_sim("touchdown", at_rest, timeout, 120):
            m = self._fresh_state()
            z = f" at z = {m.platform.position.z:.2f} m" if m is not None else ""
            if lost[0]:
                z += "; the state estimate was lost: seen from the drones' own estimates"
            t = self.sim_time()
            self.say(
                f"landing: touchdown (platform at rest{z}) at t = {t:.3f} s, "
                f"{t - t0:.1f} s after the landing began (simulated)"
            )

    def _touchdown_detector(self, bringup_z_m: float) -> TouchdownDetector:
        """The touchdown test's parameters, no higher than touchdown_height_margin_m above
        `bringup_z_m` [m] (the platform's height, or 0 for the drones' offsets)."""
        margin = float(self.get_parameter("touchdown_height_margin_m").value)
        return TouchdownDetector(
            speed_max_m_s=float(self.get_parameter("touchdown_speed_m_s").value),
            hold_s=float(self.get_parameter("touchdown_hold_s").value),
            z_max_m=bringup_z_m + margin,
        )

    def _drones_touchdown(self, t0: float) -> bool:
        """No state estimate: the touchdown from the drones' own position estimates, each
        drone's offset from its bring-up position (fpr_bringup.touchdown.mean_offset_m), as
        the platform's would be seen. False when no drone reports one (then landing_wait_s)."""
        if mean_offset_m(self._drone_positions(), self.bringup_drone_m) is None:
            return False
        detector = self._touchdown_detector(0.0)  # offsets: the bring-up is at 0
        last: list[tuple[float, float, float] | None] = [None]

        def at_rest() -> bool:
            last[0] = mean_offset_m(self._drone_positions(), self.bringup_drone_m)
            return detector.update(self.sim_time(), last[0])

        timeout = float(self.get_parameter("landing_timeout_s").value)
        what = "touchdown from the drones' own position estimates (no state estimate)"
        if self._wait_sim(what, at_rest, timeout, 120):
            t = self.sim_time()
            dz = f" {last[0][2]:+.2f} m from their bring-up height," if last[0] else ""
            self.say(
                f"landing: touchdown (drones at rest,{dz} their autopilots' estimates; no state "
                f"estimate) at t = {t:.3f} s, {t - t0:.1f} s after the landing began (simulated)"
            )
        return True

    def land_and_shutdown(self) -> None:
        if self.aborted:
            for r in self.relays:
                # a relay restarted during the flight comes back unconfigured: configure and
                # activate it, so that its status and its disarm get through (the relay accepts
                # arm/disarm only when active; it streams nothing without fresh commands)
                try:
                    if self.lifecycle_state_retry(r.name, 20.0) == "unconfigured":
                        self.transition(r.name, Transition.TRANSITION_CONFIGURE, "configure")
                        self.transition(r.name, Transition.TRANSITION_ACTIVATE, "activate")
                except FlightError as exc:
                    self.say(f"warning: {exc}")
            try:
                self.land()
            except FlightError as exc:
                self.say(f"warning: {exc}")
        for r in self.relays:
            for attempt in range(3):
                try:
                    res = self.call(
                        SetBool, f"/{r.name}/arm", SetBool.Request(data=False), timeout=10.0
                    )
                except FlightError as exc:
                    self.say(f"warning: {r.name}: disarm: {exc}")
                    if "not available" in str(exc):
                        break  # no relay answers there (gone, or never started): nothing to retry
                    continue
                if res.success:
                    self.say(f"{r.name}: disarmed")
                    break
                self.say(f"warning: {r.name}: disarm attempt {attempt + 1} failed: {res.message}")
        for n in reversed(self.graph.lifecycle_nodes()):
            try:
                if self.lifecycle_state(n.name, timeout=5.0) == "active":
                    self.transition(n.name, Transition.TRANSITION_DEACTIVATE, "deactivate")
            except FlightError as exc:
                self.say(f"warning: {exc}")


def positive_seconds(name: str, value: object) -> float:
    """A duration parameter [s] given as int or float, > 0; ValueError naming it otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} = {value!r}: must be a number of seconds")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} = {value!r}: must be finite and > 0 [s]")
    return float(value)


def go_answer(wait_for_go: bool, phase: str) -> tuple[bool, str]:
    """The answer to ~/go (success, message) in a go-gate phase (Director.go_phase)."""
    if not wait_for_go:
        return False, "not waiting for go: wait_for_go is false (the trajectory starts by itself)"
    if phase == "before":
        return True, "go noted: the trajectory starts once the drones are armed and settled"
    if phase == "waiting":
        return True, "go: the trajectory starts now"
    if phase == "given":
        return False, "go was already given"
    return False, "the trajectory has already started"


#: the spin thread's pause once nothing is ready [s] (the main thread polls every 50 ms)
SPIN_PERIOD_S = 0.02
#: set by SIGUSR1 (fpr_fly: a process of the graph died): abort and land, as on any loss
PROCESS_LOST = threading.Event()
#: a gap between two checks of the parts longer than this is the director's own stall [s]
STALL_S = 1.0


def spin_paced(ex: SingleThreadedExecutor, period_s: float = SPIN_PERIOD_S) -> None:
    """ex.spin(), but sleeping period_s whenever no callback is ready: the director watches 200 Hz
    streams it needs at 20 Hz, and waking the executor for each sample cost it ~14 % of a core
    (py-spy: 90 % of that in rclpy's wait set) of a 2-core machine the graph already saturates.
    Service responses wait up to period_s longer. Returns when the executor or the context is
    shut down; a callback's exception ends the thread (check_executor notices)."""
    while True:
        try:
            handler, _, _ = ex.wait_for_ready_callbacks(timeout_sec=0.0)
        except TimeoutException:
            time.sleep(period_s)
            continue
        except (ShutdownException, ExternalShutdownException):
            return
        handler()
        if handler.exception() is not None:
            raise handler.exception()


def main(args: list[str] | None = None) -> None:
    if answer_help(args, "fpr_director", purpose_of(__doc__)):
        return
    # Ctrl-C or SIGTERM unwinds the sequence into the landing below with the context valid
    # (rclpy's own handler invalidated it first: the landing's service calls then failed)
    # one handler from the start: fpr_fly's SIGUSR1 may come while the node is being made, and
    # SIGUSR1's default would kill it
    signal.signal(signal.SIGUSR1, lambda *_: PROCESS_LOST.set())
    print("[director] started", flush=True)  # fpr_fly signals it only from here on
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    interrupt_on_signals()
    node = Director()
    ex = SingleThreadedExecutor()  # cheaper than the multi-threaded one; the main thread only polls
    ex.add_node(node)
    spin = threading.Thread(target=spin_paced, args=(ex,), daemon=True)
    node.spin_thread = spin
    spin.start()
    code = 0
    try:
        node.bring_up()
        node.healthy()
        if node.get_parameter("arm").value:
            node.check_feasibility()
            node.arm_all()
            node.fly()
        node.say("flight complete")
    except FlightError as exc:
        node.say(f"FLIGHT ABORTED: {exc}")
        node.aborted = True
        code = 1
    except KeyboardInterrupt:
        node.say("interrupted (SIGINT/SIGTERM): landing and stopping before leaving")
        code = 130
    finally:
        node.landing = True
        try:
            node.land_and_shutdown()
        except Exception as exc:  # shutdown must not hide the original error
            node.say(f"warning during shutdown: {exc!r}")
        ex.shutdown()
        # the spinning thread must be gone before the interpreter exits, or the C++ side aborts
        # ("terminate called without an active exception", exit -6)
        spin.join(timeout=10.0)
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    sys.exit(code)


if __name__ == "__main__":
    main()
