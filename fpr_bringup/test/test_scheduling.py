"""Real-time scheduling of the graph's processes (fpr_bringup.scheduling, graph field rt_priority).

Whether SCHED_FIFO is permitted depends on the machine (CAP_SYS_NICE, `ulimit -r`): each test
checks both outcomes' contracts — applied means the process really runs under SCHED_FIFO at that
priority, refused means a reason that says so and the default policy."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fpr_bringup.graph import GraphError, load_graph, parse_graph
from fpr_bringup.runner import GraphRun, executable_path
from fpr_bringup.scheduling import RtGuard, policy_of, set_realtime, validate_priority

REPO = Path(__file__).resolve().parents[2]


def _sleeper() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])


def test_priority_validation_names_the_field():
    assert validate_priority(0, "x") == 0
    assert validate_priority(99, "x") == 99
    for bad in (100, -1, "high", 1.5, True):
        with pytest.raises(ValueError, match="nodes.fpr_sim"):
            validate_priority(bad, "nodes.fpr_sim")
    with pytest.raises(GraphError, match=r"nodes\[0\].rt_priority"):
        parse_graph(
            {"nodes": [{"name": "a", "package": "p", "executable": "e", "rt_priority": 120}]},
            drone_names=[],
            config_dir=REPO / "config",
        )


def test_set_realtime_applies_or_says_why():
    assert set_realtime(os.getpid(), 0) is None  # 0: nothing to do, nothing changed
    assert policy_of(os.getpid())[0] == os.SCHED_OTHER
    p = _sleeper()
    try:
        why = set_realtime(p.pid, 7)
        if why is None:
            assert policy_of(p.pid) == (os.SCHED_FIFO, 7)
        else:
            assert "not permitted" in why and "ulimit -r" in why
            assert policy_of(p.pid)[0] == os.SCHED_OTHER
    finally:
        p.kill()
        p.wait()


def test_rt_exec_sets_its_policy_then_execs():
    rt_exec = str(executable_path("fpr_bringup", "fpr_rt_exec"))
    probe = "import os; print(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)"
    res = subprocess.run(
        [rt_exec, "9", "--", sys.executable, "-c", probe], capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    policy, prio = map(int, res.stdout.split())
    if "not permitted" in res.stderr:
        assert (policy, prio) == (os.SCHED_OTHER, 0)
    else:
        assert (policy, prio) == (os.SCHED_FIFO, 9), res.stderr
    bad = subprocess.run([rt_exec, "100", "--", "true"], capture_output=True, text=True)
    assert bad.returncode == 2 and "outside 0 (off) or 1-99" in bad.stderr


def test_runner_threads_inherit_the_policy(tmp_path, monkeypatch):
    """A node's threads (rclpy's, DDS's receive threads) start after the runner set the policy:
    every one of them must carry it (SCHED_RESET_ON_FORK would have reset them)."""
    import fpr_bringup.runner as runner

    graph = parse_graph(
        {"nodes": [{"name": "t", "package": "p", "executable": "e", "rt_priority": 5}]},
        drone_names=[],
        config_dir=REPO / "config",
    )
    script = (
        "import os, threading, time\n"
        "ts = [threading.Thread(target=time.sleep, args=(1,)) for _ in range(3)]\n"
        "[t.start() for t in ts]\n"
        "print(sorted({os.sched_getscheduler(int(t)) for t in os.listdir('/proc/self/task')}))\n"
    )
    # a stand-in for the node's program: a Python that starts threads and reports their policy
    monkeypatch.setattr(runner, "command_line", lambda node: [sys.executable, "-c", script])
    (tmp_path / "logs").mkdir()
    run = GraphRun(graph, tmp_path / "logs")
    proc = run.start_node(graph.nodes[0])
    proc.popen.wait(timeout=30)
    run.stop()
    out = proc.log_path.read_text().splitlines()[-1]
    if "t" in run.rt_refused:
        assert out == f"[{os.SCHED_OTHER}]"
    else:
        assert out == f"[{os.SCHED_FIFO}]", out


def test_flight_graph_puts_the_path_on_fifo_when_asked_and_nothing_else():
    g = load_graph("flight", {"mavlink_base_port": 15000, "rt_priority": 20})
    path = {"fpr_sim", "fpr_mocap", "fpr_estimator", "fpr_controller", "relay1", "relay2", "relay3"}
    assert {n.name for n in g.nodes if n.rt_priority} == path
    assert {n.rt_priority for n in g.nodes if n.rt_priority} == {20}
    default = load_graph("flight", {"mavlink_base_port": 15000})  # opt-in: off by default
    assert default.variables["rt_priority"] == 0
    assert not any(n.rt_priority for n in default.nodes)


def test_without_the_privilege_the_node_runs_on_the_default_policy(tmp_path):
    """CAP_SYS_NICE dropped and `ulimit -r` 0 (a user without real-time rights): the runner
    starts the node anyway, on the default policy, and says why; fpr_rt_exec warns and execs."""
    import shutil

    # capsh lives in /usr/sbin, which a minimal PATH (CI's env -i) leaves out
    capsh = shutil.which("capsh") or shutil.which("capsh", path="/usr/sbin:/sbin")
    if capsh is None:
        pytest.skip("capsh (libcap) is not installed: cannot drop CAP_SYS_NICE here")
    script = (
        "import sys, os\n"
        "from pathlib import Path\n"
        "from fpr_bringup.graph import parse_graph\n"
        "import fpr_bringup.runner as runner\n"
        "g = parse_graph({'nodes': [{'name': 't', 'package': 'p', 'executable': 'e',"
        " 'rt_priority': 5}]}, drone_names=[], config_dir=Path('.'))\n"
        "runner.command_line = lambda node: [sys.executable, '-c', 'import time; time.sleep(1)']\n"
        f"log = Path({str(tmp_path)!r})\n"
        "run = runner.GraphRun(g, log)\n"
        "p = run.start_node(g.nodes[0])\n"
        "print(os.sched_getscheduler(p.popen.pid), run.rt_refused.get('t'))\n"
        "run.stop()\n"
    )
    res = subprocess.run(
        [
            capsh,
            "--drop=cap_sys_nice",
            "--",
            "-c",
            'ulimit -r 0; exec "$0" -c "$1"',
            sys.executable,
            script,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    policy, why = res.stdout.strip().split(" ", 1)
    assert int(policy) == os.SCHED_OTHER
    assert "not permitted" in why


def test_housekeeping_threads_go_back_to_the_default_policy():
    """Threads named like Fast DDS's asynchronous writer and event threads leave SCHED_FIFO (one
    spun at 100 % after a peer was killed); a receive thread (dds.shm.<port>) keeps it."""
    # each thread names itself, then all meet at the barrier: "ready" means every name is set
    script = (
        "import threading, time\n"
        "names = ('dds.asyn.0.0', 'dds.ev.0', 'dds.shm.7417')\n"
        "named_all = threading.Barrier(len(names) + 1)\n"
        "def named(n):\n"
        "    open(f'/proc/self/task/{threading.get_native_id()}/comm', 'w').write(n)\n"
        "    named_all.wait()\n"
        "    time.sleep(30)\n"
        "for n in names:\n"
        "    threading.Thread(target=named, args=(n,), daemon=True).start()\n"
        "named_all.wait()\n"
        "print('ready', flush=True)\n"
        "time.sleep(30)\n"
    )
    # fpr_rt_exec's own watcher would demote them too: start the script directly, then set FIFO
    p = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    guard = RtGuard()
    try:
        assert p.stdout.readline().strip() == "ready"
        tasks = {
            (Path(f"/proc/{p.pid}/task/{t}/comm").read_text().strip()): int(t)
            for t in os.listdir(f"/proc/{p.pid}/task")
        }
        assert {"dds.asyn.0.0", "dds.ev.0", "dds.shm.7417"} <= set(tasks), tasks
        why = None
        for tid in tasks.values():
            why = why or set_realtime(tid, 3)
        if why:
            pytest.skip(f"SCHED_FIFO refused here: {why}")
        done = guard.check(p.pid)
        assert sorted(d.name for d in done) == ["dds.asyn.0.0", "dds.ev.0"]
        assert not any(d.hog for d in done) and all("housekeeping" in str(d) for d in done)
        assert policy_of(tasks["dds.asyn.0.0"])[0] == os.SCHED_OTHER
        assert policy_of(tasks["dds.ev.0"])[0] == os.SCHED_OTHER
        assert policy_of(tasks["dds.shm.7417"]) == (os.SCHED_FIFO, 3)
        assert guard.check(p.pid) == []  # nothing left to do
    finally:
        p.kill()
        p.wait()
    assert guard.check(p.pid) == []  # gone: nothing, no error


# a thread named "spinner" that spins until it is off SCHED_FIFO (at most 10 s), beside an idle one
_SPINNER = (
    "import os, threading, time\n"
    "def spin():\n"
    "    open(f'/proc/self/task/{threading.get_native_id()}/comm', 'w').write('spinner')\n"
    "    end = time.monotonic() + 10\n"
    "    while os.sched_getscheduler(0) == os.SCHED_FIFO and time.monotonic() < end:\n"
    "        pass\n"
    "    print(os.sched_getscheduler(0), flush=True)\n"
    "t = threading.Thread(target=spin)\n"
    "t.start()\n"
    "t.join()\n"
    "print(os.sched_getscheduler(0), flush=True)\n"
)


def test_a_spinning_fifo_thread_is_put_back_on_the_default_policy():
    """RtGuard demotes a SCHED_FIFO thread that takes more than HOG_SHARE of a core over its
    window (what would starve the machine), and leaves an idle FIFO thread alone. Priority 1,
    a 0.5 s window: the spinner holds one of the two cores for about a second."""
    p = subprocess.Popen(
        [sys.executable, "-c", "import sys; sys.stdin.readline(); exec(sys.argv[1])", _SPINNER],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    guard = RtGuard(window_s=0.5)
    try:
        why = set_realtime(p.pid, 1)  # before the threads exist: the spinner inherits it
        if why:
            pytest.skip(f"SCHED_FIFO refused here: {why}")
        p.stdin.write("go\n")
        p.stdin.flush()
        done = []
        deadline = time.monotonic() + 5
        while not done and time.monotonic() < deadline:
            done = guard.check(p.pid)
            time.sleep(0.1)
        assert [(d.name, d.hog) for d in done] == [("spinner", True)], done
        assert "of a core over" in done[0].why and "SCHED_FIFO" in done[0].why
        out, err = p.communicate(timeout=10)
        # the spinner saw itself demoted; the main thread (idle in join) kept SCHED_FIFO
        assert out.split() == [str(os.SCHED_OTHER), str(os.SCHED_FIFO)], (out, err)
    finally:
        p.kill()
        p.wait()


def test_rt_exec_watcher_demotes_a_spinner_and_says_so_on_stderr():
    """The launch prefix's watcher does the same and writes the reason on the program's stderr."""
    rt_exec = str(executable_path("fpr_bringup", "fpr_rt_exec"))
    res = subprocess.run(
        [rt_exec, "1", "--", sys.executable, "-c", _SPINNER],
        capture_output=True,
        text=True,
        timeout=30,
    )
    if "not permitted" in res.stderr:
        pytest.skip(f"SCHED_FIFO refused here: {res.stderr.strip()}")
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == [str(os.SCHED_OTHER), str(os.SCHED_FIFO)], res
    assert "fpr_rt_exec: thread spinner" in res.stderr and "of a core over" in res.stderr, res
