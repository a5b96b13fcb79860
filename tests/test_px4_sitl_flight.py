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


def _px4_root_and_base(tmp_path_factory) -> tuple[Path, int]:
    """The unpacked PX4 SITL (or the test is skipped saying why) and a free instance base."""
    import importlib.util

    from fpr_sim.autopilots.px4_sitl import free_instance_base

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
    base = None
    deadline = time.monotonic() + 120.0
    while base is None and time.monotonic() < deadline:
        base = free_instance_base(3)  # other PX4 tests may hold some instances for a while
        if base is None:
            time.sleep(2.0)
    assert base is not None, "no three free PX4 instance numbers in 0..9 for 120 s"
    return root, base


@pytest.fixture(scope="module")
def px4_flight(tmp_path_factory):
    root, base = _px4_root_and_base(tmp_path_factory)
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
        "--set",
        "autopilot=px4_sitl",
        "--set",
        f"px4_instance_base={base}",
        "--set",
        f"mavlink_base_port={14540 + base}",
        "--set",
        f"autopilot_system_base={base + 1}",
        "--set",
        f"px4_events_file={root / 'etc' / 'extras' / 'all_events.json.xz'}",
        "--set",
        "start_time_s=0.0",  # no 10 s hold on the first sample: it costs ~40 s of wall time
    ]
    t0 = time.monotonic()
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
    """fault_hover on three PX4 SITL; 3 s after the trajectory starts the controller is killed
    (SIGKILL): every relay's watchdog stops its stream and each PX4's own offboard-loss failsafe
    (COM_OF_LOSS_T, then COM_OBL_RC_ACT 4: AUTO.LAND) must land its drone."""
    from tests import test_faults as tf

    root, base = _px4_root_and_base(tmp_path_factory)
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
    events = [("trajectory started", 3.0, tf.kill("fpr_controller"))]
    res = tf.run_flight(g, tmp / "out", slot=0, events=events)
    # Once in a clean-clone CI run (2026-12-24) drone 1's PX4 flipped 2.6 s after its arm, before
    # the fault (PX4: "Attitude failure detected", then its failsafe disarmed it; the other two
    # had armed 0.5 s earlier): not the behaviour under test, so that flight is flown once more,
    # said here. Why it flipped is not known yet (see the notes of issue 28).
    flipped = [k for k in (1, 2, 3) if "Attitude failure detected" in tf.log_text(res, f"relay{k}")]
    if flipped:
        print(f"PX4 of drone(s) {flipped} detected an attitude failure: flying once more")
        res = tf.run_flight(g, tmp / "out2", slot=0, events=events)
    return res


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


def test_killed_controller_each_px4_failsafe_lands_its_drone(px4_controller_killed):
    from tests import test_faults as tf

    res = px4_controller_killed
    assert res["events"] == ["killed fpr_controller"]
    t_kill = res["kill_wall_s"]
    bag = tf.Bag(res["out"] / "bag")
    for k in (1, 2, 3):
        log = tf.log_text(res, f"relay{k}")
        assert "watchdog: no fresh command" in log, k
        # PX4 switched to AUTO.LAND by itself, before anyone asked it to
        i_land = log.find("-> AUTO.LAND")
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
