"""The runner never leaves a process of its graph behind: not when it is SIGKILLed itself, not
when a signal comes while it is stopping the graph (issue 26: orphaned fpr_viz processes ran on
for an hour after crash flights)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

from fpr_bringup.graph import NodeSpec
from fpr_bringup.runner import GraphRun

#: a process that takes `delay` s to leave after SIGINT (as a node finishing its callback)
SLOW_STOP = (
    "import signal, sys, time; d = float(sys.argv[1]); "
    "signal.signal(signal.SIGINT, lambda *a: (time.sleep(d), sys.exit(0))); time.sleep(300)"
)


class Interrupted(Exception):
    pass


def _raise(signum, frame):
    raise Interrupted(signal.Signals(signum).name)


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (a reparented zombie may wait for its reaper)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _start(run: GraphRun, name: str, delay_s: float):
    node = NodeSpec(name=name, package="none", executable="none")
    return run._start(node, [sys.executable, "-c", SLOW_STOP, str(delay_s)], (name,))


def test_a_signal_while_stopping_does_not_cut_the_stop_short(tmp_path, capsys):
    run = GraphRun(graph=None, log_dir=tmp_path)
    procs = [_start(run, f"p{i}", 0.5) for i in range(3)]
    time.sleep(0.5)  # their handlers set
    # Ctrl-C and a SIGTERM to the runner during the first process's stop
    me = os.getpid()
    timers = [
        threading.Timer(0.2, os.kill, (me, signal.SIGINT)),
        threading.Timer(0.4, os.kill, (me, signal.SIGTERM)),
    ]
    # as fpr_fly's handlers (KeyboardInterrupt), but an exception of ours: a regression must
    # fail this test, not stop the whole session
    previous = {sig: signal.signal(sig, _raise) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        for t in timers:
            t.start()
        codes = run.stop()
    finally:
        for t in timers:
            t.join()
        for sig, handler in previous.items():
            try:
                signal.signal(sig, handler)
            except Interrupted:  # the second signal, after the first cut the stop short
                signal.signal(sig, handler)
        for p in procs:
            if p.popen.poll() is None:
                os.killpg(p.popen.pid, signal.SIGKILL)
    assert codes == {"p2": 0, "p1": 0, "p0": 0}, codes
    assert not any(_alive(p.popen.pid) for p in procs)
    out = capsys.readouterr().out
    assert "SIGINT: already stopping the graph" in out and "SIGTERM: already" in out, out


def test_a_runner_killed_with_sigkill_takes_its_processes_with_it(tmp_path):
    """A runner in its own process starts three processes and is SIGKILLed: each gets SIGTERM
    (the parent-death signal) and leaves; none is left orphaned."""
    script = textwrap.dedent(
        f"""
        import sys, time
        from pathlib import Path
        from fpr_bringup.graph import NodeSpec
        from fpr_bringup.runner import GraphRun
        run = GraphRun(graph=None, log_dir=Path({str(tmp_path)!r}))
        for i in range(3):
            node = NodeSpec(name=f"p{{i}}", package="none", executable="none")
            p = run._start(node, ["sleep", "300"], (node.name,))
            print(p.popen.pid, flush=True)
        time.sleep(300)
        """
    )
    runner = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    pids = [int(runner.stdout.readline()) for _ in range(3)]
    assert all(_alive(p) for p in pids)
    runner.kill()
    runner.wait()
    end = time.monotonic() + 20.0
    while time.monotonic() < end and any(_alive(p) for p in pids):
        time.sleep(0.05)
    left = [p for p in pids if _alive(p)]
    for p in left:  # do not leave them to the next test either
        os.kill(p, signal.SIGKILL)
    assert not left, f"left running after the runner's SIGKILL: {left}"
