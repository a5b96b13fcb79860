"""The flight director's sequence as a pure machine (no rclpy): `FlightSequence.step(observations)
-> actions`, with its phases, the go gate, what a controller diagnostic means for the flight,
when a part is lost, how to bring a lifecycle node up. fpr_bringup.director_node
(fpr_director) gathers the observations, calls `step`, and executes the actions (the service
calls, the landing of fpr_bringup.director_landing, the prints); see also docs/operations.md.

Sequence (each step bounded by a wall-clock timeout; any failure lands first, then exits 1):
  1. configure, then activate, every managed (lifecycle) node of the graph in its startup_order
     (simulator/autopilots, MOCAP, estimator, relays, controller);
  2. wait until every part reports healthy: a fresh, non-stale state estimate and every relay
     linked to its autopilot;
  3. with set-points already streaming (controller active, relays active), switch every
     autopilot to OFFBOARD; once every autopilot reports its pre-arm checks passing, arm them
     back to back (all or none: a drone whose arm is still refused ARM_SPREAD_LIMIT_S after
     the first was armed aborts the flight, which lands the armed ones);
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
  b. otherwise: command every autopilot that may be in the air (`drones_to_land`: its last
     status armed, or arming begun and its state unknown) to AUTO.LAND through its relay
     (`~/land`; a relay not there is not asked again in the landing and shutdown), wait until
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
from collections.abc import Callable, Generator, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

from fpr_bringup.arming import arm_refusal
from fpr_bringup.flight_rules import (
    CONTROLLER_HOLD,
    FlightError,
    FlightEvent,
    GoPhase,
    Phase,
    bring_up_transitions,
    drones_to_land,
    flight_event,
    part_lost,
    positive_seconds,
    progress_line,
)

# ------------------------------------------------------------------------- the machine
#: a gap between two checks of the parts longer than this is the director's own stall [s]
STALL_S = 1.0
#: [s] pauses before the second, third and fourth disarm attempt of a relay (not back to
#: back), in the graph's time (simulated in a lockstep flight): PX4's land detector says
#: "landed" about 2.5 s of its time after a touchdown (LNDMC_TRIG_TIME hysteresis chain on low
#: thrust) and refuses a disarm before ("Disarming denied: not landed"); it then disarms by
#: itself COM_DISARM_LAND (2 s) later, which a retry also sees
DISARM_RETRY_PAUSE_S = (1.0, 2.0, 4.0)
#: [s wall] the longest a disarm pause waits, should the graph's clock stop
DISARM_PAUSE_WALL_LIMIT_S = 30.0
#: [s] the pause between two looks while waiting for a condition; in the go gate and in flight
WAIT_PERIOD_S, WATCH_PERIOD_S = 0.02, 0.05
#: [s] the pause before OFFBOARD or arming is asked again after a refusal
RETRY_PAUSE_S = 0.5
#: [s] of the graph's clock: the longest a drone may stay armed while another's arm is still
#: refused (all or none, see FlightSequence._arm); then the sequence aborts and lands them
ARM_SPREAD_LIMIT_S = 1.0
#: the abort reasons the node's own checks give too (director_node.check_executor)
EXECUTOR_DIED = "the director's executor thread died (its traceback is above)"
PROCESS_DIED = "a process of the graph died (fpr_fly names it above)"
LINK_OK = 0  # fpr_msgs/DroneStatus.LINK_OK


class Do(StrEnum):
    """What a `Request` asks the node to do; its `Result` comes back in the next observations."""

    GET_STATE = "get_state"  # target's lifecycle state label -> Result.message
    TRANSITION = "transition"  # target's lifecycle transition `transition`
    SET_OFFBOARD = "set_offboard"  # relay target: its autopilot to OFFBOARD
    ARM = "arm"  # relay target: arm its drone
    DISARM = "disarm"  # relay target: disarm its drone
    START_TRAJECTORY = "start_trajectory"  # controller target
    FEASIBILITY = "feasibility"  # the pre-arm check: ok, else message = the refusal
    KEEP_PLATFORM = "keep_platform"  # keep the estimated platform's height as the bring-up's
    KEEP_DRONES = "keep_drones"  # keep each drone's own position estimate as the bring-up's
    LAND = "land"  # the landing paths (director_landing.Landing.land)


@dataclass(frozen=True)
class Request:
    """One thing for the node to do (a service call, mostly) before it observes again.
    timeout_s: the call's answer timeout [s wall] (None: step_timeout_s); retry_s: GET_STATE
    asked again for this long [s wall] (None: once); drones: LAND's relays, those whose drone
    may be in the air (drones_to_land, decided here and nowhere else)."""

    do: Do
    target: str = ""
    transition: str | None = None
    timeout_s: float | None = None
    retry_s: float | None = None
    drones: tuple[str, ...] = ()


@dataclass(frozen=True)
class Result:
    """The outcome of a Request: ok (the service's success), its message (for GET_STATE the
    state's label), or error: why the call itself failed (no service, no answer, refused
    transition), then ok is False."""

    ok: bool
    message: str = ""
    error: str | None = None


@dataclass(frozen=True)
class DroneObs:
    """One drone's newest DroneStatus as the director sees it; age_s [s wall] since it came;
    ready_to_arm: its autopilot's pre-arm checks pass."""

    link: int
    armed: bool
    offboard_active: bool
    streaming: bool
    flight_mode: str
    age_s: float
    ready_to_arm: bool = False


@dataclass(frozen=True)
class ControllerObs:
    """The controller's newest diagnostics; age_s [s wall] since they came."""

    state: int
    age_s: float
    trajectory_time_s: float = 0.0
    message: str = ""
    error: Sequence[float] = ()  # tracking error (x, y, z [m], ...)
    thrust_n: Sequence[float] = ()  # each drone's commanded thrust [N]


@dataclass(frozen=True)
class Observations:
    """What the director knows at one moment. wall_s: monotonic clock [s]; sim_s: simulated
    time [s]; drones: drone index -> DroneObs, only those heard from; estimate_ok: a state
    estimate came and the newest is not stale; go: ~/go was accepted; process_lost: fpr_fly
    said (SIGUSR1) a process of the graph died; interrupted: SIGINT/SIGTERM; result: the answer
    to the last Request (None when the last action asked nothing)."""

    wall_s: float
    sim_s: float = 0.0
    drones: Mapping[int, DroneObs] = field(default_factory=dict)
    controller: ControllerObs | None = None
    estimate_ok: bool = False
    go: bool = False
    process_lost: bool = False
    executor_alive: bool = True
    interrupted: bool = False
    result: Result | None = None


@dataclass(frozen=True)
class Actions:
    """What the node does after one step, in order: print `say` (each line after
    "[director] "), move its go gate forward to `go_phase`, do `request` and give its Result in
    the next observations, then sleep `sleep_s` [s wall] before observing again. exit_code:
    the sequence is over, the director exits with it."""

    phase: Phase
    say: tuple[str, ...] = ()
    request: Request | None = None
    sleep_s: float = 0.0
    go_phase: GoPhase | None = None
    exit_code: int | None = None


@dataclass(frozen=True)
class SequenceConfig:
    """The director's sequence: its graph (lifecycle nodes in startup order; relays as (drone
    index, node name)), controller node, durations [s wall unless said] and switches."""

    lifecycle_nodes: Sequence[str]
    relays: Sequence[tuple[int, str]]
    controller: str = "fpr_controller"
    step_timeout_s: float = 60.0
    flight_timeout_s: float = 900.0
    part_timeout_s: float = 2.0
    settle_s: float = 2.0  # simulated
    progress_period_s: float = 5.0  # simulated (trajectory time)
    arm: bool = True
    wait_for_go: bool = False
    go_name: str = "/fpr_director/go"

    def __post_init__(self) -> None:
        for name in ("step_timeout_s", "flight_timeout_s", "part_timeout_s", "progress_period_s"):
            positive_seconds(name, getattr(self, name))
        if not (isinstance(self.settle_s, int | float) and 0 <= self.settle_s < math.inf):
            raise ValueError(f"settle_s = {self.settle_s!r}: must be finite and >= 0 [s]")
        indices = [i for i, _ in self.relays]
        if len(set(indices)) != len(indices):
            raise ValueError(f"relays {list(self.relays)}: a drone index twice")


#: what the sequence's generators yield: a Request, or a pause [s wall] before looking again
_Step = Request | float
_Gen = Generator[_Step, Observations, None]


class FlightSequence:
    """The director's sequence (module docstring): feed `step` the observations, do its actions.

    The sequence is written as generators that yield a Request or a pause and receive the next
    observations; an abort is a FlightError raised in them. Ordinary ends: the trajectory
    finished and the drones landed (exit 0), arm false after the bring-up (0), an abort (land
    first; 1), an interrupt (disarm and deactivate; 130)."""

    def __init__(self, config: SequenceConfig) -> None:
        self.config = config
        self.phase = Phase.BRING_UP
        self.aborted = False
        self.exit_code = 0
        self.obs: Observations | None = None
        self._said: list[str] = []
        self._go_phase: GoPhase | None = None
        self._gen: _Gen = self._flight()
        self._started = False  # next() has started _gen
        #: OFFBOARD or arm was asked: a drone not heard lately may then be in the air
        self._arming_began = False
        self._ending = False
        self._finished = False
        #: the last check of the parts, and the end of the director's last stall (no check for
        #: more than STALL_S: starved of CPU, stopped) [s wall]: after a stall every part has
        #: part_timeout_s again to be heard, its messages may still be on their way in
        self._checked_wall = -math.inf
        self._resumed_wall = -math.inf

    @property
    def interruptible(self) -> bool:
        """An interrupt still ends the sequence its own way (not yet landing after an abort,
        nor shutting down)."""
        return not self._ending

    def step(self, obs: Observations) -> Actions:
        """One step: the actions for these observations (see Actions)."""
        if self._finished:
            raise RuntimeError("the flight sequence is over: step called after its exit code")
        self.obs = obs
        if not self._ending:
            self._check_interrupts(obs)
        try:
            item = self._advance(obs)
        except FlightError as exc:
            self._abort(str(exc))
            item = self._advance(obs)
        return self._actions(item)

    # -------------------------------------------------------------------------- the engine
    def say(self, text: str) -> None:
        self._said.append(text)

    def _check_interrupts(self, obs: Observations) -> None:
        """Before the end sequence: an interrupt, a dead executor, a lost process end it."""
        if obs.interrupted:
            self.say("interrupted (SIGINT/SIGTERM): landing and stopping before leaving")
            self.exit_code = 130
            # lands as an abort does: a drone disarmed in the air falls
            self._start_ending(aborted=False, land=self._arming_began)
        elif not obs.executor_alive:
            self._abort(EXECUTOR_DIED)
        elif obs.process_lost and not self.phase.landing:
            self._abort(PROCESS_DIED)

    def _abort(self, reason: str) -> None:
        self.say(f"FLIGHT ABORTED: {reason}")
        self.exit_code = 1
        self._start_ending(aborted=True)

    def _start_ending(self, aborted: bool, land: bool | None = None) -> None:
        self.aborted = aborted
        self.phase = max(self.phase, Phase.LANDING)
        self._gen.close()
        self._gen = self._end(aborted if land is None else land)
        self._ending = True
        self._started = False

    def _advance(self, obs: Observations) -> _Step | None:
        """The generator's next item, None once it is over; started with next(), then sent
        the observations."""
        try:
            if not self._started:
                self._started = True
                return next(self._gen)
            return self._gen.send(obs)
        except StopIteration:
            if self._ending:
                return None
            self.say("flight complete")
            self._start_ending(aborted=False)
            return self._advance(obs)

    def _actions(self, item: _Step | None) -> Actions:
        said, self._said = tuple(self._said), []
        go, self._go_phase = self._go_phase, None
        if item is None:
            self._finished = True
            self.phase = Phase.DONE
            return Actions(self.phase, said, go_phase=go, exit_code=self.exit_code)
        if isinstance(item, Request):
            self._arming_began = self._arming_began or item.do in (Do.SET_OFFBOARD, Do.ARM)
            return Actions(self.phase, said, request=item, go_phase=go)
        return Actions(self.phase, said, sleep_s=float(item), go_phase=go)

    def _ask(self, request: Request) -> Generator[_Step, Observations, Result]:
        """Yield a request, return its Result (a missing one is an error)."""
        obs = yield request
        if obs.result is None:
            return Result(False, error=f"{request.do} {request.target}: no result")
        return obs.result

    def _call(self, request: Request) -> Generator[_Step, Observations, Result]:
        """_ask, and abort (FlightError) when the call itself failed."""
        res = yield from self._ask(request)
        if res.error is not None:
            raise FlightError(res.error)
        return res

    def _wait_for(
        self, what: str, pred: Callable[[Observations], bool], timeout_s: float | None = None
    ) -> _Gen:
        t = self.config.step_timeout_s if timeout_s is None else timeout_s
        end = self.obs.wall_s + t
        while not pred(self.obs):
            if self.obs.wall_s > end:
                raise FlightError(f"timed out after {t:.0f} s waiting for {what}")
            yield WAIT_PERIOD_S

    # ------------------------------------------------------------------------ the sequence
    def _flight(self) -> _Gen:
        yield from self._bring_up()
        yield from self._health()
        if self.config.arm:
            yield from self._arm()
            yield from self._go_gate()
            yield from self._fly()

    def _bring_up(self) -> _Gen:
        self.phase = Phase.BRING_UP
        for name in self.config.lifecycle_nodes:
            # retried: a first answer can be lost while DDS matches
            req = Request(Do.GET_STATE, name, retry_s=self.config.step_timeout_s)
            label = (yield from self._call(req)).message
            try:
                steps = bring_up_transitions(label)
            except ValueError as exc:
                raise FlightError(f"{name} {exc}") from None
            for label in steps:
                yield from self._call(Request(Do.TRANSITION, name, label))

    def _health(self) -> _Gen:
        self.phase = Phase.HEALTH
        yield from self._wait_for("a fresh state estimate on /fpr/state", lambda o: o.estimate_ok)
        yield from self._call(Request(Do.KEEP_PLATFORM))
        for i, _name in self.config.relays:

            def linked(o: Observations, i: int = i) -> bool:
                return (d := o.drones.get(i)) is not None and d.link == LINK_OK

            yield from self._wait_for(f"drone {i + 1} linked to its autopilot", linked)
        yield from self._call(Request(Do.KEEP_DRONES))
        self.say("all parts healthy")

    def _arm(self) -> _Gen:
        """The pre-arm feasibility check, then OFFBOARD and arm every drone."""
        res = yield from self._call(Request(Do.FEASIBILITY))
        if not res.ok:
            raise FlightError(f"refusing to arm: {res.message}")
        self.say("pre-arm feasibility: " + res.message)
        self.phase = Phase.ARMING
        relays = self.config.relays

        def streaming(o: Observations) -> bool:
            return all((d := o.drones.get(i)) is not None and d.streaming for i, _ in relays)

        yield from self._wait_for("every relay streaming set-points", streaming)
        for _i, name in relays:
            # PX4 takes OFFBOARD only after set-points have streamed for a while: retry until
            # the relay (which knows PX4's rule) accepts, within the step timeout
            end = self.obs.wall_s + self.config.step_timeout_s
            while not (res := (yield from self._call(Request(Do.SET_OFFBOARD, name)))).ok:
                if self.obs.wall_s > end:
                    raise FlightError(f"{name}: OFFBOARD refused: {res.message}")
                yield RETRY_PAUSE_S

        # All or none: PX4 takes the controller's hover-level set-points from the moment it
        # arms, and its land detector calls it airborne at once (thrust above its minimum), so
        # a drone armed while another's arm is refused pulls its leg alone (on the robot) or,
        # held on the simulator's stand, winds up its rate integrators (PX4 SITL: 0.09 of the
        # 0.42 limit in 0.7 s). No drone is armed before every autopilot reports its pre-arm
        # checks passing; then all are armed back to back.
        def ready(o: Observations) -> bool:
            return all((d := o.drones.get(i)) is not None and d.ready_to_arm for i, _ in relays)

        # PX4 SITL's EKF2 needs ~5 s of simulated time after boot, a minute of wall time when
        # the lockstep runs at 0.08 x: step_timeout_s per drone, the arm retries' budget before
        limit_s = self.config.step_timeout_s * len(relays)
        yield from self._wait_for("every autopilot ready to arm (pre-arm checks)", ready, limit_s)
        self.say("every autopilot ready to arm")
        armed: list[str] = []
        t_first = math.inf  # graph time of the first accepted arm [s]
        for i, name in relays:
            d = self.obs.drones.get(i)
            why = arm_refusal(d, math.inf if d is None else d.age_s, self.config.part_timeout_s)
            if why is not None:
                raise FlightError(f"{name}: not armed: {why}")
            # a real PX4 answers TEMPORARILY_REJECTED until its estimator has converged on the
            # vision it is fed (seconds after boot): retried within the step timeout while no
            # drone is armed, for ARM_SPREAD_LIMIT_S of the graph's clock once one is
            end = self.obs.wall_s + self.config.step_timeout_s
            while not (res := (yield from self._call(Request(Do.ARM, name)))).ok:
                if "TEMPORARILY_REJECTED" not in res.message or self.obs.wall_s > end:
                    raise FlightError(f"{name}: arming refused: {res.message}")
                if self.obs.sim_s - t_first > ARM_SPREAD_LIMIT_S:
                    raise FlightError(
                        f"{name}: arming refused {self.obs.sim_s - t_first:.1f} s after "
                        f"{', '.join(armed)} armed (all or none: landing them): {res.message}"
                    )
                yield RETRY_PAUSE_S if not armed else WAIT_PERIOD_S
            armed.append(name)
            t_first = min(t_first, self.obs.sim_s)

        def all_armed(o: Observations) -> bool:
            return all(
                (d := o.drones.get(i)) is not None and d.armed and d.offboard_active
                for i, _ in relays
            )

        yield from self._wait_for("every drone armed in OFFBOARD", all_armed)
        self.say("all drones armed in OFFBOARD")

    def _go_gate(self) -> _Gen:
        """Settle, then (wait_for_go) hover on the first sample until ~/go, watching the parts
        as in flight; then start the trajectory."""
        self.phase = Phase.GO_GATE
        cfg = self.config
        # let the drones settle on their hover attitude after the release (simulated time)
        t_arm = self.obs.sim_s
        yield from self._wait_for(
            f"{cfg.settle_s} s of settling", lambda o: o.sim_s >= t_arm + cfg.settle_s
        )
        if cfg.wait_for_go:
            self._go_phase = GoPhase.WAITING
            self.say(
                f"armed and hovering on the first sample: waiting for {cfg.go_name} (wait_for_go)"
            )
            limit = self.obs.wall_s + cfg.flight_timeout_s
            while not self.obs.go:
                self._check_parts()
                if self.obs.wall_s > limit:
                    raise FlightError(f"no call of {cfg.go_name} within flight_timeout_s")
                yield WATCH_PERIOD_S
            self.say("go given: starting the trajectory")
        self._go_phase = GoPhase.STARTED
        res = yield from self._call(Request(Do.START_TRAJECTORY, cfg.controller))
        if not res.ok:
            raise FlightError(f"trajectory refused: {res.message}")
        self.phase = Phase.FLIGHT
        self.say(f"trajectory started: {res.message}")

    def _fly(self) -> _Gen:
        """Watch the flight until the controller reports FINISHED, then land."""
        cfg = self.config
        limit = self.obs.wall_s + cfg.flight_timeout_s
        wall0 = self.obs.wall_s
        next_print = -math.inf
        holding = False
        while True:
            c = self.obs.controller
            wall = self.obs.wall_s - wall0
            if c is not None and c.trajectory_time_s >= next_print:
                next_print = c.trajectory_time_s + cfg.progress_period_s
                self.say(progress_line(c.trajectory_time_s, wall, list(c.error), c.thrust_n))
            event = flight_event(None if c is None else c.state, holding)
            if event is FlightEvent.FINISHED:
                self.say(
                    f"trajectory finished: {c.trajectory_time_s:.2f} s of trajectory in "
                    f"{wall:.1f} s wall time"
                )
                self.say(
                    "landing: the trajectory's end is not known to be the ground; landing "
                    "before disarming"
                )
                break
            if event is FlightEvent.HOLD_ENTERED:
                self.say(f"controller in HOLD at t = {c.trajectory_time_s:.2f} s: {c.message}")
            elif event is FlightEvent.HOLD_LEFT:
                self.say(f"controller back to tracking at t = {c.trajectory_time_s:.2f} s")
            holding = c is not None and c.state == CONTROLLER_HOLD
            if event is FlightEvent.DESCEND:
                raise FlightError(f"controller in DESCEND (controlled descent): {c.message}")
            self._check_parts()
            if self.obs.wall_s > limit:
                raise FlightError("flight did not finish within flight_timeout_s")
            yield WATCH_PERIOD_S
        self.phase = Phase.LANDING
        yield from self._call(Request(Do.LAND, drones=tuple(self._landing_targets())))

    def _check_parts(self) -> None:
        """Abort (FlightError) when a part of the flight is gone: see part_lost. A gap of more
        than STALL_S since the last check is the director's own stall, not its parts'."""
        now = self.obs.wall_s
        if now - self._checked_wall > STALL_S and self._checked_wall > -math.inf:
            self._resumed_wall = now
        self._checked_wall = now
        since_s = now - self._resumed_wall
        c = self.obs.controller
        diag_age_s = min(math.inf if c is None else c.age_s, since_s)
        statuses = dict(self.obs.drones)
        ages = {i: min(d.age_s, since_s) for i, d in statuses.items()}
        why = part_lost(
            diag_age_s, statuses, ages, list(self.config.relays), self.config.part_timeout_s
        )
        if why is not None:
            raise FlightError(why)

    def _end(self, land: bool) -> _Gen:
        """After an abort (or an interrupt once arming began): bring restarted relays back,
        land; then disarm every drone and deactivate the lifecycle nodes in reverse order.
        Only drones that may be in the air are addressed (drones_to_land); a relay found not
        there is not asked again. Failures here are warnings."""
        targets = self._landing_targets()
        gone: set[str] = set()
        if land and not targets:
            self.say(
                "landing: no drone armed (none reported armed, none unheard since arming "
                "began): none landed"
            )
        elif land:
            until = self.obs.wall_s + 20.0  # for restarted relays: one shared wait, not each
            for _i, name in self.config.relays:
                if name not in targets:
                    continue
                # a relay restarted during the flight comes back unconfigured: configure and
                # activate it, so that its status and its disarm get through (the relay accepts
                # arm/disarm only when active; it streams nothing without fresh commands)
                left_s = max(2.0, until - self.obs.wall_s)
                res = yield from self._ask(Request(Do.GET_STATE, name, retry_s=left_s))
                if res.error is None and res.message == "unconfigured":
                    for label in ("configure", "activate"):
                        res = yield from self._ask(Request(Do.TRANSITION, name, label))
                        if res.error is not None:
                            break
                if res.error is not None:
                    self.say(f"warning: {res.error}")
                    gone.add(name)  # not even its state within the wait
            # judged on the statuses now: a restarted relay may have reported since
            land_now = tuple(n for n in self._landing_targets() if n not in gone)
            res = yield from self._ask(Request(Do.LAND, drones=land_now))
            if res.error is not None:
                self.say(f"warning: {res.error}")
        self.phase = Phase.SHUTDOWN
        for i, name in self.config.relays:
            if name in gone or (name not in targets and not self._arming_began):
                continue
            if not (yield from self._disarm(i, name)):
                gone.add(name)
        for name in reversed(self.config.lifecycle_nodes):
            if name in gone:
                continue
            # a node alive answers in ms (its client matched at the bring-up)
            res = yield from self._ask(Request(Do.GET_STATE, name, timeout_s=2.0))
            if res.error is None and res.message == "active":
                res = yield from self._ask(Request(Do.TRANSITION, name, "deactivate"))
            if res.error is not None:
                self.say(f"warning: {res.error}")

    def _landing_targets(self) -> list[str]:
        """The relays whose drone may be in the air (drones_to_land, statuses fresh within
        part_timeout_s)."""
        drones = self.obs.drones
        return drones_to_land(
            list(self.config.relays),
            drones,
            {i: d.age_s for i, d in drones.items()},
            self.config.part_timeout_s,
            self._arming_began,
        )

    def _disarm(self, index: int, name: str) -> Generator[_Step, Observations, bool]:
        """Disarm one relay's drone, four attempts (PX4's land detector may still say "not
        landed": the pauses give it time, and PX4 may disarm by itself meanwhile, which ends
        the attempts); no retry where no relay answers (False: it is not there)."""
        for attempt in range(len(DISARM_RETRY_PAUSE_S) + 1):
            if attempt:
                disarmed = yield from self._disarmed_within(
                    index, DISARM_RETRY_PAUSE_S[attempt - 1]
                )
                if disarmed:
                    self.say(f"{name}: disarmed (by its autopilot, landed)")
                    return True
            res = yield from self._ask(Request(Do.DISARM, name, timeout_s=10.0))
            if res.error is not None:
                self.say(f"warning: {name}: disarm: {res.error}")
                d = self.obs.drones.get(index)
                if (
                    "not available" in res.error
                    or d is None
                    or d.age_s > self.config.part_timeout_s
                ):
                    return False  # no relay answers there (gone, never started): no retry
                continue
            if res.ok:
                self.say(f"{name}: disarmed")
                return True
            self.say(f"warning: {name}: disarm attempt {attempt + 1} failed: {res.message}")
        return True

    def _disarmed_within(self, index: int, pause_s: float) -> Generator[_Step, Observations, bool]:
        """Wait pause_s [s] of the graph's clock (at most DISARM_PAUSE_WALL_LIMIT_S of wall
        time); True as soon as the drone's status says it is disarmed."""
        end_sim = self.obs.sim_s + pause_s
        end_wall = self.obs.wall_s + DISARM_PAUSE_WALL_LIMIT_S
        while self.obs.sim_s < end_sim and self.obs.wall_s < end_wall:
            d = self.obs.drones.get(index)
            if d is not None and not d.armed:
                return True
            yield WATCH_PERIOD_S
        return False
