"""Fault matrix of issue 9 on the simulated flight (docs/operations.md): every row is one scripted
flight of the whole node graph as separate processes (sim with emulated PX4s over MAVLink,
MOCAP, estimator, relays, controller, recorder, director), asserted on the recorded bag, the
logs and the exit codes, never on wall-clock timing.

The graph is config/graph/flight.yaml with these changes (written to tmp_path, loaded with
fpr_bringup.graph.load_graph): the `ideal` profile and the 10 s `fault_hover` trajectory; the
estimator also publishes at 200 Hz on simulated time (rate_hz 200), so that a stale estimate
still reaches the controller during a MOCAP dropout (with rate_hz 0, one estimate per MOCAP
sample, a dropout would silence the controller instead of making it HOLD); the simulator's
`lockstep_max_wait_s` is 0.02 s, so that simulated time keeps running (~0.25 x real time)
when no command can come (killed relay or controller), and the autopilots' COM_OF_LOSS_T
failsafe can fire; the fault itself as simulator parameters (mocap_dropout_windows,
mavlink_blackout, thrust_limit_n) or as a process killed and restarted by the test.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.helpers.slot import run_slot

REPO = Path(__file__).resolve().parents[1]
GRAPH = REPO / "config" / "graph" / "flight.yaml"
DIRECTOR = "fpr_director"
RECORDER = "fpr_record"
TRAJ_START_FLIGHT_S = 2.0  # director's settle_s: the trajectory starts ~2 s after the release

STATE_IDLE, STATE_TRACKING, STATE_HOLD, STATE_DESCEND, STATE_FINISHED = range(5)


def _stamp(st) -> float:
    return st.sec + st.nanosec * 1e-9


def _port(slot: int) -> int:
    return 21000 + (run_slot() % 300) * 24 + 4 * slot  # slots 0-5


def write_graph(
    tmp: Path,
    *,
    sim: dict | None = None,
    estimator: dict | None = None,
    director: dict | None = None,
    controller: dict | None = None,
    variables: dict | None = None,
    relays: dict | None = None,
) -> Path:
    data = yaml.safe_load(GRAPH.read_text())
    # start_time_s 0: the faults are timed in flight time (since the stand let go), and their
    # windows assume the trajectory starts right after the director's settle
    data["variables"].update({"profile": "ideal", "trajectory": "fault_hover", "start_time_s": 0.0})
    data["variables"].update(variables or {})
    path = tmp / "graph.yaml"
    extra = {
        "fpr_sim": {"lockstep_max_wait_s": 0.02, **(sim or {})},
        "fpr_estimator": {"rate_hz": 200.0, **(estimator or {})},
        # the director disarms after the touchdown it sees in the estimate (a fixed 2 s wait
        # once disarmed drones still ~0.7 m up after the link-loss abort: the robot fell at
        # 3.7 m/s, in a clean-clone run)
        "fpr_director": {"graph": str(path), **(director or {})},
        # the platform's height on the simulator's ground (the default, the trajectory's start z,
        # is the stand's 0.8 m: a DESCEND would end 0.8 m above the ground)
        "fpr_controller": {"ground_z_m": 0.1, **(controller or {})},
    }
    for node in data["nodes"]:
        node.setdefault("parameters", {}).update(extra.get(node["name"], {}))
        if node["name"].startswith("relay"):
            node["parameters"].update(relays or {})
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run_flight(graph_path: Path, out: Path, slot: int, events=(), timeout_s: float = 400.0):
    """Run the graph like fpr_fly (all nodes, then the director), with `events`: (line the
    director prints, wall delay [s], action(run)) fired once each. Returns a result dict."""
    from fpr_bringup.graph import load_graph
    from fpr_bringup.runner import GraphRun, stream_lines, tail

    graph = load_graph(graph_path, {"output": str(out), "mavlink_base_port": _port(slot)})
    run = GraphRun(graph, out / "logs", stream={DIRECTOR})
    run.test_events = []  # type: ignore[attr-defined]
    text: list[str] = []
    pending = [[trig, delay, act, None] for trig, delay, act in events]
    crashed = []
    t0 = time.monotonic()
    try:
        run.start([n.name for n in graph.nodes if n.name != DIRECTOR])
        time.sleep(1.0)
        run.start([DIRECTOR])
        director = run.proc(DIRECTOR)
        while True:
            text += stream_lines(director)
            joined = "".join(text)
            for ev in pending:
                if ev[3] is None and ev[0] in joined:
                    ev[3] = time.monotonic() + ev[1]
                if ev[3] is not None and ev[3] is not True and time.monotonic() >= ev[3]:
                    ev[2](run)
                    ev[3] = True
            exited = run.poll()
            if director in exited:
                text += stream_lines(director)
                break
            crashed = [
                p
                for p in exited
                if p.node.name != DIRECTOR and not getattr(p, "killed_by_test", False)
            ]
            if crashed:
                break
            assert time.monotonic() - t0 < timeout_s, "flight did not end:\n" + "".join(text)
            time.sleep(0.05)
    finally:
        order = [n.name for n in graph.nodes if n.name not in (RECORDER, DIRECTOR)]
        order = [DIRECTOR, *reversed(order), RECORDER]
        codes: dict[str, int] = {}
        for name in order:
            # a node's own process, or the container it shares (graph `process`)
            for p in [q for q in run.procs if q.runs(name)]:
                c = run.stop_node(p)
                if not getattr(p, "killed_by_test", False):
                    codes[name] = c
    logs = {p.node.name: p.log_path for p in run.procs}
    assert not crashed, "\n".join(f"{p.node.name}: {tail(p.log_path)}" for p in crashed)
    return {
        "out": out,
        "director": "".join(text),
        "director_rc": director.returncode,
        "codes": codes,
        "logs": logs,
        "graph": graph,
        "events": run.test_events,  # type: ignore[attr-defined]
        "kill_wall_s": getattr(run, "kill_wall_s", None),
    }


def kill(name: str, restart_after_s: float | None = None):
    """Action: SIGKILL node `name` (a crash, no clean shutdown), optionally start it again."""

    def act(run):
        # the node's process: a container takes the nodes it shares with `name` down too
        p = next(q for q in reversed(run.procs) if q.runs(name))
        assert restart_after_s is None or p.members == (name,), "restart: a node's own process"
        p.killed_by_test = True  # type: ignore[attr-defined]
        os.killpg(p.popen.pid, signal.SIGKILL)
        p.popen.wait(10)
        run.test_events.append(f"killed {name}")
        run.kill_wall_s = time.time()  # type: ignore[attr-defined]  # status stamps: wall clock
        if restart_after_s is not None:
            time.sleep(restart_after_s)
            run.start_node(p.node)
            run.test_events.append(f"restarted {name}")

    return act


class Bag:
    def __init__(self, path: Path) -> None:
        from fpr_bringup.bag import BagReader

        self.reader = BagReader(path)
        self.cache: dict[str, list] = {}

    def __call__(self, topic: str) -> list:
        if topic not in self.cache:
            r = self.reader
            self.cache[topic] = [r.decode(m) for m in r.messages([topic])]
        return self.cache[topic]


def assert_no_nan_reached_a_drone(bag: Bag, n: int = 3) -> None:
    for k in range(1, n + 1):
        cmds = bag(f"/fpr/drone{k}/command")
        assert cmds, k
        vals = np.array(
            [[c.thrust_n, c.attitude.x, c.attitude.y, c.attitude.z, c.attitude.w] for c in cmds]
        )
        assert np.all(np.isfinite(vals)), f"drone{k}: non-finite command"
        assert np.all(vals[:, 0] >= 0) and np.all(vals[:, 0] <= 18.0 + 1e-9)
        assert np.allclose(np.linalg.norm(vals[:, 1:], axis=1), 1.0, atol=1e-6)


def assert_all_disarmed(res, n: int = 3) -> None:
    """Every relay had its disarm accepted by its autopilot (COMMAND_ACK) at the end. (The
    DroneStatus armed flag follows PX4's 1 Hz heartbeat in simulated time and may not have
    caught up when the graph stops.)"""
    for k in range(1, n + 1):
        assert "disarm: accepted by PX4" in log_text(res, f"relay{k}"), f"relay{k} not disarmed"


def assert_touchdown_before_disarm(res, bag: Bag) -> None:
    """The director saw the touchdown (estimate at rest) before disarming: the ground truth
    platform was on the ground then (a disarm in the air drops the robot) and stayed there. The
    drones dropping after the disarm may lever it up and let it fall back (seen: up to +12 cm,
    then -0.5 m/s), hence a height bound, not a speed bound."""
    out = res["director"]
    line = next((ln for ln in out.splitlines() if "landing: touchdown (platform at rest" in ln), "")
    assert line, out[-3000:]
    t_touch = float(line.split(" at t = ")[1].split(" s")[0])
    z = np.array(
        [
            m.platform.position.z
            for m in bag("/fpr/ground_truth/state")
            if _stamp(m.header.stamp) >= t_touch
        ]
    )
    assert len(z) > 10, (t_touch, len(z))
    # on the ground: the platform rests at ~0.01 m, tilted on a landed drone up to 0.12 m (seen)
    assert z[0] < 0.3, (t_touch, z[0])
    assert z.max() < 0.3, (t_touch, z.max())  # levered up by the drones: up to 0.13 m seen


def assert_on_the_ground_at_every_disarm(bag: Bag, n: int = 3) -> None:
    """Without an estimate (fpr_estimator gone) the director sees the touchdown from the
    drones' own position estimates only: the ground truth platform must be on the ground by
    each disarm.
    The disarm's time is its status's receive time in the bag (the recorder runs on /clock)."""
    r = bag.reader
    gt = bag("/fpr/ground_truth/state")
    t_gt = np.array([_stamp(m.header.stamp) for m in gt])
    z_gt = np.array([m.platform.position.z for m in gt])
    for k in range(1, n + 1):
        prev, t_disarm = None, None
        for m in r.messages([f"/fpr/drone{k}/status"]):
            x = r.decode(m)
            if prev is not None and prev.armed and not x.armed:
                t_disarm = m.timestamp_ns * 1e-9
                break
            prev = x
        assert t_disarm is not None, f"drone{k}: no disarm recorded"
        i = int(np.searchsorted(t_gt, t_disarm))
        assert i < len(z_gt), (k, t_disarm, t_gt[-1])
        assert z_gt[i:].max() < 0.3, (k, t_disarm, z_gt[i:].max())


def statuses(bag: Bag, k: int) -> list:
    return bag(f"/fpr/drone{k}/status")


def log_text(res, name: str) -> str:
    return Path(res["logs"][name]).read_text(errors="replace")


def assert_clean_exits(res) -> None:
    """Every node but the director (exit 1 after an abort) exited 0 when stopped. The message
    names every exit code and ends each failing node's log (pytest would shorten the dict)."""
    bad = {n: c for n, c in res["codes"].items() if n != DIRECTOR and c != 0}
    if bad:
        codes = ", ".join(f"{n}: {c}" for n, c in res["codes"].items())
        tails = "\n".join(f"--- {n}:\n{log_text(res, n)[-1500:]}" for n in bad if n in res["logs"])
        raise AssertionError(f"non-zero exit codes {bad} (all: {codes})\n{tails}")


def relay_stall_end_s(res, k: int) -> float | None:
    """Wall time [s, the relay's ROS clock] at which relay k found it had not been running
    (its WARN 'relay not running for ...': process suspended or starved), the last one; None if
    it never stalled. A stalled relay decides on its watchdog only once it runs again."""
    ends = [
        float(m.group(1))
        for m in re.finditer(
            r"\[WARN\] \[([0-9.]+)\] \[relay\d+\]: relay not running for",
            log_text(res, f"relay{k}"),
        )
    ]
    return ends[-1] if ends else None


def flight_to_sim(res) -> float:
    """Simulated time of the stand's release (from the simulator's fault log lines)."""
    m = [ln for ln in log_text(res, "fpr_sim").splitlines() if "fault injection:" in ln]
    assert m, "no fault-injection log line in fpr_sim's log"
    ln = m[0]
    flight = float(ln.split("flight time ")[1].split(" s")[0])
    sim = float(ln.split("sim time ")[1].split(" s")[0])
    return sim - flight


# ----------------------------------------------------------------------------------------------
# Row 1 + row 5: a 0.3 s MOCAP dropout early (bridged, flight goes on) and, later, drone 3's
# MAVLink link lost for 1.5 s (> COM_OF_LOSS_T: its autopilot's failsafe lands it) and restored.
# The relay's link monitor runs on the wall clock: 1.5 s simulated is ~1.05 s wall on SCHED_FIFO
# (lockstep faster than real time), under its default 1.5 s DEGRADED threshold; so heartbeats
# come at 4 Hz and the threshold is 0.6 s (normal gaps <= 0.25 s wall).
# ----------------------------------------------------------------------------------------------
DROP_SHORT = (4.0, 0.3)  # flight time [s]: trajectory time ~2 s, during the climb
BLACKOUT = (2, 9.0, 1.5)  # drone index 2 (drone3), flight time 9 s, 1.5 s


@pytest.fixture(scope="module")
def short_dropout_and_link_loss(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fault_dropout_link")
    g = write_graph(
        tmp,
        sim={
            "mocap_dropout_windows": list(DROP_SHORT),
            "mavlink_blackout": [float(x) for x in BLACKOUT],
            "heartbeat_rate_hz": 4.0,
        },
        relays={"link_degraded_after_s": 0.6},
    )
    return run_flight(g, tmp / "out", slot=0)


def test_short_mocap_dropout_is_bridged_and_the_flight_goes_on(short_dropout_and_link_loss):
    res = short_dropout_and_link_loss
    bag = Bag(res["out"] / "bag")
    t_rel = flight_to_sim(res)
    d0, d1 = t_rel + DROP_SHORT[0], t_rel + sum(DROP_SHORT)
    # the MOCAP frames in the window came as NaN poses (QTM-like), none valid
    poses = [
        (_stamp(m.header.stamp), p.position.x)
        for m in bag("/mocap/frame")
        for name, p in zip(m.body_names, m.poses, strict=True)
        if name == "platform"
    ]
    inside = [x for t, x in poses if d0 + 1e-3 < t < d1 - 1e-3]
    assert inside and all(math.isnan(x) for x in inside)
    # the estimate is flagged stale inside the window and fresh again after it
    st = [(_stamp(m.header.stamp), m.stale) for m in bag("/fpr/state")]
    assert any(s for t, s in st if d0 < t < d1 + 0.05)
    assert any(not s for t, s in st if d1 < t < d1 + 1.0)  # re-initialised and fresh within 1 s
    # the controller held (HOLD) during the gap and went back to tracking; no descent then
    dg = [(_stamp(m.header.stamp), m.state) for m in bag("/fpr/controller/diagnostics")]
    win = [s for t, s in dg if d0 < t < d1 + 0.05]
    assert STATE_HOLD in win, sorted(set(win))
    assert STATE_DESCEND not in [s for t, s in dg if t < d1 + 3.0]
    assert STATE_TRACKING in [s for t, s in dg if d1 + 0.1 < t < d1 + 3.0]
    assert "controller in HOLD" in res["director"] and "back to tracking" in res["director"]
    # the robot stayed in the air: ground truth platform height within 5 cm of its reference
    ref = [(_stamp(m.header.stamp), m.platform.position.z) for m in bag("/fpr/reference")]
    gt = [(_stamp(m.header.stamp), m.platform.position.z) for m in bag("/fpr/ground_truth/state")]
    tr, zr = np.array(ref).T
    tg, zg = np.array([p for p in gt if d0 - 0.5 < p[0] < d1 + 2.0]).T
    assert np.max(np.abs(zg - np.interp(tg, tr, zr))) < 0.05
    assert_no_nan_reached_a_drone(bag)


def test_link_loss_fires_that_autopilots_failsafe_and_the_director_lands_everyone(
    short_dropout_and_link_loss,
):
    res = short_dropout_and_link_loss
    bag = Bag(res["out"] / "bag")
    t_rel = flight_to_sim(res)
    b0, b1 = t_rel + BLACKOUT[1], t_rel + BLACKOUT[1] + BLACKOUT[2]
    sim_log = log_text(res, "fpr_sim")
    assert "drone3 MAVLink blackout starts" in sim_log and "drone3 MAVLink blackout ends" in sim_log
    # the flight was aborted because drone 3's autopilot left OFFBOARD (its failsafe), and the
    # director landed first: it deactivated the controller so every autopilot's failsafe landed
    out = res["director"]
    assert res["director_rc"] == 1
    assert "FLIGHT ABORTED: drone 3" in out, out[-3000:]
    assert "landing: every autopilot left OFFBOARD" in out, out[-3000:]
    assert_touchdown_before_disarm(res, bag)
    # drone 3's relay saw its link degrade during the blackout, and the link came back
    s3 = statuses(bag, 3)
    bad = [i for i, s in enumerate(s3) if s.link != 0]
    assert bad, "relay3 never reported its link degraded"
    # came back: OK again after the blackout. (Not "OK at the end": in the landing's slow
    # lockstep periods the emulated PX4's 1 Hz of simulated time is seconds of wall time between
    # heartbeats, and the relay's wall-clock link monitor calls that DEGRADED.)
    assert any(s.link == 0 for s in s3[bad[0] + 1 :]), "drone 3's link did not come back"
    # after the restored link drone 3 reports the failsafe mode (not OFFBOARD); everyone ends
    # disarmed (the disarm went over the restored link)
    assert any("LAND" in s.flight_mode for s in s3), {s.flight_mode for s in s3}
    assert_all_disarmed(res)
    # the drones did not fall: platform descended at less than 2 m/s, no NaN anywhere
    gt = [
        (_stamp(m.header.stamp), m.platform.position.z)
        for m in bag("/fpr/ground_truth/state")
        if _stamp(m.header.stamp) > b0
    ]
    t, z = np.array(gt).T
    vz = np.diff(z) / np.maximum(np.diff(t), 1e-6)
    assert np.all(np.isfinite(z)) and np.min(vz) > -2.5, np.min(vz)
    assert b1 > b0
    assert_no_nan_reached_a_drone(bag)
    # every process but the director (exit 1 on abort) exits cleanly
    assert_clean_exits(res)
    json.dumps(res["codes"])


# ----------------------------------------------------------------------------------------------
# Row 1b: a 2 s MOCAP dropout: stale estimate -> controller HOLD -> DESCEND (open-loop controlled
# descent to the ground) -> the director waits for the touchdown, then disarms.
# ----------------------------------------------------------------------------------------------
DROP_LONG = (6.0, 2.0)


@pytest.fixture(scope="module")
def long_dropout(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fault_long_dropout")
    g = write_graph(tmp, sim={"mocap_dropout_windows": list(DROP_LONG)})
    return run_flight(g, tmp / "out", slot=1)


def test_long_mocap_dropout_gives_a_controlled_descent(long_dropout):
    res = long_dropout
    bag = Bag(res["out"] / "bag")
    t_rel = flight_to_sim(res)
    d0, d1 = t_rel + DROP_LONG[0], t_rel + sum(DROP_LONG)
    st = [(_stamp(m.header.stamp), m.stale) for m in bag("/fpr/state")]
    assert all(s for t, s in st if d0 + 0.15 < t < d1 - 0.01), "estimate not stale in the gap"
    dg = [(_stamp(m.header.stamp), m.state, m.thrust_n) for m in bag("/fpr/controller/diagnostics")]
    t_hold = min(t for t, s, _ in dg if s == STATE_HOLD and t > d0)
    t_desc = min(t for t, s, _ in dg if s == STATE_DESCEND)
    # HOLD about stale_after_s (0.1) + hold... after the gap starts, DESCEND descend_after_s later
    assert d0 < t_hold < d0 + 0.3, t_hold - d0
    assert 0.9 < t_desc - t_hold < 1.3, t_desc - t_hold
    # DESCEND is latched: MOCAP back at d1 does not resume tracking
    assert all(s == STATE_DESCEND for t, s, _ in dg if t > t_desc)
    modes = {c.mode for c in bag("/fpr/drone1/command") if _stamp(c.header.stamp) > t_desc}
    assert modes == {2}, modes  # DroneCommand.MODE_DESCEND
    # the descent is controlled: ~0.3 m/s down to ground_z_m (0.1 m here), then minimum thrust
    gt = np.array(
        [
            (_stamp(m.header.stamp), m.platform.position.z)
            for m in bag("/fpr/ground_truth/state")
            if _stamp(m.header.stamp) > t_desc
        ]
    )
    t_touch = min(t for t, s, th in dg if s == STATE_DESCEND and max(th) <= 0.5 + 1e-6)
    flying = gt[gt[:, 0] < t_touch]
    vz = np.diff(flying[:, 1]) / np.maximum(np.diff(flying[:, 0]), 1e-6)
    assert flying[0, 1] > 1.1, flying[0, 1]
    assert np.percentile(vz, 1) > -0.6, np.percentile(vz, 1)  # 0.3 m/s commanded
    assert flying[-1, 1] < 0.3, flying[-1, 1]  # near the ground before the thrust is cut
    assert min(max(th) for _, s, th in dg if s == STATE_DESCEND) <= 0.5 + 1e-6
    out = res["director"]
    assert "FLIGHT ABORTED: controller in DESCEND" in out, out[-2000:]
    assert "landing: touchdown (controller at minimum thrust)" in out, out[-2000:]
    assert res["director_rc"] == 1
    assert_all_disarmed(res)
    assert_no_nan_reached_a_drone(bag)
    assert_clean_exits(res)


# ----------------------------------------------------------------------------------------------
# Row 2: relay 2 killed mid-flight (SIGKILL: a crashed onboard computer) and restarted.
# ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def relay_killed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fault_relay_kill")
    g = write_graph(tmp)
    return run_flight(
        g,
        tmp / "out",
        slot=2,
        events=[("trajectory started", 3.0, kill("relay2", restart_after_s=0.5))],
    )


def test_killed_relay_its_autopilot_fails_safe_the_others_keep_streaming(relay_killed):
    res = relay_killed
    bag = Bag(res["out"] / "bag")
    out = res["director"]
    assert res["events"] == ["killed relay2", "restarted relay2"], res["events"]
    assert "FLIGHT ABORTED: drone 2" in out, out[-2000:]
    # relays 1 and 3 kept streaming set-points while relay 2 was gone (until the abort)
    s2 = statuses(bag, 2)
    t2 = np.array([_stamp(m.header.stamp) for m in s2])  # relay's wall clock (no sim time)
    g = int(np.argmax(np.diff(t2)))
    g0, g1 = t2[g], t2[g + 1]
    assert g1 - g0 > 0.9, g1 - g0  # drone 2's status stopped with its relay
    for k in (1, 3):
        during = [s for s in statuses(bag, k) if g0 < _stamp(s.header.stamp) < g0 + 0.9]
        assert during and all(s.streaming and s.offboard_active for s in during), k
    # the restarted relay was configured again by the director and reports drone 2's
    # autopilot in its offboard-loss failsafe, then disarmed it
    relay2_logs = log_text(res, "relay2")
    assert "disarm: accepted by PX4" in relay2_logs
    assert any("LAND" in s.flight_mode for s in s2), {s.flight_mode for s in s2}
    assert "landing: every autopilot left OFFBOARD" in out
    assert_touchdown_before_disarm(res, bag)
    assert_all_disarmed(res)
    assert_no_nan_reached_a_drone(bag)
    assert_clean_exits(res)


# ----------------------------------------------------------------------------------------------
# Row 3: the controller killed: every relay's watchdog stops streaming, every autopilot's
# offboard-loss failsafe fires.
# ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=["separate", "central_process"])
def controller_killed(request, tmp_path_factory):
    """The controller's own process, or (central_process) the one it shares with fpr_mocap and
    fpr_estimator (docs/operations.md, "One process for the central computer"): one crash takes
    all three down, and the relays must fail safe the same way."""
    tmp = tmp_path_factory.mktemp(f"fault_controller_kill_{request.param}")
    variables = {"central_process": "fpr_central"} if request.param == "central_process" else {}
    g = write_graph(tmp, variables=variables)
    res = run_flight(
        g,
        tmp / "out",
        slot=3 if request.param == "separate" else 5,
        events=[("trajectory started", 3.0, kill("fpr_controller"))],
    )
    return {**res, "composed": request.param == "central_process"}


def test_killed_controller_every_watchdog_stops_and_every_failsafe_fires(controller_killed):
    res = controller_killed
    bag = Bag(res["out"] / "bag")
    out = res["director"]
    # which watcher fires first: the director's (no controller output for part_timeout_s, 2 s
    # wall) or an autopilot's offboard-loss failsafe (relay watchdog 0.5 s, then COM_OF_LOSS_T;
    # since the lockstep stops waiting for silent drones, simulated time runs with the wall
    # clock there, and the failsafe usually wins, as it would in a real flight)
    # A relay can itself stall right after the kill (CI, once: relay3 'not running for 1.968 s'
    # from the kill on, relays 1 and 2 not): its status stops with it, and the director may
    # abort on that first. Its watchdog then decides when it runs again (d036016).
    t_kill = res["kill_wall_s"]
    assert res["events"] == ["killed fpr_controller"] and t_kill is not None
    stall_end = {k: relay_stall_end_s(res, k) for k in (1, 2, 3)}
    stall_end = {k: e if e is not None and e > t_kill else None for k, e in stall_end.items()}
    assert (
        "FLIGHT ABORTED: no controller output" in out
        or "autopilot left OFFBOARD (mode AUTO.LAND" in out
        or any(
            f"FLIGHT ABORTED: drone {k}: no status for" in out
            for k, end in stall_end.items()
            if end is not None
        )
    ), out[-2000:]
    # the relays' wall-clock watchdog of the flight graph (command_timeout_s), plus 0.3 s for a
    # command still in flight at the kill and the status period under load (the window started
    # at exactly kill + timeout and once caught a last "streaming" status in a full test run)
    relay = next(n for n in yaml.safe_load(GRAPH.read_text())["nodes"] if n["name"] == "relay${k}")
    stop_by = float(relay["parameters"]["command_timeout_s"]) + 0.3
    for k in (1, 2, 3):
        s = statuses(bag, k)
        before = [x.streaming for x in s if t_kill - 1.0 < _stamp(x.header.stamp) < t_kill]
        # from the kill, or for a relay that stalled after it, from when it ran again
        t_from = max(t_kill, stall_end[k] or -math.inf) + stop_by
        after = [x for x in s if _stamp(x.header.stamp) > t_from]
        assert any(before), k  # streaming up to the kill (the wall watchdog may flicker
        # under CPU load in the slower-than-real-time lockstep flight)
        # the watchdog stopped the stream and it never restarted (no controller)
        assert after and not any(x.streaming for x in after), k
        assert "watchdog: no fresh command" in log_text(res, f"relay{k}"), k
        modes = [x.flight_mode for x in after]
        assert any("LAND" in m for m in modes), (k, set(modes))
    if res["composed"]:
        # the estimator died with the controller: the director sees the touchdown from the
        # drones' own position estimates (their autopilots', through the relays), not the
        # fixed landing_wait_s
        assert "touchdown (drones at rest" in out, out[-2000:]
        assert "touchdown not seen: waited" not in out, out[-2000:]
        assert_on_the_ground_at_every_disarm(bag)
    else:
        assert_touchdown_before_disarm(res, bag)
    assert_all_disarmed(res)
    assert_no_nan_reached_a_drone(bag)
    assert_clean_exits(res)


# ----------------------------------------------------------------------------------------------
# Row 4: a drone's thrust saturating. drone1's motors give only 12.0 N (a weak battery: below its
# 12.3 N hover share), while the description (what the controller knows) says 13.1 N, enough
# for the pre-flight feasibility check of fault_hover (it needs 12.96 N at most).
# ----------------------------------------------------------------------------------------------
WEAK_DRONE_LIMIT_N = 12.0
DECLARED_LIMIT_N = 13.1


@pytest.fixture(scope="module")
def saturating(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fault_saturation")
    desc = yaml.safe_load((REPO / "config" / "robots" / "3dsr.yaml").read_text())
    robot = tmp / "3dsr_weak_drone1.yaml"
    desc_text = yaml.safe_dump(desc, sort_keys=False)
    robot.write_text(desc_text)
    from fpr_model.description import load_description

    base = load_description(robot)
    # drone1's own limit: per-drone override in the description copy
    legs = desc["legs"]
    drone = dict(legs[0].get("drone") or {})
    drone["max_thrust_n"] = DECLARED_LIMIT_N
    legs[0]["drone"] = drone
    robot.write_text(yaml.safe_dump(desc, sort_keys=False))
    weak = load_description(robot)
    assert weak.drones[0].max_thrust_n == DECLARED_LIMIT_N, weak.drones[0]
    assert weak.drones[1].max_thrust_n == base.drones[1].max_thrust_n
    g = write_graph(
        tmp,
        sim={"thrust_limit_n": [WEAK_DRONE_LIMIT_N, 0.0, 0.0]},
        variables={"robot": str(robot)},
    )
    return run_flight(g, tmp / "out", slot=4)


def test_thrust_saturation_is_flagged_and_the_flight_continues(saturating):
    res = saturating
    bag = Bag(res["out"] / "bag")
    dg = bag("/fpr/controller/diagnostics")
    tracking = [d for d in dg if d.state in (STATE_TRACKING, STATE_FINISHED)]
    sat = [d for d in tracking if d.thrust_saturated[0]]
    assert sat, "drone1's saturation was never flagged"
    assert all(d.thrust_n[0] <= DECLARED_LIMIT_N + 1e-9 for d in dg)
    assert not any(d.thrust_saturated[1] or d.thrust_saturated[2] for d in tracking[:50])
    warn = [
        s for a in bag("/diagnostics") for s in a.status if "thrust saturated: drone1" in s.message
    ]
    assert warn and all(s.level >= 1 for s in warn)
    # the weak drone cannot carry its share: the platform sags and drifts (larger error than
    # the ~mm of the nominal flight), and the controller asks drone1 for its whole limit
    err = np.array([np.linalg.norm(d.error[:3]) for d in tracking])
    assert np.max(err) > 0.02, np.max(err)
    assert max(d.thrust_n[0] for d in tracking) == pytest.approx(DECLARED_LIMIT_N)
    # documented outcome: the flight continues (no abort for saturation), with a larger error
    assert "trajectory finished" in res["director"], res["director"][-3000:]
    assert res["director_rc"] == 0
    # fault_hover ends 0.5 m above its start: the director lands before disarming (it used to
    # disarm there, and the robot fell)
    assert "landing before disarming" in res["director"], res["director"][-3000:]
    assert_touchdown_before_disarm(res, bag)
    assert_no_nan_reached_a_drone(bag)
    assert all(c == 0 for c in res["codes"].values()), res["codes"]
