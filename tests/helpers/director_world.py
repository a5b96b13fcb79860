"""A small world for the director's sequence machine (fpr_bringup.flight_sequence): lifecycle
nodes, three drones and a controller that answer its requests as a graph would, no rclpy.
Used by fpr_bringup/test/test_director_sequence.py and test_director_run.py."""

from __future__ import annotations

from dataclasses import replace

from fpr_bringup.flight_rules import CONTROLLER_FINISHED, CONTROLLER_TRACKING, GOAL_STATE, Phase
from fpr_bringup.flight_sequence import (
    ControllerObs,
    Do,
    DroneObs,
    FlightSequence,
    Observations,
    Request,
    Result,
    SequenceConfig,
)

RELAYS = [(0, "relay1"), (1, "relay2"), (2, "relay3")]
NODES = ["relay1", "relay2", "relay3", "fpr_controller"]
TICK_S = 0.05  # wall and simulated time per step of the world [s]


class World:
    """A graph for the machine: lifecycle nodes, three drones and a controller that answer its
    requests as the real ones would, one TICK_S per step. `answers[(do, target)]` overrides an
    answer (a Result, or a function of the request); `hooks` run after every step."""

    def __init__(self, trajectory_s: float = 3.0, **config) -> None:
        self.seq = FlightSequence(SequenceConfig(lifecycle_nodes=NODES, relays=RELAYS, **config))
        self.wall_s, self.sim_s = 1000.0, 0.0
        self.lifecycle = dict.fromkeys(NODES, "unconfigured")
        self.drones = {
            i: DroneObs(
                link=0,
                armed=False,
                offboard_active=False,
                streaming=True,
                flight_mode="POSCTL",
                age_s=0.0,
                ready_to_arm=True,
            )
            for i, _ in RELAYS
        }
        self.heard = {i: self.wall_s for i, _ in RELAYS}
        self.silent: set = set()  # drone indices, or "controller": no message from it any more
        self.controller_state, self.controller_heard = 0, self.wall_s
        self.trajectory_s, self.started_sim_s = trajectory_s, None
        self.estimate_ok = True
        self.flags: dict[str, bool] = {}  # go, process_lost, executor_alive, interrupted
        self.answers: dict = {}
        self.hooks: list = []
        self.requests: list[Request] = []
        self.said: list[str] = []
        self.actions: list = []
        self.walls: list[float] = []  # the wall time of each step's observations [s]
        self.sims: list[float] = []  # their simulated time [s]
        self.exit_code: int | None = None

    # ------------------------------------------------------------------------------ graph
    def drone(self, i: int, **changes) -> None:
        self.drones[i] = replace(self.drones[i], **changes)

    def answer(self, r: Request) -> Result:
        given = self.answers.get((r.do, r.target))
        if given is not None:
            return given(r) if callable(given) else given
        return self.default(r)

    def refuse_first(self, do: Do, target: str, results: list[Result]) -> None:
        """`target` answers `do` with these results first, then as by default."""
        left = list(results)
        self.answers[(do, target)] = lambda r: left.pop(0) if left else self.default(r)

    def default(self, r: Request) -> Result:
        """What the graph answers when the test does not say otherwise."""
        i = next((i for i, name in RELAYS if name == r.target), None)
        if r.do is Do.GET_STATE:
            return Result(True, self.lifecycle[r.target])
        if r.do is Do.TRANSITION:
            self.lifecycle[r.target] = GOAL_STATE[r.transition]
        elif r.do is Do.SET_OFFBOARD:
            self.drone(i, offboard_active=True, flight_mode="OFFBOARD")
        elif r.do in (Do.ARM, Do.DISARM):
            self.drone(i, armed=r.do is Do.ARM)
        elif r.do is Do.START_TRAJECTORY:
            self.started_sim_s = self.sim_s
            return Result(True, "trajectory clock starts now")
        elif r.do is Do.FEASIBILITY:
            return Result(True, "every thrust within limits, margin 3.1 N")
        elif r.do is Do.LAND:
            for k, name in RELAYS:
                if name in r.drones:
                    self.drone(k, offboard_active=False, flight_mode="AUTO.LAND")
        return Result(True)

    def controller(self) -> ControllerObs | None:
        state = self.controller_state
        t = 0.0 if self.started_sim_s is None else self.sim_s - self.started_sim_s
        if self.started_sim_s is not None and state == 0:
            state = CONTROLLER_FINISHED if t >= self.trajectory_s else CONTROLLER_TRACKING
        return ControllerObs(
            state=state,
            age_s=self.wall_s - self.controller_heard,
            trajectory_time_s=t,
            message="a message",
            error=(0.001, -0.002, 0.0005),
            thrust_n=(10.0, 10.0, 10.0),
        )

    def observe(self, result: Result | None) -> Observations:
        for i in self.drones:
            if i not in self.silent:
                self.heard[i] = self.wall_s
        if "controller" not in self.silent:
            self.controller_heard = self.wall_s
        drones = {i: replace(d, age_s=self.wall_s - self.heard[i]) for i, d in self.drones.items()}
        return Observations(
            wall_s=self.wall_s,
            sim_s=self.sim_s,
            drones=drones,
            controller=self.controller(),
            estimate_ok=self.estimate_ok,
            go=self.flags.get("go", False),
            process_lost=self.flags.get("process_lost", False),
            executor_alive=self.flags.get("executor_alive", True),
            interrupted=self.flags.pop("interrupted", False),
            result=result,
        )

    # ---------------------------------------------------------------------------- driving
    def run(self, max_steps: int = 100_000) -> World:
        result = None
        for _ in range(max_steps):
            act = self.seq.step(self.observe(result))
            self.actions.append(act)
            self.walls.append(self.wall_s)
            self.sims.append(self.sim_s)
            self.said += act.say
            result = None
            if act.exit_code is not None:
                self.exit_code = act.exit_code
                return self
            if act.request is not None:
                self.requests.append(act.request)
                result = self.answer(act.request)
            self.wall_s += TICK_S + act.sleep_s
            self.sim_s += TICK_S + act.sleep_s
            for hook in self.hooks:
                hook(self, act)
        raise AssertionError(f"no exit after {max_steps} steps; said {self.said[-5:]}")

    def asked(self, do: Do) -> list[str]:
        """The targets of every request of this kind, in order."""
        return [r.target for r in self.requests if r.do is do]

    def phases(self) -> list[Phase]:
        """The phases the sequence went through, each once, in order."""
        out: list[Phase] = []
        for a in self.actions:
            if not out or out[-1] != a.phase:
                out.append(a.phase)
        return out

    def aborted_with(self) -> str:
        lines = [s for s in self.said if s.startswith("FLIGHT ABORTED: ")]
        assert len(lines) == 1, self.said
        return lines[0].removeprefix("FLIGHT ABORTED: ")


def when(pred, then):
    """A hook that runs `then(world)` once, at the first step where pred(world, actions)."""
    done = []

    def hook(w: World, act) -> None:
        if not done and pred(w, act):
            done.append(True)
            then(w)

    return hook


def in_phase(phase: Phase, after_s: float = 0.0):
    """pred: the sequence has been in `phase` for after_s [s wall] (world time)."""
    since: list[float] = []

    def pred(w: World, act) -> bool:
        if act.phase != phase:
            return False
        if not since:
            since.append(w.wall_s)
        return w.wall_s - since[0] >= after_s

    return pred
