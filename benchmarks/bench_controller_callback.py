"""Benchmark (issue 26): where the controller hop's time goes, section by section.

    python benchmarks/bench_controller_callback.py --states /tmp/states.json --out run.json \
        [--count 3000] [--period-ms 5] [--viz]
    python benchmarks/bench_controller_callback.py --extract <flight dir>/bag --states s.json
    python benchmarks/bench_controller_callback.py --role micro --count 20000 --out m.json

fpr_controller runs in this process (trigger=state, tracking ci_segment after start, on the
wall clock) with its callback's sections timed by wrappers (CLOCK_MONOTONIC, ns): the extra
take() calls (take_queued), the stamp checks, set_state, the step, each command's publish, and
what follows them (trace, reference, diagnostics). Around it, as in the flight graph: an
"estimator" process that publishes recorded /fpr/state messages (one every period-ms, stamped
now) and reads the three commands, three "relays" reading their drone's command, a "recorder"
reading everything raw (keep last 100), and with --viz an fpr_viz-like best-effort reader of
the commands, the state and the reference. The readers take the QoS of the build they run in
(fpr_common.qos), so the same script measures any build: source the build's .fpr_env.sh and
run this file. Joined on the state's stamp: the state's publication -> the callback's entry
(delivery), the callback's entry -> the last command published, the state's publication -> the
last command published (the latency trace's controller hop), each command -> its relay.
The DDS transport is the environment's (the flight graph's: FASTDDS_BUILTIN_TRANSPORTS=UDPv4).
Writes the JSON of --out; benchmarks/results/latency_issue26_lat3.md has the comparison.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
N_DRONES = 3


def _ns() -> int:
    return time.monotonic_ns()


def _key(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# ------------------------------------------------------------------------------ input
def extract(bag: str, out: str) -> None:
    """The /fpr/state messages of a flight bag -> JSON rows (the replayed input)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    rows = []
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        conns = [c for c in r.connections if c.topic == "/fpr/state"]
        for c, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            p, o = m.platform.position, m.platform.orientation
            lv, av = m.platform_velocity.linear, m.platform_velocity.angular
            rows.append(
                {
                    "pose": [p.x, p.y, p.z, o.x, o.y, o.z, o.w],
                    "twist": [lv.x, lv.y, lv.z, av.x, av.y, av.z],
                    "joints": list(m.joint_positions),
                    "joint_rates": list(m.joint_velocities),
                    "covariance": list(m.covariance),
                    "disturbance": list(m.disturbance_acceleration),
                    "age_s": m.measurement_age_s,
                }
            )
    Path(out).write_text(json.dumps(rows))
    print(f"{len(rows)} states -> {out}")


# ------------------------------------------------------------------------------ readers
def _qos():
    from fpr_common import qos

    cmd = getattr(qos, "COMMAND_READER_QOS", qos.COMMAND_QOS)
    state = getattr(qos, "STATE_READER_QOS", qos.STATE_QOS)
    return qos, cmd, state


def run_reader(name: str, args) -> None:
    """One reader process; `feeder` also publishes the states. Writes {topic: {stamp: ns}}."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from fpr_msgs.msg import DroneCommand, Reference, State

    qos, cmd_qos, _ = _qos()
    cmds = [f"/fpr/drone{k + 1}/command" for k in range(N_DRONES)]
    rec_qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE
    )
    latest = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT
    )
    if name == "feeder":  # the estimator: publishes the state, reads the commands
        topics = [(t, DroneCommand, cmd_qos, False) for t in cmds]
    elif name.startswith("relay"):
        topics = [(cmds[int(name[5:]) - 1], DroneCommand, cmd_qos, False)]
    elif name == "recorder":
        topics = [(t, DroneCommand, rec_qos, True) for t in cmds]
        topics += [
            ("/fpr/state", State, rec_qos, True),
            ("/fpr/reference", Reference, rec_qos, True),
        ]
    elif name == "viz":
        topics = [(t, DroneCommand, latest, True) for t in cmds]
        topics += [("/fpr/state", State, latest, True), ("/fpr/reference", Reference, latest, True)]
    else:
        raise SystemExit(f"unknown reader {name}")
    rclpy.init()
    node = rclpy.create_node(f"bench_{name}")
    got: dict[str, dict[int, int]] = {t: {} for t, *_ in topics}

    def on_msg(topic, msg, raw):
        t = _ns()
        if raw:  # the header stamp is the CDR's first 8 bytes after the 4-byte encapsulation
            sec = int.from_bytes(msg[4:8], "little", signed=True)
            nsec = int.from_bytes(msg[8:12], "little")
            k = sec * 1_000_000_000 + nsec
        else:
            k = _key(msg.header.stamp)
        got[topic].setdefault(k, t)

    for topic, cls, q, raw in topics:
        node.create_subscription(cls, topic, lambda m, t=topic, r=raw: on_msg(t, m, r), q, raw=raw)
    ex = EventsExecutor()
    ex.add_node(node)
    published: dict[int, int] = {}
    if name == "feeder":
        rows = json.loads(Path(args.states).read_text())
        pub = node.create_publisher(State, "/fpr/state", qos.STATE_QOS)
        deadline = time.monotonic() + 30.0
        while pub.get_subscription_count() < (3 if args.viz else 2):
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise SystemExit("feeder: the controller never subscribed")
        time.sleep(float(args.settle_s))  # the other readers match too
        period_ns = int(args.period_ms * 1e6)
        nxt = _ns()
        for i in range(args.count):
            r = rows[(args.first + i) % len(rows)]
            m = State()
            m.header.stamp = node.get_clock().now().to_msg()
            m.header.frame_id = "world"
            p, o = m.platform.position, m.platform.orientation
            p.x, p.y, p.z, o.x, o.y, o.z, o.w = r["pose"]
            lv, av = m.platform_velocity.linear, m.platform_velocity.angular
            lv.x, lv.y, lv.z, av.x, av.y, av.z = r["twist"]
            m.joint_positions = r["joints"]
            m.joint_velocities = r["joint_rates"]
            m.covariance = r["covariance"]
            m.disturbance_acceleration = r["disturbance"]
            m.measurement_age_s = float(r["age_s"])
            pub.publish(m)
            published[_key(m.header.stamp)] = _ns()
            nxt += period_ns
            while (left := nxt - _ns()) > 0:
                ex.spin_once(timeout_sec=left * 1e-9)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
    else:
        stop = Path(args.stop_file)
        while not stop.exists():
            ex.spin_once(timeout_sec=0.05)
    doc = {"name": name, "received": {t: list(d.items()) for t, d in got.items()}}
    doc["published"] = list(published.items())
    Path(args.out).write_text(json.dumps(doc))
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


# ------------------------------------------------------------------------------ controller
class Sections:
    """Per callback: its entry, section totals [ns], and the last command's publish time."""

    def __init__(self) -> None:
        self.rows: list[dict] = []
        self.cur: dict | None = None

    def add(self, what: str, dt: int) -> None:
        if self.cur is not None:
            self.cur[what] = self.cur.get(what, 0) + dt

    def timed(self, what: str, fn):
        def wrapper(*a, **kw):
            t0, c0 = _ns(), time.thread_time_ns()
            try:
                return fn(*a, **kw)
            finally:
                t1 = _ns()
                self.add(what, t1 - t0)
                self.add(what + "@cpu", time.thread_time_ns() - c0)
                if self.cur is not None:
                    self.cur[what + "@end"] = t1

        return wrapper


def run_controller(args) -> dict:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    import fpr_controller.controller_node as cn

    rclpy.init()
    overrides = [
        Parameter("robot", value="3dsr"),
        Parameter("trajectory", value="ci_segment"),
        Parameter("trigger", value="state"),
        Parameter("autostart", value=False),
        Parameter("ground_z_m", value=0.1),
    ]
    node = cn.ControllerNode(parameter_overrides=overrides)
    sec = Sections()
    inner = node._on_state

    def on_state(msg):
        sec.cur = {"entry": _ns(), "stamp": _key(msg.header.stamp)}
        c0 = time.thread_time_ns()
        try:
            inner(msg)
        finally:
            sec.cur["exit"] = _ns()
            sec.cur["callback@cpu"] = time.thread_time_ns() - c0
            sec.rows.append(sec.cur)
            sec.cur = None

    node._on_state = on_state  # before configure: the subscription is made with this
    gc_t0 = [0]

    def on_gc(phase, info):  # the cyclic collector's passes inside a callback
        if phase == "start":
            gc_t0[0] = _ns()
        else:
            sec.add(f"gc_gen{info['generation']}", _ns() - gc_t0[0])

    gc.callbacks.append(on_gc)
    if hasattr(cn, "take_queued"):
        cn.take_queued = sec.timed("take_queued", cn.take_queued)
    sw = getattr(node, "stamp_window", None)
    if sw is not None:
        sw.check = sec.timed("stamp_check", sw.check)
    ex = EventsExecutor()
    ex.add_node(node)
    ok = TransitionCallbackReturn.SUCCESS
    if node.trigger_configure() != ok:
        raise SystemExit(f"configure failed: {node.last_error}")
    c = node.controller
    c.set_state = sec.timed("set_state", c.set_state)
    c.step = sec.timed("step", c.step)
    for k, pub in enumerate(node._cmd_pubs):
        pub.publish = sec.timed(f"publish_cmd{k + 1}", pub.publish)
    node._ref_pub.publish = sec.timed("publish_reference", node._ref_pub.publish)
    node._cdiag_pub.publish = sec.timed("publish_cdiag", node._cdiag_pub.publish)
    node._diag_pub.publish = sec.timed("publish_diagnostics", node._diag_pub.publish)
    if node.trigger_activate() != ok:
        raise SystemExit("activate failed")
    res = node._on_start(Trigger.Request(), Trigger.Response())
    if not res.success:
        raise SystemExit(f"start_trajectory: {res.message}")
    stop = Path(args.stop_file)
    while not stop.exists():
        ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    node.close()
    node.destroy_node()
    rclpy.try_shutdown()
    return {"rows": sec.rows}


# ------------------------------------------------------------------------------ micro
def run_micro(n: int) -> dict:
    """The callback's Python costs without DDS, interleaved call by call (a load that drifts
    falls alike on each): three DroneCommands built per step (main's loop) against three
    refilled (this branch's), one clock read, one take_queued() on an empty queue."""
    import rclpy
    from rclpy.qos import QoSProfile

    from fpr_msgs.msg import DroneCommand, State

    rclpy.init()
    node = rclpy.create_node("bench_micro")
    sub = node.create_subscription(State, "/bench_micro/state", lambda m: None, QoSProfile(depth=1))
    thrust = np.array([11.1, 12.2, 13.3])
    att = np.array([[0.01, 0.02, 0.03, 0.9993], [0.0, 0.1, 0.0, 0.995], [0.1, 0.0, 0.0, 0.995]])
    att /= np.linalg.norm(att, axis=1)[:, None]
    stamp = node.get_clock().now().to_msg()
    names = ["drone1", "drone2", "drone3"]
    kept = []
    for k, name in enumerate(names):
        c = DroneCommand()
        c.header.frame_id, c.drone_index, c.drone_name = "world", k, name
        kept.append(c)

    def built():
        out = []
        for i in range(3):
            c = DroneCommand()
            c.header.stamp = stamp
            c.header.frame_id = "world"
            c.drone_index = i
            c.drone_name = names[i]
            c.thrust_n = float(thrust[i])
            h = att[i]
            c.attitude.x, c.attitude.y, c.attitude.z, c.attitude.w = (float(x) for x in h)
            c.mode = 0
            out.append(c)
        return out

    def refilled():
        for c, t, h in zip(kept, thrust.tolist(), att.tolist(), strict=True):
            c.header.stamp = stamp
            c.thrust_n = t
            a = c.attitude
            a.x, a.y, a.z, a.w = h
            c.mode = 0
        return kept

    def clock():
        return node.get_clock().now().nanoseconds * 1e-9

    def take_empty():
        with sub.handle:
            return sub.handle.take_message(sub.msg_type, sub.raw)

    fns = {"commands_built": built, "commands_refilled": refilled, "clock_read": clock}
    fns["take_queued_empty"] = take_empty
    times: dict[str, list[int]] = {k: [] for k in fns}
    for _ in range(n):
        for k, f in fns.items():
            t0 = time.thread_time_ns()
            f()
            times[k].append(time.thread_time_ns() - t0)
    node.destroy_node()
    rclpy.try_shutdown()
    return {k: _stats(v) for k, v in times.items()}


# ------------------------------------------------------------------------------ analysis
def _stats(v) -> dict:
    a = np.asarray(v, dtype=float) * 1e-3  # ns -> us
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "median_us": float(np.median(a)),
        "p90_us": float(np.percentile(a, 90)),
        "p99_us": float(np.percentile(a, 99)),
        "mean_us": float(a.mean()),
    }


def analyse(ctrl: dict, readers: dict, warmup: int) -> dict:
    rows = ctrl["rows"][warmup:]
    pubs = dict(readers["feeder"]["published"])
    out: dict[str, dict] = {}
    sections = sorted({k for r in rows for k in r if k not in ("entry", "exit", "stamp")})
    sections = [s for s in sections if not s.endswith("@end")]
    for s in sections:
        out[s] = _stats([r.get(s, 0) for r in rows])
    stepping = [r for r in rows if "publish_cmd3@end" in r]
    out["callback_total"] = _stats([r["exit"] - r["entry"] for r in rows])
    out["entry_to_last_command"] = _stats([r["publish_cmd3@end"] - r["entry"] for r in stepping])
    # what the timed sections do not cover before the commands: conversion, clock reads, ...
    covered = ("take_queued", "stamp_check", "set_state", "step")
    cmds = [f"publish_cmd{k + 1}" for k in range(N_DRONES)]
    out["untimed_before_commands"] = _stats(
        [
            r["publish_cmd3@end"] - r["entry"] - sum(r.get(s, 0) for s in (*covered, *cmds))
            for r in stepping
        ]
    )
    out["commands_publish_all"] = _stats([sum(r.get(s, 0) for s in cmds) for r in stepping])
    out["delivery_state"] = _stats(
        [r["entry"] - pubs[r["stamp"]] for r in rows if r["stamp"] in pubs]
    )
    out["controller_hop"] = _stats(
        [r["publish_cmd3@end"] - pubs[r["stamp"]] for r in stepping if r["stamp"] in pubs]
    )
    for k in range(N_DRONES):
        rel = readers.get(f"relay{k + 1}")
        if rel is None:
            continue
        got = dict(rel["received"][f"/fpr/drone{k + 1}/command"])
        out[f"command{k + 1}_to_relay"] = _stats(
            [got[r["stamp"]] - r[f"publish_cmd{k + 1}@end"] for r in stepping if r["stamp"] in got]
        )
        out[f"state_to_relay{k + 1}"] = _stats(
            [
                got[r["stamp"]] - pubs[r["stamp"]]
                for r in stepping
                if r["stamp"] in got and r["stamp"] in pubs
            ]
        )
    out["callbacks"] = {"n": len(rows), "stepping": len(stepping), "published": len(pubs)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--role", default="main")
    ap.add_argument("--extract", help="a flight bag directory: write its states to --states")
    ap.add_argument("--states", default="/tmp/fpr_bench_states.json")
    ap.add_argument("--count", type=int, default=3000, help="states published")
    ap.add_argument("--first", type=int, default=2000, help="first recorded state replayed")
    ap.add_argument("--period-ms", type=float, default=5.0)
    ap.add_argument("--settle-s", type=float, default=2.0)
    ap.add_argument("--warmup", type=int, default=200, help="callbacks left out at the start")
    ap.add_argument("--viz", action="store_true", help="an fpr_viz-like reader too")
    ap.add_argument("--out", default="/tmp/fpr_bench_callback.json")
    ap.add_argument("--stop-file", default="")
    args = ap.parse_args()
    if args.extract:
        extract(args.extract, args.states)
        return 0
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import claim_own_domain

    if args.role in ("main", "micro"):
        claim_own_domain()  # a ROS domain no other run on this machine uses (readers inherit it)
    if args.role == "micro":
        res = run_micro(args.count)
        res["meta"] = {"loadavg_end": os.getloadavg()[0], "count": args.count}
        Path(args.out).write_text(json.dumps(res, indent=1))
        for k, v in res.items():
            if "median_us" in v:
                print(f"{k:20s} median {v['median_us']:7.2f}  p90 {v['p90_us']:7.2f} us (CPU)")
        return 0
    if args.role != "main":
        run_reader(args.role, args)
        return 0
    work = Path(args.out).with_suffix(".d")
    work.mkdir(parents=True, exist_ok=True)
    stop = work / "stop"
    stop.unlink(missing_ok=True)
    names = ["relay1", "relay2", "relay3", "recorder", *(["viz"] if args.viz else []), "feeder"]
    procs = {}
    base = [sys.executable, __file__, "--states", args.states, "--stop-file", str(stop)]
    base += ["--count", str(args.count), "--first", str(args.first)]
    base += ["--period-ms", str(args.period_ms), "--settle-s", str(args.settle_s)]
    base += ["--viz"] if args.viz else []
    for n in names:
        procs[n] = subprocess.Popen([*base, "--role", n, "--out", str(work / f"{n}.json")])
    import threading

    def stopper():
        procs["feeder"].wait()
        stop.touch()

    threading.Thread(target=stopper, daemon=True).start()
    t0 = time.time()
    ctrl = run_controller(argparse.Namespace(stop_file=str(stop)))
    readers = {}
    for n, p in procs.items():
        if p.wait(timeout=60) != 0:
            raise SystemExit(f"reader {n} failed: exit {p.returncode}")
        readers[n] = json.loads((work / f"{n}.json").read_text())
    res = analyse(ctrl, readers, args.warmup)
    res["meta"] = {
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t0)),
        "cwd": os.getcwd(),
        "transport": os.environ.get("FASTDDS_BUILTIN_TRANSPORTS", "(Fast DDS default)"),
        "viz": bool(args.viz),
        "count": args.count,
        "period_ms": args.period_ms,
        "loadavg_end": os.getloadavg()[0],
    }
    Path(args.out).write_text(json.dumps(res, indent=1))
    for k, v in res.items():
        if "median_us" in v:
            print(f"{k:28s} median {v['median_us']:8.1f}  p90 {v['p90_us']:8.1f} us  (n {v['n']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
