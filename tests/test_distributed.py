"""More than one machine (issue 9, part 3).

1. The central nodes and each relay on separate "hosts": Linux network namespaces made by this
   test (central, drone1..3, and a bridge namespace holding a Linux bridge), joined by veth
   pairs on a private /24 chosen per run; only interfaces this test creates are addressed.
   DDS discovery crosses them by FastDDS's default multicast (the bridge forwards it), data by
   UDPv4 only (FASTDDS_BUILTIN_TRANSPORTS=UDPv4: shared memory would otherwise bypass the links),
   MAVLink UDP from each relay to the simulator's address in the central namespace. A segment
   is flown, and the command latency across the links is measured: the same DroneCommand is
   received by a probe in the central namespace and by one in drone1's namespace, both stamping
   the wall clock (same kernel clock), matched by their header stamp (the difference is what the
   link adds over a same-host subscriber), and a ping-pong between the central namespace and
   drone1's gives the one-way latency (half the round trip) during the flight. Skipped, with the
   reason, where the machine forbids network namespaces (no root, no CAP_NET_ADMIN, no iproute2).
2. Two flights at the same time on one machine with different ROS_DOMAIN_IDs and MAVLink ports
   never interfere: different trajectories, each bag holds only its own reference values and
   one publisher per topic. The overlap is made, not hoped for: flight a hovers (its director's
   wait_for_go) until flight b is armed, then gets its go.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.helpers.slot import extra_domain_id, run_slot

REPO = Path(__file__).resolve().parents[1]
GRAPH = REPO / "config" / "graph" / "flight.yaml"
DIRECTOR = "fpr_director"
RECORDER = "fpr_record"


def _stamp(st) -> float:
    return st.sec + st.nanosec * 1e-9


def _fly(args: list[str], env: dict[str, str], out: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "fpr_bringup.fly", "--output", str(out), "--no-report", *args]
    log = open(out.parent / f"{out.name}.stdout", "w")  # noqa: SIM115
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)


# ------------------------------------------------------------------------- two ROS domains
GO_WAIT = "waiting for /fpr_director/go"


def _wait_line(log: Path, proc: subprocess.Popen, line: str, timeout_s: float, what: str) -> None:
    """Wait until `line` is in the flight's log; fail with its tail if it exits or times out."""
    end = time.monotonic() + timeout_s
    while line not in log.read_text():
        assert proc.poll() is None, (
            f"{what} exited (rc {proc.returncode}):\n{log.read_text()[-4000:]}"
        )
        assert time.monotonic() < end, (
            f"{what}: no {line!r} in {timeout_s:.0f} s:\n{log.read_text()[-4000:]}"
        )
        time.sleep(0.2)


_GO_CODE = (
    "import rclpy, sys\n"
    "from std_srvs.srv import Trigger\n"
    "rclpy.init(); n = rclpy.create_node('fpr_test_go')\n"
    "c = n.create_client(Trigger, '/fpr_director/go')\n"
    "assert c.wait_for_service(timeout_sec=60.0), 'no /fpr_director/go'\n"
    "f = c.call_async(Trigger.Request())\n"
    "rclpy.spin_until_future_complete(n, f, timeout_sec=60.0)\n"
    "r = f.result(); print(r.message); sys.exit(0 if r.success else 3)\n"
)


def _call_go(env: dict[str, str]) -> str:
    """Call /fpr_director/go (std_srvs/Trigger) in env's ROS domain; its answer's message."""
    res = subprocess.run(
        [sys.executable, "-c", _GO_CODE], env=env, capture_output=True, text=True, timeout=180
    )
    assert res.returncode == 0, (
        f"go refused or failed (rc {res.returncode}): {res.stdout}{res.stderr}"
    )
    return res.stdout.strip()


def test_two_flights_with_different_domain_ids_never_interfere(tmp_path):
    from fpr_bringup.bag import BagReader

    base = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    dom_b = extra_domain_id()
    port = 24000 + (run_slot() % 200) * 16
    env = {n: dict(os.environ, ROS_DOMAIN_ID=str(d)) for n, d in (("a", base), ("b", dom_b))}
    logs = {n: tmp_path / f"{n}.stdout" for n in ("a", "b")}
    runs = {}

    def start(name: str, traj: str, p: int, extra: list[str]) -> None:
        out = tmp_path / name
        out.mkdir()
        args = ["--profile", "ideal", "--trajectory", traj, "--mavlink-base-port", str(p)]
        # steps bounded generously: each bring-up shares two cores with the other graph
        args += ["--timeout", "900", "--set", "step_timeout_s=240", *extra]
        runs[name] = (_fly(args, env[name], out), out)

    # the overlap by construction, not by timing (CI once brought b up in more wall time than
    # a's whole flight took): a arms, then hovers on its first sample until its director's go;
    # b is brought up meanwhile (the two bring-ups, 18 interpreters, are not started together on
    # a 2-core machine); once b is armed, a gets its go, and both graphs fly at once
    start("a", "hover_long_a", port, ["--set", "wait_for_go=true"])
    _wait_line(logs["a"], runs["a"][0], GO_WAIT, 400, "flight a")
    start("b", "hover_short_b", port + 8, [])
    _wait_line(logs["b"], runs["b"][0], "all drones armed in OFFBOARD", 600, "flight b")
    assert runs["a"][0].poll() is None, f"flight a ended:\n{logs['a'].read_text()[-4000:]}"
    assert "starts now" in _call_go(env["a"])
    for name, (proc, out) in runs.items():
        rc = proc.wait(timeout=700)
        text = (out.parent / f"{out.name}.stdout").read_text()
        assert rc == 0, f"flight {name} failed:\n{text[-4000:]}"
        assert "[director] trajectory finished" in text
    bags = {n: BagReader(out / "bag") for n, (_, out) in runs.items()}

    def refs(n):
        r = bags[n]
        return [r.decode(m) for m in r.messages(["/fpr/reference"])]

    ra, rb = refs("a"), refs("b")
    xa = np.array(
        [(m.platform.position.x, m.platform.position.y, m.platform.position.z) for m in ra]
    )
    xb = np.array(
        [(m.platform.position.x, m.platform.position.y, m.platform.position.z) for m in rb]
    )
    # a (hover_long_a): y always 0, z up to 1.6; b: x always 0, y down to -0.1, z up to 1.1
    assert np.max(np.abs(xa[:, 1])) < 1e-9
    assert abs(np.max(xa[:, 2]) - 1.6) < 1e-6
    assert np.max(np.abs(xb[:, 0])) < 1e-9 and np.min(xb[:, 1]) < -0.09
    assert abs(np.max(xb[:, 2]) - 1.1) < 1e-6
    # one publisher per topic in each flight (a second flight's nodes would double them)
    for n, r in bags.items():
        for topic in ("/fpr/reference", "/fpr/state", "/fpr/drone1/command", "/clock"):
            assert len(r.offered_qos(topic)) == 1, (n, topic, r.offered_qos(topic))


# ----------------------------------------------------------------------- network namespaces
class Netns:
    """Namespaces central/drone1..3 + a bridge namespace, veth pairs, a private /24."""

    def __init__(self, hosts: list[str]) -> None:
        self.tag = f"{os.getpid() % 1000:03d}{random.randrange(100):02d}"
        self.subnet = f"10.{random.randrange(200, 250)}.{random.randrange(1, 250)}"
        self.bridge = f"fprbr{self.tag}"
        self.ns = {h: f"fpr{h[:2]}{h[-1]}{self.tag}" for h in hosts}
        self.ip = {h: f"{self.subnet}.{i + 1}" for i, h in enumerate(hosts)}
        self.created: list[str] = []

    @staticmethod
    def run(*argv: str) -> None:
        res = subprocess.run(argv, capture_output=True, text=True, timeout=20)
        if res.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)}: {res.stderr.strip()}")

    def up(self) -> None:
        r = self.run
        r("ip", "netns", "add", self.bridge)
        self.created.append(self.bridge)
        r("ip", "-n", self.bridge, "link", "add", "br0", "type", "bridge")
        r("ip", "-n", self.bridge, "link", "set", "br0", "up")
        for i, (h, ns) in enumerate(self.ns.items()):
            r("ip", "netns", "add", ns)
            self.created.append(ns)
            a, b = f"fa{self.tag}{i}", f"fb{self.tag}{i}"
            r("ip", "link", "add", a, "type", "veth", "peer", "name", b)
            r("ip", "link", "set", a, "netns", ns)
            r("ip", "link", "set", b, "netns", self.bridge)
            r("ip", "-n", self.bridge, "link", "set", b, "master", "br0")
            r("ip", "-n", self.bridge, "link", "set", b, "up")
            r("ip", "-n", ns, "addr", "add", f"{self.ip[h]}/24", "dev", a)
            r("ip", "-n", ns, "link", "set", a, "up")
            r("ip", "-n", ns, "link", "set", "lo", "up")
            # DDS discovery is multicast (239.255.0.1): route it onto the link
            r("ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", a)

    def down(self) -> None:
        for ns in reversed(self.created):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20)
        self.created = []

    def prefix(self, host: str) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host]]


def _namespaces_allowed() -> str | None:
    """None when this machine lets us create network namespaces, else the reason."""
    if shutil.which("ip") is None:
        return "iproute2 ('ip') is not installed"
    name = f"fprprobe{os.getpid() % 100000}"
    res = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if res.returncode != 0:
        return f"'ip netns add' is not permitted here: {res.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return None


PROBE = r"""
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from fpr_msgs.msg import DroneCommand
out, seconds = sys.argv[1], float(sys.argv[2])
rclpy.init()
n = rclpy.create_node("latency_probe_" + sys.argv[3])
got = []
n.create_subscription(DroneCommand, "/fpr/drone1/command",
    lambda m: got.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, time.time())),
    QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
end = time.monotonic() + seconds
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
    if got and len(got) % 500 == 0:
        json.dump(got, open(out, "w"))
json.dump(got, open(out, "w"))
"""


PING = r"""
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
mode, out, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
rclpy.init()
n = rclpy.create_node("latency_" + mode)
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
rtt = []
if mode == "pong":  # echo every ping back (drone namespace)
    pub = n.create_publisher(Header, "/fpr/latency/pong", qos)
    n.create_subscription(Header, "/fpr/latency/ping", pub.publish, qos)
else:  # ping at 50 Hz (central namespace), round trip from the echoed wall-clock stamp
    pub = n.create_publisher(Header, "/fpr/latency/ping", qos)
    n.create_subscription(Header, "/fpr/latency/pong",
        lambda m: rtt.append(time.time() - (m.stamp.sec + m.stamp.nanosec * 1e-9)), qos)
    def ping():
        t = time.time()
        h = Header(frame_id="ping")
        h.stamp.sec, h.stamp.nanosec = int(t), int((t % 1) * 1e9)
        pub.publish(h)
    n.create_timer(0.02, ping)
end = time.monotonic() + seconds
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.01)
    if mode == "ping" and rtt and len(rtt) % 250 == 0:
        json.dump(rtt, open(out, "w"))
if mode == "ping":
    json.dump(rtt, open(out, "w"))
"""


def test_graph_flies_across_network_namespaces_and_command_latency_is_measured(tmp_path):
    reason = _namespaces_allowed()
    if reason is not None:
        pytest.skip(f"network namespaces unavailable, multi-host test not run: {reason}")
    from fpr_bringup.graph import load_graph
    from fpr_bringup.runner import GraphRun, stream_lines, tail

    hosts = ["central", "drone1", "drone2", "drone3"]
    net = Netns(hosts)
    data = yaml.safe_load(GRAPH.read_text())
    data["variables"].update({"profile": "ideal", "trajectory": "fault_hover"})
    path = tmp_path / "graph.yaml"
    for node in data["nodes"]:
        p = node.setdefault("parameters", {})
        if node["name"] == "fpr_sim":
            p["mavlink_bind_address"] = net.ip["central"]
        elif node["name"].startswith("relay"):
            p["connection"] = f"udpout:{net.ip['central']}:${{port}}"
        elif node["name"] == DIRECTOR:
            p["graph"] = str(path)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "out"
    port = 25000 + (run_slot() % 200) * 8
    graph = load_graph(path, {"output": str(out), "mavlink_base_port": port})
    assert {n.host for n in graph.nodes} == set(hosts)
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    env.pop("ROS_LOCALHOST_ONLY", None)
    probes = []
    text: list[str] = []
    try:
        net.up()
        run = GraphRun(
            graph,
            out / "logs",
            env=env,
            stream={DIRECTOR},
            host_prefix={h: net.prefix(h) for h in hosts},
        )
        try:
            run.start([n.name for n in graph.nodes if n.name != DIRECTOR])
            for h in ("central", "drone1"):
                probes.append(
                    subprocess.Popen(
                        [
                            *net.prefix(h),
                            sys.executable,
                            "-c",
                            PROBE,
                            str(tmp_path / f"{h}.json"),
                            "240",
                            h,
                        ],
                        env=env,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.STDOUT,
                    )
                )
            for h, mode in (("drone1", "pong"), ("central", "ping")):
                probes.append(
                    subprocess.Popen(
                        [
                            *net.prefix(h),
                            sys.executable,
                            "-c",
                            PING,
                            mode,
                            str(tmp_path / "rtt.json"),
                            "240",
                        ],
                        env=env,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.STDOUT,
                    )
                )
            time.sleep(2.0)
            run.start([DIRECTOR])
            director = run.proc(DIRECTOR)
            t0 = time.monotonic()
            while True:
                text += stream_lines(director)
                exited = run.poll()
                if director in exited:
                    text += stream_lines(director)
                    break
                crashed = [p for p in exited if p is not director]
                assert not crashed, "\n".join(f"{p.node.name}: {tail(p.log_path)}" for p in crashed)
                assert time.monotonic() - t0 < 500, "".join(text)[-3000:]
                time.sleep(0.05)
        finally:
            order = [n.name for n in graph.nodes if n.name not in (RECORDER, DIRECTOR)]
            codes = run.stop([DIRECTOR, *reversed(order), RECORDER])
            for p in probes:
                p.terminate()
            for p in probes:
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
    finally:
        net.down()
    joined = "".join(text)
    assert director.returncode == 0, joined[-4000:]
    assert "[director] trajectory finished" in joined
    assert all(c == 0 for c in codes.values()), codes
    # the relays really ran in the drone namespaces and talked to the sim across the links
    for k in (1, 2, 3):
        log = (out / "logs" / f"relay{k}.log").read_text()
        assert log.startswith(f"ip netns exec {net.ns[f'drone{k}']} "), log[:200]
        assert f"udpout:{net.ip['central']}:{port + k - 1}" in log
    # latency of the same command: drone1's namespace minus the central namespace
    central = dict(json.loads((tmp_path / "central.json").read_text()))
    remote = dict(json.loads((tmp_path / "drone1.json").read_text()))
    common = sorted(set(central) & set(remote))
    assert len(common) > 200, (len(central), len(remote), len(common))
    extra = np.array([remote[s] - central[s] for s in common]) * 1e3
    rtt = np.array(json.loads((tmp_path / "rtt.json").read_text())) * 1e3
    assert len(rtt) > 100, len(rtt)
    res = {
        "commands_matched": len(common),
        "command_latency_ms_vs_central_median": float(np.median(extra)),
        "command_latency_ms_vs_central_p99": float(np.percentile(extra, 99)),
        "ping_pong_samples": len(rtt),
        "one_way_ms_median": float(np.median(rtt) / 2),
        "one_way_ms_p99": float(np.percentile(rtt, 99) / 2),
        "subnet": f"{net.subnet}.0/24",
    }
    (tmp_path / "latency.json").write_text(json.dumps(res, indent=2))
    print(f"command latency across the namespace link (vs the central namespace): {res}")
    # loose bounds (shared 2-core machine under a flight): the link works and is not the bottleneck
    assert abs(res["command_latency_ms_vs_central_median"]) < 50.0, res
    assert 0.0 < res["one_way_ms_median"] < 50.0, res


# ------------------------------------------------------------- the real graph, distributed
REAL = REPO / "config" / "graph" / "real.yaml"
STARVED = "state rejected: the estimator flags it stale"
CENTRAL_NODES = ["fpr_mocap", "fpr_estimator", "fpr_controller", "fpr_record", "fpr_director"]

# The lab's MOCAP driver, played by the world: each MocapFrame of the simulator (its own ROS
# domain, never seen by the real graph) goes out as one PoseStamped per body on
# /mocap/<body>/pose in the real graph's domain, stamped on arrival with the driver's wall
# clock, as a lab driver (mocap4r2, vrpn_mocap) on a chrony-synchronised computer stamps them.
LAB_DRIVER = r"""
import sys, time
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from geometry_msgs.msg import PoseStamped
from fpr_common.qos import SENSOR_QOS
from fpr_msgs.msg import MocapFrame
world_domain, lab_domain = int(sys.argv[1]), int(sys.argv[2])
cw, cl = Context(), Context()
rclpy.init(context=cw, domain_id=world_domain)
rclpy.init(context=cl, domain_id=lab_domain)
world = rclpy.create_node("world_mocap_tap", context=cw)
lab = rclpy.create_node("mocap_driver", context=cl)
pubs = {}
def on_frame(f):
    t = time.time()
    for name, pose in zip(f.body_names, f.poses):
        if name not in pubs:
            pubs[name] = lab.create_publisher(PoseStamped, f"/mocap/{name}/pose", SENSOR_QOS)
        m = PoseStamped()
        m.header.frame_id = f.header.frame_id
        m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
        m.pose = pose
        pubs[name].publish(m)
world.create_subscription(MocapFrame, "/mocap/frame", on_frame, SENSOR_QOS)
ex = SingleThreadedExecutor(context=cw)
ex.add_node(world)
try:
    while rclpy.ok(context=cw):
        ex.spin_once(timeout_sec=0.1)
except KeyboardInterrupt:
    pass
"""


def _children(pid: int) -> list[str]:
    """The command lines of the processes whose parent is `pid` (one pid namespace here)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                cmd = (stat.parent / "cmdline").read_bytes().split(b"\0")
                out.append(" ".join(c.decode() for c in cmd if c))
        except (OSError, IndexError, ValueError):
            continue  # exited meanwhile
    return out


def _started_nodes(cmdlines: list[str]) -> list[str]:
    """The ROS node names (-r __node:=NAME) of these command lines."""
    names = []
    for c in cmdlines:
        words = c.split()
        names += [w.split(":=", 1)[1] for w in words if w.startswith("__node:=")]
    return sorted(names)


def _wait_text(path: Path, proc: subprocess.Popen, line: str, timeout_s: float) -> str:
    end = time.monotonic() + timeout_s
    while True:
        text = path.read_text() if path.exists() else ""
        if line in text:
            return text
        assert proc.poll() is None, f"{path.name}: exited (rc {proc.returncode}):\n{text[-4000:]}"
        assert time.monotonic() < end, f"{path.name}: no {line!r} in {timeout_s:.0f} s:\n{text}"
        time.sleep(0.2)


@pytest.mark.slow
def test_real_graph_flies_distributed_with_the_simulator_as_the_world(tmp_path):
    """config/graph/real.yaml as a lab runs it, one network namespace per computer: the central
    namespace runs `fpr_fly --graph real --host central`, drone k's `fpr_fly --graph real --host
    drone<k>` (relay k alone, its own per-drone file); the simulator is the world outside the
    graph, in a namespace of its own and its own ROS domain: its MOCAP reaches the graph only as
    a lab driver's PoseStamped topics, its emulated PX4s only over each relay's UDP link (the
    onboard computer's line to its autopilot). The test's setup reaches real.yaml only through
    fpr_fly's --set and per-drone files in a directory of the test's (drone_params_dir). The
    director is started before any relay exists and waits for them over the network; with drone
    3's autopilot unreachable it arms no drone; with drone 3's computer fixed the robot flies.
    On a machine so loaded that the MOCAP samples come further apart than the estimator's
    stale_after_s (0.1 s: seen at load average 26 on 2 cores) the controller descends, as it
    must; that flight is flown again, at most twice, the world back on its stand (the test says
    so)."""
    reason = _namespaces_allowed()
    if reason is not None:
        pytest.skip(f"network namespaces unavailable, distributed real graph not run: {reason}")
    from fpr_bringup.bag import BagReader
    from fpr_bringup.runner import executable_path

    hosts = ["central", "drone1", "drone2", "drone3", "world"]
    net = Netns(hosts)
    port = 26000 + (run_slot() % 200) * 8
    lab_domain = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    world_domain = extra_domain_id()
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    env.pop("ROS_LOCALHOST_ONLY", None)
    world_env = dict(env, ROS_DOMAIN_ID=str(world_domain))
    # the lab's own per-drone files: the repository's, with the link to this PX4 (the world's
    # emulated PX4, which answers no parameter protocol: nothing to check)
    drones_dir = tmp_path / "drones"
    drones_dir.mkdir()
    for k in (1, 2, 3):
        doc = yaml.safe_load((REPO / f"config/params/drones/drone{k}.yaml").read_text())
        p = doc[f"relay{k}"]["ros__parameters"]
        p["connection"] = f"udpout:{net.ip['world']}:{port + k - 1}"
        p["px4_params"] = "skip"
        (drones_dir / f"drone{k}.yaml").write_text(yaml.safe_dump(doc))
    # drone 3 as first brought up: its line leads to no autopilot (nothing listens there)
    dead_dir = tmp_path / "drones_dead"
    dead_dir.mkdir()
    p["connection"] = f"udpout:{net.ip['world']}:{port + 7}"
    (dead_dir / "drone3.yaml").write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    sim_cmd = [
        str(executable_path("fpr_sim", "sim_node")),
        "--ros-args",
        "-r",
        "__node:=fpr_sim",
        "--params-file",
        str(REPO / "config" / "params" / "sim.yaml"),
    ]
    for k, v in {
        "use_sim_time": "false",
        "robot": "3dsr",
        "realism_profile": "ideal",
        "clock_mode": "realtime",
        "command_source": "mavlink",
        "mavlink_base_port": str(port),
        "mavlink_bind_address": net.ip["world"],
        "initial_drone_yaw": "along_leg",
        "mocap_output": "frame",
        "mocap_rate_hz": "100.0",  # a lab's MOCAP at 100 Hz: lighter on a 2-core machine
    }.items():
        sim_cmd += ["-p", f"{k}:={v}"]
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, Path] = {}

    def start(name: str, host: str, argv: list[str], penv: dict[str, str]) -> None:
        logs[name] = tmp_path / f"{name}.log"
        f = open(logs[name], "w")  # noqa: SIM115
        procs[name] = subprocess.Popen(
            [*net.prefix(host), *argv], cwd=REPO, env=penv, stdout=f, stderr=subprocess.STDOUT
        )

    fly = [sys.executable, "-m", "fpr_bringup.fly", "--graph", "real"]
    central_args = ["--host", "central", "--no-report", "--trajectory", "fault_hover"]
    refused = tmp_path / "refused"

    def start_drone(k: int, params_dir: Path) -> None:
        args = [
            "--host",
            f"drone{k}",
            "--output",
            str(out),
            "--set",
            f"drone_params_dir={params_dir}",
        ]
        start(f"drone{k}", f"drone{k}", [*fly, *args], env)
        _wait_text(logs[f"drone{k}"], procs[f"drone{k}"], f"on host drone{k}: relay{k}", 60)
        end = time.monotonic() + 30
        while not _started_nodes(_children(procs[f"drone{k}"].pid)):
            assert time.monotonic() < end, f"drone{k}'s host started no process"
            time.sleep(0.2)
        seen[f"drone{k}"] = _started_nodes(_children(procs[f"drone{k}"].pid))

    def start_world() -> None:
        start("world_sim", "world", sim_cmd, world_env)
        lab = [sys.executable, "-c", LAB_DRIVER, str(world_domain), str(lab_domain)]
        start("world_mocap", "world", lab, env)

    seen: dict[str, list[str]] = {}
    try:
        net.up()
        start_world()
        # 1. the central computer first: its director waits for relays that do not exist yet;
        # drone 3's onboard computer then comes up with no autopilot on its line (a port where
        # nothing answers): the director must not arm the robot
        argv = [*fly, *central_args, "--output", str(refused), "--set", "step_timeout_s=10"]
        start("refused", "central", argv, env)
        _wait_text(logs["refused"], procs["refused"], "[fpr_fly]   wait_for_go = True", 120)
        end = time.monotonic() + 60
        while "fpr_director" not in _started_nodes(_children(procs["refused"].pid)):
            assert procs["refused"].poll() is None, logs["refused"].read_text()[-3000:]
            assert time.monotonic() < end, "the central host never started its director"
            time.sleep(0.2)
        seen["central"] = _started_nodes(_children(procs["refused"].pid))
        before_relays = logs["refused"].read_text()
        for k in (1, 2, 3):
            start_drone(k, drones_dir if k != 3 else dead_dir)
        rc_refused = procs["refused"].wait(timeout=300)
        # 2. drone 3's computer fixed (its right file) and the flight started again
        procs["drone3"].send_signal(15)
        assert procs["drone3"].wait(timeout=60) == 0, logs["drone3"].read_text()[-3000:]
        start_drone(3, drones_dir)
        for attempt in range(3):
            flown = out if attempt == 0 else tmp_path / f"out_again{attempt}"
            start("central", "central", [*fly, *central_args, "--output", str(flown)], env)
            # an operator's go, from the central computer, once the robot hovers
            _wait_text(logs["central"], procs["central"], GO_WAIT, 300)
            go = subprocess.run(
                [*net.prefix("central"), sys.executable, "-c", _GO_CODE],
                env=env,
                capture_output=True,
                text=True,
                timeout=180,
            )
            assert go.returncode == 0, f"go refused or failed: {go.stdout}{go.stderr}"
            rc = procs["central"].wait(timeout=400)
            text = logs["central"].read_text()
            if rc == 0 or STARVED not in text or attempt == 2:
                break
            # a machine so loaded that the MOCAP samples came more than stale_after_s apart:
            # the controller descended, as it must; the world is put back on its stand (twice
            # at most: run 20 starved at load 10.7 with nothing else running)
            print(f"flight aborted by stale states (load {os.getloadavg()[0]:.1f}): again")
            logs[f"central_starved{attempt}"] = logs["central"].rename(
                tmp_path / f"central_starved{attempt}.log"
            )
            for name in ("world_mocap", "world_sim"):
                procs[name].send_signal(2)
                try:
                    procs[name].wait(timeout=30)
                except subprocess.TimeoutExpired:
                    # the MOCAP tap outlived SIGINT by 60 s once in CI (load 10.7; it leaves
                    # within seconds on a quiet machine): the world goes down before it restarts
                    procs[name].kill()
                    procs[name].wait(timeout=30)
            start_world()
    finally:
        for name in (
            "drone1",
            "drone2",
            "drone3",
            "refused",
            "central",
            "world_mocap",
            "world_sim",
        ):
            p = procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(2 if name.startswith("world") else 15)  # SIGINT / SIGTERM
        codes = {}
        for name, p in procs.items():
            try:
                codes[name] = p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait()
        net.down()
    # each computer started its own part of real.yaml, and nothing else
    assert seen == {
        "central": sorted(CENTRAL_NODES),
        "drone1": ["relay1"],
        "drone2": ["relay2"],
        "drone3": ["relay3"],
    }, seen
    # 1. the director was up before any relay and reached them over the network later; it
    # refused to arm a robot with drone 3's autopilot unreachable, and armed none
    text = logs["refused"].read_text()
    assert "relay1: configure ok" not in before_relays
    assert "relay3: configure ok" in text, text[-4000:]
    assert rc_refused != 0 and "FLIGHT ABORTED" in text, text[-4000:]
    assert "waiting for drone 3 linked to its autopilot" in text, text[-4000:]
    assert "armed in OFFBOARD" not in text and "pre-arm" not in text, text[-4000:]
    bag = BagReader(refused / "bag")
    for k in (1, 2, 3):
        assert not any(bag.decode(m).armed for m in bag.messages([f"/fpr/drone{k}/status"]))
    # 2. the flight
    central = logs["central"].read_text()
    assert rc == 0, central[-4000:]
    assert "[director] trajectory finished" in central, central[-4000:]
    assert "all drones armed in OFFBOARD" in central
    for k in (1, 2, 3):
        text = logs[f"drone{k}"].read_text()
        assert codes[f"drone{k}"] == 0, f"drone{k}'s host did not stop cleanly:\n{text[-3000:]}"
        relay_log = (out / f"drone{k}" / "logs" / f"relay{k}.log").read_text()
        assert f"udpout:{net.ip['world']}:{port + k - 1}" in relay_log
        assert str(drones_dir / f"drone{k}.yaml") in relay_log
    # the bag holds the real graph's topics only: no /clock, no ground truth from the world
    bag = BagReader(flown / "bag")
    counts = bag.message_counts  # the recorder declares its topics up front: count messages
    assert counts["/mocap/platform/pose"] > 100 and counts["/fpr/state"] > 100, counts
    leaked = {
        t: n for t, n in counts.items() if n and (t in ("/clock", "/mocap/frame") or "truth" in t)
    }
    assert not leaked, leaked
    z = [bag.decode(m).platform.position.z for m in bag.messages(["/fpr/state"])]
    armed = {
        k: any(bag.decode(m).armed for m in bag.messages([f"/fpr/drone{k}/status"]))
        for k in (1, 2, 3)
    }
    assert all(armed.values()), armed
    # fault_hover climbs from 0.8 to 1.3 m: the MOCAP-estimated platform flew it
    assert max(z) > 1.25, max(z)
