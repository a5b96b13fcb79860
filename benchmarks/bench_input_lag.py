"""The Kalman filter's force input model side by side in the closed loop (bench_tracking):
`vector` (each drone's whole commanded force lagged by input_lag_s), `direction` (only the
thrust direction lagged, the magnitude at once) and `direction_motor` (the direction lagged, the
magnitude by thrust_lag_s: the motors), per robot, profile and seed, everything else the graph's.

    python benchmarks/bench_input_lag.py [--robots 3dsr 4dsr 6dus] [--profiles ideal paper]
        [--seeds 1] [--trajectory generic_short] [--thrust-lag-s 0.03] [--lag-s 0.12]
        [--extra-lags 0.15 ...] [--name bench_input_lag]

Mean |e| per coordinate group (x, y, z [cm]; roll, pitch, yaw [deg]; the joints' mean [deg]),
the filter's re-initialisations, the largest thrust; JSON + md in benchmarks/results/.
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

POSE = bench_tracking.POSE_NAMES


def modes(thrust_lag_s: float, lag_s: float, extra_lags: list[float]) -> dict[str, list[str]]:
    """The input models as bench_tracking `--kf` options (input_lag_s `lag_s`; `extra_lags`:
    direction_motor again with these input_lag_s)."""
    lag = f"input_lag_s={lag_s}"
    out = {
        "vector": ["input_lag_mode=vector", "thrust_lag_s=0", lag],
        "direction": ["input_lag_mode=direction", "thrust_lag_s=0", lag],
        "direction_motor": ["input_lag_mode=direction", f"thrust_lag_s={thrust_lag_s}", lag],
    }
    for x in extra_lags:
        out[f"direction_motor, input_lag_s {x:g}"] = [
            "input_lag_mode=direction",
            f"thrust_lag_s={thrust_lag_s}",
            f"input_lag_s={x}",
        ]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", default=["3dsr", "4dsr", "6dus"])
    ap.add_argument("--profiles", nargs="+", default=["ideal", "paper"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--trajectory", default="generic_short")
    ap.add_argument("--thrust-lag-s", type=float, default=0.03)
    ap.add_argument("--lag-s", type=float, default=0.12, help="input_lag_s of the three modes")
    ap.add_argument("--extra-lags", type=float, nargs="*", default=[])
    ap.add_argument("--name", default="bench_input_lag")
    args = ap.parse_args(argv)
    runs = []
    for robot in args.robots:
        for profile in args.profiles:
            for seed in args.seeds:
                for mode, kf in modes(args.thrust_lag_s, args.lag_s, args.extra_lags).items():
                    argv_t = ["--robot", robot, "--profile", profile, "--seed", str(seed)]
                    argv_t += ["--trajectory", args.trajectory]
                    for item in kf:
                        argv_t += ["--kf", item]
                    try:
                        res = bench_tracking.fly(bench_tracking.parse_args(argv_t))
                    except SimulationError as exc:  # the loop lost the robot: MuJoCo diverged
                        runs.append(
                            {
                                "robot": robot,
                                "profile": profile,
                                "seed": seed,
                                "mode": mode,
                                "kf": kf,
                                "diverged": str(exc),
                            }
                        )
                        print(f"{robot} {profile} seed {seed} {mode}: diverged ({exc})", flush=True)
                        continue
                    joints = [k for k in res["mean_abs"] if k not in POSE]
                    row = {
                        "robot": robot,
                        "profile": profile,
                        "seed": seed,
                        "mode": mode,
                        "kf": kf,
                        "mean_abs": res["mean_abs"],
                        "joints_mean_deg": float(np.mean([res["mean_abs"][j] for j in joints])),
                        "max_thrust_n": res["max_thrust_n"],
                        "reinitialized": res["kf_counts"].get("reinitialized", 0),
                    }
                    runs.append(row)
                    e = row["mean_abs"]
                    print(
                        f"{robot} {profile} seed {seed} {mode}: "
                        + " ".join(f"{k} {e[k]:.3f}" for k in POSE)
                        + f" joints {row['joints_mean_deg']:.3f}",
                        flush=True,
                    )
    m = machine()
    lines = [
        f"# Force input model of the filter: vector vs direction lag ({m['time_utc']})",
        "",
        f"`python benchmarks/bench_input_lag.py --robots {' '.join(args.robots)} --profiles "
        f"{' '.join(args.profiles)} --seeds {' '.join(map(str, args.seeds))} --trajectory "
        f"{args.trajectory} --thrust-lag-s {args.thrust_lag_s:g} --lag-s {args.lag_s:g} "
        f"--extra-lags {' '.join(f'{x:g}' for x in args.extra_lags)}`; machine: {m['cpus']} cores, "
        f"load average {m['load_avg_1min']:.1f} at the end (shared with other sessions' runs; the "
        "loop is lockstep, the numbers do not depend on the load). Mean |e|: x, y, z [cm], "
        "roll, pitch, yaw [deg], joints: the mean of the joints' means [deg].",
        "",
        "| robot | profile | seed | input model | x | y | z | roll | pitch | yaw | joints | "
        "re-inits | max thrust [N] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        if "diverged" in r:
            lines.append(
                f"| {r['robot']} | {r['profile']} | {r['seed']} | {r['mode']} | "
                + "diverged (MuJoCo: the state blew up) |" * 1
                + " |" * 8
            )
            continue
        e = r["mean_abs"]
        lines.append(
            f"| {r['robot']} | {r['profile']} | {r['seed']} | {r['mode']} | "
            + " | ".join(f"{e[k]:.3f}" for k in POSE)
            + f" | {r['joints_mean_deg']:.3f} | {r['reinitialized']} | {r['max_thrust_n']:.1f} |"
        )
    write_results(
        args.name,
        {"machine": m, "args": vars(args), "runs": runs},
        "\n".join(lines) + "\n",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
