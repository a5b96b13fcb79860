"""Latency of the MAVLink relay: DroneCommand publication -> its SET_ATTITUDE_TARGET on the wire.

    python benchmarks/bench_bridge_latency.py [--samples 1500] [--rate 100]

The relay runs as its own process (as on a drone's onboard computer), configured with
`udpout:` to a UDP socket of this process. This process publishes fpr_msgs/DroneCommand at
--rate Hz, each with a distinct thrust, stamps time.monotonic_ns() just before publish(), and
a receiver thread stamps each datagram as recvfrom() returns (CLOCK_MONOTONIC is shared by the
two processes). A packet is matched to its command by its normalized thrust (the shared thrust
curve), so a re-sent older set-point is never mistaken for a new one. Loopback UDP and the
receiver's wake-up (~10-30 us) are included in the numbers.

Writes benchmarks/results/bridge_latency.json and .md. Target: median <= 1 ms.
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

from fpr_common.qos import COMMAND_QOS  # noqa: E402
from fpr_mavlink_bridge.thrust_curve import load_thrust_curve  # noqa: E402
from fpr_msgs.msg import DroneCommand  # noqa: E402

CURVE_FILE = _common.THRUST_CURVE_FILE
RESULTS = _common.RESULTS


class Receiver(_common.UdpPeer):
    """Timestamps every datagram on arrival (CLOCK_MONOTONIC); parsing happens afterwards."""

    def __init__(self) -> None:
        self.packets: list[tuple[int, bytes]] = []
        super().__init__(lambda t, data, _addr: self.packets.append((t, data)))


def thrust_for(i: int) -> float:
    # 400 distinct thrusts 2.0 .. 9.98 N: far apart on the wire (float32) and all below max.
    return 2.0 + (i % 400) * 0.02


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1500)
    ap.add_argument("--rate", type=float, default=100.0, help="command rate [Hz]")
    ap.add_argument("--warmup", type=int, default=100)
    args = ap.parse_args()

    curve = load_thrust_curve(CURVE_FILE)
    rx = Receiver()
    rx.start()
    relay = _common.start_relay(
        rx.port,
        "relay_bench",
        # the receiving socket answers no parameter protocol: px4_params skip
        ["command_timeout_s:=0.1", "setpoint_rate_hz:=50.0", "px4_params:=skip"],
    )
    rclpy.init()
    node = rclpy.create_node("bench_bridge_publisher")
    pub = node.create_publisher(DroneCommand, "/fpr/drone1/command", COMMAND_QOS)
    sent: list[tuple[int, float]] = []
    try:
        _common.wait_for_subscriber(pub, "/fpr/drone1/command")
        time.sleep(0.5)
        msg = DroneCommand(drone_index=0, drone_name="drone1")
        # a tilted attitude (non-identity quaternion): 10 deg roll
        msg.attitude.x, msg.attitude.w = 0.0871557, 0.9961947
        period = 1.0 / args.rate
        # Warm up until set-points come back on the wire (DDS matching can take a while).
        probe = mavutil.mavlink.MAVLink(None)
        probe.robust_parsing = True
        seen, n_probed, deadline = False, 0, time.monotonic() + 20.0
        while not seen and time.monotonic() < deadline:
            msg.thrust_n = 1.0
            msg.header.stamp = node.get_clock().now().to_msg()  # the relay's stamp window
            pub.publish(msg)
            time.sleep(period)
            for _, data in rx.packets[n_probed:]:
                msgs = probe.parse_buffer(data) or []
                seen = seen or any(m.get_type() == "SET_ATTITUDE_TARGET" for m in msgs)
            n_probed = len(rx.packets)
        if not seen:
            raise RuntimeError(
                "the relay never streamed a set-point during warm-up; its log:\n"
                + _common.stop_relay(relay)[-3000:]
            )
        t_next = time.monotonic()
        for i in range(args.warmup + args.samples):
            t_next += period
            msg.thrust_n = thrust_for(i)
            msg.header.stamp = node.get_clock().now().to_msg()
            t_pub = time.monotonic_ns()
            pub.publish(msg)
            if i >= args.warmup:
                sent.append((t_pub, curve.normalized_from_newtons(msg.thrust_n)[0]))
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        time.sleep(0.3)
    finally:
        relay_err = _common.stop_relay(relay)
        rx.close()
        node.destroy_node()
        rclpy.try_shutdown()

    # Decode the wire, then match each command to the first set-point after it with its thrust.
    mav = mavutil.mavlink.MAVLink(None)
    mav.robust_parsing = True
    wire: list[tuple[int, float]] = []
    for t, data in rx.packets:
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == "SET_ATTITUDE_TARGET":
                wire.append((t, m.thrust))
    latencies_ms: list[float] = []
    j = 0
    missing = 0
    for t_pub, u in sent:
        while j < len(wire) and wire[j][0] < t_pub:
            j += 1
        k = j
        while k < len(wire) and abs(wire[k][1] - u) > 2e-6 and wire[k][0] - t_pub < 50e6:
            k += 1
        if k < len(wire) and abs(wire[k][1] - u) <= 2e-6:
            latencies_ms.append((wire[k][0] - t_pub) / 1e6)
            j = k
        else:
            missing += 1
    if not latencies_ms:
        print(
            f"no set-point matched ({len(rx.packets)} datagrams, {len(wire)} set-points, "
            f"{len(sent)} commands); relay stderr:\n" + relay_err[-3000:],
            file=sys.stderr,
        )
        return 1
    lat = sorted(latencies_ms)

    def pct(p: float) -> float:
        return lat[min(len(lat) - 1, int(round(p / 100.0 * (len(lat) - 1))))]

    result = {
        "benchmark": "bridge_latency",
        "what": "DroneCommand publish() -> SET_ATTITUDE_TARGET datagram received on loopback",
        "date_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "rmw": os.environ.get("RMW_IMPLEMENTATION", ""),
        },
        "config": {
            "samples": args.samples,
            "warmup": args.warmup,
            "command_rate_hz": args.rate,
            "executor": "SingleThreadedExecutor (relay process)",
            "qos": "RELIABLE, KEEP_LAST 1",
        },
        "n_matched": len(lat),
        "n_missing": missing,
        "median_ms": statistics.median(lat),
        "p90_ms": pct(90),
        "p99_ms": pct(99),
        "max_ms": lat[-1],
        "mean_ms": statistics.fmean(lat),
        "target_median_ms": 1.0,
        "meets_target": statistics.median(lat) <= 1.0,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "bridge_latency.json").write_text(json.dumps(result, indent=2) + "\n")
    md = [
        "# Relay latency: command publication -> SET_ATTITUDE_TARGET on the wire",
        "",
        f"{result['date_utc']}, {result['machine']['platform']}, "
        f"{result['machine']['cpus']} CPUs, {result['machine']['rmw']}; relay in its own "
        f"process ({result['config']['executor']}), commands at {args.rate:g} Hz, loopback UDP.",
        "",
        "| samples | missing | median [ms] | p90 [ms] | p99 [ms] | max [ms] | target median |",
        "|---|---|---|---|---|---|---|",
        f"| {len(lat)} | {missing} | {result['median_ms']:.3f} | {result['p90_ms']:.3f} | "
        f"{result['p99_ms']:.3f} | {result['max_ms']:.3f} | <= 1 ms: "
        f"{'met' if result['meets_target'] else 'NOT met'} |",
        "",
        "Produced by `python benchmarks/bench_bridge_latency.py`.",
        "",
    ]
    (RESULTS / "bridge_latency.md").write_text("\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
