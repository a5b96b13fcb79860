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
import traceback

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

from fpr_bringup.director_landing import Landing
from fpr_bringup.flight_rules import (
    GOAL_STATE,
    FlightError,
    GoPhase,
    Phase,
    ProcessLost,
    go_answer,
    positive_seconds,
)
from fpr_bringup.flight_sequence import (
    EXECUTOR_DIED,
    PROCESS_DIED,
    ControllerObs,
    Do,
    DroneObs,
    FlightSequence,
    Observations,
    Request,
    Result,
    SequenceConfig,
)
from fpr_bringup.graph import load_graph
from fpr_common import params
from fpr_common.node_main import answer_help, interrupt_on_signals, purpose_of
from fpr_common.qos import READER_DEPTH
from fpr_common.ros import (
    declare_stamp_window,
    refuse_unknown_parameters,
    stamp_window_help,
    take_queued,
)
from fpr_common.stamp_window import newest_accepted, stamp_s
from fpr_msgs.msg import ControllerDiagnostics, DroneStatus, State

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


#: the director's /fpr/state reader: best effort (a 20 Hz watcher of a 200 Hz stream), a queue of
#: READER_DEPTH so that a second publisher's state cannot take the graph's own place unjudged
STATE_READER_QOS = QoSProfile(depth=READER_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)


class Director(Landing, Node):
    """The flight director node (module docstring); its landing paths are Landing's."""

    def __init__(self) -> None:
        super().__init__("fpr_director")
        params.declare(self, params.from_table(PARAMETERS))
        #: judges the state estimates' stamps (the bring-up height, the touchdown)
        self.stamp_window = declare_stamp_window(self)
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
        # the controller's 200 Hz diagnostics: only the newest sample matters to a 20 Hz watcher,
        # and with the paced spin (spin_paced) the older ones are dropped by DDS, never
        # deserialised here
        newest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._state_needed = True
        self.spin_thread: threading.Thread | None = None  # set by main()
        self._state_sub = self.create_subscription(
            State, "/fpr/state", self._on_state, STATE_READER_QOS
        )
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
            # every queued state judged, the newest accepted kept: a stranger's cannot stand in
            batch = [m, *take_queued(self._state_sub)]
            now = self.get_clock().now().nanoseconds * 1e-9
            k = newest_accepted(self.stamp_window, [stamp_s(x.header.stamp) for x in batch], now)
            if self.stamp_window.new_rejections():
                self.get_logger().warning(
                    f"state rejected: {self.stamp_window.last_rejection}",
                    throttle_duration_sec=1.0,
                )
            if k is not None:
                self.state = batch[k]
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
        (SIGUSR1) that a process of the graph died; the latter only before the landing (the
        sequence then aborts and lands, and the landing goes on)."""
        if self.spin_thread is not None and not self.spin_thread.is_alive():
            raise FlightError(EXECUTOR_DIED)
        if PROCESS_LOST.is_set() and not self.phase.landing:
            raise ProcessLost(PROCESS_DIED)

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
                raise  # an abort, not a lost answer
            except FlightError:
                if time.monotonic() > end:
                    raise

    def sim_time(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------------- the sequence
    def sequence_config(self) -> SequenceConfig:
        """The sequence's graph, durations and switches, from the parameters."""

        def p(name: str):
            return self.get_parameter(name).value

        return SequenceConfig(
            lifecycle_nodes=[n.name for n in self.graph.lifecycle_nodes()],
            relays=[(r.drone_index, r.name) for r in self.relays],
            controller=p("controller_node"),
            step_timeout_s=self.timeout,
            flight_timeout_s=float(p("flight_timeout_s")),
            part_timeout_s=float(p("part_timeout_s")),
            settle_s=float(p("settle_s")),
            progress_period_s=float(p("progress_period_s")),
            arm=bool(p("arm")),
            wait_for_go=bool(p("wait_for_go")),
            go_name=f"{self.get_fully_qualified_name()}/go",
        )

    def run(self) -> int:
        """Fly the sequence (flight_sequence.FlightSequence) until its exit code: observe, step,
        do its actions. SIGINT/SIGTERM (KeyboardInterrupt) is an observation; once the sequence
        lands after an abort or shuts down, it is raised."""
        seq = FlightSequence(self.sequence_config())
        result, interrupted = None, False
        while True:
            try:
                act = seq.step(self.observe(result, interrupted))
                result, interrupted = None, False
                self.phase = act.phase
                for line in act.say:
                    self.say(line)
                if act.go_phase is not None:
                    with self.lock:
                        self.go_phase = self.go_phase.advanced(act.go_phase)
                if act.exit_code is not None:
                    return act.exit_code
                if act.request is not None:
                    result = self.execute(act.request)
                if act.sleep_s > 0:
                    time.sleep(act.sleep_s)
            except KeyboardInterrupt:
                if not seq.interruptible:
                    raise
                result, interrupted = None, True

    def observe(self, result: Result | None, interrupted: bool = False) -> Observations:
        """The sequence's observations now, from the newest messages."""
        now = time.monotonic()
        with self.lock:
            drones = {
                i: DroneObs(
                    link=s.link,
                    armed=bool(s.armed),
                    offboard_active=bool(s.offboard_active),
                    streaming=bool(s.streaming),
                    flight_mode=s.flight_mode,
                    age_s=now - self.status_wall[i],
                    ready_to_arm=bool(s.ready_to_arm),
                )
                for i, s in self.status.items()
            }
            d = self.diag
            controller = None
            if d is not None:
                controller = ControllerObs(
                    state=d.state,
                    age_s=now - self.diag_wall,
                    trajectory_time_s=d.trajectory_time_s,
                    message=d.message,
                    error=tuple(d.error),
                    thrust_n=tuple(d.thrust_n),
                )
            estimate_ok = self.state is not None and not self.state.stale
        return Observations(
            wall_s=now,
            sim_s=self.sim_time(),
            drones=drones,
            controller=controller,
            estimate_ok=estimate_ok,
            go=self._go.is_set(),
            process_lost=PROCESS_LOST.is_set(),
            executor_alive=self.spin_thread is None or self.spin_thread.is_alive(),
            interrupted=interrupted,
            result=result,
        )

    def execute(self, r: Request) -> Result:
        """Do one request of the sequence. A call that fails (FlightError), or anything else
        that raises (its traceback printed), is the Result's error."""
        try:
            return self._execute(r)
        except FlightError as exc:
            return Result(False, error=str(exc))
        except Exception as exc:  # not ours to swallow quietly, but the sequence must land
            traceback.print_exc()
            return Result(False, error=f"{r.do} {r.target}: {exc!r} (traceback above)")

    def _execute(self, r: Request) -> Result:
        node = f"/{r.target}"
        match r.do:
            case Do.GET_STATE:
                if r.retry_s is not None:
                    return Result(True, self.lifecycle_state_retry(r.target, r.retry_s))
                return Result(True, self.lifecycle_state(r.target, r.timeout_s))
            case Do.TRANSITION:
                self.transition(r.target, r.transition)
                return Result(True)
            case Do.SET_OFFBOARD | Do.START_TRAJECTORY:
                res = self.call(Trigger, f"{node}/{r.do}", Trigger.Request(), r.timeout_s)
            case Do.ARM | Do.DISARM:
                req = SetBool.Request(data=r.do is Do.ARM)
                res = self.call(SetBool, f"{node}/arm", req, r.timeout_s)
            case Do.FEASIBILITY:
                return self.feasibility()
            case Do.KEEP_PLATFORM:
                with self.lock:
                    #: platform height at the bring-up [m, world z]: the touchdown is no higher
                    self.bringup_z_m = float(self.state.platform.position.z)
                # only the bring-up needs the state: at 200 Hz, with its covariance, it cost the
                # director a tenth of a CPU for the whole flight, on a machine the lockstep
                # chain shares
                self._state_needed = False
                return Result(True)
            case Do.KEEP_DRONES:
                self.bringup_drone_m = self._drone_positions()
                return Result(True)
            case Do.LAND:
                self.land(r.drones)
                return Result(True)
            case _:
                raise ValueError(f"unknown request {r.do!r}")
        return Result(bool(res.success), res.message)

    def feasibility(self) -> Result:
        """Before arming: the model's thrusts along the whole trajectory (fpr_controller's
        check) within every drone's limits; not ok: the refusal, naming drone, time, margin."""
        from fpr_controller.feasibility import preflight

        rep = preflight(
            self.get_parameter("robot").value,
            self.get_parameter("trajectory").value,
            float(self.get_parameter("feasibility_margin_n").value),
        )
        why = rep.refusal()
        return Result(True, rep.message()) if why is None else Result(False, why)


#: the spin thread's pause once nothing is ready [s] (the main thread polls every 50 ms)
SPIN_PERIOD_S = 0.02
#: set by SIGUSR1 (fpr_fly: a process of the graph died): abort and land, as on any loss
PROCESS_LOST = threading.Event()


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
    rows = params.from_table(PARAMETERS) + stamp_window_help()
    if answer_help(args, "fpr_director", purpose_of(__doc__), rows):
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
    code = 1
    try:
        code = node.run()
    finally:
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
