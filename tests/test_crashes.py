"""Issue 26, findings 7 and 8: a process of the graph dying in flight, through fpr_fly itself.

fpr_record is SIGKILLed 1 s (wall) after the trajectory started, fpr_viz 2 s after that, and
fpr_estimator 1 s into the landing that follows. Before, fpr_fly tore the whole graph down at the
first death, with no landing (the drones armed in OFFBOARD, the director's last words unread).
Now it says loudly which process died; the flight goes on after the recorder's death; at the
viewer's the director aborts (fpr_fly's SIGUSR1) and lands as on any abort; the estimator's death
mid-landing leaves the touchdown to the drones' own estimates; the runner waits for the director,
reads its output to the end, and exits 1. And the director's own death
(test_a_dead_director_...): the drones land on their failsafes before the graph stops; and
fpr_fly's own (test_a_dead_fpr_fly_...): no process of its graph is left running."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time

import pytest

from tests.test_faults import _port, write_graph

pytestmark = pytest.mark.slow


def _pgid_of(node: str, parent: int) -> int:
    """Process group of the process running `node` that fpr_fly (pid `parent`) started, from
    /proc."""
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            args = open(f"/proc/{d}/cmdline", "rb").read().replace(b"\0", b" ").decode()
            stat = open(f"/proc/{d}/stat").read()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if f"__node:={node}" in args and ppid == parent:
            return os.getpgid(int(d))
    raise AssertionError(f"no process of {node} started by {parent}")


def fly_and_kill(tmp, plan: list[tuple], slot: int) -> dict:
    """fpr_fly on the fault graph, SIGKILLing each node of `plan` (a line fpr_fly prints, wall
    delay after it [s], node name[, another signal]) in turn. Its output, exit code and the
    signals sent."""
    g = write_graph(tmp)
    out = tmp / "out"
    cmd = [sys.executable, "-m", "fpr_bringup.fly", "--graph", str(g), "--output", str(out)]
    cmd += ["--mavlink-base-port", str(_port(slot)), "--no-report", "--timeout", "400"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    text, kills, t_seen, pending = [], [], None, b""
    plan = list(plan)
    end = time.monotonic() + 420
    try:
        while time.monotonic() < end:
            r, _, _ = select.select([p.stdout], [], [], 0.1)
            if r:
                # whole lines from the descriptor: a buffered readline() after select() left
                # read-ahead lines unseen until fpr_fly printed again (kills came late)
                chunk = os.read(p.stdout.fileno(), 65536)
                if not chunk:
                    break
                *lines, pending = (pending + chunk).split(b"\n")
                for raw in lines:
                    line = raw.decode(errors="replace") + "\n"
                    text.append(line)
                    if t_seen is None and plan and plan[0][0] in line:
                        t_seen = time.monotonic()
            if t_seen is not None and time.monotonic() >= t_seen + plan[0][1]:
                _, _, node, *sig = plan.pop(0)
                t_seen = None
                # the next kill's line may have come already
                if plan and plan[0][0] in "".join(text):
                    t_seen = time.monotonic()
                try:
                    os.killpg(_pgid_of(node, p.pid), sig[0] if sig else signal.SIGKILL)
                except AssertionError as exc:
                    raise AssertionError("".join(text)[-3000:]) from exc
                kills.append(node if not sig else f"{node} {signal.Signals(sig[0]).name}")
        p.wait(timeout=60)
    finally:
        if p.poll() is None:
            # SIGTERM: fpr_fly stops its graph in order (on SIGKILL each process gets SIGTERM)
            p.terminate()
            try:
                p.wait(timeout=240)
            except subprocess.TimeoutExpired:
                p.kill()
    return {"out": out, "text": "".join(text), "rc": p.returncode, "kills": kills}


@pytest.fixture(scope="module")
def crashed(tmp_path_factory):
    plan = [
        ("trajectory started", 1.0, "fpr_record"),
        ("the bag ends here", 2.0, "fpr_viz"),
        # the estimator dies during the landing: the touchdown from the drones' own estimates
        ("landing: every autopilot left OFFBOARD", 0.3, "fpr_estimator"),
    ]
    return fly_and_kill(tmp_path_factory.mktemp("crashes"), plan, 4)


def test_a_dying_node_makes_the_director_land_and_the_runner_wait(crashed, tmp_path, capsys):
    res = crashed
    out = res["text"]
    assert res["kills"] == ["fpr_record", "fpr_viz", "fpr_estimator"], out[-3000:]
    assert "[fpr_fly] ERROR: fpr_record exited early with code -9" in out, out[-3000:]
    assert "the recorder is gone: the bag ends here" in out, out[-3000:]
    # the recorder's death is no abort: the flight went on until the viewer's
    assert out.index("FLIGHT ABORTED") > out.index("fpr_viz exited early"), out[-3000:]
    assert "[fpr_fly] ERROR: fpr_viz exited early with code -9" in out, out[-3000:]
    assert "[director] FLIGHT ABORTED: a process of the graph died" in out, out[-3000:]
    assert "[fpr_fly] ERROR: fpr_estimator exited early with code -9" in out, out[-3000:]
    # the estimate gone mid-landing: the touchdown seen from the drones' own estimates
    assert "touchdown: not reached" not in out, out[-3000:]
    assert "landing: touchdown" in out, out[-3000:]
    if out.index("fpr_estimator exited early") < out.index("landing: touchdown"):
        assert "the state estimate was lost: seen from the drones' own" in out, out[-3000:]
    for k in (1, 2, 3):
        assert f"[director] relay{k}: disarmed" in out, (k, out[-3000:])
        log = (res["out"] / "logs" / f"relay{k}.log").read_text(errors="replace")
        assert "disarm: accepted by PX4" in log, k
    # its output read to the end: the last lifecycle steps after the disarms
    assert out.index("relay1: deactivate ok") > out.index("relay1: disarmed"), out[-3000:]
    assert "[fpr_fly] stopped" in out and res["rc"] == 1, (res["rc"], out[-2000:])
    # the SIGKILLed recorder's bag (no metadata.yaml, no footer) still makes a report, which
    # says where its data ends
    from fpr_bringup.report import main as report

    assert not (res["out"] / "bag" / "metadata.yaml").exists()
    assert report([str(res["out"] / "bag"), "--out", str(tmp_path / "report")]) == 0
    err = capsys.readouterr().err
    assert "the bag was not closed" in err and "the data ends at" in err, err[-2000:]
    assert "Incomplete bag" in (tmp_path / "report" / "table3.md").read_text()


def test_a_dead_director_leaves_the_landing_to_the_failsafes_before_the_graph_stops(
    tmp_path,
):
    """Issue 26: the director itself SIGKILLed 1 s into the trajectory. Before, fpr_fly stopped
    the whole graph at once (the simulator with the drones in the air). Now it stops the
    controller, each relay's watchdog stops its set-points, each autopilot's offboard-loss
    failsafe lands its drone and disarms it, and only then does the graph stop."""
    plan = [
        # first the director starved 2.5 s (> part_timeout_s, 2 s) of CPU: it must not take its
        # own lateness for lost relays (a flaky abort "drone 1: no status for 2.0 s", loaded)
        ("trajectory started", 0.5, "fpr_director", signal.SIGSTOP),
        ("trajectory started", 2.5, "fpr_director", signal.SIGCONT),  # each after the last
        ("trajectory started", 3.0, "fpr_director"),
    ]
    res = fly_and_kill(tmp_path, plan, 5)
    out = res["text"]
    assert res["kills"] == ["fpr_director SIGSTOP", "fpr_director SIGCONT", "fpr_director"]
    assert "FLIGHT ABORTED" not in out, out[-3000:]
    assert "[fpr_fly] ERROR: the director exited with code -9" in out, out[-3000:]
    assert "the director is gone with relay1, relay2, relay3 armed" in out, out[-3000:]
    for k in (1, 2, 3):
        assert f"[fpr_fly] relay{k}: disarmed by its autopilot" in out, (k, out[-3000:])
    assert "still armed after" not in out, out[-3000:]
    # the drones landed in the simulator before it stopped: the platform's last true height is
    # its height on the ground, and the simulator was stopped after the last disarm
    from tests.test_faults import Bag

    bag = Bag(res["out"] / "bag")
    truth = bag("/fpr/ground_truth/state")
    assert truth, "no ground truth recorded"
    z = [m.platform.position.z for m in truth]
    assert max(z) > 0.5, max(z)  # it flew
    assert z[-1] < 0.25, z[-1]  # and ended on the ground (ground_z_m 0.1)
    # finding 10: every DroneStatus a relay published while active is in the bag (the recorder
    # subscribed 2.9 s late when its discovery ran on the simulated clock)
    for k in (1, 2, 3):
        last = {}
        for arr in bag("/diagnostics"):
            for st in arr.status:
                if st.name.endswith(f"drone{k} relay"):
                    last = {kv.key: kv.value for kv in st.values}
        n = int(last["statuses_published_active"])
        first, end = (int(v) for v in last["statuses_published_active_stamps_ns"].split())
        stamps = [
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            for m in bag(f"/fpr/drone{k}/status")
        ]
        assert n > 20, (k, n)
        got = sorted(s for s in stamps if first <= s <= end)
        # all but at most the first: the relay makes its status publisher at configure, tens of
        # ms before its activation, and a volatile reader matched after its first sample misses
        # it (seen once in 7 loaded runs)
        assert got and got[-1] == end, (k, n, len(got))
        assert len(got) == n or (len(got) == n - 1 and got[0] > first), (k, n, len(got))
    assert res["rc"] == 1, (res["rc"], out[-2000:])


def test_a_node_dead_at_the_start_gives_the_director_a_clean_abort(tmp_path):
    """fpr_fly's SIGUSR1 for a process that died at once (an unknown parameter) could reach the
    director before its handler: SIGUSR1's default killed it (exit -10, no word said), or the
    signal was lost and the bring-up waited 60 s for an estimate. Now the director catches it
    from its start, fpr_fly sends it again every 2 s, and the bring-up aborts and exits 1."""
    import json

    g = write_graph(tmp_path, estimator={"no_such_parameter": 1.0})
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "fpr_bringup.fly", "--graph", str(g), "--output", str(out)]
    cmd += ["--mavlink-base-port", str(_port(3)), "--no-report", "--timeout", "300"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=330)
    text = p.stdout + p.stderr
    assert "[fpr_fly] ERROR: fpr_estimator exited early" in text, text[-3000:]
    codes = json.loads((out / "exit_codes.json").read_text())["codes"]
    assert codes["fpr_director"] == 1, (codes, text[-3000:])
    # told (SIGUSR1, again every 2 s until it listens), not a wait for the estimate timing out
    assert "[director] FLIGHT ABORTED: a process of the graph died" in text, text[-3000:]
    assert p.returncode == 1, (p.returncode, text[-2000:])


def _children(parent: int) -> list[int]:
    """Pids whose parent is `parent`, from /proc."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = open(f"/proc/{d}/stat").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == parent:
                out.append(int(d))
    return out


def _cmdline(pid: int) -> str:
    try:
        return open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode()[:100]
    except OSError:
        return "(gone)"


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (reparented, it may wait for its reaper)."""
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_a_dead_fpr_fly_leaves_no_process_of_its_graph_behind(tmp_path):
    """Issue 26: fpr_fly SIGKILLed with its whole graph up (every part healthy, the director
    arming). Before, every process of its graph (each in its own session) ran on, orphaned:
    fpr_viz processes were found an hour after crash flights. Now each gets SIGTERM when fpr_fly
    dies (the runner's parent-death signal) and leaves."""
    g = write_graph(tmp_path)
    cmd = [sys.executable, "-m", "fpr_bringup.fly", "--graph", str(g), "--output"]
    cmd += [str(tmp_path / "out"), "--mavlink-base-port", str(_port(2)), "--no-report"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    text, end = b"", time.monotonic() + 240
    try:
        while b"all parts healthy" not in text and p.poll() is None:
            assert time.monotonic() < end, text.decode(errors="replace")[-3000:]
            if select.select([p.stdout], [], [], 0.5)[0]:
                text += os.read(p.stdout.fileno(), 65536)
        children = _children(p.pid)
    finally:
        p.kill()
        p.wait()
    assert len(children) >= 9, (children, text.decode(errors="replace")[-3000:])
    t_kill = time.monotonic()
    end = t_kill + 90  # the director tries to land first: what its relays still reach
    while time.monotonic() < end and any(_alive(c) for c in children):
        time.sleep(0.2)
    print(f"{len(children)} processes, gone {time.monotonic() - t_kill:.1f} s after the SIGKILL")
    left = {c: _cmdline(c) for c in children if _alive(c)}
    for c in left:  # not left to the next test either
        os.kill(c, signal.SIGKILL)
    assert not left, f"left running after fpr_fly's SIGKILL: {left}"
