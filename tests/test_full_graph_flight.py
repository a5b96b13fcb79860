"""The paper's experiment through the whole node graph (issue 8), as separate processes: the
simulator with its emulated PX4s over MAVLink, MOCAP node, estimator, controller, one relay per
drone, recorder and flight director, flying the CI segment of Table 2 (take-off, a leg motion, a
platform rotation, descent) in lockstep.

Two flights (module fixtures). The `ideal` realism profile's flight, deterministic up to the
stand phase, feeds the tight checks: clean exits, tracking bounds, the bag read back by an
independent reader, the report's Table 3 recomputed from the bag, and the recorded MOCAP stream
replayed into a fresh estimator. The `paper` profile's flight (the main command's default) must
finish cleanly with errors of the order of the paper's real flight.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.slot import run_slot

REPO = Path(__file__).resolve().parents[1]
PROFILE = "ideal"  # the tight checks; the paper profile flies in paper_flight below
TRAJECTORY = "ci_segment"


def _stamp_s(st) -> float:
    return st.sec + st.nanosec * 1e-9


def _fly_cmd(out: Path, profile: str, port_slot: int, *sets: str) -> list[str]:
    """fpr_fly on TRAJECTORY without the video (it has its own test, tests/test_viz_video.py),
    on this run's ports (port_slot 0-7 of them), `--set` each of `sets`."""
    port = 17000 + (run_slot() % 400) * 8 + port_slot  # per test run, like the ROS domain id
    cmd = [sys.executable, "-m", "fpr_bringup.fly", "--no-video", "--profile", profile]
    cmd += ["--trajectory", TRAJECTORY, "--output", str(out), "--mavlink-base-port", str(port)]
    for item in sets:
        cmd += ["--set", item]
    return cmd + ["--timeout", "600"]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("flight")
    cmd = _fly_cmd(out, PROFILE, 0)
    t0 = time.monotonic()
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    wall = time.monotonic() - t0
    print(res.stdout[-6000:])
    return {"out": out, "res": res, "wall_s": wall}


def _decode_bag(path: Path, topics: set[str]) -> dict[str, list]:
    """Independent reader: mcap + mcap-ros2-support, types from the schemas in the bag only."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    files = sorted(path.glob("*.mcap"))
    assert files, f"no .mcap file in {path}"
    out: dict[str, list] = {t: [] for t in topics}
    with open(files[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages(
            topics=sorted(topics)
        ):
            out[channel.topic].append(decoded)
    return out


def assert_every_frame_answered(out: Path) -> None:
    """The sim never gave up waiting for the answer to a frame during the trajectory. (After it,
    the director lands: AUTO.LAND through the relays, then the controller stops; a drone left to
    its offboard-loss failsafe would cost one give-up, then the sim stops waiting for it. One
    clean-clone CI
    run had three at t = 0.48-0.49 s, when lockstep engaged during bring-up, long before the
    trajectory's start: not this check's subject, see the session notes.)"""
    import re

    t_start, t_end = trajectory_window_s(out)
    sim_log = "\n".join(p.read_text() for p in (out / "logs").glob("fpr_sim*"))
    gave_up = [
        float(x) for x in re.findall(r"gave up waiting after .* at t = ([0-9.]+) s", sim_log)
    ]
    assert not [t for t in gave_up if t_start <= t <= t_end], (gave_up, t_start, t_end)
    assert "no autopilot takes set-points" in sim_log  # in the landing, at the end


def trajectory_window_s(out: Path) -> tuple[float, float]:
    """Simulated time [s] of the trajectory's start and end, from the bag's references."""
    ref = _decode_bag(out / "bag", {"/fpr/reference"})["/fpr/reference"]
    tt = np.array([m.trajectory_time_s for m in ref])
    t_end = min(_stamp_s(m.header.stamp) for m, x in zip(ref, tt, strict=True) if x >= tt.max())
    t_start = min(_stamp_s(m.header.stamp) for m, x in zip(ref, tt, strict=True) if x > 0.0)
    return t_start, t_end


def state_lead_ms(out: Path) -> np.ndarray:
    """Per state the estimator published during the trajectory: its stamp minus the stamp of the
    MOCAP frame it answers [ms, rounded], from its stamp trace. `ideal` has no MOCAP latency, so
    the sim delivers each frame at its exposure time: 0 ms when the graph's clock had not moved
    on while the answer was computed (before 2026-12-17 the sim delivered every frame one
    control period late, and this was 5 ms)."""
    t_start, t_end = trajectory_window_s(out)
    trace = json.loads((out / "trace" / "fpr_estimator.json").read_text())
    stamp, answers = np.array(trace["stamp_s"]), np.array(trace["answers_s"])
    inside = (answers >= t_start) & (answers <= t_end)
    assert inside.sum() > 1000, (inside.sum(), t_start, t_end)
    return np.round((stamp[inside] - answers[inside]) * 1e3)


def test_flight_completes_and_every_node_exits_cleanly(flight):
    res = flight["res"]
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert "[director] trajectory finished" in res.stdout
    # it landed (AUTO.LAND) and saw the touchdown before disarming: ci_segment ends at the
    # stand's 0.8 m, and the stand is gone
    assert "[director] landing: touchdown (platform at rest" in res.stdout, res.stdout[-3000:]
    codes = json.loads((flight["out"] / "exit_codes.json").read_text())["codes"]
    expected = {
        "fpr_sim",
        "fpr_mocap",
        "fpr_estimator",
        "relay1",
        "relay2",
        "relay3",
        "fpr_controller",
        "fpr_record",
        "fpr_viz",
        "fpr_director",
    }
    assert set(codes) == expected
    assert all(c == 0 for c in codes.values()), codes


def test_tracking_errors_within_bounds(flight):
    table = json.loads((flight["out"] / "report" / "table3.json").read_text())
    rows = {r["coordinate"]: r for r in table["table3"]}
    # ideal profile: issue 8's target is the bound (mean <= 1 mm and <= 0.1 deg; the paper's
    # real flight: 2-4 cm, 5-8 deg, 4-5 deg mean, Table 3). Measured with the (s + 2.5)^3 gains,
    # the attitude lead and the estimator's input lag: <= 0.4 mm, <= 0.05 deg, legs 0.05 deg
    # (with the filter's input lag broken the legs oscillated at 0.8 deg mean: caught here)
    bounds_mean = {"x": 0.001, "y": 0.001, "z": 0.001, "roll": 0.1, "pitch": 0.1, "yaw": 0.1}
    bounds_mean |= dict.fromkeys(("leg1_rev", "leg2_rev", "leg3_rev"), 0.1)
    for name, bound in bounds_mean.items():
        assert rows[name]["mean_abs_error"] < bound, (name, rows[name])
        # the max: loose bounds (before the report's window stopped at the trajectory's end,
        # the landing's first samples set it: 2.6-5.5 cm in z, 0.1-2.1 deg in roll)
        assert rows[name]["max_abs_error"] < (0.2 if name in "xyz" else 15.0), (name, rows[name])


def test_bag_read_back_independently(flight):
    topics = {"/fpr/state", "/fpr/reference", "/fpr/drone1/command", "/fpr/mocap/configuration"}
    msgs = _decode_bag(flight["out"] / "bag", topics)
    for t in topics:
        assert len(msgs[t]) > 100, (t, len(msgs[t]))
    st = msgs["/fpr/state"][-1]
    assert len(st.joint_positions) == 3 and len(st.covariance) == 18 * 18
    assert all(math.isfinite(x) for x in st.joint_positions)
    cmd = msgs["/fpr/drone1/command"]
    thrusts = np.array([c.thrust_n for c in cmd])
    assert np.all(np.isfinite(thrusts)) and thrusts.max() <= 18.0 + 1e-9
    assert {c.drone_name for c in cmd} == {"drone1"}


def _qmul(a, b):
    """Hamilton product of (x, y, z, w) quaternions, written here (not fpr_model's)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def _qrot(h, v):
    x, y, z, w = h
    return _qmul(_qmul(h, np.array([*v, 0.0])), np.array([-x, -y, -z, w]))[:3]


def _world_pose(frames: dict, child: str) -> tuple[np.ndarray, np.ndarray]:
    """world -> child through the transforms {child: (parent, t, h)} of one /tf message."""
    chain = []
    while child != "world":
        parent, t, h = frames[child]
        chain.append((t, h))
        child = parent
    p, h = np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])
    for t, hh in reversed(chain):
        p = p + _qrot(h, t)
        h = _qmul(h, hh)
    return p, h


def test_bag_tf_and_markers_match_the_states_they_came_from(flight):
    """fpr_viz's /tf and markers in the flight's bag, decoded by mcap's own ROS 2 decoder (not the
    project's rosbags reader) and composed here: world -> droneK through /tf is the drone's
    position f_i(q) (eq. 2-3) of the /fpr/state with that stamp, world -> truth/droneK that of
    the ground truth's; the estimate's platform marker is the state's platform pose."""
    from fpr_model.description import load_description
    from fpr_model.model import FprModel

    topics = {"/tf", "/tf_static", "/fpr/viz/markers", "/fpr/state", "/fpr/ground_truth/state"}
    msgs = _decode_bag(flight["out"] / "bag", topics)
    assert len(msgs["/tf"]) > 100 and len(msgs["/fpr/viz/markers"]) > 30, {
        t: len(v) for t, v in msgs.items()
    }
    model = FprModel(load_description("3dsr"))

    def by_stamp(topic):
        # the estimator may publish twice for one stamp (372 of 6266 in a flight): a transform
        # came from one of the states with its stamp
        out: dict[tuple[int, int], list] = {}
        for m in msgs[topic]:
            out.setdefault((m.header.stamp.sec, m.header.stamp.nanosec), []).append(m)
        return out

    def q_of(st):
        pos, ori = st.platform.position, st.platform.orientation
        return np.array([pos.x, pos.y, pos.z, ori.x, ori.y, ori.z, ori.w, *st.joint_positions])

    states = {"": by_stamp("/fpr/state"), "truth/": by_stamp("/fpr/ground_truth/state")}
    checked = {"": 0, "truth/": 0}
    missing = []  # /tf of a state the recorder did not get, once it had that prefix's states
    # before its first state of a kind the recorder had not subscribed yet (its topics are
    # discovered, and fpr_viz's /tf can come first): those /tf have nothing to be checked against
    first = {k: min(v) for k, v in states.items() if v}
    for tf in msgs["/tf"]:
        groups: dict[str, dict] = {}
        for t in tf.transforms:
            prefix = "truth/" if t.child_frame_id.startswith("truth/") else ""
            tr, r = t.transform.translation, t.transform.rotation
            groups.setdefault(prefix, {})[t.child_frame_id] = (
                t.header.frame_id,
                np.array([tr.x, tr.y, tr.z]),
                np.array([r.x, r.y, r.z, r.w]),
                (t.header.stamp.sec, t.header.stamp.nanosec),
            )
        for prefix, frames in groups.items():
            stamp = frames[prefix + "platform"][3]
            cands = states[prefix].get(stamp)
            if cands is None:
                if prefix in first and stamp > first[prefix]:
                    missing.append((prefix, stamp))
                continue
            chain = {c: v[:3] for c, v in frames.items()}
            p, h = _world_pose(chain, prefix + "platform")
            q = min((q_of(c) for c in cands), key=lambda q: float(np.abs(q[0:3] - p).max()))
            tips = model.tip_positions(q)
            np.testing.assert_allclose(p, q[0:3], atol=1e-9)
            assert abs(abs(float(h @ q[3:7])) - 1.0) < 1e-9
            for k in range(3):
                p, h = _world_pose(chain, f"{prefix}drone{k + 1}")
                np.testing.assert_allclose(p, tips[k], atol=1e-6, err_msg=f"{prefix}drone{k + 1}")
                assert abs(np.linalg.norm(h) - 1.0) < 1e-9
            checked[prefix] += 1
    assert checked[""] > 100 and checked["truth/"] > 100, checked
    assert len(missing) < 0.02 * sum(checked.values()), (missing[:10], checked)
    static = {t.child_frame_id: t for m in msgs["/tf_static"] for t in m.transforms}
    mount = static["leg2_mount"].transform.translation
    assert static["leg2_mount"].header.frame_id == "platform"
    np.testing.assert_allclose(
        [mount.x, mount.y, mount.z],
        load_description("3dsr").legs[1].mount_position_m,
        atol=1e-12,
    )
    assert "truth/leg1_mount" in static
    seen_ns, arrows, platforms = set(), 0, 0
    for arr in msgs["/fpr/viz/markers"]:
        for mk in arr.markers:
            seen_ns.add(mk.ns)
            if mk.type == 0 and mk.action == 0:  # ARROW, ADD: a thrust
                assert len(mk.points) == 2
                arrows += 1
            cands = states[""].get((mk.header.stamp.sec, mk.header.stamp.nanosec))
            if mk.ns == "estimate" and mk.id == 0 and mk.action == 0 and cands:
                # the platform disc
                mp = np.array([mk.pose.position.x, mk.pose.position.y, mk.pose.position.z])
                err = min(float(np.abs(q_of(c)[0:3] - mp).max()) for c in cands)
                assert err < 1e-12, (err, mk.header.stamp)
                platforms += 1
    assert {"estimate", "truth", "reference"} <= seen_ns, seen_ns
    assert arrows > 0 and platforms > 30, (arrows, platforms)


def test_report_table3_matches_a_recomputation_from_the_bag(flight):
    """Mean |x error| and mean |joint 1 error| from ground truth vs the reference interpolated
    at the ground-truth stamps, over the trajectory (from its start to its end, not the landing
    after it), computed here."""
    msgs = _decode_bag(flight["out"] / "bag", {"/fpr/reference", "/fpr/ground_truth/state"})
    ref = sorted(msgs["/fpr/reference"], key=lambda m: _stamp_s(m.header.stamp))
    tt = np.array([m.trajectory_time_s for m in ref])
    first = max(int(np.flatnonzero(tt > 0)[0]) - 1, 0)
    last = int(np.flatnonzero(tt >= tt.max())[0])  # the trajectory's end (then the landing)
    ref = ref[first : last + 1]
    tr = np.array([_stamp_s(m.header.stamp) for m in ref])
    xr = np.array([m.platform.position.x for m in ref])
    jr = np.array([m.joint_positions[0] for m in ref])
    gt = sorted(msgs["/fpr/ground_truth/state"], key=lambda m: _stamp_s(m.header.stamp))
    tg = np.array([_stamp_s(m.header.stamp) for m in gt])
    keep = (tg >= tr[0]) & (tg <= tr[-1])
    xg = np.array([m.platform.position.x for m in gt])[keep]
    jg = np.array([m.joint_positions[0] for m in gt])[keep]
    ex = np.abs(xg - np.interp(tg[keep], tr, xr))
    ej = np.degrees(np.abs(jg - np.interp(tg[keep], tr, jr)))
    table = json.loads((flight["out"] / "report" / "table3.json").read_text())
    rows = {r["coordinate"]: r for r in table["table3"]}
    assert rows["x"]["mean_abs_error"] == pytest.approx(ex.mean(), rel=1e-6, abs=1e-9)
    assert rows["x"]["max_abs_error"] == pytest.approx(ex.max(), rel=1e-6, abs=1e-9)
    assert rows["leg1_rev"]["mean_abs_error"] == pytest.approx(ej.mean(), rel=1e-6, abs=1e-7)
    for png in ("fig8_tracking.png", "fig9_errors.png", "fig10_thrusts.png"):
        assert (flight["out"] / "report" / png).stat().st_size > 20_000


def test_replaying_the_mocap_stream_into_the_estimator_reproduces_its_estimates(flight):
    """fpr_replay plays the recorded MOCAP configurations and drone commands (with /clock) into a
    fresh fpr_estimator, in its own process as in the flight; its estimates match the recorded
    /fpr/state at the same stamps."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from fpr_bringup.runner import executable_path
    from fpr_msgs.msg import State

    bag = flight["out"] / "bag"
    decoded = _decode_bag(bag, {"/fpr/state", "/fpr/mocap/configuration"})
    recorded = {round(_stamp_s(m.header.stamp), 6): m for m in decoded["/fpr/state"]}
    # what the replay can feed: the configurations the recorder took (best effort, like any
    # MOCAP stream; a loaded machine may drop some)
    conf = {round(_stamp_s(m.header.stamp), 6) for m in decoded["/fpr/mocap/configuration"]}
    n_measurements = len(conf)
    assert n_measurements > 0.8 * len(recorded), (n_measurements, len(recorded))
    params = REPO / "config" / "params" / "estimator.yaml"
    est = subprocess.Popen(
        [
            str(executable_path("fpr_estimator", "fpr_estimator")),
            "--ros-args",
            "--params-file",
            str(params),
            "-p",
            "use_sim_time:=true",
            "-p",
            "rate_hz:=0.0",
            "-r",
            "/fpr/state:=/replay/state",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
    )
    rclpy.init()
    node = rclpy.create_node("replay_check")
    got: dict[float, object] = {}
    answered: set[float] = set()  # the measurement each estimate answers: stamp - its age

    def on_state(m) -> None:
        t = _stamp_s(m.header.stamp)
        got.setdefault(round(t, 6), m)
        answered.add(round(t - m.measurement_age_s, 4))

    node.create_subscription(
        State,
        "/replay/state",
        on_state,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
    )
    topics = (
        "[/fpr/mocap/configuration, /fpr/drone1/command, /fpr/drone2/command, /fpr/drone3/command]"
    )
    player = subprocess.Popen(
        [
            str(executable_path("fpr_bringup", "fpr_replay")),
            "--ros-args",
            "-p",
            f"bag:={bag}",
            "-p",
            "rate:=0.5",  # the estimator keeps up with 200 Hz on a loaded 2-core machine too
            "-p",
            f"topics:={topics}",
            "-p",
            "publish_clock:=true",
            "-p",
            "wait_for_subscribers:=1",
            "-p",
            "start_delay_s:=5.0",  # the estimator builds its model first (~2 s)
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
    )
    try:
        end = time.monotonic() + 300
        while player.poll() is None and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        for _ in range(40):
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        player.terminate()
        est.terminate()
        player.wait(10)
        est.wait(10)
        node.destroy_node()
        rclpy.shutdown()
    # the replayed stamps follow the replayed /clock (the recorder's receive times), so a few
    # differ from the flight's by a period: pair each estimate with the flight's nearest one
    rec_t = np.array(sorted(recorded))
    pairs = []
    for t in sorted(got):
        i = int(np.clip(np.searchsorted(rec_t, t), 1, len(rec_t) - 1))
        j = i if abs(rec_t[i] - t) < abs(rec_t[i - 1] - t) else i - 1
        if abs(rec_t[j] - t) <= 1e-3:
            pairs.append((got[t], recorded[float(rec_t[j])]))
    # the estimator must answer (nearly) every replayed measurement that the flight's estimator
    # answered (not: every measurement recorded; the flight's own estimator answers none before
    # it is up, 2 s of them in one flight, and rejects some after the disarm, when the drones
    # tip over: 60-70 in a flight; the replayed one need not do better) ...
    flight_answered = {
        round(_stamp_s(m.header.stamp) - m.measurement_age_s, 4) for m in decoded["/fpr/state"]
    }
    wanted = {round(t, 4) for t in conf} & flight_answered
    assert len(wanted) > 0.8 * n_measurements, (len(wanted), n_measurements)
    missed = sorted(wanted - answered)
    assert len(missed) < 0.1 * len(wanted), (len(missed), len(wanted), missed[:5], missed[-5:])
    # ... and where its estimate has the flight's stamp, equal it. The replayed /clock is the
    # recorder's receive time, which lags the flight's now and then: an estimate then answers its
    # measurement at a later clock (a larger measurement_age_s) and shares its stamp with the next
    assert len(pairs) > 0.3 * len(recorded), (len(pairs), len(recorded), len(got))

    def pos(m):
        p = m.platform.position
        return (p.x, p.y, p.z)

    dp = np.array([math.dist(pos(a), pos(b)) for a, b in pairs])
    dj = np.array(
        [np.abs(np.subtract(a.joint_positions, b.joint_positions)).max() for a, b in pairs]
    )
    assert np.median(dp) < 0.5e-3 and np.percentile(dp, 95) < 3e-3, (np.median(dp), dp.max())
    assert np.degrees(np.percentile(dj, 95)) < 0.5, np.degrees(dj.max())


@pytest.fixture(scope="module")
def paper_flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_flight")
    cmd = _fly_cmd(out, "paper", 4)
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    print(res.stdout[-6000:])
    return {"out": out, "res": res}


def test_paper_profile_flight_completes_with_bounded_errors(paper_flight):
    """The `paper` profile (MOCAP noise, latency and drops, 10 % mass errors, 2 cm CoM offsets,
    gusts, prop wash, ground effect, 30 ms motors): the flight finishes cleanly, with errors of
    the order of the paper's real flight (Table 3: 2-4 cm, 5-8 deg mean; 16-28 cm, 16-61 deg max).
    Measured here (tuned gains, attitude lead): 2-3 cm and 0.9-3.3 deg mean, legs 2.4-3.5 deg."""
    res = paper_flight["res"]
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert "[director] trajectory finished" in res.stdout
    codes = json.loads((paper_flight["out"] / "exit_codes.json").read_text())["codes"]
    assert all(c == 0 for c in codes.values()), codes
    # an unsolvable frame (platform and a drone dropped together) is answered too
    # (fpr_mocap publish_unsolved), or the lockstep would wait 1 s for it
    assert_every_frame_answered(paper_flight["out"])
    table = json.loads((paper_flight["out"] / "report" / "table3.json").read_text())
    rows = {r["coordinate"]: r for r in table["table3"]}
    for name in ("x", "y", "z"):
        assert rows[name]["mean_abs_error"] < 0.10, rows[name]
        assert rows[name]["max_abs_error"] < 0.40, rows[name]
    for name in ("roll", "pitch", "yaw", "leg1_rev", "leg2_rev", "leg3_rev"):
        assert rows[name]["mean_abs_error"] < 20.0, rows[name]
        assert rows[name]["max_abs_error"] < 45.0, rows[name]
    thrust = table["thrust"]
    for got, limit in zip(thrust["max_commanded_n"], thrust["max_thrust_limit_n"], strict=True):
        assert got <= limit + 1e-9


def test_pipelined_lockstep_flight_completes_with_bounded_errors(tmp_path):
    """`--set command_delay_periods=1`: the sim steps while the graph computes, each set-point
    acting one control period after the frame it answers. The flight finishes cleanly, never
    gives up waiting for an answer, answers every frame in its own period, and tracks nearly as
    well as the plain lockstep (ideal, measured 2026-12-17: <= 0.5 mm and <= 0.08 deg mean with
    either b of the estimator; the plain lockstep's bounds are 1 mm and 0.1 deg)."""
    out = tmp_path / "pipelined"
    # on the default scheduling policy, as CI machines may not grant SCHED_FIFO
    cmd = _fly_cmd(out, "ideal", 6, "command_delay_periods=1", "rt_priority=0")
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    print(res.stdout[-4000:])
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert "[director] trajectory finished" in res.stdout
    codes = json.loads((out / "exit_codes.json").read_text())["codes"]
    assert len(codes) == 10 and all(c == 0 for c in codes.values()), codes
    assert_every_frame_answered(out)
    # every answer is stamped in its own frame's period, so it counts for that frame alone and
    # acts exactly one period late (before fpr_sim held each stepped period back until then,
    # a third of them were stamped a period or more later and the sim ran ahead of the graph)
    lead = state_lead_ms(out)
    assert np.all(lead == 0.0), {v: int((lead == v).sum()) for v in np.unique(lead)}
    rows = {
        r["coordinate"]: r
        for r in json.loads((out / "report" / "table3.json").read_text())["table3"]
    }
    for name in ("x", "y", "z"):
        assert rows[name]["mean_abs_error"] < 0.001, rows[name]
    for name in ("roll", "pitch", "yaw", "leg1_rev", "leg2_rev", "leg3_rev"):
        assert rows[name]["mean_abs_error"] < 0.25, rows[name]


def test_central_process_flies_the_same_flight_in_one_container(flight, tmp_path):
    """`--set central_process=fpr_central --set recorder_process=fpr_central`: fpr_mocap,
    fpr_estimator, fpr_controller and the recorder in one fpr_container process
    (docs/operations.md, "One process for the central computer"; the controller-kill fault
    test flies central_process without the recorder). The same ideal flight finishes cleanly
    with one exit code for the container, answers every frame, records a bag the report reads,
    tracks as the separate processes do, and each node still writes its stamp trace, so
    `fpr_bringup.latency` walks the path through the container."""
    out = tmp_path / "central"
    cmd = _fly_cmd(out, PROFILE, 2, "central_process=fpr_central", "recorder_process=fpr_central")
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    print(res.stdout[-4000:])
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert "process fpr_central: fpr_mocap, fpr_estimator, fpr_controller, fpr_record" in res.stdout
    assert "[director] trajectory finished" in res.stdout
    codes = json.loads((out / "exit_codes.json").read_text())["codes"]
    assert set(codes) == {
        "fpr_sim",
        "fpr_central",
        "relay1",
        "relay2",
        "relay3",
        "fpr_viz",
        "fpr_director",
    }
    # stopped last, with the recorder it holds, so the bag has the whole shutdown
    assert list(codes)[-1] == "fpr_central", codes
    assert all(c == 0 for c in codes.values()), codes
    assert_every_frame_answered(out)

    def rows(d: Path) -> dict:
        table = json.loads((d / "report" / "table3.json").read_text())["table3"]
        return {r["coordinate"]: r["mean_abs_error"] for r in table}

    # the recorder shares the path's thread: it still took every sample (report continuity)
    assert json.loads((out / "report" / "table3.json").read_text())["warnings"] == []
    alone, together = rows(flight["out"]), rows(out)
    for name, err in together.items():
        # ideal bounds, and the separate processes' flight within 0.1 mm / 0.01 deg (measured:
        # 0.00 mm, 0.0001 deg)
        assert err < (0.001 if name in "xyz" else 0.1), (name, err)
        assert abs(err - alone[name]) < (1e-4 if name in "xyz" else 0.01), (name, err, alone)
    lat = subprocess.run(
        [sys.executable, "-m", "fpr_bringup.latency", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert lat.returncode == 0, lat.stdout + lat.stderr
    assert "| pooled |" in lat.stdout, lat.stdout
