"""ros2 launch fpr_config flight.launch.py [graph:=flight] [robot:=3dsr] [profile:=paper] ...

Starts the node graph described by config/graph/<graph>.yaml: the same description our runner
(`fpr_fly`) reads, so launch and runner start the same nodes with the same parameters and
remappings, in the same processes (nodes that share a `process` run in one fpr_container, with
the command line the runner gives it). Any launch argument named like a graph variable
overrides it. `host:=central` / `host:=drone<k>` starts only the nodes whose graph `host` field
names that computer (as `fpr_fly --host`; config/graph/real.yaml).
"""

import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node

from fpr_bringup.graph import load_graph
from fpr_bringup.runner import command_line, executable_path
from fpr_model.description import config_dir

# launch arguments forwarded as graph variables (strings typed through YAML: "14600" -> 14600):
# every variable of every graph in config/graph, so a variable added there is a launch argument too
VARIABLES = tuple(
    dict.fromkeys(
        name
        for f in sorted((config_dir() / "graph").glob("*.yaml"))
        for name in (yaml.safe_load(f.read_text()) or {}).get("variables") or {}
    )
)


def _nodes(context, *args, **kwargs):
    overrides = {}
    for name in VARIABLES:
        value = LaunchConfiguration(name).perform(context)
        if value != "":
            overrides[name] = yaml.safe_load(value)
    graph = load_graph(LaunchConfiguration("graph").perform(context), overrides)
    host = LaunchConfiguration("host").perform(context)
    if host:
        graph = graph.on_host(host)
    actions = []
    for proc in graph.processes():
        prefix = {}
        if proc.rt_priority:
            # SCHED_FIFO as our runner sets it (fpr_bringup.scheduling); without the privilege
            # fpr_rt_exec warns and the node runs on the default policy
            rt_exec = executable_path("fpr_bringup", "fpr_rt_exec")
            prefix["prefix"] = f"{rt_exec} {proc.rt_priority} --"
        if proc.composed:
            # launch_ros's Node would append global `--ros-args -r __node:=`, which the
            # container refuses: it takes each node's arguments from its own section
            cmd = command_line(proc)
            actions.append(ExecuteProcess(cmd=cmd, name=proc.name, output="screen", **prefix))
            continue
        n = proc.nodes[0]
        kw = {
            "package": n.package,
            "executable": n.executable,
            "name": n.name,
            "namespace": n.namespace,
            "parameters": [*n.params_files, n.parameters],
            "remappings": list(n.remappings.items()),
            "output": "screen",
            **prefix,
        }
        actions.append(LifecycleNode(**kw) if n.lifecycle else Node(**kw))
    return actions


def generate_launch_description():
    args = [DeclareLaunchArgument("graph", default_value="flight")]
    args += [DeclareLaunchArgument("host", default_value="")]  # only this computer's nodes
    args += [DeclareLaunchArgument(name, default_value="") for name in VARIABLES]
    return LaunchDescription([*args, OpaqueFunction(function=_nodes)])
