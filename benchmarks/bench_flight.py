"""Benchmark (issue 8): the paper's Table 2 flight through the whole node graph, for this
project's cascade controller and for the baseline (per-drone position control to f_i(q_d)), under
the `ideal` and `paper` realism profiles, beside the paper's Table 3; and the wall time of each
lockstep flight on this machine.

    python benchmarks/bench_flight.py [--trajectory table2] [--runs cascade:ideal,cascade:paper,...]

Each run is `python -m fpr_bringup.fly` (separate processes, MAVLink relays, bag, report), one
after the other. Writes benchmarks/results/bench_flight.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import claim_own_domain, machine, write_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEFAULT_RUNS = (
    "cascade:ideal,cascade:paper,baseline:ideal,baseline:paper,cascade:paper:pipelined,"
    "cascade:ideal:fifo,cascade:paper:fifo,cascade:paper:central,cascade:paper:fifo+central"
)
#: `fifo` runs: the path's nodes on SCHED_FIFO (graph variable rt_priority, docs/operations.md)
FIFO_PRIORITY = 20
#: `central` runs: fpr_mocap, fpr_estimator, fpr_controller in one process (central_process)
CENTRAL_PROCESS = "fpr_central"
#: `recorder` (with central): fpr_record in that process too (recorder_process)
#: `px4_sitl`: three real PX4 SITL in lockstep instead of the emulated PX4s (graph variable
#: autopilot, docs/px4.md), from $FPR_PX4_SITL (a directory with bin/px4 and etc/)
#: `unsigned`: MAVLink 2 signing off (the flight graph signs every link by default)
#: `shm`: Fast DDS's default transports (shared memory first) instead of the runner's UDPv4;
#: `shmhc`: shared memory with a 250 ms port health check (config/dds/fastdds_shm_fast_health.xml)
MODES = ("pipelined", "fifo", "central", "recorder", "px4_sitl", "unsigned", "shm", "shmhc")
#: the environment of each transport mode (fpr_bringup.runner.graph_env)
DDS_PROFILE = REPO / "config" / "dds" / "fastdds_shm_fast_health.xml"
TRANSPORT_ENV = {
    "shm": {"FASTDDS_BUILTIN_TRANSPORTS": "DEFAULT"},
    "shmhc": {"FASTRTPS_DEFAULT_PROFILES_FILE": str(DDS_PROFILE)},
}
#: what the runner gives the graph when neither is set (the default runs)
TRANSPORT_KEYS = ("FASTDDS_BUILTIN_TRANSPORTS", "FASTRTPS_DEFAULT_PROFILES_FILE")
COORDS = ["x", "y", "z", "roll", "pitch", "yaw", "leg1_rev", "leg2_rev", "leg3_rev"]


def label(r: dict) -> str:
    mode = "" if r.get("mode", "lockstep") == "lockstep" else f" / {r['mode']}"
    again = f" #{r['repeat']}" if r.get("repeat", 1) > 1 else ""
    return f"{r['controller']} / {r['profile']}{mode}{again}"


def fly(
    controller: str, profile: str, trajectory: str, out: Path, port: int, mode: str = "lockstep"
) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "fpr_bringup.fly",
        "--no-video",  # wall and CPU of the flight alone
        "--controller",
        controller,
        "--profile",
        profile,
        "--trajectory",
        trajectory,
        "--output",
        str(out),
        "--mavlink-base-port",
        str(port),
        "--timeout",
        "1500",
    ]
    parts = set() if mode == "lockstep" else set(mode.split("+"))
    if not parts <= set(MODES):
        raise SystemExit(f"run mode {mode!r}: lockstep, or {' | '.join(MODES)} joined by +")
    if "pipelined" in parts:  # set-points act one period after their frame (docs/sim.md)
        cmd += ["--set", "command_delay_periods=1"]
    if "fifo" in parts:
        cmd += ["--set", f"rt_priority={FIFO_PRIORITY}"]
    if "central" in parts:  # one process for the central computer (docs/operations.md)
        cmd += ["--set", f"central_process={CENTRAL_PROCESS}"]
    if "recorder" in parts:
        cmd += ["--set", f"recorder_process={CENTRAL_PROCESS}"]
    if "px4_sitl" in parts:
        from fpr_sim.autopilots.px4_sitl import fly_set_args, free_instance_base

        root = Path(os.environ.get("FPR_PX4_SITL", ""))
        if not (root / "bin" / "px4").is_file():
            raise SystemExit("px4_sitl runs: $FPR_PX4_SITL must name an unpacked PX4 SITL build")
        base = free_instance_base(3)
        if base is None:
            raise SystemExit("px4_sitl runs: no three free PX4 instance numbers in 0..9")
        cmd += fly_set_args(base, root)
    if "unsigned" in parts:
        cmd += ["--set", "mavlink_signing_key="]
    if len(parts & set(TRANSPORT_ENV)) > 1:
        raise SystemExit(f"run mode {mode!r}: one transport mode at most")
    env = {k: v for k, v in os.environ.items() if k not in TRANSPORT_KEYS}
    for p in parts & set(TRANSPORT_ENV):
        env.update(TRANSPORT_ENV[p])
    t0 = time.monotonic()
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=env)
    wall = time.monotonic() - t0
    (out / "fly_stdout.txt").write_text(res.stdout + "\n--- stderr ---\n" + res.stderr)
    table_path = out / "report" / "table3.json"
    rows, warnings = {}, []
    if table_path.exists():
        table = json.loads(table_path.read_text())
        rows = {r["coordinate"]: r for r in table["table3"]}
        warnings = table.get("warnings", [])  # samples missing from the bag (report continuity)
    codes_path = out / "exit_codes.json"
    codes = json.loads(codes_path.read_text()) if codes_path.exists() else {}
    finished = "[director] trajectory finished" in res.stdout
    m = re.search(r"trajectory finished: ([0-9.]+) s of trajectory in ([0-9.]+) s wall", res.stdout)
    latency = {}
    lat_path = out / "latency.json"
    if lat_path.exists():
        per_drone = json.loads(lat_path.read_text())
        pooled = np.concatenate(
            [np.asarray(d["samples_ms"], dtype=float) for d in per_drone.values()]
        )
        latency = {
            "median_ms": float(np.median(pooled)) if len(pooled) else None,
            "p99_ms": float(np.percentile(pooled, 99)) if len(pooled) else None,
            "per_drone": {
                k: {"count": d["count"], "median_ms": d["median_ms"], "p99_ms": d["p99_ms"]}
                for k, d in per_drone.items()
            },
        }
    # the issue's latency, to the set-point leaving the relay, hop by hop (fpr_bringup.latency)
    from fpr_bringup.latency import flight_latency, load_traces, period_split

    try:
        traces = load_traces(out)
        hops = flight_latency(traces)
        split = period_split(traces)
    except FileNotFoundError:
        hops, split = {}, {}
    return {
        "latency_to_relay_send": hops,
        "period_split": split,
        "trajectory_s": float(m.group(1)) if m else None,
        "trajectory_wall_s": float(m.group(2)) if m else None,
        "latency_mocap_to_setpoint": latency,
        "controller": controller,
        "profile": profile,
        "mode": mode,
        "exit_code": res.returncode,
        "finished": finished,
        "wall_s": wall,
        "table3": rows,
        "bag_warnings": warnings,
        "rt_refused": codes.get("rt_refused", {}),
        "rt_demoted": codes.get("rt_demoted", {}),
    }


def with_emulated_twins(items: list[str]) -> list[str]:
    """The runs to fly: each `px4_sitl` run preceded by its emulated twin (the same controller,
    profile and other modes, the emulated PX4), unless listed already, so that every PX4 SITL
    Table 3 has the emulated one of the same benchmark run beside it. A run listed again flies
    again (alternating pairs: `a,b,a,b`)."""
    out: list[str] = []
    for item in items:
        controller, profile, *rest = item.split(":")
        parts = rest[0].split("+") if rest else []
        if "px4_sitl" in parts:
            others = [m for m in parts if m != "px4_sitl"]
            twin = ":".join([controller, profile, *(["+".join(others)] if others else [])])
            if twin not in items and twin not in out:
                out.append(twin)
        out.append(item)
    return out


def twin_of(r: dict, results: list[dict]) -> dict | None:
    """The emulated run a px4_sitl run `r` is compared with (with_emulated_twins)."""
    others = [m for m in r["mode"].split("+") if m != "px4_sitl"]
    mode = "+".join(others) or "lockstep"
    for e in results:
        if (e["controller"], e["profile"], e["mode"]) == (r["controller"], r["profile"], mode):
            return e
    return None


def px4_comparison(results: list[dict]) -> list[str]:
    """Markdown: each px4_sitl run's Table 3 means beside its emulated twin's, their ratio, and
    the issue's two targets (PX4 at most half the paper's mean; within 1.5x the emulated)."""
    md: list[str] = []
    for r in results:
        if "px4_sitl" not in r["mode"].split("+"):
            continue
        e = twin_of(r, results)
        if e is None or not r["table3"] or not e["table3"]:
            continue
        md += [
            "",
            f"Real PX4 SITL against the emulated PX4, the same benchmark run: {label(r)} vs "
            f"{label(e)}, mean |e| (targets: PX4 at most half the paper's mean, and at most "
            "1.5x the emulated):",
            "",
            "| coordinate | emulated PX4 | PX4 SITL | PX4 / emulated | paper / 2 | both met |",
            "|---|---|---|---|---|---|",
        ]
        for c in COORDS:
            a, b = e["table3"].get(c), r["table3"].get(c)
            if a is None or b is None:
                continue
            em, pm = a["mean_abs_error"], b["mean_abs_error"]
            half = b.get("paper_mean_abs_error")
            half = None if half is None else half / 2.0
            ok = pm <= 1.5 * em and (half is None or pm <= half)
            md.append(
                f"| {c} | {em:.4g} | {pm:.4g} | {pm / em:.2f} | "
                f"{'—' if half is None else format(half, '.4g')} | {'yes' if ok else '**no**'} |"
            )
    return md


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trajectory", default="table2")
    ap.add_argument("--runs", default=DEFAULT_RUNS)
    ap.add_argument("--out", default=str(REPO / "out" / "bench_flight"))
    ap.add_argument(
        "--name", default="bench_flight", help="results file name (benchmarks/results/NAME.*)"
    )
    args = ap.parse_args()
    claim_own_domain()
    results = []
    runs = with_emulated_twins(args.runs.split(","))
    for k, item in enumerate(runs):
        controller, profile, *rest = item.split(":")
        mode = rest[0] if rest else "lockstep"
        suffix = "" if mode == "lockstep" else f"_{mode}"
        repeat = runs[: k + 1].count(item)  # 2, 3, ... for a run listed again
        again = f"_{repeat}" if repeat > 1 else ""
        out = Path(args.out) / f"{controller}_{profile}{suffix}{again}"
        # this benchmark's own directory: an earlier run's bag and report must not be read as
        # this one's (fpr_fly refuses a directory that holds a flight)
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        print(f"[bench_flight] {controller} / {profile} / {mode} -> {out}", flush=True)
        r = fly(controller, profile, args.trajectory, out, 18000 + 10 * k, mode)
        r["repeat"] = repeat
        print(f"[bench_flight]   exit {r['exit_code']}, wall {r['wall_s']:.0f} s", flush=True)
        results.append(r)
    paper = {}
    for r in results:
        for c, row in r["table3"].items():
            paper[c] = (row.get("paper_mean_abs_error"), row.get("paper_max_abs_error"))
    data = {
        "benchmark": "bench_flight",
        "trajectory": args.trajectory,
        "runs": results,
        "machine": machine(),
    }
    md = [
        f"# Full-graph flight of `{args.trajectory}` (issue 8)",
        "",
        "`python benchmarks/bench_flight.py` — each run: every node in its own process, "
        "MAVLink relays to the emulated PX4s, lockstep (`pipelined`: set-points act one control "
        "period after their frame, `--set command_delay_periods=1`; `fifo`: the path's nodes on "
        f"SCHED_FIFO, `--set rt_priority={FIFO_PRIORITY}`; `central`: fpr_mocap, fpr_estimator "
        f"and fpr_controller in one process, `--set central_process={CENTRAL_PROCESS}`; "
        f"`recorder`: fpr_record in it too, `--set recorder_process={CENTRAL_PROCESS}`; "
        "`px4_sitl`: three real PX4 SITL in lockstep instead of the emulated PX4s, "
        "`--set autopilot=px4_sitl`, docs/px4.md; "
        "`unsigned`: MAVLink 2 signing off, `--set mavlink_signing_key=`; "
        "`shm`: Fast DDS's default transports, shared memory first, "
        "`FASTDDS_BUILTIN_TRANSPORTS=DEFAULT`, instead of the runner's UDPv4; `shmhc`: shared "
        "memory with a 250 ms port health check, "
        "`FASTRTPS_DEFAULT_PROFILES_FILE=config/dds/fastdds_shm_fast_health.xml`). "
        "Mean absolute error "
        "(max in brackets); "
        "orientation as roll/pitch/yaw of the error rotation; joints in degrees.",
        "",
        "| coordinate | " + " | ".join(label(r) for r in results) + " | paper (real flight) |",
        "|---|" + "---|" * (len(results) + 1),
    ]
    for c in COORDS:
        cells = []
        for r in results:
            row = r["table3"].get(c)
            cells.append(
                "—" if row is None else f"{row['mean_abs_error']:.4g} ({row['max_abs_error']:.3g})"
            )
        pm, px = paper.get(c, (None, None))
        md.append(f"| {c} | " + " | ".join(cells) + f" | {pm} ({px}) |")
    md += px4_comparison(results)
    md += [
        "",
        "Wall time: of the trajectory alone (director, trajectory start to finish; target: no "
        "more than the trajectory's own duration) and of the whole run (bring-up, settle, "
        "landing, report). Latency (all drones pooled; target median <= 2.5 ms, p99 <= 6 ms): "
        "wall time from a MOCAP frame's publication by fpr_sim, through fpr_mocap, "
        "fpr_estimator, fpr_controller and the relay, to the SET_ATTITUDE_TARGET stamped with "
        "its time *leaving the relay* (the issue's definition; the nodes' stamp traces, "
        "`python -m fpr_bringup.latency <run dir>`), and, one UDP hop and the simulator's "
        "wake-up more, *reaching the emulated PX4* (fpr_sim's `latency_file`).",
        "",
        "| run | finished | exit code | trajectory [s] | its wall time [s] | run wall time [s] "
        "| leaving the relay: median (p99) [ms] | reaching the PX4: median (p99) [ms] "
        "| bag gaps |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def num(x, fmt):
        return "—" if x is None else format(x, fmt)

    for r in results:
        lat = r["latency_mocap_to_setpoint"]
        send = r["latency_to_relay_send"].get("pooled", {}).get("total", {})
        md.append(
            f"| {label(r)} | {r['finished']} | {r['exit_code']} | "
            f"{num(r['trajectory_s'], '.1f')} | {num(r['trajectory_wall_s'], '.1f')} | "
            f"{r['wall_s']:.0f} | {num(send.get('median_ms'), '.2f')} "
            f"({num(send.get('p99_ms'), '.2f')}) | {num(lat.get('median_ms'), '.2f')} "
            f"({num(lat.get('p99_ms'), '.2f')}) | {len(r['bag_warnings']) or 'none'} |"
        )
    from fpr_bringup.latency import period_split_cells

    split_rows = [r for r in results if r.get("period_split", {}).get("period", {}).get("count")]
    if split_rows:
        md += [
            "",
            "Where the wall time goes, per lockstep period, median (p90) [ms]: a frame's "
            "publication to the last relay's set-point for it (the graph), that set-point to the "
            "next frame's publication (the simulator: a UDP hop, its wake-up, the physics step "
            "and what it publishes before the frame); the trajectory's wall time is about its "
            "number of periods times the period:",
            "",
            "| run | graph | simulator | period |",
            "|---|---|---|---|",
        ]
        for r in split_rows:
            md.append(f"| {label(r)} | " + " | ".join(period_split_cells(r["period_split"])) + " |")
    from fpr_bringup.latency import format_table

    for r in results:
        if r["latency_to_relay_send"].get("pooled"):
            md += [
                "",
                f"Hops of {label(r)}, median (p99) [ms], each from the previous node's "
                "publication to this one's (`relay`: to the datagram sent; it can be negative: "
                "a relay may send before the controller has published the last drone's "
                "set-point):",
                "",
                format_table(r["latency_to_relay_send"]),
            ]
    for r in results:
        for w in r["bag_warnings"]:
            md.append(f"\n{label(r)}: **{w}**")
        for name, why in r["rt_refused"].items():
            md.append(f"\n{label(r)}: {name} ran on the default policy: {why}")
    m = data["machine"]
    md += [
        "",
        f"Ended {m['time_utc']} on {m['cpus']} CPUs; load average at the end: "
        f"{m['load_avg_1min']:.2f} (a shared machine: what else ran is not controlled).",
        "",
    ]
    write_results(args.name, data, "\n".join(md))


if __name__ == "__main__":
    main()
