"""fpr_container runs several of the graph's nodes in one process, each with its own arguments
(name, parameters), the lifecycle ones driven from outside as when they run alone; SIGINT stops
them all cleanly with what their own mains do at exit (traces written). Bad command lines and
nodes that cannot be composed are refused with a message that names them."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
from ament_index_python.packages import get_package_prefix
from lifecycle_msgs.srv import GetState
from rcl_interfaces.srv import GetParameters

from fpr_bringup.container import ContainerError, entry_module, parse_args
from tests.helpers.procs import REPO_ROOT, child_env


def _exe() -> str:
    return str(Path(get_package_prefix("fpr_bringup")) / "lib" / "fpr_bringup" / "fpr_container")


def _run(args: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [_exe(), *args], env=child_env(), capture_output=True, text=True, timeout=60, **kw
    )


def test_parse_args_splits_the_sections_and_names_bad_tokens():
    name, members = parse_args(
        ["--process", "c", "--node", "p", "a", "--ros-args", "-p", "x:=1", "--"]
        + ["--node", "q", "b", "--ros-args", "-r", "__node:=b2"]
    )
    assert name == "c"
    assert [(m.package, m.executable, m.ros_args) for m in members] == [
        ("p", "a", ("--ros-args", "-p", "x:=1")),
        ("q", "b", ("--ros-args", "-r", "__node:=b2")),
    ]
    assert parse_args(["--node", "p", "a"])[1][0].ros_args == ()
    with pytest.raises(ContainerError, match="no --node given"):
        parse_args(["--process", "c"])
    with pytest.raises(ContainerError, match=r"unexpected argument '--ros-args'"):
        parse_args(["--ros-args", "-r", "__node:=x", "--node", "p", "a"])
    with pytest.raises(ContainerError, match="--node: expected PACKAGE EXECUTABLE"):
        parse_args(["--node", "p"])
    assert entry_module("fpr_estimator", "fpr_mocap") == "fpr_estimator.mocap_node"
    with pytest.raises(ContainerError, match="fpr_estimator/nope: no such executable"):
        entry_module("fpr_estimator", "nope")


def test_refused_command_lines_and_nodes_exit_2_with_the_reason():
    res = _run(["--node", "fpr_sim", "sim_node", "--ros-args", "--"])
    assert res.returncode == 2
    assert "fpr_sim/sim_node: not composable" in res.stderr, res.stderr
    res = _run(["--node", "fpr_estimator", "nope"])
    assert res.returncode == 2 and "fpr_estimator/nope: no such executable" in res.stderr
    res = _run(["--bogus"])
    assert res.returncode == 2 and "unexpected argument '--bogus'" in res.stderr
    # a node's own parameter error names the node and the parameter
    res = _run(
        ["--node", "fpr_estimator", "fpr_mocap", "--ros-args", "-p", "source:=nowhere", "--"]
    )
    assert res.returncode == 2 and "fpr_estimator/fpr_mocap" in res.stderr, res.stderr
    assert "source" in res.stderr


def _call(node, client, request, timeout_s: float = 10.0):
    assert client.wait_for_service(timeout_sec=timeout_s), client.srv_name
    fut = client.call_async(request)
    rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout_s)
    assert fut.done(), client.srv_name
    return fut.result()


def test_nodes_of_one_process_keep_their_own_arguments_and_stop_cleanly(tmp_path):
    traces = {n: tmp_path / f"{n}.json" for n in ("c_mocap", "c_estimator", "c_controller")}
    args = ["--process", "probe_central"]
    args += ["--node", "fpr_estimator", "fpr_mocap", "--ros-args", "-r", "__node:=c_mocap"]
    args += ["-p", "source:=frame_topic", "-p", f"trace_file:={traces['c_mocap']}", "--"]
    args += ["--node", "fpr_estimator", "fpr_estimator", "--ros-args"]
    args += ["-r", "__node:=c_estimator", "-p", "use_sim_time:=true", "-p", "rate_hz:=0.0"]
    args += ["-p", f"trace_file:={traces['c_estimator']}", "--"]
    args += ["--node", "fpr_controller", "fpr_controller", "--ros-args"]
    args += ["-r", "__node:=c_controller", "-p", "autostart:=false"]
    args += ["-p", "trajectory:=ci_segment", "-p", f"trace_file:={traces['c_controller']}"]
    log = (tmp_path / "container.log").open("w")
    proc = subprocess.Popen(
        [_exe(), *args], env=child_env(), stdout=log, stderr=subprocess.STDOUT, cwd=REPO_ROOT
    )
    rclpy.init()
    node = rclpy.create_node("container_probe")
    try:
        deadline = time.monotonic() + 30.0
        names: set[str] = set()
        while time.monotonic() < deadline and not set(traces) <= names:
            assert proc.poll() is None, (tmp_path / "container.log").read_text()
            rclpy.spin_once(node, timeout_sec=0.1)
            names = {n for n, _ns in node.get_node_names_and_namespaces()}
        assert set(traces) <= names, names

        def params(name: str, *keys: str) -> list:
            cli = node.create_client(GetParameters, f"/{name}/get_parameters")
            res = _call(node, cli, GetParameters.Request(names=list(keys)))
            node.destroy_client(cli)
            return res.values

        # each node has its own: use_sim_time true on the estimator alone
        assert params("c_estimator", "use_sim_time", "rate_hz")[0].bool_value is True
        assert params("c_estimator", "rate_hz")[0].double_value == 0.0
        assert params("c_mocap", "use_sim_time")[0].bool_value is False
        assert params("c_mocap", "source")[0].string_value == "frame_topic"
        assert params("c_controller", "trajectory")[0].string_value == "ci_segment"
        assert params("c_controller", "use_sim_time")[0].bool_value is False
        # the lifecycle node waits to be configured, as when it runs alone with autostart false
        cli = node.create_client(GetState, "/c_controller/get_state")
        assert _call(node, cli, GetState.Request()).current_state.label == "unconfigured"
    finally:
        node.destroy_node()
        rclpy.shutdown()
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
        log.close()
    assert code == 0, (tmp_path / "container.log").read_text()
    for name, path in traces.items():  # each node's close() ran
        assert path.exists(), name
        assert set(json.loads(path.read_text())) >= {"stamp_s", "answers_s", "wall_ns"}
