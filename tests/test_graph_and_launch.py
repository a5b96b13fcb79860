"""One graph description feeds both the launch file and our runner (issue 8): the launch file,
run against stand-ins for `launch`/`launch_ros` (not installable here), asks for exactly the
nodes, parameters and remappings the runner starts."""

from __future__ import annotations

import os
import runpy
import sys
import types
from pathlib import Path

import pytest
import yaml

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


def test_unknown_set_variable_and_graph_keys_are_refused_naming_file_path_and_closest(tmp_path):
    """Issue 26, finding 9: `--set step_timout_s=240` flew with the default 60 s. Refused now,
    as is an unknown key of the graph or of a node entry, before anything starts."""
    with pytest.raises(GraphError) as e:
        load_graph("flight", {"step_timout_s": 240.0})
    msg = str(e.value)
    assert "flight.yaml: variables (--set).step_timout_s: unknown key" in msg, msg
    assert "did you mean 'step_timeout_s'?" in msg, msg
    one = {"name": "a", "package": "p", "executable": "e"}
    with pytest.raises(
        GraphError, match=r"nodes\[0\].paramters: unknown key \(did you mean 'parameters'"
    ):
        parse_graph({"nodes": [{**one, "paramters": {}}]}, drone_names=[], config_dir=REPO)
    g = tmp_path / "g.yaml"
    g.write_text(yaml.safe_dump({"node": [one], "nodes": [one]}))
    with pytest.raises(GraphError, match=r"g.yaml: graph.node: unknown key \(did you mean 'nodes'"):
        load_graph(g)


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
    handlers = types.ModuleType("launch.event_handlers")
    events = types.ModuleType("launch.events")
    lros = types.ModuleType("launch_ros")
    lros_actions = types.ModuleType("launch_ros.actions")
    launch.LaunchDescription = lambda items: items

    def declare(name, default_value="", description=""):
        return ("arg", name, default_value, description)

    actions.DeclareLaunchArgument = declare
    actions.ExecuteProcess = lambda **kw: captured.append(_Captured("process", **kw)) or kw
    actions.OpaqueFunction = lambda function: ("opaque", function)
    actions.RegisterEventHandler = lambda handler: ("handler", handler)
    actions.EmitEvent = lambda event: ("emit", event)
    handlers.OnProcessExit = lambda target_action, on_exit: ("on_exit", target_action, on_exit)
    events.Shutdown = lambda reason: ("shutdown", reason)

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
        "launch.event_handlers": handlers,
        "launch.events": events,
        "launch_ros": lros,
        "launch_ros.actions": lros_actions,
    }


class _Context(dict):
    """A launch context for the fake modules: the launch configurations given, by name."""

    @property
    def launch_configurations(self):
        return self


def _launch_file(monkeypatch, captured: list) -> dict:
    for name, mod in _fake_launch_modules(captured).items():
        monkeypatch.setitem(sys.modules, name, mod)
    return runpy.run_path(str(REPO / "fpr_bringup" / "launch" / "flight.launch.py"))


def _run_launch(items, context):
    """Visit the fake description as launch would: in order, an OpaqueFunction is called and a
    launch argument not given takes its default."""
    out = []
    for item in items:
        if isinstance(item, tuple) and item[0] == "opaque":
            out += item[1](context) or []
        elif isinstance(item, tuple) and item[0] == "arg":
            context.setdefault(item[1], item[2])
    return out


def test_launch_file_starts_what_the_runner_starts(monkeypatch, tmp_path):
    captured: list = []
    ns = _launch_file(monkeypatch, captured)
    items = ns["generate_launch_description"]()

    def opaque(given):
        return _run_launch(items, _Context(given))

    context = {"graph": "flight", "robot": "3dsr", "profile": "ideal", "mavlink_base_port": "15100"}
    context["rt_priority"] = "20"  # the SCHED_FIFO prefix on the path's nodes
    context["output"] = str(tmp_path / "flight")
    opaque(context)
    graph = load_graph(
        "flight",
        {
            "robot": "3dsr",
            "profile": "ideal",
            "mavlink_base_port": 15100,
            "rt_priority": 20,
            "output": str(tmp_path / "flight"),
        },
    )
    assert (tmp_path / "flight").is_dir()  # the launch makes the output directory
    assert sum(1 for n in graph.nodes if n.rt_priority == 20) == 7
    assert len(captured) == len(graph.nodes)
    for cap, spec in zip(captured, graph.nodes, strict=True):
        assert cap.kind == ("lifecycle" if spec.lifecycle else "node")
        assert cap.kw["package"] == spec.package
        assert cap.kw["executable"] == spec.executable
        assert cap.kw["name"] == spec.name
        assert cap.kw["parameters"] == [*spec.params_files, spec.parameters]
        assert cap.kw["remappings"] == list(spec.remappings.items())
        # the runner's DDS transport (UDPv4 only) unless the environment chose one
        want = os.environ.get("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")
        assert cap.kw["additional_env"] == {"FASTDDS_BUILTIN_TRANSPORTS": want}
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
            "output": str(tmp_path / "flight"),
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
    # every graph variable is a launch argument with the graph's default and description
    declared = {i[1]: i[2:] for i in items if isinstance(i, tuple) and i[0] == "arg"}
    assert set(graph.variables) <= set(declared), set(graph.variables) - set(declared)
    defaults = load_graph("flight").defaults
    assert declared["seed"][0] == "1" and declared["controller"][0] == "cascade"
    assert declared["estimator_model_based"][0] == "true"
    for name in graph.variables:
        assert declared[name][0] == ns["_default_text"](defaults[name])
        assert declared[name][1], f"launch argument {name} has no description"


def test_launch_ends_with_the_director_and_fails_with_it(monkeypatch, tmp_path):
    captured: list = []
    ns = _launch_file(monkeypatch, captured)
    items = ns["generate_launch_description"]()
    out = _run_launch(
        items, _Context({"output": str(tmp_path / "f"), "mavlink_base_port": "15200"})
    )
    handlers = [a[1] for a in out if isinstance(a, tuple) and a[0] == "handler"]
    assert len(handlers) == 1
    _, target, on_exit = handlers[0]
    assert target["name"] == "fpr_director"
    # a clean director ends the launch (the simulator would otherwise step on for ever)
    ok = on_exit(types.SimpleNamespace(returncode=0), None)
    assert ok[0][0] == "emit" and ok[0][1][0] == "shutdown"
    # a failed director makes the launch fail: launch turns the raised error into return code 1
    failed = on_exit(types.SimpleNamespace(returncode=3), None)
    assert failed[0][0] == "opaque"
    with pytest.raises(RuntimeError, match="fpr_director exited with code 3"):
        failed[0][1](None)


def test_launch_refuses_an_output_that_holds_a_flight(monkeypatch, tmp_path):
    (tmp_path / "bag").mkdir()
    ns = _launch_file(monkeypatch, [])
    items = ns["generate_launch_description"]()
    with pytest.raises(RuntimeError, match="already holds a flight"):
        _run_launch(items, _Context({"output": str(tmp_path)}))


def test_graph_variables_declare_a_default_and_a_description():
    g = load_graph("flight")
    assert set(g.defaults) == set(g.variables)
    assert all(g.descriptions.values()), [n for n, d in g.descriptions.items() if not d]
    node = {"name": "a", "package": "p", "executable": "e"}
    with pytest.raises(GraphError, match=r"variables.x: .*not the keys \['help'\]"):
        parse_graph(
            {"variables": {"x": {"default": 1, "help": "?"}}, "nodes": [node]},
            drone_names=[],
            config_dir=REPO,
        )


def test_effective_parameters_are_the_params_file_then_the_graph():
    ctrl = load_graph("flight").node("fpr_controller")
    p = ctrl.effective_parameters()
    assert p["kp_orientation"] == [45.0]  # config/params/controller.yaml
    assert p["integral_limit_joints"] == [2.0]  # the graph's own value over the file's [0.3]
    assert p["trigger"] == "state"


def test_the_graphs_transport_is_udpv4_unless_the_environment_chooses_one():
    """The runner's DDS transport (fpr_bringup.runner.graph_env): UDPv4 only, unless the
    environment sets FASTDDS_BUILTIN_TRANSPORTS or names a Fast DDS XML profile file (which
    chooses the transports itself: UDPv4 added to it would override them)."""
    from fpr_bringup.runner import graph_env

    assert graph_env({})["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    assert graph_env({"FASTDDS_BUILTIN_TRANSPORTS": "DEFAULT"})["FASTDDS_BUILTIN_TRANSPORTS"] == (
        "DEFAULT"
    )
    for var in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        env = graph_env({var: "/etc/fpr/fastdds.xml"})
        assert "FASTDDS_BUILTIN_TRANSPORTS" not in env and env[var] == "/etc/fpr/fastdds.xml"
