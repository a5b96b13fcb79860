"""The estimator's filter step in a flight of the whole graph, from its own /diagnostics (issue
32: the step's p99 measured where it runs, beside bench_estimator.py's replayed figure).

fpr_estimator reports `filter_step_us_median` / `_p99` (wall) and `filter_step_cpu_us_*` (its
thread's CPU time) over its last 1000 measurements on every /diagnostics message; a flight's bag
records them. This reads them from a bag (or flies one first with --fly) and writes the
median over the flight's reports of each, their maximum, and the last report.

`--profile` (with --fly) sets FPR_ESTIMATOR_PROFILE for the flight (fpr_estimator.step_profile:
each step's sections timed, <output>/estimator_profile.json) and adds its summary; a flight
directory with that file gets it too. `--tag NAME` writes bench_estimator_flight_NAME.*.

    python benchmarks/bench_estimator_flight.py BAG_OR_OUTPUT_DIR [--tag NAME]
    python benchmarks/bench_estimator_flight.py [--profile] [--tag NAME] --fly [fpr_fly options...]
writes benchmarks/results/bench_estimator_flight[_NAME].{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

KEYS = (
    "filter_step_us_median",
    "filter_step_us_p99",
    "filter_step_cpu_us_median",
    "filter_step_cpu_us_p99",
)
TARGET_P99_US = 200.0
#: fpr_estimator.step_profile's variable, and the file --profile has it write in the flight's output
PROFILE_ENV = "FPR_ESTIMATOR_PROFILE"
PROFILE_FILE = "estimator_profile.json"
#: the profile's sections in the report, in the step's order
PROFILE_KEYS = ("cpu", "checked", "step", "accel", "ggt", "correct", "estimate")


def find_bag(path: Path) -> Path:
    """The bag directory: `path` itself or the one (metadata.yaml) below it."""
    if (path / "metadata.yaml").is_file():
        return path
    found = sorted(p.parent for p in path.rglob("metadata.yaml"))
    if len(found) != 1:
        raise SystemExit(f"{path}: expected one rosbag2 bag below it, found {len(found)}")
    return found[0]


def estimator_reports(bag: Path) -> list[dict[str, float]]:
    """fpr_estimator's /diagnostics key values (the KEYS), one dict per report that has them."""
    from fpr_bringup.bag import BagReader

    out = []
    with BagReader(bag) as r:
        for m in r.messages(["/diagnostics"]):
            for st in r.decode(m).status:
                if st.name != "fpr_estimator":
                    continue
                kv = {v.key: v.value for v in st.values}
                if all(k in kv for k in KEYS):
                    out.append({k: float(kv[k]) for k in KEYS})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("path", nargs="?", type=Path, help="a bag or a flight's output directory")
    ap.add_argument("--profile", action="store_true", help="time the step's sections (--fly)")
    ap.add_argument("--tag", default="", help="results file suffix")
    ap.add_argument("--fly", nargs=argparse.REMAINDER, help="fly first: fpr_fly's options")
    args = ap.parse_args(argv)
    command = None
    if args.fly is not None:
        fly = list(args.fly)
        if "--output" in fly:  # the flight's own output directory, when given
            i = fly.index("--output")
            out = Path(fly[i + 1])
            del fly[i : i + 2]
        else:
            out = Path(f"/tmp/bench_estimator_flight_{time.strftime('%Y%m%d_%H%M%S')}")
        command = [sys.executable, "-m", "fpr_bringup.fly", "--output", str(out), *fly]
        env = dict(os.environ)
        if args.profile:
            env[PROFILE_ENV] = str(out / PROFILE_FILE)
        subprocess.run(command, check=True, env=env)
        path = out
    elif args.path is None:
        ap.error("a bag path or --fly")
    else:
        path = args.path
    bag = find_bag(path)
    reports = estimator_reports(bag)
    if not reports:
        raise SystemExit(f"{bag}: no fpr_estimator /diagnostics with {KEYS[0]}")
    arr = {k: np.array([r[k] for r in reports]) for k in KEYS}
    stats = {
        k: {"median": float(np.median(v)), "max": float(v.max()), "last": float(v[-1])}
        for k, v in arr.items()
    }
    # the flight's Table 3 beside the step (fpr_fly's report, when it wrote one)
    t3_file = next(iter(sorted(path.rglob("table3.json"))), None)
    table3 = (
        {r["coordinate"]: r["mean_abs_error"] for r in json.loads(t3_file.read_text())["table3"]}
        if t3_file
        else None
    )
    prof_file = path / PROFILE_FILE if path.is_dir() else None
    profile = (
        json.loads(prof_file.read_text())["summary"] if prof_file and prof_file.is_file() else None
    )
    data = {
        "benchmark": "bench_estimator_flight",
        "bag": str(bag),
        "profile": profile,
        "table3_mean_abs_error": table3,
        "command": " ".join(command) if command else None,
        "reports": len(reports),
        "stats": stats,
        "target_p99_us": TARGET_P99_US,
        "meets_target_median_report": stats["filter_step_us_p99"]["median"] <= TARGET_P99_US,
        "machine": machine(),
    }
    lines = [
        "# bench_estimator_flight",
        "",
        f"`python benchmarks/bench_estimator_flight.py {' '.join(sys.argv[1:])}`",
        "",
        f"fpr_estimator's own /diagnostics in the bag {bag} ({len(reports)} reports, each over "
        "its last 1000 measurements). Machine: "
        f"{data['machine']['cpus']} CPUs, load average (1 min) at the end "
        f"{data['machine']['load_avg_1min']:.1f}, {data['machine']['time_utc']}.",
        "",
        "| key [us] | median over the reports | max | last |",
        "|---|---|---|---|",
        *(
            f"| {k} | {s['median']:.0f} | {s['max']:.0f} | {s['last']:.0f} |"
            for k, s in stats.items()
        ),
        "",
        f"Target p99 <= {TARGET_P99_US:.0f} us: "
        f"{'met' if data['meets_target_median_report'] else 'NOT met'} (median report).",
        "",
    ]
    if profile:
        lines += [
            f"The step's sections ({PROFILE_ENV}, {profile['steps']} steps; thread CPU time, "
            "the timers lengthen the step, ~100 us with cold caches; `step` is one prediction "
            "sub-step, within `estimate` when the publication runs it):",
            "",
            "| section | median [us] | p99 [us] | calls per step |",
            "|---|---|---|---|",
            *(
                f"| {k} | {profile[k]['median_us']:.0f} | {profile[k]['p99_us']:.0f} | "
                f"{profile.get(f'calls_per_step_{k}', 1.0):.2f} |"
                for k in PROFILE_KEYS
            ),
            "",
            "Garbage collections inside steps (generation: count, total us): "
            + ", ".join(
                f"{g}: {v['count']}, {v['us_total']:.0f}" for g, v in profile["gc_in_steps"].items()
            )
            + f"; involuntary context switches {profile['nivcsw_total']} over the steps (the "
            "profile's span includes the publication).",
            "",
        ]
    if table3:
        lines += [
            "The flight's Table 3, mean |e| (m, deg): "
            + ", ".join(f"{k} {v:.4f}" for k, v in table3.items()),
            "",
        ]
    name = "bench_estimator_flight" + (f"_{args.tag}" if args.tag else "")
    write_results(name, data, "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
