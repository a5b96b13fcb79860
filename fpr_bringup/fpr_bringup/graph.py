"""The node-graph description (config/graph/*.yaml): one file that both the ROS 2 launch file
(fpr_bringup/launch/flight.launch.py, for `ros2 launch`) and our runner (`fpr_fly`) read, so the two
can never drift apart. Pure Python, no rclpy.

Format::

    name: paper_flight
    variables:                        # defaults, overridable by the caller
      robot: {default: 3dsr, description: "config/robots/<robot>.yaml or a path"}
      seed: 1                         # a bare value: a variable without a description
    nodes:
      - name: fpr_sim                 # ROS node name (also the process label)
        package: fpr_sim
        executable: fpr_sim
        params_files: [sim.yaml]      # under config/params (or absolute)
        parameters: {robot_description: "${robot}"}
        remappings: {from: to}
        lifecycle: false              # managed node: the flight director configures it
        host: central                 # which computer runs it (central, drone1, ...)
        per_drone: false              # true: one instance per drone of the robot
        startup_order: 0              # lifecycle bring-up order (lower first)
        rt_priority: 0                # SCHED_FIFO priority 1-99 (0: default policy;
                                      # fpr_bringup.scheduling)
        process: ""                   # nodes with the same value share one process
                                      # (fpr_container, one executor); "": its own process

``${var}`` is replaced from the variables; per-drone nodes also get ``${index}`` (0-based),
``${k}`` (1-based), ``${drone}`` (the drone's name in the robot description) and ``${port}``
(``mavlink_base_port`` + index: the UDP port of that drone's autopilot link) and ``${sysid}``
(``autopilot_system_base``, default 1, + index: its autopilot's MAVLink system id). A value that is
exactly one ``${var}`` keeps the variable's type (so integers stay integers). A variable's value
may itself hold one level of ``${...}`` (e.g. ``${drone}``), substituted in turn.

A variable's value can bring other variables' values with it::

    implies:
      controller:                      # when the variable `controller` ...
        baseline: {estimator_model_based: false}   # ... is `baseline`, this one is false

unless the caller sets the implied variable itself (an override wins). An implied variable must
be declared under ``variables``, and implications do not chain.

Nodes whose ``process`` is the same non-empty name run as one process, ``fpr_container`` (from
fpr_bringup), which builds each node with its own command-line arguments and spins them all in
one executor: they stay separate ROS nodes talking over topics, without a process wake-up
between them (:meth:`Graph.processes`). They must share their host and rt_priority, and the
process name must not be a node's name.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from fpr_common.keys import UnknownKeyError, check_keys, unknown_key_message

_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")


class GraphError(ValueError):
    """The graph description is invalid; the message names the field."""


@dataclass(frozen=True)
class NodeSpec:
    """One process of the graph, fully resolved."""

    name: str
    package: str
    executable: str
    namespace: str = ""
    params_files: tuple[str, ...] = ()
    parameters: dict[str, Any] = field(default_factory=dict)
    remappings: dict[str, str] = field(default_factory=dict)
    lifecycle: bool = False
    host: str = "central"
    startup_order: int = 0
    drone_index: int | None = None
    rt_priority: int = 0
    process: str = ""

    def effective_parameters(self) -> dict[str, Any]:
        """The parameters the node starts with: its params files' `ros__parameters` (under its
        name or ``/**``), in order, then the graph's own `parameters` on top, as ROS 2 applies
        them."""
        out: dict[str, Any] = {}
        for f in self.params_files:
            doc = yaml.safe_load(Path(f).read_text()) or {}
            for key in ("/**", self.name):
                out.update((doc.get(key) or {}).get("ros__parameters") or {})
        out.update(self.parameters)
        return out

    def ros_args(self) -> list[str]:
        """The `--ros-args ...` part of the command line, as `ros2 run`/`ros2 launch` build it."""
        args = ["--ros-args", "-r", f"__node:={self.name}"]
        if self.namespace:
            args += ["-r", f"__ns:={self.namespace}"]
        for f in self.params_files:
            args += ["--params-file", f]
        for k, v in self.parameters.items():
            args += ["-p", f"{k}:={_param_literal(v)}"]
        for src, dst in self.remappings.items():
            args += ["-r", f"{src}:={dst}"]
        return args


#: the container executable that runs several nodes of one process (fpr_bringup.container)
CONTAINER = ("fpr_bringup", "fpr_container")


@dataclass(frozen=True)
class ProcessSpec:
    """One operating-system process of the graph: a node alone, or a container of nodes."""

    name: str
    nodes: tuple[NodeSpec, ...]

    @property
    def composed(self) -> bool:
        return len(self.nodes) > 1 or self.nodes[0].process != ""

    @property
    def host(self) -> str:
        return self.nodes[0].host

    @property
    def rt_priority(self) -> int:
        return self.nodes[0].rt_priority

    @property
    def package(self) -> str:
        return CONTAINER[0] if self.composed else self.nodes[0].package

    @property
    def executable(self) -> str:
        return CONTAINER[1] if self.composed else self.nodes[0].executable

    def arguments(self) -> list[str]:
        """The command line after the program: a node's `--ros-args ...`, or for a container
        ``--process NAME`` then ``--node PACKAGE EXECUTABLE --ros-args ... --`` per node."""
        if not self.composed:
            return self.nodes[0].ros_args()
        out = ["--process", self.name]
        for n in self.nodes:
            out += ["--node", n.package, n.executable, *n.ros_args(), "--"]
        return out


@dataclass(frozen=True)
class Graph:
    name: str
    variables: dict[str, Any]
    nodes: tuple[NodeSpec, ...]
    # each declared variable's default and description, as the description file gives them
    defaults: dict[str, Any] = field(default_factory=dict)
    descriptions: dict[str, str] = field(default_factory=dict)

    def processes(self) -> list[ProcessSpec]:
        """The processes to start, in the order of their first node in the description."""
        out: list[ProcessSpec] = []
        index: dict[str, int] = {}
        for n in self.nodes:
            if not n.process:
                out.append(ProcessSpec(n.name, (n,)))
            elif n.process in index:
                p = out[index[n.process]]
                out[index[n.process]] = ProcessSpec(p.name, (*p.nodes, n))
            else:
                index[n.process] = len(out)
                out.append(ProcessSpec(n.process, (n,)))
        return out

    def process_of(self, node_name: str) -> ProcessSpec:
        """The process that runs the node `node_name`."""
        for p in self.processes():
            if any(n.name == node_name for n in p.nodes):
                return p
        raise KeyError(node_name)

    def node(self, name: str) -> NodeSpec:
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(name)

    def hosts(self) -> list[str]:
        """The computers the graph runs on (its nodes' `host` fields), sorted."""
        return sorted({n.host for n in self.nodes})

    def on_host(self, host: str) -> Graph:
        """The part of the graph that runs on `host` (`fpr_fly --host`, the launch file's `host`
        argument): its nodes whose `host` field is `host`, in the description's order."""
        if host not in self.hosts():
            raise GraphError(
                f"host {host!r}: no node of graph {self.name!r} runs there "
                f"(its hosts: {', '.join(self.hosts())})"
            )
        return replace(self, nodes=tuple(n for n in self.nodes if n.host == host))

    def lifecycle_nodes(self) -> list[NodeSpec]:
        """Managed nodes in bring-up order (shutdown runs it backwards)."""
        return sorted((n for n in self.nodes if n.lifecycle), key=lambda n: n.startup_order)


def _param_literal(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return v if v else "''"  # `-p name:=` with nothing after is refused by rcl
    return yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()


def _rt_priority(value: Any, path: str) -> int:
    from fpr_bringup.scheduling import validate_priority

    try:
        return validate_priority(value, path)
    except ValueError as exc:
        raise GraphError(str(exc)) from exc


def _process_name(value: Any, path: str) -> str:
    if value is None:
        return ""
    if not isinstance(value, str) or not re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)?", value):
        raise GraphError(f"{path}: expected a process name (letters, digits, _), got {value!r}")
    return value


def _check_processes(nodes: list[NodeSpec]) -> None:
    """Nodes of one process run on one computer with one scheduling policy."""
    names = {n.name for n in nodes}
    groups: dict[str, list[NodeSpec]] = {}
    for n in nodes:
        if n.process:
            groups.setdefault(n.process, []).append(n)
    for proc, members in groups.items():
        if proc in names:
            raise GraphError(f"process {proc!r}: the name of a node too; choose another")
        for field_name in ("host", "rt_priority"):
            values = {getattr(m, field_name) for m in members}
            if len(values) > 1:
                which = ", ".join(f"{m.name}: {getattr(m, field_name)!r}" for m in members)
                raise GraphError(
                    f"process {proc!r}: its nodes must share one {field_name} ({which})"
                )


def _subst(value: Any, env: dict[str, Any], path: str) -> Any:
    if isinstance(value, str):
        m = _VAR.fullmatch(value)
        if m:
            if m.group(1) not in env:
                raise GraphError(f"{path}: unknown variable ${{{m.group(1)}}}")
            v = env[m.group(1)]
            if not (isinstance(v, str) and _VAR.search(v)):
                return v
            value = v  # its value names a placeholder: substituted below, once

        def rep(mm: re.Match) -> str:
            if mm.group(1) not in env:
                raise GraphError(f"{path}: unknown variable ${{{mm.group(1)}}}")
            return str(env[mm.group(1)])

        out = _VAR.sub(rep, value)
        # a variable's value may name a per-drone placeholder (implies: {vision_body: ${drone}})
        return _VAR.sub(rep, out) if out != value and not m else out
    if isinstance(value, list):
        return [_subst(v, env, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        return {k: _subst(v, env, f"{path}.{k}") for k, v in value.items()}
    return value


#: the keys of a graph description and of one node entry (anything else is refused)
GRAPH_KEYS = ("name", "variables", "implies", "nodes")
NODE_KEYS = (
    "name",
    "package",
    "executable",
    "namespace",
    "params_files",
    "parameters",
    "remappings",
    "lifecycle",
    "host",
    "startup_order",
    "per_drone",
    "rt_priority",
    "process",
)


def variable_declarations(data: dict) -> tuple[dict[str, Any], dict[str, str]]:
    """(defaults, descriptions) of the graph's `variables`: each is a bare default value or a
    mapping {default: ..., description: "..."}."""
    raw = data.get("variables") or {}
    if not isinstance(raw, dict):
        raise GraphError("variables: expected a mapping {name: default}")
    defaults: dict[str, Any] = {}
    descriptions: dict[str, str] = {}
    for name, value in raw.items():
        if isinstance(value, dict):
            extra = set(value) - {"default", "description"}
            if "default" not in value or extra:
                raise GraphError(
                    f"variables.{name}: expected a value or {{default: ..., description: ...}}"
                    + (f", not the keys {sorted(extra)}" if extra else " (no default)")
                )
            defaults[name] = value["default"]
            descriptions[name] = str(value.get("description", ""))
        else:
            defaults[name] = value
            descriptions[name] = ""
    return defaults, descriptions


def resolve_variables(data: dict, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The graph's variables: its defaults, the caller's overrides, then what the `implies`
    section derives from them for the variables the caller did not set."""
    variables, _ = variable_declarations(data)
    overrides = dict(overrides or {})
    for name in overrides:
        if name not in variables:  # a misspelt --set is refused, never flown with the default
            raise GraphError(unknown_key_message(name, variables, "variables (--set)"))
    variables.update(overrides)
    implies = data.get("implies") or {}
    if not isinstance(implies, dict):
        raise GraphError("implies: expected a mapping {variable: {value: {variable: value}}}")
    for var, cases in implies.items():
        path = f"implies.{var}"
        if var not in variables:
            raise GraphError(f"{path}: unknown variable {var!r}")
        if not isinstance(cases, dict):
            raise GraphError(f"{path}: expected a mapping {{value: {{variable: value}}}}")
        for value, implied in cases.items():
            if not isinstance(implied, dict):
                raise GraphError(f"{path}.{value}: expected a mapping {{variable: value}}")
            for name in implied:
                if name not in variables:
                    raise GraphError(f"{path}.{value}.{name}: unknown variable {name!r}")
        implied = cases.get(variables[var])
        for name, value in (implied or {}).items():
            if name not in overrides:
                variables[name] = value
    return variables


def parse_graph(
    data: Any,
    *,
    drone_names: list[str],
    config_dir: Path,
    overrides: dict[str, Any] | None = None,
) -> Graph:
    """Resolve a graph description for a robot whose drones are `drone_names`."""
    if not isinstance(data, dict):
        raise GraphError("graph: the description must be a YAML mapping")
    try:
        check_keys(data, GRAPH_KEYS, "graph")
    except UnknownKeyError as exc:
        raise GraphError(str(exc)) from exc
    variables = resolve_variables(data, overrides)
    raw_nodes = data.get("nodes")
    if not isinstance(raw_nodes, list) or not raw_nodes:
        raise GraphError("nodes: expected a non-empty list")
    nodes: list[NodeSpec] = []
    for i, raw in enumerate(raw_nodes):
        path = f"nodes[{i}]"
        if not isinstance(raw, dict):
            raise GraphError(f"{path}: expected a mapping")
        try:
            check_keys(raw, NODE_KEYS, path)
        except UnknownKeyError as exc:
            raise GraphError(str(exc)) from exc
        for key in ("name", "package", "executable"):
            if key not in raw:
                raise GraphError(f"{path}.{key}: missing required field")
        instances: list[dict[str, Any]]
        if raw.get("per_drone", False):
            base = int(variables.get("mavlink_base_port", 14600))
            sys0 = int(variables.get("autopilot_system_base", 1))
            instances = [
                {"index": j, "k": j + 1, "drone": d, "port": base + j, "sysid": sys0 + j}
                | {"drone_index": j}
                for j, d in enumerate(drone_names)
            ]
        else:
            instances = [{"drone_index": None}]
        for inst in instances:
            env = dict(variables)
            env.update({k: v for k, v in inst.items() if k != "drone_index"})
            r = _subst(copy.deepcopy(raw), env, path)
            files = []
            for f in r.get("params_files") or []:
                p = Path(f)
                files.append(str(p if p.is_absolute() else config_dir / "params" / p))
            nodes.append(
                NodeSpec(
                    name=str(r["name"]),
                    package=str(r["package"]),
                    executable=str(r["executable"]),
                    namespace=str(r.get("namespace", "")),
                    params_files=tuple(files),
                    parameters=dict(r.get("parameters") or {}),
                    remappings={str(k): str(v) for k, v in (r.get("remappings") or {}).items()},
                    lifecycle=bool(r.get("lifecycle", False)),
                    host=str(r.get("host", "central")),
                    startup_order=int(r.get("startup_order", 0)),
                    drone_index=inst["drone_index"],
                    rt_priority=_rt_priority(r.get("rt_priority", 0), f"{path}.rt_priority"),
                    process=_process_name(r.get("process", ""), f"{path}.process"),
                )
            )
    names = [n.name for n in nodes]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise GraphError(f"nodes: names used twice: {sorted(dup)}")
    _check_processes(nodes)
    defaults, descriptions = variable_declarations(data)
    return Graph(
        name=str(data.get("name", "graph")),
        variables=variables,
        nodes=tuple(nodes),
        defaults=defaults,
        descriptions=descriptions,
    )


def load_graph(path: str | Path, overrides: dict[str, Any] | None = None) -> Graph:
    """Load config/graph/<name>.yaml (or a path) for the robot named by its `robot` variable."""
    from fpr_model.description import config_dir, load_description, resolve_config_path

    p = resolve_config_path(path, "graph")
    data = yaml.safe_load(p.read_text())
    try:
        variables = resolve_variables(data, overrides) if isinstance(data, dict) else {}
        robot = variables.get("robot", "3dsr")
        desc = load_description(robot)
        return parse_graph(
            data,
            drone_names=[d.name for d in desc.drones],
            config_dir=config_dir(),
            overrides=overrides,
        )
    except GraphError as exc:
        raise GraphError(f"{p}: {exc}") from exc
