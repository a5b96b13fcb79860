"""Benchmark: tracking over simulator seeds, for any robot and realism profile. The headless
closed loop of bench_tracking.py (no ROS) flies each robot's trajectory (`default`: Table 2 for
the 3-DSR, the generic manoeuvre built from the description for the others) with the flight
graph's controller settings (config/params/controller.yaml and config/graph/flight.yaml's
overrides, resolved per coordinate group by bench_tracking.py, not copied), on several
simulator seeds (masses, CoM offsets, gusts, MOCAP noise). bench_flight.py flies one seed
through the whole graph; this shows where that one seed lies.

    python benchmarks/bench_seeds.py [--robots 3dsr] [--profiles paper] [--seeds 1 2 3 4 5]
        [--trajectory default] [--laws cascade baseline] [--name bench_seeds]

Writes benchmarks/results/<name>.json and .md: a table per robot and profile, per seed and law
the mean and max |e| (x y z [cm], roll pitch yaw [deg], the joints' mean of means and max of
maxima [deg]) and the drones' thrust margins (smallest max - thrust, smallest
thrust - min [N]); with both laws, baseline / cascade per coordinate and its minimum and
median over the seeds (issue 8's target: >= 3x).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_tracking  # noqa: E402

from _common import machine, write_results  # noqa: E402
from fpr_sim.core import SimulationError  # noqa: E402

TARGET_RATIO = 3.0
POSE = bench_tracking.POSE_NAMES


def _cells(res: dict, joints: list[str], what: str) -> list[float]:
    e = res[what]
    pose = [e[k] for k in POSE]
    js = [e[k] for k in joints]
    return [*pose, float(np.mean(js) if what == "mean_abs" else np.max(js))]


def run(robot: str, profile: str, seeds: list[int], trajectory: str, laws: list[str]) -> dict:
    rows = []
    for seed in seeds:
        row: dict = {"seed": seed}
        for law in laws:
            argv = ["--robot", robot, "--profile", profile, "--trajectory", trajectory]
            try:
                res = bench_tracking.fly(
                    bench_tracking.parse_args([*argv, "--seed", str(seed), "--controller", law])
                )
            except SimulationError as exc:  # the flight diverged: a result, not a crash
                row[law] = {"diverged": str(exc)}
                print(f"[bench_seeds] {robot} {profile} seed {seed} {law}: {exc}", flush=True)
                continue
            row[law] = {
                k: res[k]
                for k in ("mean_abs", "max_abs", "max_thrust_n", "min_margin_n", "min_low_margin_n")
            }
            row[law]["trajectory"] = res["args"]["trajectory"]
            print(
                f"[bench_seeds] {robot} {profile} seed {seed} {law}: "
                + " ".join(f"{k} {v:.2f}" for k, v in res["mean_abs"].items())
                + f" | min margin {res['min_margin_n']:.2f} N",
                flush=True,
            )
        if "cascade" in laws and "baseline" in laws and not any("diverged" in row[k] for k in laws):
            c, b = row["cascade"]["mean_abs"], row["baseline"]["mean_abs"]
            row["ratio"] = {k: b[k] / c[k] for k in c}
        rows.append(row)
    out: dict = {"robot": robot, "profile": profile, "trajectory": trajectory, "seeds": rows}
    if all("ratio" in r for r in rows):
        coords = list(rows[0]["ratio"])
        ratios = np.array([[r["ratio"][k] for k in coords] for r in rows])
        out["summary"] = {
            "min": dict(zip(coords, ratios.min(axis=0).tolist(), strict=True)),
            "median": dict(zip(coords, np.median(ratios, axis=0).tolist(), strict=True)),
        }
    return out


def table(block: dict, laws: list[str]) -> list[str]:
    flown = [r[law] for r in block["seeds"] for law in laws if "diverged" not in r[law]]
    if not flown:
        return (
            [f"## `{block['robot']}`, `{block['profile']}`: every flight diverged", ""]
            + [
                f"- seed {r['seed']} {law}: {r[law]['diverged']}"
                for r in block["seeds"]
                for law in laws
            ]
            + [""]
        )
    first = flown[0]
    joints = [k for k in first["mean_abs"] if k not in POSE]
    lines = [
        f"## `{block['robot']}`, `{block['profile']}`, trajectory `{first['trajectory']}`",
        "",
        "mean / max |e|: x y z [cm], roll pitch yaw [deg], joints: mean of the "
        f"{len(joints)} joints' means / max of their maxima [deg]; thrust margins [N]: "
        "smallest (max - thrust) / smallest (thrust - min) over the drones and the trajectory.",
        "",
        "| seed | law | x | y | z | roll | pitch | yaw | joints | max thrust | margins |",
        "|---" * 11 + "|",
    ]
    for r in block["seeds"]:
        for law in laws:
            d = r[law]
            if "diverged" in d:
                lines.append(f"| {r['seed']} | {law} | diverged: {d['diverged']} |" + " |" * 9)
                continue
            mean, mx = _cells(d, joints, "mean_abs"), _cells(d, joints, "max_abs")
            cells = [f"{a:.2f} / {b:.2f}" for a, b in zip(mean, mx, strict=True)]
            lines.append(
                f"| {r['seed']} | {law} | "
                + " | ".join(cells)
                + f" | {d['max_thrust_n']:.2f} | {d['min_margin_n']:.2f} / "
                f"{d['min_low_margin_n']:.2f} |"
            )
    if "summary" in block:
        coords = list(block["summary"]["min"])
        lines += ["", "baseline / cascade mean |e|:", ""]
        lines += ["| | " + " | ".join(coords) + " |", "|---" * (len(coords) + 1) + "|"]
        for r in block["seeds"]:
            lines.append(
                f"| seed {r['seed']} | " + " | ".join(f"{r['ratio'][k]:.2f}" for k in coords) + " |"
            )
        for name in ("min", "median"):
            cells = [
                f"**{v:.2f}**" if v < TARGET_RATIO else f"{v:.2f}"
                for v in block["summary"][name].values()
            ]
            lines.append(f"| {name} ratio | " + " | ".join(cells) + " |")
        lines += ["", f"Ratios below the target ({TARGET_RATIO:g}x) in bold."]
    return [*lines, ""]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", default=["3dsr"])
    ap.add_argument("--profiles", nargs="+", default=["paper"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--trajectory", default="default", help="default: each robot's own")
    ap.add_argument("--laws", nargs="+", default=["cascade", "baseline"])
    ap.add_argument("--name", default="bench_seeds", help="results file name")
    args = ap.parse_args(argv)
    blocks = [
        run(robot, profile, args.seeds, args.trajectory, args.laws)
        for robot in args.robots
        for profile in args.profiles
    ]
    data = {
        "benchmark": "bench_seeds",
        "argv": sys.argv[1:] if argv is None else argv,
        "blocks": blocks,
        "target_ratio": TARGET_RATIO,
        "machine": machine(),
    }
    lines = [
        "# Tracking over seeds per robot and profile (bench_seeds)",
        "",
        "`python benchmarks/bench_seeds.py "
        + " ".join(data["argv"])
        + "` — headless closed loop (bench_tracking.py), the flight graph's controller settings "
        f"resolved per coordinate group. Machine: {data['machine']}.",
        "",
    ]
    for block in blocks:
        lines += table(block, args.laws)
    write_results(args.name, data, "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
