"""The flight as a video, from its bag: MuJoCo's offscreen renderer, ffmpeg's H.264 encoder.

    fpr_video <bag> [--out report/flight.mp4] [--robot 3dsr] [--fps 25] [--size 640x360]
    fpr_video <bag> --still T --out frame.png      (one frame, T simulated seconds in)

The robot is drawn from the ground truth (/fpr/ground_truth/state) when the bag has it, else
from the state estimate (/fpr/state, a real flight), with each drone at its autopilot's attitude
(/fpr/drone<k>/status); the reference (/fpr/reference) is a transparent ghost; the simulated
time (the samples' stamps) and the trajectory's time are written on each frame. The free camera
looks at the robot's centre, smoothed over ~1 s, from a distance that fits the whole robot.

OpenGL: EGL (MUJOCO_GL=egl) on Mesa's llvmpipe where there is no GPU (Debian's libegl-mesa0
and libgl1-mesa-dri, installed by tools/bootstrap); a GPU's own EGL where there is one. EGL
rather than OSMesa: one backend for machines with and without a GPU, in Debian's default Mesa
install, while OSMesa is a separate package that Mesa itself dropped in 25.1.
Encoder: the ffmpeg binary shipped in the imageio-ffmpeg wheel (requirements.txt).
"""

from __future__ import annotations

import os

# before mujoco is imported anywhere in this process: it picks its GL backend at import
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from fpr_bringup.bag import BagReader, stamp_ns  # noqa: E402
from fpr_model import quaternion as quat  # noqa: E402
from fpr_model.description import RobotDescription, load_description  # noqa: E402
from fpr_sim.mjcf import build_model, set_configuration  # noqa: E402
from fpr_viz.scene import ESTIMATE_RGBA, REFERENCE_RGBA, TRUTH_RGBA, RobotScene  # noqa: E402

TRUTH_TOPIC = "/fpr/ground_truth/state"
ESTIMATE_TOPIC = "/fpr/state"
REFERENCE_TOPIC = "/fpr/reference"


class VideoError(ValueError):
    """The bag cannot be rendered; the message says why."""


@dataclass
class Series:
    """Samples of a stream: stamps [ns] (N,), rows (N, k); zero-order hold between them."""

    t_ns: np.ndarray
    rows: np.ndarray
    extra: np.ndarray | None = None  # e.g. the reference's trajectory time [s]

    def at(self, t_ns: int) -> np.ndarray | None:
        """The newest row at or before t_ns (None before the first)."""
        i = int(np.searchsorted(self.t_ns, t_ns, side="right")) - 1
        return None if i < 0 else self.rows[i]

    def extra_at(self, t_ns: int) -> float | None:
        i = int(np.searchsorted(self.t_ns, t_ns, side="right")) - 1
        return None if i < 0 or self.extra is None else float(self.extra[i])


def _configurations(reader: BagReader, topic: str, nq: int) -> Series | None:
    t, rows, extra = [], [], []
    for m in reader.messages([topic]):
        msg = reader.decode(m)
        p, o = msg.platform.position, msg.platform.orientation
        q = np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w, *msg.joint_positions], dtype=float)
        if q.shape != (nq,):
            raise VideoError(
                f"{topic}: a sample with {q.size - 7} joint positions, the robot has {nq - 7} "
                "(wrong --robot?)"
            )
        if not np.all(np.isfinite(q)):
            continue  # an all-NaN "no measurement" sample: the robot stays where it was
        t.append(stamp_ns(msg.header.stamp))
        rows.append(q)
        extra.append(float(getattr(msg, "trajectory_time_s", 0.0)))
    if not t:
        return None
    order = np.argsort(np.asarray(t), kind="stable")
    return Series(
        np.asarray(t, dtype=np.int64)[order],
        np.asarray(rows)[order],
        np.asarray(extra)[order],
    )


def _attitudes(reader: BagReader, n: int) -> list[Series | None]:
    out: list[Series | None] = []
    for k in range(n):
        topic = f"/fpr/drone{k + 1}/status"
        if topic not in reader.topics:
            out.append(None)
            continue
        t, rows = [], []
        for m in reader.messages([topic]):
            a = reader.decode(m).attitude
            h = np.array([a.x, a.y, a.z, a.w], dtype=float)
            if np.all(np.isfinite(h)) and np.linalg.norm(h) > 0.5:
                # the relay stamps its status on its own wall clock: the bag's receive time is
                # on the flight's (simulated) clock, as the states' stamps are
                t.append(m.timestamp_ns)
                rows.append(quat.normalized(h))
        out.append(Series(np.asarray(t, dtype=np.int64), np.asarray(rows)) if t else None)
    return out


#: what the video adds to the simulator's MJCF: a sky, a light and a floor grid (1 m squares)
_STAGE_ASSETS = """  <asset>
    <texture name="fpr_sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9"
      rgb2="0.12 0.15 0.2" width="256" height="256"/>
    <texture name="fpr_grid" type="2d" builtin="checker" rgb1="0.62 0.64 0.66"
      rgb2="0.5 0.52 0.55" width="256" height="256"/>
    <material name="fpr_floor" texture="fpr_grid" texrepeat="1 1" texuniform="true"/>
  </asset>
"""
# no shadows: on llvmpipe they cost about 3x the frame
_STAGE_LIGHT = (
    '    <light name="fpr_sun" pos="0 0 6" dir="0 0 -1" directional="true" castshadow="false"'
    ' diffuse="0.5 0.5 0.5"/>\n'
)
_GROUND = '<geom name="ground" type="plane" size="0 0 1"'


def _with_stage(xml: str) -> mujoco.MjModel:
    """The robot's MJCF (fpr_sim.mjcf) compiled with _STAGE_*: no body, joint or geom is added,
    so fpr_sim's layout (body and joint indices) holds for it."""
    if "  <worldbody>\n" not in xml or _GROUND not in xml:
        raise VideoError("fpr_sim.mjcf's MJCF has no worldbody or ground plane to stage")
    staged = xml.replace("  <worldbody>\n", _STAGE_ASSETS + "  <worldbody>\n" + _STAGE_LIGHT, 1)
    staged = staged.replace(_GROUND, _GROUND + ' material="fpr_floor"', 1)
    return mujoco.MjModel.from_xml_string(staged)


def _gl_context(width: int, height: int):
    """An offscreen GL context of the MUJOCO_GL backend, taken from its own module: mujoco's
    top-level GLContext is the one chosen when mujoco was first imported, GLFW (a display)
    if that happened before this module set MUJOCO_GL (a test session importing fpr_sim)."""
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend == "egl":
        from mujoco.egl import GLContext  # noqa: PLC0415
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext  # noqa: PLC0415
    else:
        GLContext = mujoco.GLContext  # noqa: N806
    return GLContext(width, height)


class FlightRenderer:
    """Offscreen MuJoCo rendering of one robot: the robot at q, a ghost at q_ref, a text line."""

    def __init__(
        self,
        desc: RobotDescription,
        width: int = 640,
        height: int = 360,
        robot_rgba: tuple[float, float, float, float] = TRUTH_RGBA,
    ) -> None:
        self.desc = desc
        self.width, self.height = int(width), int(height)
        _, self.layout, xml = build_model(desc)
        self.model = m = _with_stage(xml)
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, self.width)
        m.vis.global_.offheight = max(m.vis.global_.offheight, self.height)
        m.vis.headlight.ambient[:] = 0.45  # a brighter headlight than MuJoCo's 0.1
        m.vis.headlight.diffuse[:] = 0.6
        ground = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ground")
        for g in range(m.ngeom):
            if g == ground:
                continue
            m.geom_rgba[g] = robot_rgba
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
                m.geom_size[g][0] = 0.018  # the legs, thicker than the sim's 1 cm to be seen
        self.data = mujoco.MjData(m)
        self.scene = RobotScene(desc)
        self.gl = _gl_context(self.width, self.height)
        self.gl.make_current()
        self.ctx = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.ctx)
        self.scn = mujoco.MjvScene(m, maxgeom=2000)
        self.opt = mujoco.MjvOption()
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.azimuth = 135.0
        self.cam.elevation = -15.0
        q0 = self.scene.fpr.nominal_configuration()
        pts = np.array([p.position_m for p in self.scene.body_poses(q0)])
        extent = float(np.max(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))
        # the robot fills about half the image's height at fovy 45 deg
        self.cam.distance = max(3.4 * extent, 1.0)
        self.viewport = mujoco.MjrRect(0, 0, self.width, self.height)
        self._lookat: np.ndarray | None = None
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)

    def close(self) -> None:
        self.ctx.free()
        self.gl.free()

    def pose(self, q: np.ndarray, attitudes: list[np.ndarray | None]) -> None:
        """Put the MuJoCo robot at q with each drone at its attitude (level when None)."""
        m, d, lay = self.model, self.data, self.layout
        set_configuration(m, d, lay, q)
        for a in lay.drone_ball_qpos_adr:
            d.qpos[a : a + 4] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mj_kinematics(m, d)
        for b, a, h in zip(lay.drone_bodies, lay.drone_ball_qpos_adr, attitudes, strict=True):
            want = quat.IDENTITY_XYZW if h is None else h
            x = quat.wxyz_to_xyzw(d.xquat[b])
            d.qpos[a : a + 4] = quat.xyzw_to_wxyz(quat.hamilton(quat.conjugate(x), want))
        mujoco.mj_kinematics(m, d)

    def robot_centre_m(self) -> np.ndarray:
        """Mean of the platform's and the drones' positions in the world [m]."""
        ids = [self.layout.platform_body, *self.layout.drone_bodies]
        return self.data.xpos[ids].mean(axis=0)

    def _add_ghost(self, q_ref: np.ndarray, attitudes) -> None:
        for s in self.scene.shapes(
            self.scene.body_poses(q_ref, attitudes), "ghost", REFERENCE_RGBA
        ):
            if self.scn.ngeom >= self.scn.maxgeom:
                return
            if s.kind == "cylinder" and s.scale_m[2] < 0.01:
                continue  # the rotor discs would hide the robot inside its ghost
            r = quat.to_matrix(s.q_xyzw).reshape(-1)
            sx, sy, sz = s.scale_m
            if s.kind == "cylinder":
                # MuJoCo's cylinder: radius, half-length
                kind, size = mujoco.mjtGeom.mjGEOM_CYLINDER, [sx / 2.0, sz / 2.0, 0.0]
            elif s.kind == "cube":
                kind, size = mujoco.mjtGeom.mjGEOM_BOX, [sx / 2.0, sy / 2.0, sz / 2.0]
            else:
                continue
            g = self.scn.geoms[self.scn.ngeom]
            mujoco.mjv_initGeom(
                g, kind, np.asarray(size), np.asarray(s.position_m), r, np.asarray(s.rgba, float)
            )
            self.scn.ngeom += 1

    def render(
        self,
        q: np.ndarray,
        attitudes: list[np.ndarray | None],
        q_ref: np.ndarray | None = None,
        text: tuple[str, str] = ("", ""),
        follow_gain: float = 1.0,
    ) -> np.ndarray:
        """One RGB frame (height, width, 3) uint8, top row first. The camera's look-at point
        moves `follow_gain` of the way to the robot's centre (1: at once)."""
        self.pose(q, attitudes)
        c = self.robot_centre_m()
        prev = c if self._lookat is None else self._lookat
        self._lookat = prev + follow_gain * (c - prev)
        self.cam.lookat[:] = self._lookat
        mujoco.mjv_updateScene(
            self.model,
            self.data,
            self.opt,
            None,
            self.cam,
            mujoco.mjtCatBit.mjCAT_ALL,
            self.scn,
        )
        if q_ref is not None:
            self._add_ghost(q_ref, attitudes)
        mujoco.mjr_render(self.viewport, self.scn, self.ctx)
        if text[0]:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_NORMAL,
                mujoco.mjtGridPos.mjGRID_TOPLEFT,
                self.viewport,
                text[0],
                text[1],
                self.ctx,
            )
        mujoco.mjr_readPixels(self._rgb, None, self.viewport, self.ctx)
        return np.flipud(self._rgb).copy()

    def project(self, p_world: np.ndarray) -> tuple[float, float]:
        """Pixel (column, row from the top) of a world point [m] in the last rendered frame:
        a pinhole with the scene camera's pose and the model's vertical field of view."""
        cam = self.scn.camera[0]
        pos = np.asarray(cam.pos, dtype=float)
        fwd = np.asarray(cam.forward, dtype=float)
        up = np.asarray(cam.up, dtype=float)
        right = np.cross(fwd, up)
        d = np.asarray(p_world, dtype=float) - pos
        x, y, z = float(d @ right), float(d @ up), float(d @ fwd)
        if z <= 0.0:
            raise ValueError(f"point {p_world} is behind the camera")
        f_px = (self.height / 2.0) / np.tan(np.radians(self.model.vis.global_.fovy) / 2.0)
        return self.width / 2.0 + f_px * x / z, self.height / 2.0 - f_px * y / z


@dataclass
class VideoResult:
    path: Path
    frames: int
    simulated_s: float
    render_s: float  # wall time spent rendering and encoding [s]
    source: str  # the topic the robot was drawn from

    def summary(self) -> str:
        """What was written, for the command line."""
        return (
            f"wrote {self.path}: {self.frames} frames, {self.simulated_s:.1f} simulated s from "
            f"{self.source}, rendered in {self.render_s:.1f} s"
        )


def render_bag(
    bag: str | Path,
    out: str | Path,
    robot: str | Path = "3dsr",
    fps: float = 25.0,
    size: tuple[int, int] = (640, 360),
    max_simulated_s: float | None = None,
) -> VideoResult:
    """Render the flight in `bag` into the MP4 file `out` at `fps` frames per simulated second
    (real time), `size` = (width, height) pixels. Raises VideoError naming what is missing."""
    import imageio_ffmpeg  # noqa: PLC0415 - only the video needs the encoder

    if not (fps > 0.0 and np.isfinite(fps)):
        raise VideoError(f"fps must be a finite number > 0, not {fps}")
    width, height = int(size[0]), int(size[1])
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise VideoError(f"video size must be even and >= 16 pixels, not {width}x{height}")
    desc = load_description(robot)
    t_start = time.perf_counter()
    source, robot_series, ref, att = _load(bag, desc)
    t0, t1 = int(robot_series.t_ns[0]), int(robot_series.t_ns[-1])
    if max_simulated_s is not None:
        t1 = min(t1, t0 + int(max_simulated_s * 1e9))
    n_frames = max(1, int((t1 - t0) / 1e9 * fps) + 1)
    rgba = TRUTH_RGBA if source == TRUTH_TOPIC else ESTIMATE_RGBA
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    renderer = FlightRenderer(desc, width, height, rgba)
    writer = imageio_ffmpeg.write_frames(
        str(out),
        (width, height),
        fps=fps,
        codec="libx264",
        pix_fmt_out="yuv420p",
        macro_block_size=2,
        ffmpeg_log_level="error",
        output_params=["-preset", "veryfast", "-crf", "23"],
    )
    writer.send(None)
    # the look-at point follows the robot with a ~1 s time constant
    gain = 1.0 - float(np.exp(-1.0 / fps))
    try:
        for i in range(n_frames):
            t = t0 + int(i * 1e9 / fps)
            frame = _frame(renderer, t, source, robot_series, ref, att, 1.0 if i == 0 else gain)
            writer.send(frame)
    finally:
        writer.close()
        renderer.close()
    return VideoResult(out, n_frames, (t1 - t0) / 1e9, time.perf_counter() - t_start, source)


def _load(bag: str | Path, desc: RobotDescription):
    """(robot topic, its Series, the reference's or None, per-drone attitude Series or None)."""
    nq = desc.n_q + 1
    with BagReader(bag) as reader:
        topics = reader.topics
        source = next((t for t in (TRUTH_TOPIC, ESTIMATE_TOPIC) if t in topics), None)
        if source is None:
            raise VideoError(f"bag {bag} has neither {TRUTH_TOPIC} nor {ESTIMATE_TOPIC}")
        robot_series = _configurations(reader, source, nq)
        if robot_series is None:
            raise VideoError(f"{source}: no finite sample in the bag")
        ref = _configurations(reader, REFERENCE_TOPIC, nq) if REFERENCE_TOPIC in topics else None
        att = _attitudes(reader, desc.n_drones)
    return source, robot_series, ref, att


def _frame(renderer, t, source, robot_series, ref, att, gain) -> np.ndarray:
    q = robot_series.at(t)
    a = [None if s is None else s.at(t) for s in att]
    q_ref = None if ref is None else ref.at(t)
    label = "ground truth" if source == TRUTH_TOPIC else "estimate"
    names, values = ["simulated time", "robot"], [f"{t / 1e9:.2f} s", label]
    if ref is not None and q_ref is not None:
        names += ["ghost", "trajectory time"]
        values += ["reference", f"{ref.extra_at(t):.2f} s"]
    return renderer.render(q, a, q_ref, ("\n".join(names), "\n".join(values)), gain)


def render_still(
    bag: str | Path,
    out_png: str | Path,
    at_s: float,
    robot: str | Path = "3dsr",
    size: tuple[int, int] = (640, 360),
) -> Path:
    """One frame of the video as a PNG: the flight `at_s` simulated seconds after the bag's
    first robot sample, the camera at the robot's centre then."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    desc = load_description(robot)
    source, robot_series, ref, att = _load(bag, desc)
    t = int(robot_series.t_ns[0]) + int(at_s * 1e9)
    if not robot_series.t_ns[0] <= t <= robot_series.t_ns[-1]:
        span = (robot_series.t_ns[-1] - robot_series.t_ns[0]) / 1e9
        raise VideoError(f"--still {at_s} s is outside the flight's {span:.1f} s")
    rgba = TRUTH_RGBA if source == TRUTH_TOPIC else ESTIMATE_RGBA
    renderer = FlightRenderer(desc, int(size[0]), int(size[1]), rgba)
    try:
        img = _frame(renderer, t, source, robot_series, ref, att, 1.0)
    finally:
        renderer.close()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    plt.imsave(out_png, img)
    return out_png


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT, not {text!r}") from exc
    return w, h


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The video options, shared by fpr_video and fpr_report."""
    ap.add_argument("--fps", type=float, default=25.0, help="frames per simulated second")
    ap.add_argument("--size", type=_size, default=(640, 360), help="WIDTHxHEIGHT pixels")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fpr_video", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", help="rosbag2 bag directory")
    ap.add_argument("--out", default="report/flight.mp4", help="MP4 file to write")
    ap.add_argument("--robot", default="3dsr", help="robot description name or YAML path")
    ap.add_argument(
        "--still",
        type=float,
        metavar="T",
        help="write one frame, T simulated seconds into the flight, as the PNG file --out",
    )
    add_arguments(ap)
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in argv:
        argv = argv[: argv.index("--ros-args")]
    args = ap.parse_args(argv)
    try:
        if args.still is not None:
            print(f"wrote {render_still(args.bag, args.out, args.still, args.robot, args.size)}")
            return 0
        res = render_bag(args.bag, args.out, args.robot, args.fps, args.size)
    except (VideoError, FileNotFoundError) as exc:
        print(f"fpr_video: {exc}", file=sys.stderr)
        return 2
    print(res.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
