"""Benchmark (issue 31): the report video's cost, wall and CPU time per simulated minute.

    python benchmarks/bench_render.py [--bag out/flight/bag] [--seconds 30] [--sizes 640x360]

Renders `--seconds` simulated seconds of a flight bag (default: a bag written here, the 3-DSR
moving through its joints and a yaw turn) with fpr_viz.video.render_bag, MuJoCo's offscreen
renderer on EGL (Mesa llvmpipe on this machine: no GPU) and ffmpeg's libx264, at each size.
Writes benchmarks/results/bench_render.json and .md.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

FPS = 25.0


def synthetic_bag(path: Path, seconds: float) -> Path:
    """A bag of /fpr/ground_truth/state and /fpr/reference at 200 Hz: the platform climbs and
    turns, the legs swing (+-15 deg), the reference 2 cm beside the robot."""
    from rclpy.serialization import serialize_message

    from fpr_bringup.bag import BagWriter
    from fpr_model import quaternion as quat
    from fpr_model.description import load_description
    from fpr_model.model import FprModel
    from fpr_msgs.msg import Reference, State

    q0 = FprModel(load_description("3dsr"), check_rank=False).nominal_configuration()
    with BagWriter(path) as w:
        w.add_topic("/fpr/ground_truth/state", "fpr_msgs/msg/State")
        w.add_topic("/fpr/reference", "fpr_msgs/msg/Reference")
        for i in range(int(seconds * 200) + 1):
            t = i / 200.0
            t_ns = 10_000_000_000 + i * 5_000_000
            q = q0.copy()
            q[2] += 0.4 * np.sin(0.2 * t)
            q[3:7] = quat.rpy_to_quat(0.0, 0.0, 0.5 * np.sin(0.3 * t))
            q[7:] += np.radians(15.0) * np.sin(0.5 * t + np.arange(3))
            for topic, cls, off in (
                ("/fpr/ground_truth/state", State, 0.0),
                ("/fpr/reference", Reference, 0.02),
            ):
                m = cls()
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
                p, o = m.platform.position, m.platform.orientation
                p.x, p.y, p.z = float(q[0] + off), float(q[1]), float(q[2])
                o.x, o.y, o.z, o.w = map(float, q[3:7])
                m.joint_positions = [float(v) for v in q[7:]]
                if cls is Reference:
                    m.trajectory_time_s = t
                w.write(topic, t_ns, serialize_message(m))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bag", help="a flight bag (default: one written here)")
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds to render")
    ap.add_argument("--sizes", default="640x360,1280x720", help="WIDTHxHEIGHT,... to render")
    args = ap.parse_args()
    from fpr_viz.video import render_bag

    tmp = Path(tempfile.mkdtemp(prefix="bench_render_"))
    bag = Path(args.bag) if args.bag else synthetic_bag(tmp / "bag", args.seconds)
    runs = []
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    for w, h in sizes:
        r0 = resource.getrusage(resource.RUSAGE_SELF)
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the ffmpeg encoder
        t0 = time.perf_counter()
        res = render_bag(bag, tmp / f"{w}x{h}.mp4", "3dsr", FPS, (w, h), args.seconds)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_render = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
        cpu_encode = (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime)
        per_min = 60.0 / res.simulated_s
        runs.append(
            {
                "size": f"{w}x{h}",
                "fps": FPS,
                "frames": res.frames,
                "simulated_s": res.simulated_s,
                "wall_s": wall,
                "wall_s_per_simulated_min": wall * per_min,
                "cpu_s_per_simulated_min_render": cpu_render * per_min,
                "cpu_s_per_simulated_min_encode": cpu_encode * per_min,
                "ms_per_frame": wall / res.frames * 1e3,
                "mp4_bytes": (tmp / f"{w}x{h}.mp4").stat().st_size,
            }
        )
        print(runs[-1], flush=True)
    m = machine()
    lines = [
        "# Report video: render time per simulated minute (issue 31)",
        "",
        f"{m['time_utc']}, this 2-core machine without a GPU (EGL on Mesa llvmpipe), shared "
        f"with other engineers' runs (1-min load average {m['load_avg_1min']:.1f} at the end). "
        f"`python benchmarks/bench_render.py{' --bag ' + args.bag if args.bag else ''} "
        f"--seconds {args.seconds:g} --sizes {args.sizes}`: "
        f"{'that bag' if args.bag else 'a bag written by the script'}, "
        f"{FPS:g} frames per simulated second, libx264 veryfast crf 23.",
        "",
        "| size | frames | wall per simulated min [s] | CPU render + scene [s/min] "
        "| CPU encoder [s/min] | ms / frame | MP4 [kB per sim. min] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        lines.append(
            f"| {r['size']} | {r['frames']} | {r['wall_s_per_simulated_min']:.1f} "
            f"| {r['cpu_s_per_simulated_min_render']:.1f} "
            f"| {r['cpu_s_per_simulated_min_encode']:.1f} | {r['ms_per_frame']:.1f} "
            f"| {r['mp4_bytes'] / 1000 * 60 / r['simulated_s']:.0f} |"
        )
    write_results(
        "bench_render",
        {"machine": m, "bag": args.bag or "synthetic", "runs": runs},
        "\n".join(lines) + "\n",
    )


if __name__ == "__main__":
    main()
