"""ros2 launch fpr_bringup flight.launch.py [graph:=flight] [robot:=3dsr] [profile:=paper] ...

Starts the node graph described by config/graph/<graph>.yaml: the same description our runner
(`fpr_fly`) reads, so launch and runner start the same nodes with the same parameters and
remappings, in the same processes (nodes that share a `process` run in one fpr_container, with
the command line the runner gives it). Each variable of the graphs in config/graph is a launch
argument with its graph's default and description (`--show-args`). `host:=central` /
`host:=drone<k>` starts only the nodes whose `host` field names that computer (as `fpr_fly
--host`; config/graph/real.yaml). The launch makes the output directory (refusing one that
holds a flight), and ends when the flight director exits: with the director's success, or with
an error (return code 1) when the director failed.
"""

from pathlib import Path

import yaml
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    ExecuteProcess,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node

from fpr_bringup.fly import DIRECTOR, RECORDER, prepare_output
from fpr_bringup.graph import load_graph, variable_declarations
from fpr_bringup.keys import prepare_signing_keys
from fpr_bringup.runner import DDS_TRANSPORT_ENV, command_line, executable_path, graph_env
from fpr_model.description import config_dir


def _all_variables() -> tuple[dict, dict]:
    """(defaults, descriptions) of every variable of every graph in config/graph, so that a
    variable added to any of them is a launch argument too (the first graph naming it wins)."""
    defaults: dict = {}
    descriptions: dict = {}
    for f in sorted((config_dir() / "graph").glob("*.yaml")):
        d, t = variable_declarations(yaml.safe_load(f.read_text()) or {})
        for name in d:
            defaults.setdefault(name, d[name])
            descriptions.setdefault(name, t[name])
    return defaults, descriptions


DEFAULTS, DESCRIPTIONS = _all_variables()
# the launch arguments given on the command line (the others take the graph's defaults, and the
# graph's `implies` may still set them)
_GIVEN: set[str] = set()


def _remember_given(context, *args, **kwargs):
    _GIVEN.clear()
    _GIVEN.update(n for n in DEFAULTS if n in context.launch_configurations)
    return []


def _director_exited(event, context):
    if event.returncode == 0:
        return [EmitEvent(event=Shutdown(reason="the flight director finished"))]

    def fail(context, *args, **kwargs):
        # launch turns an exception into a shutdown of every process and return code 1
        raise RuntimeError(f"{DIRECTOR} exited with code {event.returncode}: flight failed")

    return [OpaqueFunction(function=fail)]


def _process_action(proc):
    # the runner's DDS transport too, for what the environment does not set (graph_env)
    extra = {"additional_env": {k: v for k, v in graph_env().items() if k in DDS_TRANSPORT_ENV}}
    if proc.rt_priority:
        # SCHED_FIFO as our runner sets it (fpr_bringup.scheduling); without the privilege
        # fpr_rt_exec warns and the node runs on the default policy
        rt_exec = executable_path("fpr_bringup", "fpr_rt_exec")
        extra["prefix"] = f"{rt_exec} {proc.rt_priority} --"
    if proc.composed:
        # launch_ros's Node would append global `--ros-args -r __node:=`, which the container
        # refuses: it takes each node's arguments from its own section
        return ExecuteProcess(cmd=command_line(proc), name=proc.name, output="screen", **extra)
    n = proc.nodes[0]
    kw = {
        "package": n.package,
        "executable": n.executable,
        "name": n.name,
        "namespace": n.namespace,
        "parameters": [*n.params_files, n.parameters],
        "remappings": list(n.remappings.items()),
        "output": "screen",
        **extra,
    }
    return LifecycleNode(**kw) if n.lifecycle else Node(**kw)


def _nodes(context, *args, **kwargs):
    overrides = {
        name: yaml.safe_load(LaunchConfiguration(name).perform(context))
        for name in DEFAULTS
        if name in _GIVEN
    }
    graph = load_graph(LaunchConfiguration("graph").perform(context), overrides)
    host = LaunchConfiguration("host").perform(context)
    if host:
        graph = graph.on_host(host)
    if any(n.name in (RECORDER, DIRECTOR) for n in graph.nodes):
        # this computer records the flight (an onboard computer only runs its relay)
        refused = prepare_output(Path(str(graph.variables.get("output", "out/flight"))))
        if refused:
            raise RuntimeError(refused)
    prepare_signing_keys(graph)  # a fresh MAVLink signing key per drone and flight
    actions = []
    for proc in graph.processes():
        action = _process_action(proc)
        actions.append(action)
        if any(n.name == DIRECTOR for n in proc.nodes):
            actions.append(
                RegisterEventHandler(OnProcessExit(target_action=action, on_exit=_director_exited))
            )
    return actions


def _default_text(value) -> str:
    return value if isinstance(value, str) else yaml.safe_dump(value).split("\n")[0]


def generate_launch_description():
    args = [
        DeclareLaunchArgument(
            "graph", default_value="flight", description="config/graph/<graph>.yaml or a path"
        ),
        DeclareLaunchArgument(
            "host",
            default_value="",
            description="start only the nodes of this computer (central, drone<k>); '': all",
        ),
    ]
    args += [
        DeclareLaunchArgument(
            name,
            default_value=_default_text(default),
            description=DESCRIPTIONS.get(name) or f"graph variable {name}",
        )
        for name, default in DEFAULTS.items()
    ]
    return LaunchDescription(
        [OpaqueFunction(function=_remember_given), *args, OpaqueFunction(function=_nodes)]
    )
