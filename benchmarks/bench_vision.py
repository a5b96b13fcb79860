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
import statistics
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402

_common.prepare_relay_rig()  # this checkout's relay, MAVLink 2, a ROS domain of its own

import rclpy  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from fpr_common.qos import STATUS_QOS  # noqa: E402
from fpr_msgs.msg import MocapFrame  # noqa: E402

RESULTS = _common.RESULTS


class FakePx4Time(_common.UdpPeer):
    """Stamps every datagram on arrival (CLOCK_REALTIME); answers the relay's TIMESYNC
    requests."""

    def __init__(self) -> None:
        self.mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.odometry: list[tuple[int, float]] = []  # (arrival ns, x)
        super().__init__(self._on_datagram, clock=time.time_ns)

    def _on_datagram(self, t: int, data: bytes, addr) -> None:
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
    relay = _common.start_relay(
        rx.port, "relay_vision_bench", ["px4_params:=skip", "vision_body:=drone1"]
    )
    rclpy.init()
    node = rclpy.create_node("bench_vision_publisher")
    pub = node.create_publisher(MocapFrame, "/mocap/frame", STATUS_QOS)
    sent: dict[int, int] = {}  # frame number -> exposure ns
    try:
        _common.wait_for_subscriber(pub, "/mocap/frame")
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
        _common.stop_relay(relay)
        rx.close()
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
