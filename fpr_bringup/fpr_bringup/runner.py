"""Our runner for a node graph (what `ros2 launch` does, for machines without launch_ros): one
process per node of a graph description, started as `ros2 run` would start it
(<prefix>/lib/<package>/<executable> --ros-args ...), or one fpr_container for the nodes that
share a `process` (fpr_bringup.graph), logs to files, clean shutdown in reverse order. Pure
Python, no rclpy; the flight itself is sequenced by the flight director node.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from fpr_bringup.graph import Graph, NodeSpec, ProcessSpec
from fpr_bringup.keys import SigningKeyError, prepare_signing_keys
from fpr_bringup.scheduling import RtGuard, set_realtime


class RunnerError(RuntimeError):
    pass


#: prctl(2) option: the signal a process gets when the thread that started it ends
_PR_SET_PDEATHSIG = 1


def _die_with_runner(parent_pid: int):
    """A preexec_fn: the started process gets SIGTERM when the runner dies, even by SIGKILL
    (PR_SET_PDEATHSIG; each process is in its own session, so nothing else would stop it:
    orphaned viewers were found running for an hour). libc's prctl is resolved here, before
    the fork: the child only calls it."""
    import ctypes

    prctl = ctypes.CDLL(None, use_errno=True).prctl

    def arm() -> None:
        prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent_pid:  # the runner died before the prctl: no one will say so
            os.kill(os.getpid(), signal.SIGTERM)

    return arm


def executable_path(package: str, executable: str) -> Path:
    """Where `ros2 run <package> <executable>` finds the program (ament index + lib/<pkg>)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError as exc:
        raise RunnerError(f"package {package!r} is not in the ament index (built?)") from exc
    path = prefix / "lib" / package / executable
    if not os.access(path, os.X_OK):
        raise RunnerError(f"no executable {path} (ros2 run {package} {executable} would fail)")
    return path


def command_line(node: NodeSpec | ProcessSpec) -> list[str]:
    """The argv that starts a node alone, or a process of the graph (a container's too)."""
    if isinstance(node, ProcessSpec):
        return [str(executable_path(node.package, node.executable)), *node.arguments()]
    return [str(executable_path(node.package, node.executable)), *node.ros_args()]


#: the graph's DDS transport, unless the environment chooses one: UDPv4 only. With Fast DDS's
#: shared memory, a process SIGKILLed in flight (a crash) left its ports to the writers, and
#: every publish to it blocked for the port's health check (healthy_check_timeout_ms, 1 s;
#: twice): each relay's DroneStatus stopped 2.5 s at once after fpr_viz's SIGKILL, and the
#: director aborted on "no status" (tests/test_crashes.py)
DDS_TRANSPORT_ENV = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
#: a Fast DDS XML profile file in the environment chooses the transports itself
#: (FASTRTPS_DEFAULT_PROFILES_FILE: Fast DDS 2.x; FASTDDS_DEFAULT_PROFILES_FILE: 3.x)
DDS_PROFILE_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def graph_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of the graph's processes: `base` (default os.environ) with
    DDS_TRANSPORT_ENV for what it does not set itself, unless it names a Fast DDS XML profile
    (DDS_PROFILE_ENV)."""
    env = dict(os.environ if base is None else base)
    if any(env.get(k) for k in DDS_PROFILE_ENV):
        return env
    for key, value in DDS_TRANSPORT_ENV.items():
        env.setdefault(key, value)
    return env


@dataclass
class Proc:
    """One started process. `node` is its node, or for a container a NodeSpec named after the
    process (package/executable the container's); `members` names every node it runs."""

    node: NodeSpec
    popen: subprocess.Popen
    log_path: Path
    started_s: float
    returncode: int | None = None
    members: tuple[str, ...] = ()

    def runs(self, name: str) -> bool:
        """Whether this is the process of the node (or the container) `name`."""
        return name == self.node.name or name in self.members


@dataclass
class GraphRun:
    """Processes of one graph run. Use as a context manager: stop() runs on exit."""

    graph: Graph
    log_dir: Path
    env: dict[str, str] = field(default_factory=graph_env)
    stream: set[str] = field(default_factory=set)  # node names whose output goes to stdout too
    host_prefix: dict[str, list[str]] = field(default_factory=dict)  # host -> argv prefix
    procs: list[Proc] = field(default_factory=list)
    #: nodes whose rt_priority could not be applied, with the reason (they run on the default
    #: policy); the caller reports them
    rt_refused: dict[str, str] = field(default_factory=dict)
    #: node -> threads put back on the default policy for spinning, one line each
    rt_demoted: dict[str, list[str]] = field(default_factory=dict)
    #: SIGINT grace of a streamed process (the director lands the drones before it exits) [s]
    streamed_grace_s: float = 180.0
    _rt_watch: threading.Thread | None = field(default=None, repr=False)
    _rt_stop: threading.Event = field(default_factory=threading.Event, repr=False)

    def start(self, names: list[str] | None = None) -> None:
        """Start the processes that run any of the nodes `names` (all: None), once each."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        try:  # a fresh MAVLink signing key per drone and flight (fpr_bringup.keys)
            prepare_signing_keys(self.graph)
        except SigningKeyError as exc:
            raise RunnerError(str(exc)) from exc
        started = {n for p in self.procs for n in p.members}
        for proc in self.graph.processes():
            members = [n.name for n in proc.nodes]
            if names is not None and not any(n in names for n in members):
                continue
            if any(n in started for n in members):
                continue
            self.start_process(proc)

    def start_process(self, proc: ProcessSpec) -> Proc:
        if not proc.composed:
            return self.start_node(proc.nodes[0])
        label = NodeSpec(
            name=proc.name,
            package=proc.package,
            executable=proc.executable,
            host=proc.host,
            rt_priority=proc.rt_priority,
        )
        return self._start(label, command_line(proc), tuple(n.name for n in proc.nodes))

    def start_node(self, node: NodeSpec) -> Proc:
        return self._start(node, command_line(node), (node.name,))

    def _start(self, node: NodeSpec, cmd: list[str], members: tuple[str, ...]) -> Proc:
        argv = self.host_prefix.get(node.host, []) + cmd
        log_path = self.log_dir / f"{node.name}.log"
        log = open(log_path, "w")  # noqa: SIM115 - owned by the process record
        log.write(" ".join(argv) + "\n")
        log.flush()
        out = subprocess.PIPE if node.name in self.stream else log
        p = subprocess.Popen(
            argv,
            env=self.env,
            stdout=out,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,  # our signals only, not the terminal's
            preexec_fn=_die_with_runner(os.getpid()),
        )
        # right after the exec, before the interpreter has started any thread: the threads
        # rclpy and DDS create later inherit the policy, and so does a program a host prefix
        # execs (`ip netns exec`) or forks
        why = set_realtime(p.pid, node.rt_priority)
        if why:
            self.rt_refused[node.name] = why
        elif node.rt_priority and self._rt_watch is None:
            self._rt_watch = threading.Thread(target=self._watch_rt, daemon=True)
            self._rt_watch.start()
        proc = Proc(node, p, log_path, time.monotonic(), members=members)
        proc._log = log  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    def _watch_rt(self, period_s: float = 0.5) -> None:
        """Keep our SCHED_FIFO processes from starving the machine (fpr_bringup.scheduling.RtGuard:
        Fast DDS's housekeeping threads, and any thread that spins, go back to the default
        policy); each spinning thread demoted is kept in rt_demoted."""
        guard = RtGuard()
        while not self._rt_stop.wait(period_s):
            for p in list(self.procs):
                if p.node.rt_priority and p.node.name not in self.rt_refused:
                    if p.popen.poll() is None:
                        for d in guard.check(p.popen.pid):
                            if d.hog:  # the housekeeping threads are demoted by design
                                self.rt_demoted.setdefault(p.node.name, []).append(str(d))

    def proc(self, name: str) -> Proc:
        """The process of the node (or container) `name`."""
        for p in self.procs:
            if p.runs(name):
                return p
        raise KeyError(name)

    def poll(self) -> list[Proc]:
        """Processes that have exited (returncode set)."""
        done = []
        for p in self.procs:
            if p.returncode is None:
                p.returncode = p.popen.poll()
            if p.returncode is not None:
                done.append(p)
        return done

    def stop_node(self, p: Proc, grace_s: float = 10.0) -> int:
        """SIGINT (rclpy shuts down cleanly), then SIGTERM, then SIGKILL."""
        if p.popen.poll() is None:
            for sig, wait in (
                (signal.SIGINT, grace_s),
                (signal.SIGTERM, 3.0),
                (signal.SIGKILL, 3.0),
            ):
                try:
                    os.killpg(p.popen.pid, sig)
                except ProcessLookupError:
                    break
                if self._wait_reading(p, wait):
                    break
        p.returncode = p.popen.wait()
        stream_lines(p)  # a streamed process's output to its end (the director's landing)
        log = getattr(p, "_log", None)
        if log is not None:
            log.close()
        return p.returncode

    @staticmethod
    def _wait_reading(p: Proc, timeout_s: float) -> bool:
        """Wait for p's exit, reading its output meanwhile if it is streamed. True if it exited."""
        if p.popen.stdout is None:
            try:
                p.popen.wait(timeout=timeout_s)
                return True
            except subprocess.TimeoutExpired:
                return False
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            stream_lines(p)
            if p.popen.poll() is not None:
                return True
            time.sleep(0.05)
        return p.popen.poll() is not None

    def stop(self, order: list[str] | None = None) -> dict[str, int]:
        """Stop every process, in `order` first (node names: a container stops at the place of
        the last of its nodes named, so that it runs as long as any of them should), then the
        rest in reverse start order. Exit codes by process name."""
        # a second Ctrl-C or a SIGTERM meanwhile must not cut the stop short: the processes
        # not stopped yet were left running, orphaned (the director landing, then the rest)
        held = _hold_signals()
        try:
            return self._stop(order)
        finally:
            held.release()

    def _stop(self, order: list[str] | None) -> dict[str, int]:
        codes: dict[str, int] = {}
        last: dict[int, int] = {}  # index in procs -> last place in `order`
        for place, n in enumerate(order or []):
            for i, q in enumerate(self.procs):
                if q.runs(n):
                    last[i] = place
        ordered = [self.procs[i] for i in sorted(last, key=last.__getitem__)]
        rest = [p for p in reversed(self.procs) if p not in ordered]
        for p in ordered + rest:
            # a streamed process (the director) lands the drones on SIGINT first: time for it
            streamed = p.popen is not None and p.popen.stdout is not None
            grace = self.streamed_grace_s if streamed else 10.0
            codes[p.node.name] = self.stop_node(p, grace)
        self._rt_stop.set()
        self._rt_watch, self._rt_stop = None, threading.Event()
        return codes

    def __enter__(self) -> GraphRun:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


@dataclass
class _HeldSignals:
    """SIGINT and SIGTERM noted instead of acted on, until release()."""

    previous: dict = field(default_factory=dict)

    def release(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def _hold_signals() -> _HeldSignals:
    held = _HeldSignals()
    if threading.current_thread() is not threading.main_thread():
        return held  # only the main thread gets (and may set) signal handlers

    def note(signum, frame) -> None:
        name = signal.Signals(signum).name
        print(f"[fpr_fly] {name}: already stopping the graph; each process gets its grace")

    for sig in (signal.SIGINT, signal.SIGTERM):
        held.previous[sig] = signal.signal(sig, note)
    return held


def clean_exit(code: int) -> bool:
    """rclpy nodes stopped by SIGINT exit 0 (or -2/130 if they did not catch it cleanly)."""
    return code == 0


def tail(path: Path, n: int = 30) -> str:
    try:
        return "".join(path.read_text(errors="replace").splitlines(keepends=True)[-n:])
    except OSError:
        return ""


def stream_lines(p: Proc, prefix: str = "") -> list[str]:
    """Non-blocking read of whatever a streamed process printed (copied into its log too), as
    whole lines (the rest at its exit). From the pipe's descriptor itself: a select() before a
    buffered readline() left lines read ahead in the buffer unseen until the process printed
    again (fpr_fly acted on the director's words seconds late)."""
    import select

    lines: list[str] = []
    if p.popen.stdout is None:
        return lines
    fd = p.popen.stdout.fileno()
    pending = getattr(p, "_pending", b"")
    eof = False
    while True:
        r, _, _ = select.select([fd], [], [], 0)
        if not r:
            break
        chunk = os.read(fd, 65536)
        if not chunk:
            eof = True
            break
        pending += chunk
    *whole, pending = pending.split(b"\n")
    if eof and pending:
        whole, pending = [*whole, pending], b""
    p._pending = pending  # type: ignore[attr-defined]
    log = getattr(p, "_log", None)
    for raw in whole:
        line = raw.decode(errors="replace") + "\n"
        lines.append(line)
        if log is not None:
            log.write(line)
        try:
            sys.stdout.write(prefix + line)
        except (BrokenPipeError, ValueError):
            pass  # our reader is gone (the log has it): the graph must still be stopped
    try:
        sys.stdout.flush()
    except (BrokenPipeError, ValueError):
        pass
    return lines
