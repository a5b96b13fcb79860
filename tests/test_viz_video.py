"""The report's video (fpr_viz.video): a short bag rendered offscreen (EGL) and encoded, then
decoded back with ffmpeg; frames are not blank and the robot is where the camera puts it."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from fpr_bringup.bag import BagWriter
from fpr_model import quaternion as quat
from fpr_model.description import load_description
from fpr_msgs.msg import DroneStatus, Reference, State

T0_NS = 20_000_000_000  # the flight's clock at the bag's start [ns]
SIZE = (320, 240)
FPS = 10.0
DURATION_S = 2.0


def _q(t_s: float, q0: np.ndarray) -> np.ndarray:
    q = q0.copy()
    q[2] += 0.1 * t_s  # the platform rises 10 cm/s
    return q


def _fill(msg, q: np.ndarray, t_ns: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    msg.header.frame_id = "world"
    p, o = msg.platform.position, msg.platform.orientation
    p.x, p.y, p.z = map(float, q[0:3])
    o.x, o.y, o.z, o.w = map(float, q[3:7])
    msg.joint_positions = [float(v) for v in q[7:]]
    return msg


@pytest.fixture(scope="module")
def short_flight(tmp_path_factory):
    from fpr_viz.scene import RobotScene

    desc = load_description("3dsr")
    scene = RobotScene(desc)
    q0 = scene.fpr.nominal_configuration()
    path = tmp_path_factory.mktemp("video") / "bag"
    with BagWriter(path) as w:
        w.add_topic("/fpr/ground_truth/state", "fpr_msgs/msg/State")
        w.add_topic("/fpr/reference", "fpr_msgs/msg/Reference")
        w.add_topic("/fpr/drone1/status", "fpr_msgs/msg/DroneStatus")
        for i in range(int(DURATION_S * 50) + 1):
            t_ns = T0_NS + i * 20_000_000
            q = _q(i * 0.02, q0)
            w.write("/fpr/ground_truth/state", t_ns, serialize_message(_fill(State(), q, t_ns)))
            ref = q.copy()
            ref[0] += 0.6  # the ghost beside the robot, not over it
            r = _fill(Reference(), ref, t_ns)
            r.trajectory_time_s = i * 0.02
            w.write("/fpr/reference", t_ns, serialize_message(r))
            s = DroneStatus()
            a = quat.rpy_to_quat(0.2, 0.0, 0.0)
            s.attitude.x, s.attitude.y, s.attitude.z, s.attitude.w = map(float, a)
            w.write("/fpr/drone1/status", t_ns, serialize_message(s))
    return {"bag": path, "desc": desc, "scene": scene, "q0": q0}


def _is_robot_orange(rgb: np.ndarray) -> bool:
    """TRUTH_RGBA's hue (1.0, 0.5, 0.05), lit or in shade: red well above blue, green between.
    The floor is grey (r = g = b within a few units) and the sky blue (b > r)."""
    r, g, b = (float(v) for v in rgb)
    return r > 30.0 and r > g > b and r - b > 0.6 * r


def _patch(img: np.ndarray, uv: tuple[float, float]) -> np.ndarray:
    u, v = int(round(uv[0])), int(round(uv[1]))
    return np.median(img[v - 1 : v + 2, u - 1 : u + 2].reshape(-1, 3), axis=0)


def test_the_robot_is_drawn_where_the_camera_projects_it(short_flight):
    from fpr_viz.video import FlightRenderer

    desc, scene, q0 = short_flight["desc"], short_flight["scene"], short_flight["q0"]
    ren = FlightRenderer(desc, *SIZE)
    try:
        img = ren.render(q0, [None, None, None])
        assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8
        assert img.std() > 10.0, "blank frame"
        tips = scene.fpr.tip_positions(q0)
        for k in range(3):
            uv = ren.project(tips[k])
            assert 0 <= uv[0] < SIZE[0] and 0 <= uv[1] < SIZE[1], uv
            assert _is_robot_orange(_patch(img, uv)), (k, uv, _patch(img, uv))
        # 1.2 m beside the robot, at the drones' height: floor or sky, not the robot
        away = ren.project(tips.mean(axis=0) + np.array([0.0, 1.2, 0.0]))
        assert not _is_robot_orange(_patch(img, away)), _patch(img, away)
    finally:
        ren.close()


def test_render_bag_writes_an_mp4_that_decodes_to_the_flight(short_flight, tmp_path):
    import imageio_ffmpeg

    from fpr_viz.video import FlightRenderer, render_bag

    out = tmp_path / "report" / "flight.mp4"
    res = render_bag(short_flight["bag"], out, "3dsr", fps=FPS, size=SIZE)
    assert res.source == "/fpr/ground_truth/state"
    assert res.frames == int(DURATION_S * FPS) + 1
    assert res.simulated_s == pytest.approx(DURATION_S)
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = reader.__next__()
    assert tuple(meta["size"]) == SIZE
    frames = [np.frombuffer(f, np.uint8).reshape(SIZE[1], SIZE[0], 3) for f in reader]
    assert len(frames) == res.frames
    assert all(f.std() > 10.0 for f in frames), "blank frames"
    # the first frame's camera looks at the robot's centre at once: the same view as a
    # renderer's first frame, so drone 1 (tilted 0.2 rad by its status) is where it projects
    ren = FlightRenderer(short_flight["desc"], *SIZE)
    try:
        a = quat.rpy_to_quat(0.2, 0.0, 0.0)
        ren.render(short_flight["q0"], [a, None, None])
        tip = short_flight["scene"].fpr.tip_positions(short_flight["q0"])[0]
        uv = ren.project(tip)
    finally:
        ren.close()
    assert _is_robot_orange(_patch(frames[0], uv)), _patch(frames[0], uv)
    # the robot rose 20 cm: the last frame differs from the first
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 1.0


def test_a_bag_without_robot_states_is_refused(tmp_path):
    from fpr_viz.video import VideoError, render_bag

    path = tmp_path / "bag"
    with BagWriter(path) as w:
        w.add_topic("/fpr/reference", "fpr_msgs/msg/Reference")
    with pytest.raises(VideoError, match="neither /fpr/ground_truth/state nor /fpr/state"):
        render_bag(path, tmp_path / "x.mp4")
    with pytest.raises(VideoError, match="even"):
        render_bag(path, tmp_path / "x.mp4", size=(321, 240))


def test_fpr_report_writes_the_video_with_video_and_tools_fly_asks_for_it(short_flight, tmp_path):
    from fpr_bringup.fly import parse_args, report_command
    from fpr_bringup.report import main

    out = tmp_path / "report"
    assert main([str(short_flight["bag"]), "--out", str(out), "--video", "--video-fps", "5"]) == 0
    assert (out / "flight.mp4").stat().st_size > 1000
    assert (out / "table3.json").exists()
    # fpr_fly (tools/fly) makes it by default, --no-video turns it off
    assert not parse_args([]).no_video and parse_args(["--no-video"]).no_video
    assert report_command(tmp_path, "3dsr", True)[-1] == "--video"
    assert "--video" not in report_command(tmp_path, "3dsr", False)


def test_a_still_frame_for_the_readme(short_flight, tmp_path):
    import matplotlib.image

    from fpr_viz.video import VideoError, render_still

    png = render_still(short_flight["bag"], tmp_path / "frame.png", 1.0, size=SIZE)
    img = matplotlib.image.imread(png)
    assert img.shape[:2] == (SIZE[1], SIZE[0]) and img[..., :3].std() > 0.04
    with pytest.raises(VideoError, match="outside the flight's 2.0 s"):
        render_still(short_flight["bag"], tmp_path / "x.png", 5.0)
