"""Real-time scheduling of the graph's processes (graph field `rt_priority`). Pure Python, no rclpy.

A node on the MOCAP -> set-point path (simulator, fpr_mocap, fpr_estimator, fpr_controller, each
relay) runs under SCHED_FIFO at `rt_priority` (1-99; 0: the default time-sharing policy). Under
the default policy each publish wakes its readers, and on two cores a woken reader off the path
(the recorder, the director) preempts the publisher half-way through its work; a FIFO task is
preempted only by a higher-priority one, so the path runs first and back to back. Measured on
the flight graph (docs/operations.md, "Real-time priority").

Every thread the process creates after it inherits the policy: the DDS receive threads that hand
samples to the executor are on the path too (SCHED_RESET_ON_FORK is not used: Linux applies it
to new threads as well, which left them on the default policy). Setting SCHED_FIFO needs
CAP_SYS_NICE or an RLIMIT_RTPRIO of at least the priority (`ulimit -r`,
/etc/security/limits.conf `@realtime - rtprio 98`); without it the caller gets the reason and
the node runs with the default policy (a slower loop, nothing else changes).

Fast DDS's housekeeping threads (HOUSEKEEPING_THREADS: the asynchronous writer, the event timer
thread, the shared-memory watchdog) are put back on the default policy once they exist: after
a peer process was SIGKILLed (tests/test_faults.py, the killed controller) a relay's `dds.asyn`
thread spun at 100 % of a core for minutes (a Fast DDS fault; under the default policy that
costs a core, under SCHED_FIFO it starved the machine: real-time throttling leaves others 5 %).
The data path keeps FIFO: the Python threads (executor, publishing) and DDS's receive threads.

`fpr_rt_exec PRIORITY -- PROGRAM [ARGS...]` (the launch file's prefix) sets the policy on
itself, warns on stderr when it cannot, leaves a small watcher (default policy) that demotes the
housekeeping threads, and execs the program, which keeps the policy.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

#: SCHED_FIFO priorities Linux accepts (sched_get_priority_min/max)
PRIORITY_RANGE = (1, 99)


def validate_priority(value: object, where: str) -> int:
    """`value` as an rt_priority (0: off, 1-99: SCHED_FIFO); ValueError naming `where`."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{where}: rt_priority must be an integer 0-99, not {value!r}")
    if value != 0 and not PRIORITY_RANGE[0] <= value <= PRIORITY_RANGE[1]:
        raise ValueError(f"{where}: rt_priority {value} is outside 0 (off) or 1-99 (SCHED_FIFO)")
    return value


def set_realtime(pid: int, priority: int) -> str | None:
    """Put process `pid` (0: this one; its threads created later inherit it) under SCHED_FIFO at
    `priority`. Returns None when done (or when priority is 0), else why it could not be done."""
    if priority == 0:
        return None
    if not hasattr(os, "sched_setscheduler"):
        return "this platform has no sched_setscheduler (Linux only)"
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return (
            f"SCHED_FIFO priority {priority} not permitted (needs CAP_SYS_NICE or "
            "RLIMIT_RTPRIO >= priority: `ulimit -r`)"
        )
    except OSError as exc:
        return f"SCHED_FIFO priority {priority} failed: {exc}"
    return None


#: name prefixes (/proc/<pid>/task/<tid>/comm) of the Fast DDS threads kept off SCHED_FIFO
HOUSEKEEPING_THREADS = ("dds.asyn", "dds.ev.", "dds.shm.wdog")


#: a SCHED_FIFO thread that used more than this share of one core over HOG_WINDOW_S is demoted:
#: on the path a thread works for well under a millisecond a frame and then waits, a spinning
#: one (a fault) would take a core from everything on the default policy
HOG_SHARE = 0.85
HOG_WINDOW_S = 2.0
_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 0.01


def _thread_cpu_s(task: Path) -> float:
    """user + system CPU seconds of one thread (/proc/<pid>/task/<tid>/stat fields 14, 15)."""
    stat = (task / "stat").read_text()
    fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) ": field 3 onwards
    return (int(fields[11]) + int(fields[12])) * _TICK_S


@dataclass(frozen=True)
class Demotion:
    """One thread RtGuard put back on the default policy; `hog`: for spinning, not by name."""

    name: str
    tid: int
    why: str
    hog: bool

    def __str__(self) -> str:
        return f"thread {self.name} ({self.tid}): {self.why}"


class RtGuard:
    """Keeps a SCHED_FIFO process from starving the machine; call check() every fraction of a
    second. It puts back on the default policy (1) the Fast DDS housekeeping threads
    (HOUSEKEEPING_THREADS) and (2) any FIFO thread that used more than `hog_share` of a core
    over the last `window_s` (a spinning thread under FIFO leaves the rest of the machine 5 %)."""

    def __init__(self, hog_share: float = HOG_SHARE, window_s: float = HOG_WINDOW_S) -> None:
        self.hog_share = hog_share
        self.window_s = window_s
        self._since: dict[tuple[int, int], tuple[float, float]] = {}  # (pid, tid) -> (t, cpu)

    def check(self, pid: int, now: float | None = None) -> list[Demotion]:
        """Demote what needs it among `pid`'s threads; returns what it demoted (empty when
        nothing, or `pid` is gone)."""
        now = time.monotonic() if now is None else now
        done = []
        try:
            tasks = list(Path(f"/proc/{pid}/task").iterdir())
        except OSError:
            return done
        for task in tasks:
            try:
                tid = int(task.name)
                if os.sched_getscheduler(tid) != os.SCHED_FIFO:
                    self._since.pop((pid, tid), None)
                    continue
                name = (task / "comm").read_text().strip()
                hog = not name.startswith(HOUSEKEEPING_THREADS)
                why = (
                    self._hog(pid, tid, now, _thread_cpu_s(task))
                    if hog
                    else "Fast DDS housekeeping"
                )
                if why is None:
                    continue
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                self._since.pop((pid, tid), None)
                done.append(Demotion(name, tid, why, hog))
            except (OSError, ValueError):
                continue  # the thread ended meanwhile
        return done

    def _hog(self, pid: int, tid: int, now: float, cpu_s: float) -> str | None:
        t0, cpu0 = self._since.setdefault((pid, tid), (now, cpu_s))
        if now - t0 < self.window_s:
            return None
        self._since[(pid, tid)] = (now, cpu_s)
        share = (cpu_s - cpu0) / (now - t0)
        if share <= self.hog_share:
            return None
        return f"used {share:.0%} of a core over {now - t0:.1f} s under SCHED_FIFO"


def watch(pid: int, period_s: float = 0.5, until=None, report=None) -> None:
    """RtGuard.check(`pid`) every `period_s` while it lives (threads may come later: DDS creates
    some on demand), or until `until()` is true; each spinning thread demoted goes to `report`
    as a line (the housekeeping threads, demoted by design, do not)."""
    guard = RtGuard()
    while Path(f"/proc/{pid}").exists() and not (until and until()):
        for d in guard.check(pid):
            if report and d.hog:
                report(str(d))
        time.sleep(period_s)


def policy_of(pid: int) -> tuple[int, int]:
    """(SCHED_* policy, priority) of process (or thread) `pid`."""
    return os.sched_getscheduler(pid), os.sched_getparam(pid).sched_priority


def rt_exec_main(argv: list[str] | None = None) -> None:
    """`fpr_rt_exec PRIORITY -- PROGRAM [ARGS...]`: set SCHED_FIFO on itself, then exec."""
    args = list(sys.argv[1:] if argv is None else argv)
    usage = "usage: fpr_rt_exec PRIORITY -- PROGRAM [ARGS...]"
    if args[:1] in (["-h"], ["--help"]):
        print(f"{usage}\n\nRuns PROGRAM under SCHED_FIFO at PRIORITY (1-99; needs CAP_SYS_NICE or")
        print("`ulimit -r`), or on the default policy with a warning when that is refused.")
        return
    if len(args) < 3 or args[1] != "--":
        print(usage, file=sys.stderr)
        raise SystemExit(2)
    try:
        priority = validate_priority(int(args[0]), "fpr_rt_exec")
    except ValueError as exc:
        print(f"fpr_rt_exec: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc
    why = set_realtime(0, priority)
    if why:
        print(f"fpr_rt_exec: {why}; running {args[2]} with the default policy", file=sys.stderr)
    elif os.fork() == 0:
        # the watcher: back on the default policy, off the program's stdio (a reader waiting
        # for its end of file would wait for us too; a demotion is written through the
        # program's stderr, opened for that line only), ending when the program has ended (we
        # are then reparented; a zombie program still has its /proc entry)
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            null = os.open(os.devnull, os.O_RDWR)
            for fd in (0, 1, 2):
                os.dup2(null, fd)
            parent = os.getppid()

            def report(line: str) -> None:
                with open(f"/proc/{parent}/fd/2", "w") as err:
                    err.write(f"fpr_rt_exec: {line}; now on the default policy\n")

            watch(parent, until=lambda: os.getppid() != parent, report=report)
        finally:
            os._exit(0)
    os.execvp(args[2], args[2:])
