"""The two nodes in-process: fpr_mocap against a small QTM RT server speaking the documented
protocol (version, getparameters 6d, streamframes 6d), and fpr_mocap (PoseStamped topics) +
fpr_estimator end to end."""

from __future__ import annotations

import asyncio
import math
import struct
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from fpr_common import qos
from fpr_estimator.bodies import (
    FLAG_BODY_MISSING,
    FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL,
    ConfigurationSolver,
)
from fpr_estimator.mocap_sources.qtm import parse_6d_body_names, poses_from_6d
from fpr_model.description import load_description
from fpr_model.model import FprModel
from fpr_msgs.msg import Configuration, DroneCommand, State

MODEL = FprModel(load_description("3dsr"))
SOLVER = ConfigurationSolver(MODEL)
BODIES = ["platform", "leg1_link", "leg2_link", "leg3_link", "drone1", "drone2", "drone3"]
HDR = struct.Struct("<II")


def _packet(ptype: int, payload: bytes) -> bytes:
    return HDR.pack(HDR.size + len(payload), ptype) + payload


def _text(ptype: int, s: str) -> bytes:
    return _packet(ptype, s.encode() + b"\0")


def _params_xml(names) -> str:
    bodies = "".join(f"<Body><Name>{n}</Name><Color R='0' G='0' B='0'/></Body>" for n in names)
    return (
        "<QTM_Parameters_Ver_1.25><The_6D>"
        f"<Bodies>{len(names)}</Bodies>{bodies}</The_6D></QTM_Parameters_Ver_1.25>"
    )


def _frame_6d(ts_us: int, frame: int, poses) -> bytes:
    """Data packet with one 6D component: per body position [mm] + rotation matrix
    (column-major), NaN for an untracked body."""
    body = struct.pack("<ihh", len(poses), 0, 0)
    for pos_m, rot in poses:
        body += struct.pack("<3f", *(np.asarray(pos_m) * 1e3))
        body += struct.pack("<9f", *np.asarray(rot).T.reshape(-1))
    comp = struct.pack("<II", 8 + len(body), 5) + body
    return _packet(3, struct.pack("<qII", ts_us, frame, 1) + comp)


class FakeQtm:
    """Minimal QTM RT server (little endian): answers version/qtmversion/byteorder/getparameters
    6d, streams the given frames at 200 Hz on `streamframes ... 6d`, stops on `streamframes
    stop`. Runs its own asyncio loop in a thread; bounded: it stops by itself."""

    def __init__(self, frames: list[bytes], names: list[str]):
        self.frames, self.names = frames, names
        self.commands: list[str] = []
        self.port = 0
        self._ready = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)

    def __enter__(self):
        self._thread.start()
        assert self._ready.wait(5.0)
        return self

    def __exit__(self, *exc):
        self._stop_flag = True
        self._thread.join(5.0)

    async def _main(self):
        self._stop_flag = False
        server = await asyncio.start_server(self._client, "127.0.0.1", 0)
        self.port = server.sockets[0].getsockname()[1]
        self._ready.set()
        t_end = time.monotonic() + 25.0
        while not self._stop_flag and time.monotonic() < t_end:
            await asyncio.sleep(0.02)
        server.close()

    async def _client(self, reader, writer):
        writer.write(_text(1, "QTM RT Interface connected"))
        streaming = None
        try:
            while not self._stop_flag:
                head = await asyncio.wait_for(reader.readexactly(HDR.size), 30.0)
                size, ptype = HDR.unpack(head)
                cmd = (await reader.readexactly(size - HDR.size)).rstrip(b"\0").decode()
                self.commands.append(cmd)
                c = cmd.lower()
                if c.startswith("version"):
                    writer.write(_text(1, f"Version set to {cmd.split()[1]}"))
                elif c == "qtmversion":
                    writer.write(_text(1, "QTM Version is 2024.1 (fake)"))
                elif c == "byteorder":
                    writer.write(_text(1, "Byte order is little endian"))
                elif c.startswith("getparameters"):
                    writer.write(_text(2, _params_xml(self.names)))
                elif c.startswith("streamframes stop"):
                    if streaming:
                        streaming.cancel()
                elif c.startswith("streamframes"):
                    streaming = asyncio.ensure_future(self._stream(writer))
                else:
                    writer.write(_text(0, "Parse error"))
                await writer.drain()
        except (TimeoutError, asyncio.IncompleteReadError, ConnectionError):
            pass
        finally:
            if streaming:
                streaming.cancel()
            writer.close()

    async def _stream(self, writer):
        for f in self.frames:
            writer.write(f)
            await writer.drain()
            await asyncio.sleep(0.005)


def _truth_frames(n_frames: int, nan_body=None, nan_frames=()):
    rng = np.random.default_rng(5)
    qs, frames = [], []
    for k in range(n_frames):
        q = MODEL.random_configuration(rng, spread_rad=0.05, spread_m=0.02)
        poses = SOLVER.body_poses(q)
        rows = []
        for name in BODIES:
            p = poses[name]
            from fpr_model import quaternion as quat

            pos, rot = p.position_m, quat.to_matrix(p.quat_xyzw)
            if name == nan_body and k in nan_frames:
                pos, rot = np.full(3, np.nan), np.full((3, 3), np.nan)
            rows.append((pos, rot))
        qs.append(q)
        frames.append(_frame_6d(1_000_000 + 5000 * k, k, rows))
    return qs, frames


def test_poses_from_6d_seam_with_qtm_rt_packets():
    """The seam alone: qtm_rt's own packet parser on a synthesized 6D packet."""
    from qtm_rt.packet import QRTPacket

    qs, frames = _truth_frames(2, nan_body="drone2", nan_frames=(1,))
    assert parse_6d_body_names(_params_xml(BODIES)) == BODIES
    for k, f in enumerate(frames):
        pkt = QRTPacket(f[HDR.size :])
        assert pkt.timestamp == 1_000_000 + 5000 * k
        poses, bad = poses_from_6d(pkt.get_6d()[1], BODIES)
        ref = SOLVER.body_poses(qs[k])
        for name, p in poses.items():
            np.testing.assert_allclose(p.position_m, ref[name].position_m, atol=1e-6)
        assert bad == ({"drone2": "nan"} if k == 1 else {})


def _spin_until(executor, cond, timeout_s=15.0):
    t_end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.01)
    return cond()


@pytest.fixture
def ctx():
    c = rclpy.Context()
    rclpy.init(context=c)
    yield c
    c.try_shutdown()


def test_mocap_node_qtm_source(ctx):
    from fpr_estimator.mocap_node import MocapNode

    n_frames = 30
    nan_frames = set(range(10, 20))
    qs, frames = _truth_frames(n_frames, nan_body="leg2_link", nan_frames=nan_frames)
    # two frames where the platform and a drone are missing: not solvable, skipped
    for k in (25, 26):
        rows = []
        poses = SOLVER.body_poses(qs[k])
        from fpr_model import quaternion as quat

        for name in BODIES:
            pos, rot = poses[name].position_m, quat.to_matrix(poses[name].quat_xyzw)
            if name in ("platform", "drone1"):
                pos, rot = np.full(3, np.nan), np.full((3, 3), np.nan)
            rows.append((pos, rot))
        frames[k] = _frame_6d(1_000_000 + 5000 * k, k, rows)
    got: list[Configuration] = []
    with FakeQtm(frames, BODIES) as srv:
        node = MocapNode(
            context=ctx,
            parameter_overrides=[
                Parameter("source", value="qtm"),
                Parameter("qtm_port", value=srv.port),
            ],
        )
        sub_node = rclpy.create_node("qtm_test_sub", context=ctx)
        # a deep queue: on a loaded machine the test's own subscriber must not be what drops
        deep = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, depth=200)
        sub_node.create_subscription(Configuration, "/fpr/mocap/configuration", got.append, deep)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(sub_node)
        try:
            ok = _spin_until(ex, lambda: len(got) >= n_frames - 2 - 2, 20.0)
            _spin_until(ex, lambda: False, 0.2)
            assert ok, (len(got), node.qtm.errors, srv.commands)
        finally:
            node.destroy_node()
            sub_node.destroy_node()
            ex.shutdown()
    assert any(c.lower().startswith("version") for c in srv.commands)
    assert any(c.lower().startswith("getparameters 6d") for c in srv.commands)
    assert node.qtm.body_names == BODIES
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got]
    # QTM's own 5 ms frame spacing survives the clock mapping (the offset only ever shrinks, by
    # the arrival jitter, when a frame arrives faster than all before it)
    d = np.diff(stamps)
    assert np.all(d > 0) and np.median(d[d < 0.007]) == pytest.approx(0.005, abs=1e-6)
    # frame numbers from the spacing of consecutive stamps: the clock mapping's offset shrinks
    # during the run (by a few ms when the first frames arrived late on a loaded machine), so
    # the distance to the first stamp alone can round to the wrong frame
    idx = np.concatenate(([0], np.cumsum(np.round(d / 0.005).astype(int))))
    by_frame = {int(i): m for i, m in zip(idx, got, strict=True)}
    assert 25 not in by_frame and 26 not in by_frame
    assert node.core.counts["unsolvable"] == 2
    for k, m in by_frame.items():
        q = np.array(
            [m.platform.position.x, m.platform.position.y, m.platform.position.z]
            + [m.platform.orientation.x, m.platform.orientation.y]
            + [m.platform.orientation.z, m.platform.orientation.w]
            + list(m.joint_positions)
        )
        # float32 on the wire: ~1e-7 relative
        assert np.max(np.abs(MODEL.difference(qs[k], q))) < 2e-5, k
        if k in nan_frames:
            assert m.flags & FLAG_BODY_MISSING and m.flags & FLAG_LEGS_FROM_DIRECT_GEOMETRIC_MODEL
        else:
            assert m.flags == 0
        assert len(m.covariance) == 81


def _mocap_frame(q, stamp_s: float, edit=None):
    """fpr_msgs/MocapFrame with every body's pose at configuration q; edit(name, pose) may spoil
    one."""
    from geometry_msgs.msg import Pose

    from fpr_estimator.mocap_node import s_to_stamp
    from fpr_msgs.msg import MocapFrame

    m = MocapFrame()
    m.header.stamp = s_to_stamp(stamp_s)
    m.header.frame_id = "world"
    for name, bp in SOLVER.body_poses(q).items():
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = map(float, bp.position_m)
        o = pose.orientation
        o.x, o.y, o.z, o.w = map(float, bp.quat_xyzw)
        if edit is not None:
            edit(name, pose)
        m.body_names.append(name)
        m.poses.append(pose)
    return m


def _frame_rig(ctx, driver_name: str, **params):
    """fpr_mocap on /mocap/frame plus a driver node (frame publisher, configuration sink)."""
    from fpr_estimator.mocap_node import MocapNode
    from fpr_msgs.msg import MocapFrame

    overrides = [Parameter("source", value="frame_topic")]
    # frames stamped 3-10 s on the wall clock: the stamp window is tested by itself
    params.setdefault("stamp_window_s", 1e10)
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    node = MocapNode(context=ctx, parameter_overrides=overrides)
    drv = rclpy.create_node(driver_name, context=ctx)
    pub = drv.create_publisher(MocapFrame, "/mocap/frame", qos.SENSOR_QOS)
    got: list[Configuration] = []
    deep = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, depth=200)
    drv.create_subscription(Configuration, "/fpr/mocap/configuration", got.append, deep)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(drv)
    assert _spin_until(ex, lambda: pub.get_subscription_count() > 0, 10.0)
    return node, drv, pub, got, ex


def test_mocap_node_frame_topic_source(ctx):
    """source frame_topic: one MocapFrame per frame -> one Configuration at its stamp; a NaN
    body, a non-unit quaternion and a frame whose lists disagree are counted, never published
    as NaN."""
    rng = np.random.default_rng(11)
    qs = [MODEL.random_configuration(rng, spread_rad=0.05, spread_m=0.02) for _ in range(12)]
    node, drv, pub, got, ex = _frame_rig(ctx, "frame_test_driver")

    def spoil(k):
        def edit(name, pose):
            if k == 4 and name == "leg2_link":
                pose.position.x = math.nan  # untracked: legs from the drones (eq. 4)
            if k == 6 and name == "drone3":
                pose.orientation.w *= 1.5  # not a unit quaternion

        return edit

    try:
        for k, q in enumerate(qs):
            m = _mocap_frame(q, 10.0 + 0.005 * k, spoil(k))
            if k == 8:
                m.body_names.pop()  # names and poses disagree: dropped whole
            pub.publish(m)
            _spin_until(ex, lambda k=k: len(got) >= k + (0 if k >= 8 else 1), 2.0)
        _spin_until(ex, lambda: len(got) >= len(qs) - 1, 5.0)
    finally:
        node.destroy_node()
        drv.destroy_node()
        ex.shutdown()
    stamps = [
        round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 - 10.0) / 0.005) for m in got
    ]
    assert 8 not in stamps and len(got) == len(qs) - 1
    assert node.core.counts["malformed_frame"] == 1
    assert node.core.counts["nan"] == 1 and node.core.counts["non_unit_quaternion"] == 1
    for k, m in zip(stamps, got, strict=True):
        p, o = m.platform.position, m.platform.orientation
        q = np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w, *m.joint_positions])
        assert np.all(np.isfinite(q))
        assert np.max(np.abs(MODEL.difference(qs[k], q))) < 1e-6, k
        assert bool(m.flags & FLAG_BODY_MISSING) == (k in (4, 6)), k


def test_mocap_node_answers_an_unsolvable_frame_when_asked(ctx):
    """publish_unsolved: a frame without the platform and a drone gives no configuration, and is
    answered by one with all of q NaN and FLAG_UNSOLVED; a solvable frame as usual."""
    q = MODEL.random_configuration(np.random.default_rng(3), spread_rad=0.05, spread_m=0.02)
    node, drv, pub, got, ex = _frame_rig(ctx, "unsolved_test_driver", publish_unsolved=True)

    def drop(name, pose):
        if name in ("platform", "drone2"):
            pose.position.x = pose.position.y = pose.position.z = math.nan

    try:
        for k, edit in enumerate((drop, None)):
            pub.publish(_mocap_frame(q, 3.0 + 0.005 * k, edit))
            assert _spin_until(ex, lambda k=k: len(got) > k, 5.0)
    finally:
        node.destroy_node()
        drv.destroy_node()
        ex.shutdown()
    bad, good = got
    assert bad.flags & Configuration.FLAG_UNSOLVED
    assert math.isnan(bad.platform.position.x) and all(math.isnan(x) for x in bad.joint_positions)
    assert len(bad.joint_positions) == MODEL.n_q - 6 and len(bad.covariance) == 0
    assert not good.flags & Configuration.FLAG_UNSOLVED
    assert node.core.counts["unsolvable"] == 1 and node.core.counts["unsolved_published"] == 1


def test_qtm_connect_failure_is_reported_not_raised(ctx):
    import socket

    from fpr_estimator.mocap_node import MocapNode

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there
    node = MocapNode(
        context=ctx,
        parameter_overrides=[Parameter("source", value="qtm"), Parameter("qtm_port", value=port)],
    )
    try:
        t_end = time.monotonic() + 10
        while not node.qtm.errors and time.monotonic() < t_end:
            time.sleep(0.02)
        assert node.qtm.errors and "returned None" in node.qtm.errors[0]
    finally:
        node.destroy_node()


def test_bad_parameter_is_rejected_with_its_name(ctx):
    from fpr_estimator.mocap_node import MocapNode
    from fpr_estimator.params import ParameterError

    with pytest.raises(ParameterError, match="source"):
        MocapNode(context=ctx, parameter_overrides=[Parameter("source", value="vicon")])
    with pytest.raises(ParameterError, match="body_names"):
        MocapNode(context=ctx, parameter_overrides=[Parameter("body_names", value=["dron=x"])])


def test_estimator_noise_overrides_are_checked_against_the_robot(ctx):
    from fpr_estimator.estimator_node import EstimatorNode
    from fpr_estimator.params import ParameterError

    bad = [Parameter("joint_overrides", value="leg9_rev: accel_density=0.2")]
    with pytest.raises(ParameterError, match="unknown joint 'leg9_rev'"):
        EstimatorNode(context=ctx, parameter_overrides=bad)
    good = [Parameter("joint_overrides", value="leg2_rev: accel_density=0.2 sigma_deg=1")]
    node = EstimatorNode(context=ctx, parameter_overrides=good)
    try:
        assert node.kf._qa_model[6 + 1] == pytest.approx(0.04)
    finally:
        node.destroy_node()


def test_estimates_before_the_first_clock_message_are_not_a_clock_jump(ctx):
    """use_sim_time and no /clock received yet: ROS time reads 0. Measurements stamped in
    simulated time are fused one after the other, not each taken for a clock that went back
    (which re-initialised the filter on every one of them)."""
    from fpr_estimator.estimator_node import EstimatorNode
    from fpr_estimator.mocap_node import s_to_stamp

    est = EstimatorNode(
        context=ctx,
        parameter_overrides=[
            Parameter("use_sim_time", value=True),
            Parameter("rate_hz", value=0.0),
        ],
    )
    try:
        assert est.get_clock().now().nanoseconds == 0
        q = MODEL.nominal_configuration()
        kf = None
        for k in range(20):
            m = Configuration()
            m.header.stamp = s_to_stamp(5.0 + 0.005 * k)
            m.header.frame_id = "world"
            p, o = m.platform.position, m.platform.orientation
            p.x, p.y, p.z = (float(x) for x in q[0:3])
            o.x, o.y, o.z, o.w = (float(x) for x in q[3:7])
            m.joint_positions = [float(x) for x in q[7:]]
            est._on_configuration(m)
            kf = kf or est.kf
            assert est.kf is kf, f"re-initialised at measurement {k}"
        assert est.kf.stats.accepted == 20  # the first one initialises (counted too)
        assert abs(est.kf.t - 5.095) < 1e-9
    finally:
        est.destroy_node()


def test_pose_topics_to_state_end_to_end(ctx):
    """PoseStamped per body -> fpr_mocap -> fpr_estimator -> /fpr/state, with hover commands."""
    from fpr_estimator.estimator_node import EstimatorNode
    from fpr_estimator.mocap_node import MocapNode, s_to_stamp

    mocap = MocapNode(context=ctx)
    est = EstimatorNode(context=ctx)
    drv = rclpy.create_node("pose_driver", context=ctx)
    pubs = {
        b: drv.create_publisher(PoseStamped, f"/mocap/{b}/pose", qos.SENSOR_QOS) for b in BODIES
    }
    cmd_pubs = [
        drv.create_publisher(DroneCommand, f"/fpr/drone{k + 1}/command", qos.COMMAND_QOS)
        for k in range(3)
    ]
    states: list[State] = []
    drv.create_subscription(State, "/fpr/state", states.append, qos.STATE_QOS)
    ex = SingleThreadedExecutor(context=ctx)
    for n in (mocap, est, drv):
        ex.add_node(n)
    q = MODEL.nominal_configuration()
    poses = SOLVER.body_poses(q)
    f = MODEL.hover_forces(q).reshape(3, 3)
    try:
        assert _spin_until(
            ex, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 10.0
        )
        assert _spin_until(ex, lambda: est.state_pub.get_subscription_count() > 0, 10.0)
        end = time.monotonic() + 60.0  # bounded: until enough went through, ~3 s unloaded
        while time.monotonic() < end:
            if sum(not m.stale for m in states) > 20 and mocap.core.published >= 50:
                break
            n_published = mocap.core.published
            stamp = s_to_stamp(drv.get_clock().now().nanoseconds * 1e-9)
            for i, cp in enumerate(cmd_pubs):
                c = DroneCommand(drone_index=i, drone_name=f"drone{i + 1}")
                c.thrust_n = float(np.linalg.norm(f[i]))
                from fpr_model import quaternion as quat

                z = f[i] / np.linalg.norm(f[i])
                axis = np.cross([0, 0, 1.0], z)
                ang = math.asin(min(1.0, np.linalg.norm(axis)))
                h = quat.exp_map(axis / max(np.linalg.norm(axis), 1e-12) * ang)
                c.attitude.x, c.attitude.y, c.attitude.z, c.attitude.w = (float(x) for x in h)
                cp.publish(c)
            for b, p in poses.items():
                m = PoseStamped()
                m.header.stamp = stamp
                m.header.frame_id = "world"
                m.pose.position.x, m.pose.position.y, m.pose.position.z = (
                    float(x) for x in p.position_m
                )
                o = m.pose.orientation
                o.x, o.y, o.z, o.w = (float(x) for x in p.quat_xyzw)
                pubs[b].publish(m)
            # paced by the consumer: a frame is handled before the next goes out, so a slow
            # (loaded) executor never builds a backlog that makes every estimate arrive stale
            _spin_until(ex, lambda n=n_published: mocap.core.published > n, 0.5)
            _spin_until(ex, lambda: False, 0.005)
        # /diagnostics reports the filter's time per measurement (issue 5's step time, in the
        # node): update + the prediction to the published time
        sent: list[DiagnosticArray] = []
        diag_pub = est.diag_pub
        est.diag_pub = SimpleNamespace(publish=sent.append)
        est._publish_diagnostics()
        est.diag_pub = diag_pub
        kv = {v.key: v.value for v in sent[-1].status[0].values}
        for key in ("filter_step_us", "filter_step_cpu_us"):
            median, p99 = float(kv[f"{key}_median"]), float(kv[f"{key}_p99"])
            assert 0.0 < median <= p99 < 1e6, key
    finally:
        for n in (mocap, est, drv):
            n.destroy_node()
        ex.shutdown()
    s = states[-1]
    assert not s.stale or s.measurement_age_s > est.kf.cfg.stale_after_s
    fresh = [m for m in states if not m.stale]
    assert len(fresh) > 10
    m = fresh[-1]
    assert abs(m.platform.position.z - q[2]) < 1e-3
    np.testing.assert_allclose(m.joint_positions, q[7:], atol=2e-3)
    assert abs(m.platform_velocity.linear.z) < 0.05
    assert len(m.covariance) == (2 * 9) ** 2
    # the disturbance state b, n_q finite values, for the controller's compensation
    assert len(m.disturbance_acceleration) == 9
    assert np.all(np.isfinite(m.disturbance_acceleration))
    assert mocap.core.published >= 50
    assert est.kf.stats.accepted >= 40  # best effort: the last few may still be in flight


def test_the_robots_own_noise_reaches_the_filter(ctx, tmp_path):
    # a robot file with its own estimator block: the node's filter takes it, the parameter
    # applies over it
    import copy

    import yaml

    from fpr_estimator.estimator_node import EstimatorNode
    from fpr_model.description import load_description

    raw = copy.deepcopy(load_description("3dsr").raw)
    raw["estimator"] = {"joint_overrides": {"leg2_rev": {"accel_density": 0.3}}}
    robot = tmp_path / "my_robot.yaml"
    robot.write_text(yaml.safe_dump(raw))
    node = EstimatorNode(context=ctx, parameter_overrides=[Parameter("robot", value=str(robot))])
    try:
        assert node.kf._qa_model[6 + 1] == pytest.approx(0.09)
    finally:
        node.destroy_node()


def test_the_node_freezes_its_objects_and_profiles_its_steps(ctx, tmp_path, monkeypatch):
    """gc.freeze() once built (a full collection scanned them inside a step); with
    FPR_ESTIMATOR_PROFILE every measurement's step is timed and written at close()."""
    import gc
    import json

    from fpr_estimator.estimator_node import EstimatorNode
    from fpr_estimator.mocap_node import s_to_stamp

    out = tmp_path / "profile.json"
    monkeypatch.setenv("FPR_ESTIMATOR_PROFILE", str(out))
    gc.unfreeze()
    est = EstimatorNode(
        context=ctx,
        parameter_overrides=[
            Parameter("use_sim_time", value=True),  # no /clock: the stamps stand in for now
            Parameter("rate_hz", value=0.0),
        ],
    )
    try:
        assert gc.get_freeze_count() > 0
        q = MODEL.nominal_configuration()
        for k in range(10):
            m = Configuration()
            m.header.stamp = s_to_stamp(5.0 + 0.005 * k)
            p, o = m.platform.position, m.platform.orientation
            p.x, p.y, p.z = (float(x) for x in q[0:3])
            o.x, o.y, o.z, o.w = (float(x) for x in q[3:7])
            m.joint_positions = [float(x) for x in q[7:]]
            est._on_configuration(m)
        est.close()
    finally:
        est.destroy_node()
        gc.unfreeze()
    data = json.loads(out.read_text())
    assert data["summary"]["steps"] == len(data["rows"]) == 10
    assert data["summary"]["calls_per_step_correct"] == pytest.approx(0.9)  # the 1st initialises
    assert all(r["cpu"] > 0.0 for r in data["rows"])
