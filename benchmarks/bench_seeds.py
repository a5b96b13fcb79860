"""Benchmark (issue 8): how much the baseline ratio depends on the random draws. The headless
closed loop of bench_tracking.py (no ROS) flies Table 2 in the `paper` profile for this
project's cascade and for the baseline, on several simulator seeds (masses, CoM offsets,
gusts, MOCAP noise), with the flight graph's controller settings (config/params/controller.yaml
and config/graph/flight.yaml's overrides, which bench_tracking.py reads, not copies).
bench_flight.py flies one seed through the whole graph; this shows where that one seed lies.

    python benchmarks/bench_seeds.py [--seeds 1 2 3 4 5] [--trajectory table2] [--profile paper]

Writes benchmarks/results/bench_seeds.json and .md: per seed the mean |e| of both laws and
baseline / cascade, then the minimum and median ratio per coordinate.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_tracking  # noqa: E402

from _common import machine, write_results  # noqa: E402

TARGET_RATIO = 3.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--trajectory", default="table2")
    ap.add_argument("--profile", default="paper")
    args = ap.parse_args(argv)
    common = ["--trajectory", args.trajectory, "--profile", args.profile]
    rows = []
    for seed in args.seeds:
        row = {"seed": seed}
        for law in ("cascade", "baseline"):
            res = bench_tracking.fly(
                bench_tracking.parse_args([*common, "--seed", str(seed), "--controller", law])
            )
            row[law] = res["mean_abs"]
            row[f"{law}_max_thrust_n"] = res["max_thrust_n"]
            print(
                f"[bench_seeds] seed {seed} {law}: "
                + " ".join(f"{k} {v:.2f}" for k, v in res["mean_abs"].items()),
                flush=True,
            )
        row["ratio"] = {k: row["baseline"][k] / row["cascade"][k] for k in row["cascade"]}
        rows.append(row)
    coords = list(rows[0]["ratio"])
    ratios = np.array([[r["ratio"][k] for k in coords] for r in rows])
    summary = {
        "min": dict(zip(coords, ratios.min(axis=0).tolist(), strict=True)),
        "median": dict(zip(coords, np.median(ratios, axis=0).tolist(), strict=True)),
    }
    data = {
        "benchmark": "bench_seeds",
        "trajectory": args.trajectory,
        "profile": args.profile,
        "controller_argv": common,
        "seeds": rows,
        "summary": summary,
        "target_ratio": TARGET_RATIO,
        "machine": machine(),
    }
    head = "| seed | " + " | ".join(coords) + " |"
    sep = "|---" * (len(coords) + 1) + "|"
    lines = [
        f"# Baseline / cascade over seeds: `{args.trajectory}`, `{args.profile}` (issue 8)",
        "",
        "`python benchmarks/bench_seeds.py` — headless closed loop (bench_tracking.py), the "
        "flight graph's controller settings; mean |e| cascade / baseline (x y z [cm], "
        "orientation and legs [deg]) and their ratio, target >= 3x.",
        "",
        head,
        sep,
    ]
    for r in rows:
        cells = [
            f"{r['cascade'][k]:.2f} / {r['baseline'][k]:.2f} = {r['ratio'][k]:.2f}" for k in coords
        ]
        lines.append(f"| {r['seed']} | " + " | ".join(cells) + " |")
    for name in ("min", "median"):
        cells = [f"**{v:.2f}**" if v < TARGET_RATIO else f"{v:.2f}" for v in summary[name].values()]
        lines.append(f"| {name} ratio | " + " | ".join(cells) + " |")
    lines += ["", "Ratios below the target in bold.", ""]
    write_results("bench_seeds", data, "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
