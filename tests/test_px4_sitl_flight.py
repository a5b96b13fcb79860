"""The CI segment of Table 2 on three real PX4 firmwares (graph variable autopilot = px4_sitl):
one PX4 SITL per drone in lockstep with the simulator (simulator_mavlink, HIL_SENSOR /
HIL_ACTUATOR_CONTROLS), the same relays on PX4's own offboard ports, MOCAP fed to PX4 as vision.

Skipped with the reason when no PX4 is found ($FPR_PX4_SITL, else the bundle beside the
repository: fpr_mavlink_bridge/test/px4_sitl.py). Run alone: `tools/test -m px4_sitl`.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.px4_sitl, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
#: Table 3 of the paper (real flight), mean absolute errors: m and deg
PAPER_MEAN = {
    "x": 0.021,
    "y": 0.0227,
    "z": 0.039,
    "roll": 7.25,
    "pitch": 5.08,
    "yaw": 7.99,
    "leg1_rev": 4.79,
    "leg2_rev": 4.04,
    "leg3_rev": 4.04,
}


def _px4_root_and_claim(tmp_path_factory):
    """The unpacked PX4 SITL (or the test is skipped saying why) and three PX4 instances claimed
    for this flight (tests/helpers/px4_instances.py; release it after the flight)."""
    import importlib.util

    from tests.helpers import px4_instances

    # the px4_sitl tests' own finder (fpr_mavlink_bridge/test/px4_sitl.py): one rule for all
    spec = importlib.util.spec_from_file_location(
        "px4_sitl_finder", REPO / "fpr_mavlink_bridge" / "test" / "px4_sitl.py"
    )
    finder = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = finder  # its dataclasses look their module up
    spec.loader.exec_module(finder)
    find_px4, unpack = finder.find_px4, finder.unpack

    source, where = find_px4()
    if source is None:
        pytest.skip(f"skipped: no PX4 SITL ({where}); build it with PX4's `make px4_sitl_default`")
    root = unpack(source, tmp_path_factory.mktemp("px4_bin"))
    claim = None
    deadline = time.monotonic() + 120.0
    while claim is None and time.monotonic() < deadline:
        claim = px4_instances.claim(3)  # other PX4 tests may hold some instances for a while
        if claim is None:
            time.sleep(2.0)
    assert claim is not None, "no three free PX4 instance numbers in 0..9 for 120 s"
    return root, claim


@pytest.fixture(scope="module")
def px4_flight(tmp_path_factory):
    from fpr_sim.autopilots.px4_sitl import fly_set_args

    root, claim = _px4_root_and_claim(tmp_path_factory)
    base = claim.base
    out = tmp_path_factory.mktemp("px4_flight")
    env = dict(os.environ, FPR_PX4_SITL=str(root))
    cmd = [
        sys.executable,
        "-m",
        "fpr_bringup.fly",
        "--no-video",
        "--trajectory",
        "ci_segment",
        "--output",
        str(out),
        "--timeout",
        "600",
        *fly_set_args(base, root),
        "--set",
        "start_time_s=0.0",  # no 10 s hold on the first sample: it costs ~40 s of wall time
    ]
    t0 = time.monotonic()
    with claim:
        res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    print(res.stdout[-5000:], res.stderr[-2000:])
    return {"out": out, "res": res, "wall_s": time.monotonic() - t0, "base": base}


def _pids_with(text: str) -> list[int]:
    """Processes whose command line mentions `text` (our own PX4s' working directories)."""
    found = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                cmdline = (p / "cmdline").read_bytes().replace(b"\0", b" ")
                if text in cmdline.decode(errors="replace"):
                    found.append(int(p.name))
            except OSError:
                pass
    return found


def test_ci_segment_on_three_px4_sitl_flies_lands_and_tracks(px4_flight):
    res, out = px4_flight["res"], px4_flight["out"]
    assert res.returncode == 0, res.stdout[-3000:]
    assert "flight complete" in res.stdout
    assert "all drones armed in OFFBOARD" in res.stdout
    for k in (1, 2, 3):  # by the director once PX4 says landed, or by PX4 itself
        assert f"relay{k}: disarmed" in res.stdout, res.stdout[-3000:]
    # one PX4 per drone, each in its own working dir, its console in logs/px4_<k>.log, connected
    # to the simulator and stopped with it (by PID)
    for k in (1, 2, 3):
        log = (out / "logs" / f"px4_{k}.log").read_text(errors="replace")
        assert "Simulator connected on TCP port" in log, k
        assert f"TCP port {4560 + px4_flight['base'] + k - 1}" in log, k
        assert (out / "px4" / f"wd_{k}").is_dir()
    assert not _pids_with(str(out / "px4" / "wd_")), "a PX4 outlived the flight"
    # lockstep: every PX4 answered every HIL_SENSOR step it was sent after its first answer
    sim_log = (out / "logs" / "fpr_sim.log").read_text()
    m = re.search(r"PX4 SITL: (\{.*\}); stopping PX4", sim_log)
    assert m, sim_log[-2000:]
    status = json.loads(m.group(1).replace("'", '"'))
    assert status["missed_replies"] == [0, 0, 0], status
    assert all(r > 0.95 * status["steps"] for r in status["replies"]), status
    # the relays checked PX4's parameters at configure (px4_params: check) and fed vision
    for k in (1, 2, 3):
        relay = (out / "logs" / f"relay{k}.log").read_text()
        assert "PX4 parameter" not in relay, relay[-1500:]  # no requirement unmet
    # the target, at most half the paper's real flight (Table 3), measured from the bag
    # (measured on a loaded 2-core machine: 0.37-0.38 x the paper's at most, leg3_rev, in two runs)
    t3 = json.loads((out / "report" / "table3.json").read_text())
    assert t3["autopilot"] == "px4_sitl"  # the report names what flew
    means = {r["coordinate"]: r["mean_abs_error"] for r in t3["table3"]}
    for c, paper in PAPER_MEAN.items():
        assert means[c] <= 0.5 * paper, (c, means[c], paper)


@pytest.fixture(scope="module")
def px4_controller_killed(tmp_path_factory, monkeypatch_module):
    """fault_hover on three PX4 SITL; 5 s into the trajectory the controller is killed
    (SIGKILL): every relay's watchdog stops its stream and each PX4's own offboard-loss failsafe
    (COM_OF_LOSS_T, then COM_OBL_RC_ACT 4: AUTO.LAND) must land its drone."""
    from tests import test_faults as tf

    root, claim = _px4_root_and_claim(tmp_path_factory)
    base = claim.base
    tmp = tmp_path_factory.mktemp("px4_fault_controller_kill")
    monkeypatch_module.setenv("FPR_PX4_SITL", str(root))
    # run_flight sets mavlink_base_port from its slot: the relays must reach PX4's own ports
    monkeypatch_module.setattr(tf, "_port", lambda slot: 14540 + base)
    g = tf.write_graph(
        tmp,
        # the director's own watch (no controller output for part_timeout_s) would command
        # AUTO.LAND itself after 2 s: late enough here that only PX4's failsafe can land them
        director={"part_timeout_s": 20.0},
        variables={
            "autopilot": "px4_sitl",
            "px4_instance_base": base,
            "autopilot_system_base": base + 1,
            "px4_events_file": str(root / "etc" / "extras" / "all_events.json.xz"),
        },
    )
    out = tmp / "out"
    # all or none: drone 3's PX4 refuses to arm (COM_ARMABLE 0, "Vehicle is in safety
    # configuration") from the bring-up until 2 s after the pre-arm check, as an EKF2 late to
    # converge does; the director must wait for it before arming anyone
    events = [
        ("relay3: activate ok", 0.0, _px4_param(root, base, 3, out, "COM_ARMABLE", 0)),
        ("pre-arm feasibility", 2.0, _px4_param(root, base, 3, out, "COM_ARMABLE", 1)),
        # at 5 s of trajectory (the director's progress line), up at 1.3 m: a kill timed on the
        # wall clock (3 s after the start) found the robot still below 1 m on a loaded machine
        ("t =   5.0", 0.0, tf.kill("fpr_controller")),
    ]
    with claim:
        return tf.run_flight(g, out, slot=0, events=events)


def _px4_param(root: Path, base: int, k: int, out: Path, name: str, value: int):
    """Action: set a parameter on drone k's running PX4 (PX4's own px4-param client)."""
    from fpr_mavlink_bridge import px4_process

    def act(run) -> None:
        wd = out / "px4" / f"wd_{k}"
        px4_process.run_command(root, base + k - 1, ["param", "set", name, str(value)], wd)
        run.test_events.append(f"{name} {value}")

    return act


def _px4_timesync_ms(out: Path, k: int) -> tuple[list[float], list[float]]:
    """Drone k's PX4 TIMESYNC filter from its ULog (timesync_status, 1 Hz): the observed and the
    estimated offset of each logged sample [ms]."""
    from pyulog import ULog

    (ulg,) = sorted((out / "px4" / f"wd_{k}" / "log").glob("*/*.ulg"))[-1:]
    data = ULog(str(ulg), ["timesync_status"]).get_dataset("timesync_status").data
    return list(data["observed_offset"] / 1e3), list(data["estimated_offset"] / 1e3)


def _px4_arms(out: Path) -> tuple[list[float], list[tuple[float, str, float]]]:
    """From the PX4s' ULogs, in PX4's time (simulated) [s]: each drone's first arm
    (vehicle_status), and drone 3's parameter changes (time, name, value)."""
    from pyulog import ULog

    times, changed = [], []
    for k in (1, 2, 3):
        (ulg,) = sorted((out / "px4" / f"wd_{k}" / "log").glob("*/*.ulg"))[-1:]
        log = ULog(str(ulg), ["vehicle_status"])
        status = log.get_dataset("vehicle_status").data
        armed = status["arming_state"] == 2  # vehicle_status_s::ARMING_STATE_ARMED
        assert armed.any(), f"PX4 of drone {k} never armed"
        times.append(float(status["timestamp"][armed.argmax()]) * 1e-6)
        if k == 3:
            changed = [(t * 1e-6, name, value) for t, name, value in log.changed_parameters]
    return times, changed


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


def test_killed_controller_each_px4_failsafe_lands_its_drone(px4_controller_killed):
    from tests import test_faults as tf

    res = px4_controller_killed
    assert res["events"] == ["COM_ARMABLE 0", "COM_ARMABLE 1", "killed fpr_controller"]
    # all or none: nobody armed while drone 3's PX4 refused; then the three back to back, in
    # PX4's (simulated) time, and none of them flipped after its arm (a drone armed seconds
    # before another winds up its rate integrators against the stand)
    assert "every autopilot ready to arm" in res["director"]
    arms, changed = _px4_arms(res["out"])
    armable = [(t, v) for t, name, v in changed if name == "COM_ARMABLE"]
    assert [v for _, v in armable] == [0, 1], changed  # PX4 3 took both, before anyone armed
    assert min(arms) > armable[-1][0], (arms, armable)
    assert max(arms) - min(arms) < 1.0, arms  # fpr_bringup.flight_sequence.ARM_SPREAD_LIMIT_S
    for k in (1, 2, 3):
        assert "Attitude failure detected" not in tf.log_text(res, f"relay{k}"), k
    # TIMESYNC on the simulated clock (the relays' timesync_clock: sim): PX4's samples of the
    # offset stay well inside its filter's 100 ms deviation limit (measured: within 3 ms; on
    # the wall clock they ran away ~1.8 s per second), and its estimate settles on them
    for k in (1, 2, 3):
        observed, estimated = _px4_timesync_ms(res["out"], k)
        assert len(observed) >= 5, (k, observed)
        assert max(observed) - min(observed) < 50.0, (k, observed)
        assert abs(estimated[-1] - observed[-1]) < 50.0, (k, observed, estimated)
    t_kill = res["kill_wall_s"]
    bag = tf.Bag(res["out"] / "bag")
    for k in (1, 2, 3):
        log = tf.log_text(res, f"relay{k}")
        assert "watchdog: no fresh command" in log, k
        # PX4 switched to AUTO.LAND by itself, before anyone asked it to: its own EVENT, or the
        # mode in its HEARTBEAT (which lags the EVENT by up to a heartbeat of PX4's time: on a
        # loaded machine the director's request came between the two)
        marks = [log.find(t) for t in ("Failsafe activated: switching to Land", "-> AUTO.LAND")]
        i_land = min((i for i in marks if i >= 0), default=-1)
        i_asked = log.find("AUTO.LAND requested")
        assert i_land > log.find("watchdog: no fresh command"), (k, log[-2000:])
        assert i_asked < 0 or i_asked > i_land, (k, log[-2000:])
        after = [s for s in tf.statuses(bag, k) if tf._stamp(s.header.stamp) > t_kill + 2.5]
        modes = {s.flight_mode for s in after}
        # PX4's own failsafe: AUTO.LAND, not the director's landing (the controller is gone)
        assert any("LAND" in m for m in modes), (k, modes)
    # the robot came down: the platform near the ground at the end (ground truth)
    z = [s.platform.position.z for s in bag("/fpr/ground_truth/state")]
    assert max(z) > 1.0 and z[-1] < 0.3, (max(z), z[-1])
    # and the fault ends disarmed, as on the emulated PX4: the director's disarm once PX4's land
    # detector says landed, or PX4's own disarm after it (COM_DISARM_LAND), whichever comes first
    for k in (1, 2, 3):
        assert f"relay{k}: disarmed" in res["director"], res["director"][-2000:]
