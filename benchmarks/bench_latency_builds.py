"""Benchmark (issue 26): the MOCAP -> set-point latency of several builds, side by side.

    python benchmarks/bench_latency_builds.py --repeats 4 \
        --variant before=/tmp/before --variant after=. --variant after_shm=.:shm \
        [--variant after_noviz=.:noviz] [--trajectory ci_segment] [--name latency_issue26_lat3]

Each variant is NAME=BUILD[:MODE+MODE]: a checkout built with its own tools/bootstrap (its
.fpr_env.sh is sourced), flown with its own `python -m fpr_bringup.fly` (cascade, paper, lockstep,
no video, separate processes). Modes: `shm` (Fast DDS's default transports, shared memory
first, FASTDDS_BUILTIN_TRANSPORTS=DEFAULT), `udp` (FASTDDS_BUILTIN_TRANSPORTS=UDPv4), `noviz`
(the build's config/graph/flight.yaml less its fpr_viz node). The variants fly in turn, one
flight at a time, `repeats` rounds, so that the machine's drift falls alike on all. Latency:
the nodes' stamp traces joined by this checkout's fpr_bringup.latency (a frame's publication
by fpr_sim to the SET_ATTITUDE_TARGET leaving the relay, pooled over the drones), per flight
median and p99, and per hop. Writes benchmarks/results/<name>.json (every flight) and prints
the tables; the .md is written by hand from it (what else ran is not known to this script).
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
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import claim_own_domain, machine  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
HOPS = ("mocap", "estimator", "controller", "relay", "total")
TRANSPORTS = {"shm": "DEFAULT", "udp": "UDPv4"}


def parse_variant(text: str) -> tuple[str, Path, set[str]]:
    name, _, rest = text.partition("=")
    build, _, modes = rest.partition(":")
    parts = set(modes.split("+")) if modes else set()
    bad = parts - {"shm", "udp", "noviz"}
    if not name or not build or bad:
        raise SystemExit(f"--variant {text!r}: NAME=BUILD[:shm|udp|noviz[+...]]")
    b = Path(build).resolve()
    if not (b / ".fpr_env.sh").is_file():
        raise SystemExit(f"--variant {text!r}: {b} has no .fpr_env.sh (run its tools/bootstrap)")
    return name, b, parts


def graph_without_viz(build: Path, tmp: Path) -> Path:
    g = yaml.safe_load((build / "config" / "graph" / "flight.yaml").read_text())
    g["nodes"] = [n for n in g["nodes"] if n["name"] != "fpr_viz"]
    p = tmp / f"flight_noviz_{abs(hash(str(build)))}.yaml"
    p.write_text(yaml.safe_dump(g, sort_keys=False))
    return p


def fly(build: Path, parts: set[str], trajectory: str, out: Path, port: int, tmp: Path) -> dict:
    args = [
        "python -m fpr_bringup.fly --controller cascade --profile paper",
        f"--trajectory {trajectory} --output {out} --mavlink-base-port {port} --timeout 600",
    ]
    fly_py = build / "fpr_bringup" / "fpr_bringup" / "fly.py"
    if "--no-video" in fly_py.read_text():  # a build from before the video has none to skip
        args.append("--no-video")
    if "noviz" in parts:
        args.append(f"--graph {graph_without_viz(build, tmp)}")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("FASTDDS", "FASTRTPS"))}
    for p in parts & set(TRANSPORTS):
        env["FASTDDS_BUILTIN_TRANSPORTS"] = TRANSPORTS[p]
    # the build's own environment: its venv and install/ (nothing of this checkout)
    for k in (
        "VIRTUAL_ENV",
        "PYTHONPATH",
        "AMENT_PREFIX_PATH",
        "COLCON_PREFIX_PATH",
        "ROS_LOG_DIR",
    ):
        env.pop(k, None)
    env["PATH"] = os.pathsep.join(
        d for d in env.get("PATH", "").split(os.pathsep) if not d.startswith(str(REPO))
    )
    cmd = f"cd {build} && . ./.fpr_env.sh && exec {' '.join(args)}"
    t0 = time.monotonic()
    res = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, env=env)
    wall = time.monotonic() - t0
    out.mkdir(parents=True, exist_ok=True)
    (out / "fly_stdout.txt").write_text(res.stdout + "\n--- stderr ---\n" + res.stderr)
    from fpr_bringup.latency import flight_latency

    try:
        lat = flight_latency(out)["pooled"]
    except FileNotFoundError as exc:
        lat = {"error": str(exc)}
    return {
        "exit_code": res.returncode,
        "finished": "trajectory finished" in res.stdout,
        "wall_s": round(wall, 1),
        "loadavg_1min_end": os.getloadavg()[0],
        "latency_to_relay_send": lat,
    }


def _median_of(flights: list[dict], hop: str, key: str = "median_ms") -> float | None:
    v = [f["latency_to_relay_send"].get(hop, {}).get(key) for f in flights]
    v = [x for x in v if x is not None]
    return float(np.median(v)) if v else None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variant", action="append", required=True)
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--trajectory", default="ci_segment")
    ap.add_argument("--out", default="/tmp/bench_latency_builds")
    ap.add_argument("--port", type=int, default=18600)
    ap.add_argument("--name", default="")
    args = ap.parse_args()
    variants = [parse_variant(v) for v in args.variant]
    claim_own_domain()  # every flight on a ROS domain no other run on this machine uses
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    flights: dict[str, list[dict]] = {name: [] for name, *_ in variants}
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    for i in range(args.repeats):
        for name, build, parts in variants:
            d = out / f"{name}{i + 1}"
            r = fly(build, parts, args.trajectory, d, args.port, out)
            r.update(repeat=i + 1, build=str(build), modes=sorted(parts), output=str(d))
            r["utc_end"] = time.strftime("%H:%M:%S", time.gmtime())
            flights[name].append(r)
            t = r["latency_to_relay_send"].get("total", {})
            print(
                f"{name} #{i + 1}: exit {r['exit_code']} median {t.get('median_ms')} "
                f"p99 {t.get('p99_ms')} ms, load {r['loadavg_1min_end']:.2f}",
                flush=True,
            )
    summary = {name: {hop: _median_of(fl, hop) for hop in HOPS} for name, fl in flights.items()}
    first = variants[0][0]
    for name in summary:
        a, b = summary[name]["total"], summary[first]["total"]
        summary[name]["ratio_to_" + first] = a / b if a and b else None
        meds = [f["latency_to_relay_send"].get("total", {}).get("median_ms") for f in flights[name]]
        meds = [m for m in meds if m is not None]
        summary[name]["flight_medians_range_ms"] = [min(meds), max(meds)] if meds else None
    doc = {
        "benchmark": "bench_latency_builds",
        "started_utc": started,
        "ended_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": machine(),
        "trajectory": args.trajectory,
        "variants": {n: {"build": str(b), "modes": sorted(p)} for n, b, p in variants},
        "summary_median_of_flight_medians_ms": summary,
        "flights": flights,
    }
    text = json.dumps(doc, indent=1)
    (out / "result.json").write_text(text)
    if args.name:
        (REPO / "benchmarks" / "results" / f"{args.name}.json").write_text(text + "\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
