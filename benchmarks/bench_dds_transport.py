"""Benchmark (issue 26): the round trip of a /fpr/state-sized message between two processes over
Fast DDS's default transports (shared memory first) and over UDPv4 only, which the runner gives
the graph (fpr_bringup.runner.DDS_TRANSPORT_ENV).

    python benchmarks/bench_dds_transport.py [--samples 2000] [--rounds 2] [--name NAME]

Each round runs both transports, one after the other (the machine's load drifts): an echo
process takes fpr_msgs/State on one topic and publishes it back on another (STATE_QOS, reliable,
keep last 1), the pinging process sends one every 5 ms and times each answer. Writes
benchmarks/results/<NAME>.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

TRANSPORTS = {"shared memory + UDPv4 (Fast DDS default)": "DEFAULT", "UDPv4 only": "UDPv4"}


def echo() -> None:
    import rclpy

    from fpr_common.qos import STATE_QOS
    from fpr_msgs.msg import State

    rclpy.init()
    node = rclpy.create_node("bench_echo")
    pub = node.create_publisher(State, "/bench/pong", STATE_QOS)
    node.create_subscription(State, "/bench/ping", pub.publish, STATE_QOS)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass


def ping(samples: int) -> None:
    import rclpy

    from fpr_common.qos import STATE_QOS
    from fpr_msgs.msg import State

    rclpy.init()
    node = rclpy.create_node("bench_ping")
    got: list[int] = []
    pub = node.create_publisher(State, "/bench/ping", STATE_QOS)
    node.create_subscription(State, "/bench/pong", lambda m: got.append(time.perf_counter_ns()), 1)
    end = time.monotonic() + 30.0
    while pub.get_subscription_count() == 0 or node.count_publishers("/bench/pong") == 0:
        rclpy.spin_once(node, timeout_sec=0.1)
        if time.monotonic() > end:
            raise SystemExit("no echo after 30 s")
    msg, rtt_us, lost = State(), [], 0
    for k in range(samples + 100):  # the first 100 warm up
        n0, t0 = len(got), time.perf_counter_ns()
        pub.publish(msg)
        deadline = time.monotonic() + 1.0
        while len(got) == n0 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.005)
        if len(got) == n0:
            lost += 1
        elif k >= 100:
            rtt_us.append((got[-1] - t0) / 1000.0)
        time.sleep(max(0.0, 0.005 - (time.perf_counter_ns() - t0) * 1e-9))
    print(json.dumps({"rtt_us": rtt_us, "lost": lost}), flush=True)


def run(transport: str, samples: int) -> dict:
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS=transport)
    env.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))
    me = [sys.executable, __file__]
    e = subprocess.Popen([*me, "--role", "echo"], env=env)
    try:
        out = subprocess.run(
            [*me, "--role", "ping", "--samples", str(samples)],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        e.terminate()
        e.wait(timeout=10)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    rtt = np.asarray(res["rtt_us"])
    return {
        "median_us": float(np.median(rtt)),
        "p99_us": float(np.percentile(rtt, 99)),
        "n": int(rtt.size),
        "lost": res["lost"],
        "load_avg_1min": os.getloadavg()[0],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--role", default="driver", choices=("driver", "echo", "ping"))
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--name", default="bench_dds_transport")
    args = ap.parse_args()
    if args.role == "echo":
        return echo()
    if args.role == "ping":
        return ping(args.samples)
    rows = []
    for r in range(args.rounds):
        for label, transport in TRANSPORTS.items():
            rows.append({"round": r + 1, "transport": label, **run(transport, args.samples)})
            print(rows[-1], flush=True)
    md = [
        "# Round trip of a State message between two processes, by Fast DDS transport",
        "",
        f"{machine()['time_utc']}, {os.cpu_count()} cores shared with other engineers' work "
        "(the 1-minute load at each run's end in the table).",
        "",
        f"    python benchmarks/bench_dds_transport.py --samples {args.samples} "
        f"--rounds {args.rounds}",
        "",
        "| round | transport | median [us] | p99 [us] | answers | lost | load |",
        "|---|---|---|---|---|---|---|",
    ]
    md += [
        f"| {x['round']} | {x['transport']} | {x['median_us']:.0f} | {x['p99_us']:.0f} | "
        f"{x['n']} | {x['lost']} | {x['load_avg_1min']:.1f} |"
        for x in rows
    ]
    write_results(args.name, {"machine": machine(), "runs": rows}, "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
