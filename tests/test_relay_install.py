"""The relay installed alone, as on a drone's onboard computer (issue 30): `tools/bootstrap
--relay` into a fresh venv and build folder (requirements-relay*.txt; colcon builds fpr_msgs,
fpr_config, fpr_common and fpr_mavlink_bridge only), then that install's relay executable runs
over a pseudo-terminal serial line against the stand-in PX4 and streams this process's commands.

Needs PyPI (pip's cache makes a second run quick); 60-70 s on our loaded 2-core machine."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from fpr_common.qos import COMMAND_QOS, STATUS_QOS
from fpr_mavlink_bridge.fake_px4 import FakePx4
from fpr_msgs.msg import DroneCommand, DroneStatus
from tests.helpers.pty_link import PtySerialBridge

REPO = Path(__file__).resolve().parents[1]
CENTRAL_ONLY = ("pinocchio", "mujoco", "scipy", "matplotlib", "fpr_model", "fpr_sim")
# what the developer's environment sets; the relay's install must not lean on any of it
OURS = ("PYTHONPATH", "AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "LD_LIBRARY_PATH", "VIRTUAL_ENV")


def _clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in OURS and not k.startswith("COLCON")}
    env["PATH"] = "/usr/local/bin:/usr/bin:/bin"
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    return env


@pytest.mark.slow
def test_relay_only_install_builds_and_flies_a_serial_link(tmp_path):
    work = tmp_path / "onboard"
    env = dict(_clean_env(), FPR_VENV=str(work / "venv"), FPR_WORK=str(work))
    t0 = time.monotonic()
    boot = subprocess.run(
        [str(REPO / "tools" / "bootstrap"), "--relay"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    build_s = time.monotonic() - t0
    if boot.returncode != 0 and "pip" in boot.stderr and "connection" in boot.stderr.lower():
        pytest.skip(
            f"PyPI unreachable, the relay-only install cannot be made: {boot.stderr[-300:]}"
        )
    assert boot.returncode == 0, boot.stderr[-3000:]
    print(f"tools/bootstrap --relay: {build_s:.1f} s\n{boot.stderr}")
    installed = sorted(p.name for p in (work / "install").glob("share/fpr_*"))
    assert installed == ["fpr_common", "fpr_config", "fpr_mavlink_bridge", "fpr_msgs"], installed
    probe = subprocess.run(
        [
            str(work / "venv" / "bin" / "python"),
            "-c",
            "import importlib.util as u, sys; "
            f"print(' '.join(m for m in {CENTRAL_ONLY!r} if u.find_spec(m)))",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd="/",  # not the checkout: its folders would pass for packages
    )
    assert probe.returncode == 0 and probe.stdout.strip() == "", (probe.stdout, probe.stderr)

    with FakePx4() as fake, PtySerialBridge(fake.address, tmp_path / "ttyPX4") as line:
        relay = subprocess.Popen(
            [
                "bash",
                "-c",
                f". {work}/.fpr_env.sh && exec {work}/install/lib/fpr_mavlink_bridge/relay "
                f"--ros-args -r __node:=relay1 -p connection:={line.connection} "
                "-p autostart:=true -p command_timeout_s:=0.5",
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        rclpy.init()
        node = rclpy.create_node("relay_install_check")
        statuses: list[DroneStatus] = []
        node.create_subscription(DroneStatus, "/fpr/drone1/status", statuses.append, STATUS_QOS)
        pub = node.create_publisher(DroneCommand, "/fpr/drone1/command", COMMAND_QOS)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        try:
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline and relay.poll() is None:
                cmd = DroneCommand(drone_index=0, drone_name="drone1", thrust_n=5.0)
                cmd.attitude.w = 1.0
                cmd.header.stamp = node.get_clock().now().to_msg()
                pub.publish(cmd)
                ex.spin_once(timeout_sec=0.02)
                if statuses and statuses[-1].streaming and statuses[-1].link == 0:
                    break
            assert relay.poll() is None, relay.communicate(timeout=10)[0][-3000:]
            assert statuses, "no DroneStatus from the relay-only install"
            assert statuses[-1].streaming and statuses[-1].link == 0, statuses[-1]
            assert fake.wait_for(lambda: len(fake.messages("SET_ATTITUDE_TARGET")) > 5, 5.0)
            assert line.frames_from_relay > 0
        finally:
            relay.send_signal(signal.SIGINT)
            try:
                out, _ = relay.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                relay.kill()
                out, _ = relay.communicate()
            ex.shutdown()
            node.destroy_node()
            rclpy.try_shutdown()
        assert relay.returncode == 0, out[-3000:]
