"""Flight director (`fpr_director`): brings a graph up in a defined order and flies one trajectory.

The sequence, its phases and its landing paths are described in fpr_bringup.flight_sequence
(and docs/operations.md); the landing paths are in fpr_bringup.director_landing.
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
from fpr_bringup.director_landing import Landing
from fpr_bringup.flight_sequence import (
    GOAL_STATE,
    FlightError,
    FlightEvent,
    GoPhase,
    Phase,
    ProcessLost,
    bring_up_transitions,
    flight_event,
    go_answer,
    part_lost,
    positive_seconds,
    progress_line,
)
from fpr_bringup.graph import load_graph
from fpr_common import params
from fpr_common.node_main import answer_help, interrupt_on_signals, purpose_of
from fpr_common.ros import refuse_unknown_parameters
from fpr_msgs.msg import ControllerDiagnostics, DroneStatus, State

#: [s] pauses before the second and third disarm attempt of a relay (they came back to back)
DISARM_RETRY_PAUSE_S = (1.0, 2.0)

_TRANSITION_ID = {
    "configure": Transition.TRANSITION_CONFIGURE,
    "activate": Transition.TRANSITION_ACTIVATE,
    "deactivate": Transition.TRANSITION_DEACTIVATE,
}

# name: (default, [type,] description with units, range[, dynamic typing])
PARAMETERS: dict[str, tuple] = {
    "graph": ("flight", "graph description name/path", None),
    "robot": ("3dsr", "robot description (graph var)", None),
    "trajectory": ("default", "trajectory the controller flies (graph var)", None),
    "feasibility_margin_n": (
        0.0,
        "thrust margin the pre-arm feasibility check requires [N]",
        None,
    ),
    "controller_node": ("fpr_controller", "node name", None),
    "relay_node_prefix": ("relay", "relay k: <prefix><k>", None),
    # dynamic typing: a graph variable typed as YAML gives an int for "240"
    "step_timeout_s": (
        60.0,
        params.F,
        "wall-clock timeout of each bring-up step [s]",
        None,
        True,
    ),
    "flight_timeout_s": (900.0, "wall-clock limit [s]", None),
    "progress_period_s": (5.0, "sim time between prints [s]", None),
    "arm": (True, "arm and fly (false: bring-up only)", None),
    "settle_s": (2.0, "simulated time between arming and the start [s]", None),
    "wait_for_go": (
        False,
        "after settling, hover on the first sample until ~/go is called "
        "(at most flight_timeout_s wall)",
        None,
    ),
    "part_timeout_s": (
        2.0,
        "wall time without a drone's status or controller output -> abort [s]",
        None,
    ),
    "landing_timeout_s": (
        20.0,
        "abort: simulated time allowed for the landing until touchdown [s]",
        None,
    ),
    "landing_wait_s": (
        4.0,
        "abort, neither a fresh state estimate nor the drones' own position estimates to see "
        "the touchdown: simulated time after the failsafes fired before disarming [s]",
        None,
    ),
    "touchdown_speed_m_s": (
        0.05,
        "touchdown: estimated platform's mean speed over the hold below this (it stays within "
        "speed x hold of where it came to rest) [m/s]",
        None,
    ),
    "touchdown_hold_s": (0.5, "touchdown: ... for this long (simulated time) [s]", None),
    "touchdown_height_margin_m": (
        0.2,
        "touchdown: ... and the estimated platform no higher than this above its height at the "
        "bring-up (on the ground or its stand) [m]: a climb's apex is at rest for a moment too",
        None,
    ),
}


class Director(Landing, Node):
    """The flight director node (module docstring); its landing paths are Landing's."""

    def __init__(self) -> None:
        super().__init__("fpr_director")
        params.declare(self, params.from_table(PARAMETERS))
        refuse_unknown_parameters(self)  # ValueError: a misspelt parameter is not ignored
        self.phase = Phase.BRING_UP
        #: one client per service, created at its first call and kept (Director.call)
        self._service_clients: dict[str, object] = {}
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
        #: nodes whose services were not there at all in the landing and shutdown: not asked
        #: again (each call waited its timeout)
        self.unreachable: set[str] = set()
        #: arm_all began (OFFBOARD, then arm): from then on a drone not heard lately may be
        #: armed, and the landing addresses it (flight_sequence.drones_to_land)
        self.arming_began = False
        #: the go gate (wait_for_go)
        self.go_phase = GoPhase.BEFORE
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
                self.go_phase = GoPhase.GIVEN
                self._go.set()
        self.say(f"go requested: {res.message}")
        return res

    # ------------------------------------------------------------------------------- helpers
    def say(self, text: str) -> None:
        try:
            print(f"[director] {text}", flush=True)
        except (BrokenPipeError, ValueError):
            pass  # fpr_fly is gone (its log has the rest): the landing goes on all the same

    def call(self, srv_type, name: str, request, timeout: float | None = None, lost=None):
        """Call service `name` and wait for its answer (timeout [s], default step_timeout_s).
        One client per service, created at its first call and kept: a new client per call made
        DDS match its reader again each time, and an answer sent before that was lost. An
        answer that does not come is `lost()`'s to tell (the response it stands for, or None),
        else FlightError."""
        cli = self._service_clients.get(name)
        if cli is None:
            cli = self._service_clients[name] = self.create_client(srv_type, name)
        t = self.timeout if timeout is None else timeout
        end = time.monotonic() + t
        # in short waits: a lost process must abort at once, not after the service's timeout
        while not cli.wait_for_service(timeout_sec=min(0.1, t)):
            self.check_executor()
            if time.monotonic() > end:
                raise FlightError(f"service {name} not available after {t:.0f} s")
        fut = cli.call_async(request)
        end = time.monotonic() + t
        while not fut.done():
            self.check_executor()
            if time.monotonic() > end:
                cli.remove_pending_request(fut)  # a late answer is dropped, not kept for ever
                res = None if lost is None else lost()
                if res is not None:
                    return res
                raise FlightError(f"service {name} did not answer within {t:.0f} s")
            time.sleep(0.01)
        return fut.result()

    def check_executor(self) -> None:
        """Fail at once, not on a timeout, when the spinning thread has died or the runner said
        (SIGUSR1) that a process of the graph died; the latter once, so the landing goes on."""
        if self.spin_thread is not None and not self.spin_thread.is_alive():
            raise FlightError("the director's executor thread died (its traceback is above)")
        if PROCESS_LOST.is_set() and not self.phase.landing:
            self.phase = Phase.LANDING
            raise ProcessLost("a process of the graph died (fpr_fly names it above)")

    def wait_for(self, what: str, pred, timeout: float | None = None) -> None:
        t = self.timeout if timeout is None else timeout
        end = time.monotonic() + t
        while not pred():
            self.check_executor()
            if time.monotonic() > end:
                raise FlightError(f"timed out after {t:.0f} s waiting for {what}")
            time.sleep(0.02)

    def transition(self, node: str, label: str) -> None:
        """Lifecycle transition `label` (GOAL_STATE's keys) of `node`; FlightError if refused."""
        req = ChangeState.Request()
        req.transition = Transition(id=_TRANSITION_ID[label])
        note = []

        def lost() -> ChangeState.Response | None:
            # a response can be lost while DDS still matches a client's reader ("failed to send
            # response (timeout)" in the node's log): the state tells
            if self.lifecycle_state_retry(node, 10.0) == GOAL_STATE[label]:
                note.append(" (its answer was lost; the state says so)")
                return ChangeState.Response(success=True)
            return None

        res = self.call(ChangeState, f"/{node}/change_state", req, lost=lost)
        if not res.success:
            raise FlightError(f"{node}: transition {label} refused (see that node's log)")
        self.say(f"{node}: {label} ok{''.join(note)}")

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
            except ProcessLost:
                raise
            except FlightError:
                if time.monotonic() > end:
                    raise

    def sim_time(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # --------------------------------------------------------------------------------- flight
    def bring_up(self) -> None:
        self.phase = Phase.BRING_UP
        for n in self.graph.lifecycle_nodes():
            # retried every 2 s: a first answer can be lost while DDS matches
            label = self.lifecycle_state_retry(n.name, self.timeout)
            try:
                steps = bring_up_transitions(label)
            except ValueError as exc:
                raise FlightError(f"{n.name} {exc}") from None
            for step in steps:
                self.transition(n.name, step)

    def healthy(self) -> None:
        self.phase = Phase.HEALTH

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
        self.phase = Phase.ARMING
        self.arming_began = True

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
            # a real PX4 answers TEMPORARILY_REJECTED until its estimator has converged on the
            # vision it is fed (seconds after boot): retry that within the step timeout
            end = time.monotonic() + self.timeout
            while True:
                res = self.call(SetBool, f"/{r.name}/arm", SetBool.Request(data=True))
                if res.success:
                    break
                if "TEMPORARILY_REJECTED" not in res.message or time.monotonic() > end:
                    raise FlightError(f"{r.name}: arming refused: {res.message}")
                time.sleep(0.5)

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
        self.phase = Phase.GO_GATE
        # let the drones settle on their hover attitude after the release (simulated time)
        t_arm = self.sim_time()
        settle = float(self.get_parameter("settle_s").value)
        self.wait_for(f"{settle} s of settling", lambda: self.sim_time() >= t_arm + settle)
        if self.get_parameter("wait_for_go").value:
            self.wait_go()
        with self.lock:
            self.go_phase = GoPhase.STARTED
        res = self.call(Trigger, f"/{ctrl}/start_trajectory", Trigger.Request())
        if not res.success:
            raise FlightError(f"trajectory refused: {res.message}")
        self.phase = Phase.FLIGHT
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
                wall = time.monotonic() - wall0
                self.say(progress_line(diag.trajectory_time_s, wall, diag.error, diag.thrust_n))
            event = flight_event(None if diag is None else diag.state, holding)
            if event is FlightEvent.FINISHED:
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
            if event is FlightEvent.HOLD_ENTERED:
                self.say(
                    f"controller in HOLD at t = {diag.trajectory_time_s:.2f} s: {diag.message}"
                )
            elif event is FlightEvent.HOLD_LEFT:
                self.say(f"controller back to tracking at t = {diag.trajectory_time_s:.2f} s")
            holding = diag is not None and diag.state == ControllerDiagnostics.STATE_HOLD
            if event is FlightEvent.DESCEND:
                raise FlightError(f"controller in DESCEND (controlled descent): {diag.message}")
            self.check_parts()
            if time.monotonic() > limit:
                raise FlightError("flight did not finish within flight_timeout_s")
            time.sleep(0.05)

    def wait_go(self) -> None:
        """Hover on the first sample until ~/go, watching the parts as in flight."""
        with self.lock:
            if self.go_phase == GoPhase.BEFORE:
                self.go_phase = GoPhase.WAITING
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
        drones = [(r.drone_index, r.name) for r in self.relays]
        why = part_lost(diag_age, status, ages, drones, t_out)
        if why is not None:
            raise FlightError(why)

    def land_and_shutdown(self) -> None:
        # only drones that may be in the air: after an abort in the bring-up nothing is landed
        # or disarmed (an unreachable relay cost each call its timeout: minutes)
        targets = self.landing_targets()
        gone = self.unreachable  # relays found unreachable: not asked again
        if self.aborted and not targets:
            self.say("landing: no drone armed (none reported armed, arming not begun): none landed")
        elif self.aborted:
            until = time.monotonic() + 20.0  # for a restarted relay; one shared wait, not each
            for r in self.relays:
                if r.name not in targets:
                    continue
                # a relay restarted during the flight comes back unconfigured: configure and
                # activate it, so that its status and its disarm get through (the relay accepts
                # arm/disarm only when active; it streams nothing without fresh commands)
                try:
                    left_s = max(2.0, until - time.monotonic())
                    if self.lifecycle_state_retry(r.name, left_s) == "unconfigured":
                        self.transition(r.name, "configure")
                        self.transition(r.name, "activate")
                except FlightError as exc:  # not even its state within the wait: gone
                    self.say(f"warning: {exc}")
                    gone.add(r.name)
            try:
                self.land()
            except FlightError as exc:
                self.say(f"warning: {exc}")
        self.phase = Phase.SHUTDOWN
        for r in self.relays:
            if r.name in gone or (r.name not in targets and not self.arming_began):
                continue
            for attempt in range(3):
                if attempt:  # PX4's land detector may still say "not landed": give it time
                    time.sleep(DISARM_RETRY_PAUSE_S[attempt - 1])
                try:
                    res = self.call(
                        SetBool, f"/{r.name}/arm", SetBool.Request(data=False), timeout=10.0
                    )
                except FlightError as exc:
                    self.say(f"warning: {r.name}: disarm: {exc}")
                    if "not available" in str(exc) or self.relay_silent(r):
                        gone.add(r.name)
                        break  # no relay answers there (gone, or never started): nothing to retry
                    continue
                if res.success:
                    self.say(f"{r.name}: disarmed")
                    break
                self.say(f"warning: {r.name}: disarm attempt {attempt + 1} failed: {res.message}")
        for n in reversed(self.graph.lifecycle_nodes()):
            if n.name in gone:
                continue
            try:  # a node alive answers in ms (its client matched at the bring-up)
                if self.lifecycle_state(n.name, timeout=2.0) == "active":
                    self.transition(n.name, "deactivate")
            except FlightError as exc:
                self.say(f"warning: {exc}")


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
    if answer_help(args, "fpr_director", purpose_of(__doc__), params.from_table(PARAMETERS)):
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
        node.aborted = True  # it lands as on an abort: disarmed in the air, a drone falls
        code = 130
    finally:
        node.phase = max(node.phase, Phase.LANDING)
        try:
            node.land_and_shutdown()
            node.phase = Phase.DONE
        except Exception as exc:  # shutdown must not hide the original error
            node.say(f"warning during shutdown: {exc!r}")
        ex.shutdown()
        # the spinning thread must be gone before the interpreter exits, or the C++ side aborts
        # ("terminate called without an active exception", exit -6)
        spin.join(timeout=10.0)
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    # a late SIGUSR1 (fpr_fly: another death) ignored: the interpreter's exit puts back the
    # default action, which would kill us (exit -10) after a clean landing
    signal.signal(signal.SIGUSR1, signal.SIG_IGN)
    sys.exit(code)


if __name__ == "__main__":
    main()
