"""The relay runs alone on a Raspberry Pi class computer: starting it must not load Pinocchio or
MuJoCo (or our packages that do), and the installed executable starts and stops cleanly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ament_index_python.packages import get_package_prefix

from fpr_mavlink_bridge.fake_px4 import FakePx4

REPO = Path(__file__).resolve().parents[2]
CURVE_FILE = str(REPO / "config" / "params" / "thrust_curve.yaml")
FORBIDDEN = ("pinocchio", "mujoco", "fpr_model", "fpr_sim", "fpr_controller", "fpr_estimator")

CHILD = """
import json, sys, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from fpr_mavlink_bridge import relay_node
rclpy.init(args=["--ros-args", "-p", "connection:=udpout:%(addr)s",
                 "-p", "thrust_curve_file:=%(curve)s"])
node = relay_node.RelayNode("relay_import_check")
ok = (node.trigger_configure() == TransitionCallbackReturn.SUCCESS
      and node.trigger_activate() == TransitionCallbackReturn.SUCCESS)
ex = SingleThreadedExecutor()
ex.add_node(node)
t_end = time.monotonic() + 1.5
while time.monotonic() < t_end:
    ex.spin_once(timeout_sec=0.05)
loaded = [m for m in %(forbidden)r if m in sys.modules]
print(json.dumps({"ok": ok, "loaded": loaded,
                  "relay_file": relay_node.__file__}))
node._teardown()
node.destroy_node()
rclpy.shutdown()
"""


def test_starting_the_relay_loads_neither_pinocchio_nor_mujoco():
    with FakePx4() as fake:
        code = CHILD % {"addr": fake.address, "curve": CURVE_FILE, "forbidden": FORBIDDEN}
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd="/"
        )
        assert out.returncode == 0, out.stderr[-3000:]
        report = json.loads(out.stdout.strip().splitlines()[-1])
        assert report["ok"], out.stderr[-3000:]
        assert report["loaded"] == [], report
        assert fake.messages("HEARTBEAT"), "the relay did not start talking MAVLink"


def test_installed_executable_starts_streams_heartbeats_and_stops_on_sigint():
    exe = Path(get_package_prefix("fpr_mavlink_bridge")) / "lib" / "fpr_mavlink_bridge" / "relay"
    assert exe.is_file(), f"{exe} missing: run tools/bootstrap"
    with FakePx4() as fake:
        proc = subprocess.Popen(
            [
                str(exe),
                "--ros-args",
                "-r",
                "__node:=relay_exe_check",
                "--params-file",
                str(REPO / "config" / "params" / "relay.yaml"),
                "-p",
                f"connection:=udpout:{fake.address}",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=dict(os.environ),
        )
        try:
            ok = fake.wait_for(lambda: len(fake.messages("HEARTBEAT")) >= 2, 15.0)
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                _, err = proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                _, err = proc.communicate()
        assert ok, err[-3000:]
        assert proc.returncode == 0, err[-3000:]
        assert "configured drone1" in err
        time.sleep(0.1)
