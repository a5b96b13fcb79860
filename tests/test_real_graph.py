"""The real robot's graph (issue 30): config/graph/real.yaml without a simulator, split by host.
`fpr_fly --host` / the launch file's `host` select one computer's nodes; the systemd unit starts
drone k's relay exactly as the graph does; the director refuses to arm an unhealthy drone."""

from __future__ import annotations

import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from fpr_bringup.arming import arm_refusal
from fpr_bringup.graph import GraphError, load_graph
from tests.test_graph_and_launch import _Context, _launch_file, _run_launch

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / "config" / "params"
CENTRAL = ["fpr_mocap", "fpr_estimator", "fpr_controller", "fpr_record", "fpr_director"]


def test_real_graph_has_no_simulator_and_puts_each_relay_on_its_drone():
    graph = load_graph("real")
    assert "fpr_sim" not in {n.package for n in graph.nodes}
    assert graph.hosts() == ["central", "drone1", "drone2", "drone3"]
    for n in graph.nodes:
        p = n.effective_parameters()  # every params file exists and parses
        assert p.get("use_sim_time") is False, f"{n.name}: no /clock on the real robot"
    assert [n.name for n in graph.on_host("central").nodes] == CENTRAL
    assert [n.name for n in graph.on_host("drone2").nodes] == ["relay2"]
    relay = graph.node("relay2")
    assert relay.parameters == {}, "relay parameters in files only (the systemd unit's too)"
    p = relay.effective_parameters()
    assert p["drone_index"] == 1 and p["target_system"] == 2 and p["source_system"] == 2
    assert p["connection"].endswith(":921600") and p["connection"].startswith("/dev/")
    assert p["autostart"] is False and p["max_clock_offset_s"] > 0.0
    assert graph.node("fpr_director").parameters["graph"] == "real"
    assert graph.node("fpr_mocap").parameters["source"] == "pose_topics"
    with pytest.raises(GraphError, match=r"host 'drone9': no node .* central, drone1"):
        graph.on_host("drone9")


def test_the_systemd_unit_starts_the_relay_as_the_graph_does():
    unit = (REPO / "config" / "systemd" / "fpr-relay@.service").read_text()
    exec_start = re.search(r"^ExecStart=(.*)$", unit, re.M).group(1)
    words = shlex.split(shlex.split(exec_start)[2])  # bash -c '<script>'
    node = words[words.index("-r") + 1]
    files = [words[i + 1] for i, w in enumerate(words) if w == "--params-file"]
    for k in (1, 2, 3):
        spec = load_graph("real").node(f"relay{k}")
        assert node.replace("%i", str(k)) == f"__node:={spec.name}"
        unit_files = [f.removeprefix("$P/").replace("%i", str(k)) for f in files]
        assert unit_files == [str(Path(f).relative_to(PARAMS)) for f in spec.params_files]
    assert "KillSignal=SIGINT" in unit  # the relay's clean stop


def test_launch_file_host_argument_starts_only_that_computers_nodes(monkeypatch, tmp_path):
    captured: list = []
    ns = _launch_file(monkeypatch, captured)
    items = ns["generate_launch_description"]()
    declared = {i[1] for i in items if isinstance(i, tuple) and i[0] == "arg"}
    assert {"host", "mocap_source", "qtm_host"} <= declared  # real.yaml's variables too

    def opaque(given):
        return _run_launch(items, _Context({"output": str(tmp_path / "flight"), **given}))

    opaque({"graph": "real", "host": "drone3"})
    assert [(c.kind, c.kw["name"]) for c in captured] == [("lifecycle", "relay3")]
    assert not (tmp_path / "flight").exists()  # an onboard computer records nothing
    captured.clear()
    opaque({"graph": "real", "host": "central", "mocap_source": "qtm"})
    assert [c.kw["name"] for c in captured] == CENTRAL
    assert captured[0].kw["parameters"][-1]["source"] == "qtm"


def _status(**kw):
    base = {"link": 0, "streaming": True}
    return SimpleNamespace(**{**base, **kw})


def test_the_director_refuses_to_arm_an_unhealthy_drone():
    assert arm_refusal(_status(), 0.1, 2.0) is None
    assert "no status ever received" in arm_refusal(None, float("inf"), 2.0)
    assert "for 3.5 s" in arm_refusal(_status(), 3.5, 2.0)
    assert "link LOST" in arm_refusal(_status(link=2), 0.1, 2.0)
    assert "link DEGRADED" in arm_refusal(_status(link=1), 0.1, 2.0)
    assert "no set-points" in arm_refusal(_status(streaming=False), 0.1, 2.0)


@pytest.mark.slow
def test_fpr_fly_host_drone_runs_that_relay_until_stopped(tmp_path):
    """`fpr_fly --graph real --host drone1`: relay1 alone, unconfigured until the director
    (here: nobody) configures it; SIGTERM stops it cleanly (exit 0)."""
    import rclpy
    from lifecycle_msgs.srv import GetState

    fly = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fpr_bringup.fly",
            "--graph",
            "real",
            "--host",
            "drone1",
            "--output",
            str(tmp_path / "out"),
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    rclpy.init()
    node = rclpy.create_node("host_check")
    try:
        client = node.create_client(GetState, "/relay1/get_state")
        assert client.wait_for_service(timeout_sec=60.0), "relay1 never came up"
        fut = client.call_async(GetState.Request())
        end = time.monotonic() + 20.0
        while not fut.done() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
        assert fut.done() and fut.result().current_state.label == "unconfigured"
        others = {n for n, _ in node.get_node_names_and_namespaces()} & set(CENTRAL)
        assert not others, f"central nodes started on drone1's host: {others}"
        assert fly.poll() is None
    finally:
        fly.send_signal(signal.SIGTERM)
        out, _ = fly.communicate(timeout=60)
        node.destroy_node()
        rclpy.try_shutdown()
    assert fly.returncode == 0, out[-3000:]
    assert "on host drone1: relay1" in out, out[-3000:]


def test_systemd_accepts_the_unit(tmp_path):
    """systemd-analyze verify on an instance of the template: no line it would ignore."""
    import shutil

    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed here")
    unit = tmp_path / "fpr-relay@.service"
    unit.write_text((REPO / "config" / "systemd" / "fpr-relay@.service").read_text())
    out = subprocess.run(
        ["systemd-analyze", "verify", str(tmp_path / "fpr-relay@2.service")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    problems = [line for line in out.stderr.splitlines() if "fpr-relay@" in line]
    assert out.returncode == 0 and not problems, out.stderr


def test_the_directors_disarm_attempts_are_spaced(monkeypatch):
    """A refused disarm (a real PX4's land detector still saying "not landed") is tried again
    after each pause of DISARM_RETRY_PAUSE_S on the graph's clock, not back to back; a disarm
    that succeeds is not repeated; a drone its autopilot disarmed meanwhile (PX4, once landed)
    is not asked again."""
    import threading

    from fpr_bringup import director_node

    pauses = (0.1, 0.2, 0.4)
    monkeypatch.setattr(director_node, "DISARM_RETRY_PAUSE_S", pauses)
    calls: list[tuple[str, float]] = []

    def call(srv, name, req, timeout=None):
        calls.append((name, time.monotonic()))
        ok = name == "/relay2/arm"
        if name == "/relay3/arm":  # PX4 disarms by itself after the first refusal
            status[3] = SimpleNamespace(armed=False)
        return SimpleNamespace(success=ok, message="" if ok else "not landed")

    said: list[str] = []
    status = {3: SimpleNamespace(armed=True)}
    stub = SimpleNamespace(
        aborted=False,
        relays=[SimpleNamespace(name=f"relay{k}", drone_index=k) for k in (1, 2, 3)],
        call=call,
        say=said.append,
        graph=SimpleNamespace(lifecycle_nodes=lambda: []),
        sim_time=time.monotonic,
        lock=threading.Lock(),
        status=status,
    )
    stub.disarmed_within = lambda r, p: director_node.Director.disarmed_within(stub, r, p)
    director_node.Director.land_and_shutdown(stub)
    times = [t for n, t in calls if n == "/relay1/arm"]
    assert len(times) == 4 and [n for n, _ in calls].count("/relay2/arm") == 1
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert all(g >= p for g, p in zip(gaps, pauses, strict=True)), gaps
    assert "warning: relay1: disarm attempt 4 failed: not landed" in said
    assert "relay2: disarmed" in said
    assert [n for n, _ in calls].count("/relay3/arm") == 1
    assert "relay3: disarmed (by its autopilot, landed)" in said
