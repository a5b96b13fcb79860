"""External vision through the relay: MOCAP exposure -> its ODOMETRY on the wire; stream rate.

    python benchmarks/bench_vision.py [--samples 1500] [--rate 100]

The relay runs as its own process (as on a drone's onboard computer) with `vision_body: drone1`,
sending MAVLink to a UDP socket of this process, which plays PX4's part of TIMESYNC (answers the
relay's requests with its clock, so the relay starts forwarding). This process publishes
fpr_msgs/MocapFrame at --rate Hz stamped with the wall clock at publication (the exposure, with
no camera delay), the body's x encoding the frame's number; a receiver thread stamps each
datagram as recvfrom() returns. Latency = arrival - exposure (CLOCK_REALTIME, shared by both
processes); rate = ODOMETRY per second of the run.

Writes benchmarks/results/vision.json and .md. Target: rate >= 50 Hz.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "fpr_mavlink_bridge"))
os.environ["MAVLINK20"] = "1"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))

import rclpy  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from fpr_common.qos import STATUS_QOS  # noqa: E402
from fpr_msgs.msg import MocapFrame  # noqa: E402

CURVE_FILE = REPO / "config" / "params" / "thrust_curve.yaml"
RESULTS = REPO / "benchmarks" / "results"


class FakePx4Time(threading.Thread):
    """Stamps every datagram on arrival; answers the relay's TIMESYNC requests."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.odometry: list[tuple[int, float]] = []  # (arrival ns, x)
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            t = time.time_ns()
            for m in self.mav.parse_buffer(data) or []:
                kind = m.get_type()
                if kind == "ODOMETRY":
                    self.odometry.append((t, float(m.y)))  # NED y = ENU x
                elif kind == "TIMESYNC" and m.tc1 == 0:
                    reply = self.mav.timesync_encode(time.time_ns(), m.ts1)
                    self.sock.sendto(reply.pack(self.mav), addr)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1500)
    ap.add_argument("--rate", type=float, default=100.0, help="MOCAP frame rate [Hz]")
    args = ap.parse_args()
    rx = FakePx4Time()
    rx.start()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(REPO / "fpr_mavlink_bridge"), env.get("PYTHONPATH", "")) if p
    )
    relay = subprocess.Popen(
        [sys.executable, "-m", "fpr_mavlink_bridge.relay_node", "--ros-args"]
        + ["-r", "__node:=relay_vision_bench"]
        + ["-p", f"connection:=udpout:127.0.0.1:{rx.port}"]
        + ["-p", f"thrust_curve_file:={CURVE_FILE}", "-p", "autostart:=true"]
        + ["-p", "px4_params:=skip", "-p", "vision_body:=drone1"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    rclpy.init()
    node = rclpy.create_node("bench_vision_publisher")
    pub = node.create_publisher(MocapFrame, "/mocap/frame", STATUS_QOS)
    sent: dict[int, int] = {}  # frame number -> exposure ns
    try:
        deadline = time.monotonic() + 20.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        if pub.get_subscription_count() < 1:
            raise RuntimeError("the relay never subscribed to /mocap/frame")
        msg = MocapFrame()
        msg.header.frame_id = "world"
        msg.body_names = ["platform", "drone1"]
        from geometry_msgs.msg import Pose

        msg.poses = [Pose(), Pose()]
        msg.poses[1].orientation.w = 1.0
        period = 1.0 / args.rate
        # warm-up: until ODOMETRY comes (TIMESYNC answered, DDS matched)
        deadline = time.monotonic() + 20.0
        while not rx.odometry and time.monotonic() < deadline:
            t = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
            pub.publish(msg)
            time.sleep(period)
        if not rx.odometry:
            raise RuntimeError("the relay never sent ODOMETRY during warm-up")
        n0 = len(rx.odometry)
        t_next = time.monotonic()
        t_start = time.time_ns()
        for i in range(1, args.samples + 1):
            t_next += period
            t = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
            msg.poses[1].position.x = i * 1e-3
            pub.publish(msg)
            sent[i] = t
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        t_end = time.time_ns()
        time.sleep(0.3)
    finally:
        relay.send_signal(signal.SIGINT)
        try:
            relay.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            relay.kill()
        rx.stop.set()
        rx.join(timeout=2)
        node.destroy_node()
        rclpy.try_shutdown()
    lat_ms = []
    seen = set()
    for t_arr, x in rx.odometry[n0:]:
        i = round(x * 1e3)
        if i in sent and i not in seen:
            seen.add(i)
            lat_ms.append((t_arr - sent[i]) / 1e6)
    lat_ms.sort()
    rate = len(seen) / ((t_end - t_start) / 1e9)

    def q(p: float) -> float:
        return lat_ms[min(len(lat_ms) - 1, int(p * len(lat_ms)))]

    res = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.platform()}, {os.cpu_count()} CPUs",
        "mocap_rate_hz": args.rate,
        "samples": args.samples,
        "received": len(seen),
        "odometry_rate_hz": rate,
        "latency_median_ms": statistics.median(lat_ms),
        "latency_p99_ms": q(0.99),
        "latency_max_ms": lat_ms[-1],
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "vision.json").write_text(json.dumps(res, indent=2) + "\n")
    met = "met" if rate >= 50.0 else "NOT met"
    (RESULTS / "vision.md").write_text(
        "# External vision: MOCAP exposure -> ODOMETRY on the wire\n\n"
        f"{res['date']}, {res['machine']}; relay in its own process, MocapFrame at "
        f"{args.rate:g} Hz, loopback UDP.\n\n"
        "| frames | received | rate [Hz] | median [ms] | p99 [ms] | max [ms] | target rate |\n"
        "|---|---|---|---|---|---|---|\n"
        f"| {args.samples} | {len(seen)} | {rate:.1f} | {res['latency_median_ms']:.3f} | "
        f"{res['latency_p99_ms']:.3f} | {res['latency_max_ms']:.3f} | >= 50 Hz: {met} |\n\n"
        "Produced by `python benchmarks/bench_vision.py`.\n"
    )
    print(json.dumps(res, indent=2))
    return 0 if rate >= 50.0 else 1


if __name__ == "__main__":
    sys.exit(main())
