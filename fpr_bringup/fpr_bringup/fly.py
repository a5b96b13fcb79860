"""`fpr_fly`: fly a graph description end to end — start every node as its own process, let the
flight director fly, record a bag, stop everything in order, write the report.

    fpr_fly [--graph flight] [--robot 3dsr] [--profile paper|ideal] [--trajectory table2]
            [--controller cascade|baseline] [--output out/flight] [--timeout 1200]
            [--no-report] [--no-video]

The report includes the flight's video, report/flight.mp4, unless --no-video.

Exit code 0 only when the director finished the flight and every node exited cleanly.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from fpr_bringup.graph import load_graph
from fpr_bringup.runner import GraphRun, executable_path, stream_lines, tail

DIRECTOR = "fpr_director"
RECORDER = "fpr_record"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="fpr_fly", description=__doc__.split("\n\n")[0])
    ap.add_argument("--graph", default="flight", help="config/graph/<name>.yaml or a path")
    ap.add_argument("--robot", help="robot description (graph variable)")
    ap.add_argument("--profile", help="simulator realism profile: ideal | paper")
    ap.add_argument("--trajectory", help="config/trajectories/<name>.yaml")
    ap.add_argument("--controller", help="cascade | baseline")
    ap.add_argument("--output", help="directory for the bag, logs and report")
    ap.add_argument("--mavlink-base-port", type=int, dest="mavlink_base_port")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--set", action="append", default=[], metavar="VAR=VALUE", help="graph var")
    ap.add_argument("--timeout", type=float, default=1800.0, help="wall-clock limit [s]")
    ap.add_argument("--no-report", action="store_true")
    ap.add_argument(
        "--no-video", action="store_true", help="no report/flight.mp4 (the report's video)"
    )
    return ap.parse_args(argv)


def overrides_from(args: argparse.Namespace) -> dict:
    import yaml

    out = {}
    for key in ("robot", "profile", "trajectory", "controller", "output", "mavlink_base_port"):
        if getattr(args, key) is not None:
            out[key] = getattr(args, key)
    if args.seed is not None:
        out["seed"] = args.seed
    for item in args.set:
        k, _, v = item.partition("=")
        out[k] = yaml.safe_load(v)
    return out


def report_command(out: Path, robot: str, video: bool) -> list[str]:
    """fpr_report on the flight in `out`: figures and Table 3 in out/report, and with `video`
    its video, out/report/flight.mp4."""
    exe = executable_path("fpr_bringup", "fpr_report")
    cmd = [str(exe), str(out / "bag"), "--out", str(out / "report"), "--robot", robot]
    return cmd + (["--video"] if video else [])


def _terminate(signum, frame) -> None:
    # SIGTERM must stop the graph too (the finally below), not orphan its processes
    raise KeyboardInterrupt


def fly(args: argparse.Namespace) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    overrides = overrides_from(args)
    graph = load_graph(args.graph, overrides)
    out = Path(str(graph.variables.get("output", "out/flight")))
    earlier = [d for d in ("bag", "report") if (out / d).exists()]
    if earlier:
        # the recorder never overwrites a bag; flying anyway would end with the report of the
        # earlier flight presented as this one's
        print(
            f"[fpr_fly] output {out}/ already holds a flight ({', '.join(earlier)}); choose a new "
            "--output or remove it",
            file=sys.stderr,
        )
        return 2
    out.mkdir(parents=True, exist_ok=True)
    (out / "graph.json").write_text(
        json.dumps(
            {
                "name": graph.name,
                "variables": graph.variables,
                "nodes": [n.name for n in graph.nodes],
                "processes": {p.name: [n.name for n in p.nodes] for p in graph.processes()},
            },
            indent=2,
        )
    )
    procs = graph.processes()
    print(
        f"[fpr_fly] graph {graph.name!r}: {len(graph.nodes)} nodes in {len(procs)} processes; "
        f"output in {out}/"
    )
    for p in procs:
        if p.composed:
            print(f"[fpr_fly]   process {p.name}: {', '.join(n.name for n in p.nodes)}")
    for key, value in sorted(graph.variables.items()):
        print(f"[fpr_fly]   {key} = {value}")
    t0 = time.monotonic()
    run = GraphRun(graph, out / "logs", stream={DIRECTOR})
    code = 1
    try:
        # everything but the director first, so its services exist when it starts asking
        run.start([n.name for n in graph.nodes if n.name != DIRECTOR])
        for name, why in run.rt_refused.items():
            print(f"[fpr_fly] {name}: {why}; it runs with the default scheduling policy")
        time.sleep(1.0)
        run.start([DIRECTOR])
        director = run.proc(DIRECTOR)
        while True:
            stream_lines(director)
            exited = run.poll()
            crashed = [p for p in exited if p.node.name != DIRECTOR]
            if crashed:
                for p in crashed:
                    print(f"[fpr_fly] {p.node.name} exited early with code {p.returncode}:")
                    print(tail(p.log_path))
                break
            if director in exited:
                stream_lines(director)
                code = director.returncode or 0
                break
            if time.monotonic() - t0 > args.timeout:
                print(f"[fpr_fly] wall-clock limit {args.timeout:.0f} s reached, stopping")
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        print("[fpr_fly] interrupted: stopping the graph")
    finally:
        # the recorder goes last so the bag holds the whole shutdown
        order = [n.name for n in graph.nodes if n.name not in (RECORDER,)]
        order = [DIRECTOR, *reversed([n for n in order if n != DIRECTOR])]
        codes = run.stop(order + [RECORDER])
    wall = time.monotonic() - t0
    bad = {n: c for n, c in codes.items() if c != 0}
    print(f"[fpr_fly] stopped {len(codes)} processes in order; wall time {wall:.1f} s")
    for name, lines in run.rt_demoted.items():
        for line in lines:
            print(f"[fpr_fly] {name}: {line}; put back on the default policy")
    if bad:
        print(f"[fpr_fly] not clean: {bad} (logs in {out / 'logs'})")
        code = code or 1
    summary = {
        "codes": codes,
        "wall_s": wall,
        "rt_refused": run.rt_refused,
        "rt_demoted": run.rt_demoted,
    }
    (out / "exit_codes.json").write_text(json.dumps(summary, indent=2))
    if not args.no_report and (out / "bag").exists():
        robot = str(graph.variables.get("robot", "3dsr"))
        rep = subprocess.run(report_command(out, robot, not args.no_video), env=dict(os.environ))
        if rep.returncode != 0:
            print("[fpr_fly] report failed")
            code = code or 1
    return code


def main(argv: list[str] | None = None) -> None:
    sys.exit(fly(parse_args(argv)))


if __name__ == "__main__":
    main()
