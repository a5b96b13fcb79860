"""`fpr_fly`: fly a graph description end to end — start every node as its own process, let the
flight director fly, record a bag, stop everything in order, write the report.

    fpr_fly [--graph flight] [--robot 3dsr] [--profile paper|ideal] [--trajectory table2]
            [--controller cascade|baseline] [--output out/flight] [--timeout 1200]
            [--host central|drone<k>] [--no-video]

The report includes the flight's video, report/flight.mp4, unless --no-video.

Exit code 0 only when the director finished the flight and every node exited cleanly.

--host runs only the nodes whose graph `host` field is that computer's (config/graph/real.yaml:
`--host central` on the central computer, `--host drone<k>` on drone k's onboard computer). A host
without the director (a drone's) runs its nodes until SIGINT/SIGTERM, exit code 0 when they
stopped cleanly, or until one exits by itself (exit code 1).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from fpr_bringup.graph import GraphError, load_graph
from fpr_bringup.runner import GraphRun, RunnerError, executable_path, stream_lines, tail
from fpr_model.description import DescriptionError

DIRECTOR = "fpr_director"
RECORDER = "fpr_record"
CONTROLLER_PACKAGE = "fpr_controller"
#: what a relay logs when its autopilot's heartbeat says armed / disarmed (relay_core._event)
ARMED_EVENT, DISARMED_EVENT = "PX4 armed", "PX4 disarmed"
#: a dead director's drones: the longest wait for every autopilot's failsafe landing and its
#: disarm before the graph (the simulator too) is stopped anyway [s, wall]
FAILSAFE_LANDING_TIMEOUT_S = 180.0


def variables_help(graph_name: str = "flight") -> str:
    """The graph's variables with their defaults and descriptions, for --help."""
    try:
        graph = load_graph(graph_name)
    except Exception as exc:  # --help must answer even when the graph does not load
        return f"graph variables: cannot load the graph {graph_name!r}: {exc}"
    lines = [f"graph variables of {graph_name!r} (--set NAME=VALUE), with their defaults:"]
    for name, default in graph.defaults.items():
        lines.append(f"  {name} = {default!r}")
        if graph.descriptions.get(name):
            lines += textwrap.wrap(
                graph.descriptions[name],
                width=88,
                initial_indent="      ",
                subsequent_indent="      ",
            )
    return "\n".join(lines)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="fpr_fly",
        description=__doc__.split("\n\n")[0],
        epilog=variables_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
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
    ap.add_argument("--host", help="run only this computer's nodes (the graph's host field)")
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
        out[k] = yaml.safe_load(v) if v else ""  # NAME= : the empty string, not None
    return out


def report_command(out: Path, robot: str, video: bool, autopilot: str = "") -> list[str]:
    """fpr_report on the flight in `out`: figures and Table 3 in out/report, and with `video`
    its video, out/report/flight.mp4; `autopilot` (the graph's variable) named in it."""
    exe = executable_path("fpr_bringup", "fpr_report")
    cmd = [str(exe), str(out / "bag"), "--out", str(out / "report"), "--robot", robot]
    cmd += ["--autopilot", autopilot] if autopilot else []
    return cmd + (["--video"] if video else [])


def armed_relays(run: GraphRun, graph) -> list[str]:
    """Relays whose drone is armed by their own logs: the last of ARMED_EVENT / DISARMED_EVENT
    in the relay's lines of its process log (a container's log holds several nodes)."""
    armed = []
    for node in graph.nodes:
        if node.drone_index is None:
            continue
        try:
            text = run.proc(node.name).log_path.read_text(errors="replace")
        except (KeyError, OSError):
            continue
        last = None
        for line in text.splitlines():
            if f"[{node.name}]" in line:
                if DISARMED_EVENT in line:
                    last = False
                elif ARMED_EVENT in line:
                    last = True
        if last:
            armed.append(node.name)
    return armed


def land_without_director(run: GraphRun, graph, timeout_s: float) -> bool:
    """The director is gone with drones armed: stop the controller, so that each relay's command
    watchdog stops its set-points and its autopilot's offboard-loss failsafe (COM_OF_LOSS_T,
    then COM_OBL_RC_ACT = Land) lands the drone and disarms it; keep everything else (the
    simulator, the relays, the recorder) running until every relay reports its drone disarmed
    or timeout_s passed. True if every drone disarmed in time."""
    armed = armed_relays(run, graph)
    if not armed:
        return True
    print(
        f"[fpr_fly] ERROR: the director is gone with {', '.join(armed)} armed: stopping the "
        "controller; each relay stops its set-points and the autopilot's offboard-loss "
        f"failsafe lands the drone; the graph stops once every drone is disarmed (at most "
        f"{timeout_s:.0f} s)",
        flush=True,
    )
    for p in run.procs:
        if p.returncode is None and any(
            n.package == CONTROLLER_PACKAGE for n in graph.nodes if p.runs(n.name)
        ):
            run.stop_node(p)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        now_armed = armed_relays(run, graph)
        for name in sorted(set(armed) - set(now_armed)):
            print(f"[fpr_fly] {name}: disarmed by its autopilot (failsafe landing)", flush=True)
        armed = now_armed
        if not armed:
            return True
        time.sleep(0.25)
    print(f"[fpr_fly] ERROR: still armed after {timeout_s:.0f} s: {', '.join(armed)}")
    return False


def _terminate(signum, frame) -> None:
    # SIGTERM must stop the graph too (the finally below), not orphan its processes
    raise KeyboardInterrupt


def prepare_output(out: Path) -> str | None:
    """Make the flight's output directory; the reason it cannot be used, or None. A directory
    that holds a flight (bag/ or report/) is refused: the recorder never overwrites a bag, and
    flying anyway would end with the earlier flight's report presented as this one's."""
    earlier = [d for d in ("bag", "report") if (out / d).exists()]
    if earlier:
        return (
            f"output {out}/ already holds a flight ({', '.join(earlier)}); choose a new "
            "output or remove it"
        )
    out.mkdir(parents=True, exist_ok=True)
    return None


def fly(args: argparse.Namespace) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    overrides = overrides_from(args)
    try:
        graph = load_graph(args.graph, overrides)
    except (DescriptionError, OSError) as exc:  # names the file (and field): one line
        print(f"[fpr_fly] {exc}", file=sys.stderr)
        return 2
    except GraphError as exc:  # refused before anything starts, naming file, key and closest
        print(f"[fpr_fly] {exc}", file=sys.stderr)
        return 2
    if args.host:
        graph = graph.on_host(args.host)
        if DIRECTOR not in {n.name for n in graph.nodes}:
            return serve(graph, args)
    out = Path(str(graph.variables.get("output", "out/flight")))
    refused = prepare_output(out)
    if refused:
        print(f"[fpr_fly] {refused}", file=sys.stderr)
        return 2
    _describe(graph, out)
    return _fly_graph(graph, out, args, time.monotonic())


def _describe(graph, out: Path) -> None:
    """Write out/graph.json (name, variables, nodes, processes) and print the graph's layout."""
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


def _fly_graph(graph, out: Path, args: argparse.Namespace, t0: float) -> int:
    """Start the graph (the director last), follow the director to its exit, stop it all."""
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
        lost: list[str] = []
        abort, told, spoke = False, -float("inf"), False  # told: last SIGUSR1 [s, monotonic]
        heard = False  # it said FLIGHT ABORTED: landing, it takes no new abort
        while True:
            said = stream_lines(director)
            spoke = spoke or bool(said)
            if any("FLIGHT ABORTED" in line for line in said):
                # heard: no more signals, not for a later death either (one at its exit killed
                # it: exit -10 after a clean landing)
                abort, heard = False, True
            # SIGUSR1 only once it spoke (its handler is set by then: SIGUSR1's default would kill
            # it), and again every 2 s until it aborts
            exited = run.poll()
            if abort and spoke and time.monotonic() - told > 2.0:
                if director.popen.poll() is None:
                    director.popen.send_signal(signal.SIGUSR1)
                    told = time.monotonic()
            # never tear the graph down under flying drones: the director lands first (a crash
            # is an abort to it), the runner waits for it and reads its output to the end
            if _note_lost(exited, director, lost) and not heard:
                abort = True
            if director in exited:
                stream_lines(director)
                if director.returncode != 0:
                    print(f"[fpr_fly] ERROR: the director exited with code {director.returncode}")
                # a signal's negative code would leave fpr_fly as 256 - n
                code = director.returncode if director.returncode > 0 else 0
                code = code or (1 if lost or director.returncode else 0)
                # never tear the simulator down under armed drones: with the director gone,
                # their own failsafes land them first
                if not land_without_director(run, graph, FAILSAFE_LANDING_TIMEOUT_S):
                    code = code or 1
                break
            if time.monotonic() - t0 > args.timeout:
                print(f"[fpr_fly] wall-clock limit {args.timeout:.0f} s reached, stopping")
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        print("[fpr_fly] interrupted: stopping the graph")
    except RunnerError as exc:  # e.g. a signing key file others can read: before any start
        print(f"[fpr_fly] {exc}", file=sys.stderr)
        code = 2
    finally:
        # the recorder goes last so the bag holds the whole shutdown
        order = [n.name for n in graph.nodes if n.name not in (RECORDER,)]
        order = [DIRECTOR, *reversed([n for n in order if n != DIRECTOR])]
        codes = run.stop(order + [RECORDER])
    return _summarise(run, codes, graph, out, args, t0, code)


def _note_lost(exited, director, lost: list[str]) -> bool:
    """Report the processes (not the director) newly exited early, appending them to `lost`;
    True when the director, still running, is to land the robot (abort)."""
    abort = False
    for p in exited:
        if p is director or p.node.name in lost:
            continue
        lost.append(p.node.name)
        print(f"[fpr_fly] ERROR: {p.node.name} exited early with code {p.returncode}:")
        print(tail(p.log_path))
        if p.members == (RECORDER,):
            print(
                "[fpr_fly] ERROR: the recorder is gone: the bag ends here (fpr_report "
                "says where); the flight goes on and lands normally"
            )
        elif director.popen.poll() is None:
            print("[fpr_fly] the director lands the robot (abort) before the graph stops")
            abort = True
    return abort


def _summarise(run, codes: dict, graph, out: Path, args: argparse.Namespace, t0, code) -> int:
    """Print the stop's outcome, write out/exit_codes.json, run the report; the exit code."""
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
        autopilot = str(graph.variables.get("autopilot", ""))
        rep = subprocess.run(
            report_command(out, robot, not args.no_video, autopilot), env=dict(os.environ)
        )
        if rep.returncode != 0:
            print("[fpr_fly] report failed")
            code = code or 1
    return code


def serve(graph, args: argparse.Namespace) -> int:
    """A host without the director (a drone's onboard computer): start its nodes, keep them
    running until SIGINT/SIGTERM (0 when they then stop cleanly) or until one exits (1)."""
    out = Path(str(graph.variables.get("output", "out/flight"))) / args.host
    names = [n.name for n in graph.nodes]
    print(f"[fpr_fly] graph {graph.name!r} on host {args.host}: {', '.join(names)}")
    run = GraphRun(graph, out / "logs", stream=set(names))
    code = 0
    try:
        run.start(names)
        while True:
            for p in run.procs:
                stream_lines(p)
            exited = run.poll()
            if exited:
                for p in exited:
                    print(f"[fpr_fly] {p.node.name} exited by itself with code {p.returncode}")
                code = 1
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        print(f"[fpr_fly] stopping host {args.host}")
    finally:
        codes = run.stop()
    bad = {n: c for n, c in codes.items() if c != 0}
    if bad:
        print(f"[fpr_fly] not clean: {bad} (logs in {out / 'logs'})")
    return 1 if bad else code


def main(argv: list[str] | None = None) -> None:
    sys.exit(fly(parse_args(argv)))


if __name__ == "__main__":
    main()
