"""The director node's loop (Director.run) around its sequence machine: it does what the machine
asks, gives the answers back, pauses as told, and turns SIGINT/SIGTERM into an observation
(a second one while shutting down is raised). The node's graph side is a stub here."""

from __future__ import annotations

import math
import threading
import time
from types import SimpleNamespace

import pytest

from fpr_bringup.director_node import Director
from fpr_bringup.flight_rules import GoPhase, Phase
from fpr_bringup.flight_sequence import Do, Result
from tests.helpers.director_world import World


def _stub(world: World, interrupt_on: dict) -> SimpleNamespace:
    """A Director for Director.run: observations and answers from `world`; KeyboardInterrupt
    raised when a request's (do, target) is in interrupt_on (as many times as it says)."""
    stub = SimpleNamespace(
        lock=threading.Lock(),
        go_phase=GoPhase.BEFORE,
        phase=Phase.BRING_UP,
        said=[],
        requests=[],
        wall=[],
    )
    stub.sequence_config = lambda: world.seq.config
    stub.say = stub.said.append

    def observe(result, interrupted=False):
        if interrupted:
            world.flags["interrupted"] = True
        world.wall_s = world.sim_s = time.monotonic()
        return world.observe(result)

    def execute(r):
        stub.requests.append(r)
        stub.wall.append(time.monotonic())
        key = (r.do, r.target)
        if interrupt_on.get(key, 0) > 0:
            interrupt_on[key] -= 1
            raise KeyboardInterrupt
        return world.answer(r)

    stub.observe, stub.execute = observe, execute
    return stub


def test_the_loop_flies_the_sequence_and_pauses_as_told():
    world = World(arm=False)
    world.answers[(Do.DISARM, "relay1")] = Result(False, "not landed")
    world.drone(0, armed=True)  # relay1's drone stays armed: every attempt is made
    stub = _stub(world, {})
    assert Director.run(stub) == 0
    assert "flight complete" in stub.said and stub.phase is Phase.DONE
    disarms = [t for r, t in zip(stub.requests, stub.wall, strict=True) if r.do is Do.DISARM]
    assert len(disarms) == 4  # relay1 four times; the others were never armed
    gaps = [b - a for a, b in zip(disarms[:3], disarms[1:4], strict=True)]
    assert all(g >= p for g, p in zip(gaps, (1.0, 2.0, 4.0), strict=True)), gaps


def test_an_interrupt_is_an_observation_and_a_second_one_in_the_shutdown_is_raised():
    world = World(trajectory_s=1.0, settle_s=0.1)
    stub = _stub(world, {(Do.START_TRAJECTORY, "fpr_controller"): 1})
    assert Director.run(stub) == 130
    assert "interrupted (SIGINT/SIGTERM): landing and stopping before leaving" in stub.said
    k = next(k for k, r in enumerate(stub.requests) if r.do is Do.START_TRAJECTORY)
    after = [r.do for r in stub.requests[k + 1 :]]
    assert after.index(Do.LAND) < after.index(Do.DISARM) and after.count(Do.DISARM) == 3
    assert stub.go_phase is GoPhase.STARTED

    world = World(arm=False)
    world.drone(1, armed=True)  # armed all the same: the director disarms it
    stub = _stub(world, {(Do.DISARM, "relay2"): 1})
    with pytest.raises(KeyboardInterrupt):
        Director.run(stub)
    assert stub.phase is Phase.SHUTDOWN


def test_observations_are_the_newest_messages_with_their_ages():
    from fpr_msgs.msg import ControllerDiagnostics, DroneStatus, State

    now = time.monotonic()
    status = DroneStatus(
        link=DroneStatus.LINK_DEGRADED,
        armed=True,
        offboard_active=True,
        streaming=True,
        flight_mode="OFFBOARD",
        ready_to_arm=True,
    )
    diag = ControllerDiagnostics(
        state=ControllerDiagnostics.STATE_HOLD,
        trajectory_time_s=4.5,
        message="stale estimate",
        error=[0.001, 0.002, 0.003],
        thrust_n=[9.0, 9.5, 10.0],
    )
    stub = SimpleNamespace(
        lock=threading.Lock(),
        status={1: status},
        status_wall={1: now - 1.5},
        diag=diag,
        diag_wall=now - 0.25,
        state=State(stale=True),
        _go=threading.Event(),
        spin_thread=None,
        sim_time=lambda: 12.0,
    )
    obs = Director.observe(stub, Result(True, "active"))
    assert set(obs.drones) == {1}  # only the drones heard from
    d = obs.drones[1]
    assert (d.link, d.armed, d.offboard_active, d.streaming, d.flight_mode) == (
        1,
        True,
        True,
        True,
        "OFFBOARD",
    )
    assert d.ready_to_arm
    assert 1.5 <= d.age_s < 1.5 + 5.0  # wall time since it came (a loaded machine is slow)
    c = obs.controller
    assert (c.state, c.trajectory_time_s, c.message) == (2, 4.5, "stale estimate")
    assert c.error == (0.001, 0.002, 0.003) and c.thrust_n == (9.0, 9.5, 10.0)
    assert 0.25 <= c.age_s < 0.25 + 5.0
    assert not obs.estimate_ok  # a stale estimate is no estimate
    assert obs.sim_s == 12.0 and obs.result == Result(True, "active") and not obs.go
    stub.state = State(stale=False)
    stub._go.set()
    obs = Director.observe(stub, None, interrupted=True)
    assert obs.estimate_ok and obs.go and obs.interrupted and obs.executor_alive


def test_a_strangers_late_state_never_stands_in_for_the_graphs_own(monkeypatch):
    """Every queued /fpr/state is judged on its stamp against the director's clock and the
    newest accepted kept (the bring-up height, the touchdown): a second publisher's state 1 s
    late, queued after the graph's own, is counted and not believed."""
    from fpr_bringup import director_node
    from fpr_common.stamp_window import StampWindow
    from fpr_msgs.msg import State

    def state(t_s: float, z_m: float) -> State:
        m = State()
        m.header.stamp.sec, m.header.stamp.nanosec = int(t_s), int(round(t_s % 1 * 1e9))
        m.platform.position.z = z_m
        return m

    warned = []
    stub = SimpleNamespace(
        lock=threading.Lock(),
        _state_needed=True,
        _state_sub=object(),
        stamp_window=StampWindow(0.5),
        state=None,
        state_wall=-math.inf,
        get_clock=lambda: SimpleNamespace(now=lambda: SimpleNamespace(nanoseconds=20_020_000_000)),
        get_logger=lambda: SimpleNamespace(warning=lambda text, **kw: warned.append(text)),
    )
    queued = [state(20.01, 0.81), state(19.01, 3.0)]  # the graph's own, then the stranger's
    monkeypatch.setattr(director_node, "take_queued", lambda sub: queued)
    Director._on_state(stub, state(20.0, 0.8))
    assert stub.state.platform.position.z == 0.81 and stub.state_wall > 0
    assert stub.stamp_window.counts["stamp_too_old"] == 1
    assert warned and "stamp_too_old" in warned[0]
    queued = []
    Director._on_state(stub, state(18.0, 5.0))  # alone and late: the last good one stays
    assert stub.state.platform.position.z == 0.81
