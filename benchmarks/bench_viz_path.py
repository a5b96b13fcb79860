"""Benchmark (issue 31): does fpr_viz (/tf and markers, live) slow the MOCAP -> set-point path?

    python benchmarks/bench_viz_path.py [--pairs 3] [--trajectory ci_segment] [--profile paper]

Flies the flight graph with and without its fpr_viz node (a copy of config/graph/flight.yaml
less that node), alternating which goes first in each pair so that the machine's load drifts
alike on both, and compares the latency from a MOCAP frame to the set-point leaving each relay
(fpr_bringup.latency, pooled over the drones), the lockstep flight's wall time, and the CPU time
of the fpr_viz process. Writes benchmarks/results/bench_viz_path.json and .md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
VIZ_NODE = "fpr_viz"


def graph_without_viz(tmp: Path) -> Path:
    g = yaml.safe_load((REPO / "config" / "graph" / "flight.yaml").read_text())
    before = len(g["nodes"])
    g["nodes"] = [n for n in g["nodes"] if n["name"] != VIZ_NODE]
    if len(g["nodes"]) != before - 1:
        raise SystemExit(f"config/graph/flight.yaml has no node {VIZ_NODE!r}")
    path = tmp / "flight_without_viz.yaml"
    path.write_text(yaml.safe_dump(g, sort_keys=False))
    return path


def _viz_cpu_s(pid_cache: dict) -> None:
    """Record the fpr_viz process's user + system CPU time [s] from /proc (last value seen)."""
    tick = 100.0
    for stat in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            cmd = stat.read_bytes().split(b"\0")
            if not any(c.endswith(b"lib/fpr_viz/fpr_viz") for c in cmd):
                continue
            fields = (stat.parent / "stat").read_text().rsplit(")", 1)[1].split()
            pid_cache[stat.parent.name] = (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            continue


def fly(graph: str, out: Path, trajectory: str, profile: str, port: int) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "fpr_bringup.fly",
        "--graph",
        graph,
        "--trajectory",
        trajectory,
        "--profile",
        profile,
        "--output",
        str(out),
        "--mavlink-base-port",
        str(port),
        "--no-report",
    ]
    t0 = time.monotonic()
    cpu: dict = {}
    with open(out.parent / f"{out.name}.stdout", "w") as log:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
        while proc.poll() is None:
            _viz_cpu_s(cpu)
            time.sleep(0.5)
    wall = time.monotonic() - t0
    from fpr_bringup.latency import flight_latency, load_traces  # noqa: PLC0415

    hops = flight_latency(load_traces(out))
    total = hops["pooled"]["total"]
    codes = json.loads((out / "exit_codes.json").read_text())
    return {
        "exit_code": proc.returncode,
        "codes": codes["codes"],
        "fly_wall_s": codes["wall_s"],
        "wall_s": wall,
        "latency_median_ms": total["median_ms"],
        "latency_p99_ms": total["p99_ms"],
        "latency_count": total["count"],
        "viz_cpu_s": sum(cpu.values()) if cpu else None,
        "load_avg_1min_after": machine()["load_avg_1min"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--trajectory", default="ci_segment")
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--port", type=int, default=15400)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_viz_path_"))
    without = str(graph_without_viz(tmp))
    runs = []
    for i in range(args.pairs):
        order = [("with", "flight"), ("without", without)]
        if i % 2:
            order.reverse()
        for label, graph in order:
            out = tmp / f"{label}{i}"
            r = fly(graph, out, args.trajectory, args.profile, args.port)
            r |= {"variant": label, "pair": i}
            runs.append(r)
            print(json.dumps({k: v for k, v in r.items() if k != "codes"}), flush=True)

    def col(label: str, key: str) -> list[float]:
        return [r[key] for r in runs if r["variant"] == label and r[key] is not None]

    summary = {
        label: {
            "latency_median_ms": float(np.median(col(label, "latency_median_ms"))),
            "latency_p99_ms": float(np.median(col(label, "latency_p99_ms"))),
            "fly_wall_s": float(np.median(col(label, "fly_wall_s"))),
        }
        for label in ("with", "without")
    }
    viz_cpu = col("with", "viz_cpu_s")
    data = {
        "machine": machine(),
        "trajectory": args.trajectory,
        "profile": args.profile,
        "runs": runs,
        "summary": summary,
        "viz_cpu_s_median": float(np.median(viz_cpu)) if viz_cpu else None,
    }
    lines = [
        "# fpr_viz and the MOCAP -> set-point path (issue 31)",
        "",
        f"{machine()['time_utc']}, this 2-core machine shared with other engineers' runs "
        f"(1-min load average {machine()['load_avg_1min']:.1f} at the end); "
        f"`python benchmarks/bench_viz_path.py --pairs {args.pairs}`: the flight graph "
        f"({args.trajectory}, {args.profile}, separate processes, default scheduling) with "
        "and without its fpr_viz node, in alternating order.",
        "",
        "Latency: a MOCAP frame to the set-point leaving the relay, pooled over the drones "
        "(fpr_bringup.latency). Wall: the lockstep flight's, bring-up to shutdown.",
        "",
        "| run | variant | exit | latency median [ms] | p99 [ms] | wall [s] | fpr_viz CPU [s] "
        "| load |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        cpu = "" if r["viz_cpu_s"] is None else f"{r['viz_cpu_s']:.1f}"
        lines.append(
            f"| {r['pair']} | {r['variant']} | {r['exit_code']} | {r['latency_median_ms']:.2f} "
            f"| {r['latency_p99_ms']:.2f} | {r['fly_wall_s']:.1f} | {cpu} "
            f"| {r['load_avg_1min_after']:.1f} |"
        )
    lines += ["", "| variant | median of medians [ms] | median p99 [ms] | median wall [s] |"]
    lines += ["|---|---|---|---|"]
    for label, s in summary.items():
        lines.append(
            f"| {label} fpr_viz | {s['latency_median_ms']:.2f} | {s['latency_p99_ms']:.2f} "
            f"| {s['fly_wall_s']:.1f} |"
        )
    write_results("bench_viz_path", data, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
