"""Small helpers shared by the benchmark scripts: timing statistics and result files."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def time_calls(
    fn: Callable[[], object], n: int, warmup: int = 200, clock: Callable[[], int] | None = None
) -> np.ndarray:
    """Time of `n` calls of fn [us], one sample per call: wall time, or `clock` [ns]."""
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    clock = clock or time.perf_counter_ns
    for k in range(n):
        t0 = clock()
        fn()
        out[k] = clock() - t0
    return out / 1000.0


def stats_us(samples_us: np.ndarray) -> dict[str, float]:
    return {
        "median_us": float(np.median(samples_us)),
        "p99_us": float(np.percentile(samples_us, 99)),
        "mean_us": float(np.mean(samples_us)),
        "n": int(samples_us.size),
    }


def timing_table(res: dict[str, dict], first: str = "what") -> list[str]:
    """Markdown rows of stats_us results by name: median and p99 [us]."""
    rows = [f"| {first} | median [us] | p99 [us] |", "|---|---|---|"]
    return rows + [f"| {k} | {s['median_us']:.1f} | {s['p99_us']:.1f} |" for k, s in res.items()]


def machine() -> dict[str, object]:
    return {
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def write_results(name: str, data: dict, markdown: str) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(data, indent=2) + "\n")
    (RESULTS / f"{name}.md").write_text(markdown)
    print(markdown)


# ------------------------------------------------------------------ the relay as a process
REPO = Path(__file__).resolve().parents[1]
THRUST_CURVE_FILE = REPO / "config" / "params" / "thrust_curve.yaml"


def prepare_relay_rig() -> None:
    """Before importing rclpy or pymavlink: this checkout's relay sources first, MAVLink 2, and a
    ROS domain of this process's own (like the tests, conftest.py), so no other graph on this
    machine interferes."""
    import sys

    sys.path.insert(0, str(REPO / "fpr_mavlink_bridge"))
    os.environ["MAVLINK20"] = "1"
    claim_own_domain()


def claim_own_domain() -> None:
    """ROS_DOMAIN_ID (unless the caller set one) from a slot this process holds a lock on, as
    the tests do (tests/helpers/slot.py): no other run on this machine shares it."""
    import sys

    if "ROS_DOMAIN_ID" in os.environ:
        return
    sys.path.insert(0, str(REPO))
    from tests.helpers.slot import DOMAIN_BASE, claim_slot

    os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_BASE + claim_slot(os.getpid()))


class UdpPeer:
    """The relay's `udpout:` peer: a loopback UDP socket read by a thread that stamps each
    datagram as recvfrom() returns (`clock`, ns) and hands (stamp_ns, data, addr) to
    `on_datagram` (which may answer through `sock`)."""

    def __init__(self, on_datagram, clock=time.monotonic_ns) -> None:
        import socket
        import threading

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.on_datagram, self.clock = on_datagram, clock
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            self.on_datagram(self.clock(), data, addr)

    def start(self) -> None:
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)


def start_relay(port: int, node_name: str, params: list[str]):
    """The relay node as its own process (as on a drone's onboard computer), streaming to
    127.0.0.1:`port`, with the thrust curve, autostart and `params` ("name:=value")."""
    import subprocess
    import sys

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(REPO / "fpr_mavlink_bridge"), env.get("PYTHONPATH", "")) if p
    )
    cmd = [sys.executable, "-m", "fpr_mavlink_bridge.relay_node", "--ros-args"]
    cmd += ["-r", f"__node:={node_name}", "-p", f"connection:=udpout:127.0.0.1:{port}"]
    cmd += ["-p", f"thrust_curve_file:={THRUST_CURVE_FILE}", "-p", "autostart:=true"]
    for p in params:
        cmd += ["-p", p]
    return subprocess.Popen(
        cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )


def stop_relay(relay) -> str:
    """SIGINT, then kill after 10 s; the relay's stderr."""
    import signal
    import subprocess

    relay.send_signal(signal.SIGINT)
    try:
        return relay.communicate(timeout=10)[1] or ""
    except subprocess.TimeoutExpired:
        relay.kill()  # then what it wrote until then
    return relay.communicate()[1] or ""


def wait_for_subscriber(pub, topic: str, timeout_s: float = 20.0) -> None:
    """Until `pub` (rclpy publisher on `topic`) has a subscriber; RuntimeError after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    if pub.get_subscription_count() < 1:
        raise RuntimeError(f"the relay never subscribed to {topic}")
