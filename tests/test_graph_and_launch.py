"""One graph description feeds both the launch file and our runner (issue 8): the launch file,
run against stand-ins for `launch`/`launch_ros` (not installable here), asks for exactly the
nodes, parameters and remappings the runner starts."""

from __future__ import annotations

import runpy
import sys
import types
from pathlib import Path

import pytest

from fpr_bringup.graph import GraphError, load_graph, parse_graph
from fpr_bringup.runner import executable_path

REPO = Path(__file__).resolve().parents[1]


def test_flight_graph_resolves_one_relay_per_drone():
    g = load_graph("flight", {"robot": "3dsr", "mavlink_base_port": 15000})
    relays = [n for n in g.nodes if n.drone_index is not None]
    assert [r.name for r in relays] == ["relay1", "relay2", "relay3"]
    assert [r.parameters["connection"] for r in relays] == [
        "udpout:127.0.0.1:15000",
        "udpout:127.0.0.1:15001",
        "udpout:127.0.0.1:15002",
    ]
    assert [r.parameters["drone_index"] for r in relays] == [0, 1, 2]  # typed, not "0"
    assert [r.host for r in relays] == ["drone1", "drone2", "drone3"]
    # bring-up order: relays before the controller
    names = [n.name for n in g.lifecycle_nodes()]
    assert names.index("relay1") < names.index("fpr_controller")
    g4 = load_graph("flight", {"robot": "4dsr"})
    assert sum(n.drone_index is not None for n in g4.nodes) == 4


def test_ros_args_are_what_ros2_run_passes():
    g = load_graph("flight")
    r1 = g.node("relay1")
    args = r1.ros_args()
    assert args[:3] == ["--ros-args", "-r", "__node:=relay1"]
    assert "--params-file" in args
    assert "drone_index:=0" in args
    assert "use_sim_time:=false" in args  # an onboard computer: wall-clock watchdog


def test_graph_errors_name_the_field():
    with pytest.raises(GraphError, match=r"nodes\[0\].executable: missing"):
        parse_graph({"nodes": [{"name": "a", "package": "p"}]}, drone_names=[], config_dir=REPO)
    with pytest.raises(GraphError, match="unknown variable"):
        parse_graph(
            {
                "nodes": [
                    {"name": "a", "package": "p", "executable": "e", "parameters": {"x": "${nope}"}}
                ]
            },
            drone_names=[],
            config_dir=REPO,
        )
    with pytest.raises(GraphError, match="used twice"):
        parse_graph(
            {"nodes": [{"name": "a", "package": "p", "executable": "e"}] * 2},
            drone_names=[],
            config_dir=REPO,
        )


def test_the_baseline_brings_a_kinematic_estimator_unless_told_otherwise():
    """`implies`: controller baseline -> estimator_model_based false (no FPR dynamic model
    anywhere in the baseline's loop); a caller's own value wins."""

    def model_based(overrides):
        return load_graph("flight", overrides).node("fpr_estimator").parameters["model_based"]

    assert model_based({}) is True
    assert model_based({"controller": "baseline"}) is False
    assert model_based({"controller": "baseline", "estimator_model_based": True}) is True
    assert model_based({"controller": "cascade"}) is True
    variables = load_graph("flight", {"controller": "baseline"}).variables
    assert variables["estimator_model_based"] is False


def test_implies_errors_name_the_field():
    node = {"name": "a", "package": "p", "executable": "e"}

    def parse(data):
        return parse_graph({**data, "nodes": [node]}, drone_names=[], config_dir=REPO)

    with pytest.raises(GraphError, match=r"implies.mode: unknown variable 'mode'"):
        parse({"variables": {"x": 1}, "implies": {"mode": {"a": {"x": 2}}}})
    with pytest.raises(GraphError, match=r"implies.x.1.y: unknown variable 'y'"):
        parse({"variables": {"x": 1}, "implies": {"x": {1: {"y": 2}}}})
    with pytest.raises(GraphError, match=r"implies.x.1: expected a mapping"):
        parse({"variables": {"x": 1}, "implies": {"x": {1: 2}}})
    g = parse({"variables": {"x": 1, "y": 0}, "implies": {"x": {1: {"y": 2}, 3: {"y": 4}}}})
    assert g.variables == {"x": 1, "y": 2}


def test_central_process_puts_the_path_nodes_in_one_container_in_order():
    """`central_process`: fpr_mocap, fpr_estimator and fpr_controller in one fpr_container
    process, each with its own --ros-args section; the rest one process per node."""
    alone = load_graph("flight")
    assert [p.name for p in alone.processes()] == [n.name for n in alone.nodes]
    assert not any(p.composed for p in alone.processes())
    g = load_graph("flight", {"central_process": "fpr_central", "rt_priority": 20})
    procs = {p.name: p for p in g.processes()}
    central = procs["fpr_central"]
    assert [n.name for n in central.nodes] == ["fpr_mocap", "fpr_estimator", "fpr_controller"]
    assert central.composed and (central.package, central.executable) == (
        "fpr_bringup",
        "fpr_container",
    )
    assert central.host == "central" and central.rt_priority == 20
    assert len(procs) == len(g.nodes) - 2
    assert g.process_of("fpr_estimator") is not None
    assert g.process_of("fpr_estimator").name == "fpr_central"
    assert g.process_of("relay2").name == "relay2"
    assert g.process_of("fpr_record").name == "fpr_record"  # recorder_process: its own
    both = load_graph(
        "flight", {"central_process": "fpr_central", "recorder_process": "fpr_central"}
    )
    assert [n.name for n in both.process_of("fpr_record").nodes] == [
        "fpr_mocap",
        "fpr_estimator",
        "fpr_controller",
        "fpr_record",
    ]
    # the recorder stays off SCHED_FIFO: with rt_priority the two do not go together
    with pytest.raises(GraphError, match="must share one rt_priority.*fpr_record: 0"):
        load_graph(
            "flight",
            {"central_process": "c", "recorder_process": "c", "rt_priority": 20},
        )
    args = central.arguments()
    assert args[:2] == ["--process", "fpr_central"]
    # one section per node: --node PACKAGE EXECUTABLE <its ros_args> --
    sections, i = [], 2
    while i < len(args):
        assert args[i] == "--node"
        end = args.index("--", i)
        sections.append(args[i + 1 : end])
        i = end + 1
    assert [s[:2] for s in sections] == [
        ["fpr_estimator", "fpr_mocap"],
        ["fpr_estimator", "fpr_estimator"],
        ["fpr_controller", "fpr_controller"],
    ]
    for sec, node in zip(sections, central.nodes, strict=True):
        assert sec[2:] == node.ros_args()
    # the container's own parser reads back what the graph wrote
    from fpr_bringup.container import parse_args

    name, members = parse_args(args)
    assert name == "fpr_central"
    assert [list(m.ros_args) for m in members] == [n.ros_args() for n in central.nodes]


def test_process_errors_name_the_field():
    def node(name, **kw):
        return {"name": name, "package": "p", "executable": "e", **kw}

    def parse(nodes):
        return parse_graph({"nodes": nodes}, drone_names=[], config_dir=REPO)

    with pytest.raises(GraphError, match=r"process 'c': its nodes must share one host"):
        parse([node("a", process="c"), node("b", process="c", host="drone1")])
    with pytest.raises(GraphError, match=r"process 'c': its nodes must share one rt_priority"):
        parse([node("a", process="c", rt_priority=20), node("b", process="c")])
    with pytest.raises(GraphError, match=r"process 'a': the name of a node too"):
        parse([node("a"), node("b", process="a")])
    with pytest.raises(GraphError, match=r"nodes\[0\].process: expected a process name"):
        parse([node("a", process="no spaces")])
    # one node may have a process of its own name (a container of one)
    g = parse([node("a", process="c"), node("b")])
    assert [(p.name, p.composed) for p in g.processes()] == [("c", True), ("b", False)]


def test_a_container_stops_at_the_last_of_its_nodes_in_the_order(tmp_path):
    """fpr_fly stops the recorder last so that the bag holds the whole shutdown: a container
    that holds it (recorder_process) stops there too, not at its first node's place."""
    from fpr_bringup.runner import GraphRun, Proc

    g = load_graph("flight", {"central_process": "fpr_central", "recorder_process": "fpr_central"})
    run = GraphRun(g, tmp_path)
    for proc in g.processes():
        node = proc.nodes[0] if not proc.composed else g.node("fpr_mocap")
        label = node if not proc.composed else type(node)(name=proc.name, package="", executable="")
        run.procs.append(
            Proc(label, None, tmp_path / "x.log", 0.0, members=tuple(n.name for n in proc.nodes))
        )
    stopped: list[str] = []
    run.stop_node = lambda p, grace_s=10.0: stopped.append(p.node.name) or 0
    order = ["fpr_director", "fpr_controller", "relay3", "relay2", "relay1"]
    order += ["fpr_estimator", "fpr_mocap", "fpr_sim", "fpr_viz", "fpr_record"]
    codes = run.stop(order)
    assert stopped == [
        "fpr_director",
        "relay3",
        "relay2",
        "relay1",
        "fpr_sim",
        "fpr_viz",
        "fpr_central",
    ]
    assert set(codes) == set(stopped)


class _Captured:
    def __init__(self, kind, **kw):
        self.kind = kind
        self.kw = kw


def _fake_launch_modules(captured: list):
    launch = types.ModuleType("launch")
    actions = types.ModuleType("launch.actions")
    subst = types.ModuleType("launch.substitutions")
    lros = types.ModuleType("launch_ros")
    lros_actions = types.ModuleType("launch_ros.actions")
    launch.LaunchDescription = lambda items: items
    actions.DeclareLaunchArgument = lambda name, default_value="": ("arg", name, default_value)
    actions.ExecuteProcess = lambda **kw: captured.append(_Captured("process", **kw)) or kw
    actions.OpaqueFunction = lambda function: ("opaque", function)

    class LaunchConfiguration:
        values: dict = {}

        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context.get(self.name, "")

    subst.LaunchConfiguration = LaunchConfiguration
    lros_actions.Node = lambda **kw: captured.append(_Captured("node", **kw)) or kw
    lros_actions.LifecycleNode = lambda **kw: captured.append(_Captured("lifecycle", **kw)) or kw
    return {
        "launch": launch,
        "launch.actions": actions,
        "launch.substitutions": subst,
        "launch_ros": lros,
        "launch_ros.actions": lros_actions,
    }


def test_launch_file_starts_what_the_runner_starts(monkeypatch):
    captured: list = []
    for name, mod in _fake_launch_modules(captured).items():
        monkeypatch.setitem(sys.modules, name, mod)
    ns = runpy.run_path(str(REPO / "config" / "launch" / "flight.launch.py"))
    items = ns["generate_launch_description"]()
    opaque = [i for i in items if isinstance(i, tuple) and i[0] == "opaque"][0][1]
    context = {"graph": "flight", "robot": "3dsr", "profile": "ideal", "mavlink_base_port": "15100"}
    context["rt_priority"] = "20"  # the SCHED_FIFO prefix on the path's nodes
    opaque(context)
    graph = load_graph(
        "flight",
        {"robot": "3dsr", "profile": "ideal", "mavlink_base_port": 15100, "rt_priority": 20},
    )
    assert sum(1 for n in graph.nodes if n.rt_priority == 20) == 7
    assert len(captured) == len(graph.nodes)
    for cap, spec in zip(captured, graph.nodes, strict=True):
        assert cap.kind == ("lifecycle" if spec.lifecycle else "node")
        assert cap.kw["package"] == spec.package
        assert cap.kw["executable"] == spec.executable
        assert cap.kw["name"] == spec.name
        assert cap.kw["parameters"] == [*spec.params_files, spec.parameters]
        assert cap.kw["remappings"] == list(spec.remappings.items())
        if spec.rt_priority:
            rt_exec = executable_path("fpr_bringup", "fpr_rt_exec")
            assert cap.kw["prefix"] == f"{rt_exec} {spec.rt_priority} --"
        else:
            assert "prefix" not in cap.kw
    sim = [c for c in captured if c.kw["name"] == "fpr_sim"][0]
    assert sim.kw["parameters"][-1]["realism_profile"] == "ideal"
    est = [c for c in captured if c.kw["name"] == "fpr_estimator"][0]
    assert est.kw["parameters"][-1]["model_based"] is True
    # `controller:=baseline` brings the kinematic estimator along (the graph's implies)
    captured.clear()
    opaque({**context, "controller": "baseline"})
    est = [c for c in captured if c.kw["name"] == "fpr_estimator"][0]
    assert est.kw["parameters"][-1]["model_based"] is False
    # `central_process:=fpr_central`: one process for the path's three nodes, started with the
    # command line our runner gives it
    from fpr_bringup.runner import command_line

    captured.clear()
    opaque({**context, "central_process": "fpr_central"})
    composed = load_graph(
        "flight",
        {
            "robot": "3dsr",
            "profile": "ideal",
            "mavlink_base_port": 15100,
            "rt_priority": 20,
            "central_process": "fpr_central",
        },
    )
    assert len(captured) == len(composed.processes()) == len(graph.nodes) - 2  # recorder alone
    central = [c for c in captured if c.kind == "process"]
    assert len(central) == 1 and central[0].kw["name"] == "fpr_central"
    assert central[0].kw["cmd"] == command_line(composed.process_of("fpr_controller"))
    rt_exec = executable_path("fpr_bringup", "fpr_rt_exec")
    assert central[0].kw["prefix"] == f"{rt_exec} 20 --"
    assert not {"fpr_mocap", "fpr_estimator", "fpr_controller"} & {
        c.kw["name"] for c in captured if c.kind != "process"
    }
    # every graph variable is a launch argument (one description: seed, command_delay_periods)
    declared = {i[1] for i in items if isinstance(i, tuple) and i[0] == "arg"}
    assert set(graph.variables) <= declared, set(graph.variables) - declared


def test_effective_parameters_are_the_params_file_then_the_graph():
    ctrl = load_graph("flight").node("fpr_controller")
    p = ctrl.effective_parameters()
    assert p["kp"][3] == 45.0  # config/params/controller.yaml
    assert p["integral_limit"] == [2.0]  # the graph's own value over the file's [0.3]
    assert p["trigger"] == "state"
