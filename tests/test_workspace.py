"""What `ros2 run` relies on: packages in the ament index, package.xml installed, executables in
lib/<pkg>/ (issue 2). Parsed from the sources so that a new package or entry point is checked
without editing this test."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

REPO = Path(__file__).resolve().parents[1]


def _source_packages() -> dict[str, Path]:
    pkgs = {}
    for xml in sorted(REPO.glob("*/package.xml")):
        name = ET.parse(xml).getroot().findtext("name")
        pkgs[name] = xml.parent
    return pkgs


PACKAGES = _source_packages()


def _entry_points(pkg_dir: Path) -> list[str]:
    setup_py = pkg_dir / "setup.py"
    if not setup_py.exists():
        return []
    tree = ast.parse(setup_py.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.AnnAssign | ast.Assign):
            targets = [node.target] if isinstance(node, ast.AnnAssign) else node.targets
            if any(isinstance(t, ast.Name) and t.id == "ENTRY_POINTS" for t in targets):
                values = ast.literal_eval(node.value)
                return [v.split("=")[0].strip() for v in values]
    return []


def test_all_design_packages_exist():
    expected = {
        "fpr_msgs",
        "fpr_model",
        "fpr_controller",
        "fpr_estimator",
        "fpr_sim",
        "fpr_mavlink_bridge",
        "fpr_config",
    }
    assert expected <= set(PACKAGES)


@pytest.mark.parametrize("name", sorted(PACKAGES))
def test_package_in_ament_index_with_package_xml(name):
    prefix = Path(get_package_prefix(name))
    share = Path(get_package_share_directory(name))
    assert share == prefix / "share" / name
    installed = share / "package.xml"
    assert installed.is_file(), f"{installed} missing"
    assert ET.parse(installed).getroot().findtext("name") == name
    # package format 3, as REP 149 and a stock Jazzy expect
    assert ET.parse(installed).getroot().get("format") == "3"


@pytest.mark.parametrize("name", sorted(PACKAGES))
def test_declared_executables_exist_under_lib(name):
    prefix = Path(get_package_prefix(name))
    for exe in _entry_points(PACKAGES[name]):
        path = prefix / "lib" / name / exe
        assert path.is_file(), f"`ros2 run {name} {exe}` would not find {path}"
        assert os.access(path, os.X_OK), f"{path} is not executable"


def test_fpr_msgs_interfaces_registered():
    prefix = Path(get_package_prefix("fpr_msgs"))
    marker = prefix / "share/ament_index/resource_index/rosidl_interfaces/fpr_msgs"
    listed = set(marker.read_text().split())
    for msg in (REPO / "fpr_msgs" / "msg").glob("*.msg"):
        assert f"msg/{msg.name}" in listed
        assert (prefix / "share/fpr_msgs/msg" / msg.name).is_file()


def test_run_isolated_domain_id():
    # conftest.py takes ROS_DOMAIN_ID from the slot this run holds; 0 (everyone's default) is
    # never used
    dom = int(os.environ["ROS_DOMAIN_ID"])
    assert 10 <= dom < 210
    assert dom == 10 + int(os.environ["FPR_TEST_SLOT"])


def test_parallel_runs_never_share_a_slot():
    """Runs that start from the same pid-derived slot (the collision seen between two engineers'
    runs) each get their own while the others hold theirs."""
    code = (
        "import sys, time; from tests.helpers.slot import claim_slot; "
        "print(claim_slot(int(sys.argv[1])), flush=True); time.sleep(30)"
    )
    mine = int(os.environ["FPR_TEST_SLOT"])
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, str(mine)], cwd=REPO, stdout=subprocess.PIPE, text=True
        )
        for _ in range(3)
    ]
    try:
        slots = [int(p.stdout.readline()) for p in procs]
    finally:
        for p in procs:
            p.kill()
            p.wait()
    assert len(set(slots + [mine])) == 4, (mine, slots)


EXECUTABLES = [
    (name, exe) for name, d in sorted(PACKAGES.items()) for exe in _entry_points(d) if exe
]
#: executables whose --help lists every parameter of their table with its type and default:
#: the module and the name of that table
PARAMETER_TABLES = {
    "fpr_controller": ("fpr_controller.controller_node", "PARAMETERS"),
    "relay": ("fpr_mavlink_bridge.relay_node", "PARAMETERS"),
    "sim_node": ("fpr_sim.sim_params", "PARAMS"),
    "fpr_director": ("fpr_bringup.director_node", "PARAMETERS"),
    "fpr_record": ("fpr_bringup.recorder_node", "PARAMETERS"),
    "fpr_replay": ("fpr_bringup.replay_node", "PARAMETERS"),
    "fpr_estimator": ("fpr_estimator.estimator_node", "PARAMETERS"),
    "fpr_mocap": ("fpr_estimator.mocap_node", "PARAMETERS"),
}


@pytest.mark.parametrize(("pkg", "exe"), EXECUTABLES)
def test_every_executable_answers_help_without_starting(pkg, exe, tmp_path):
    """`ros2 run <pkg> <exe> --help` prints what it does and exits 0, writes nothing and joins
    no ROS graph (a recorder once started recording into the current directory)."""
    import subprocess

    path = Path(get_package_prefix(pkg)) / "lib" / pkg / exe
    env = {**os.environ, "ROS_DOMAIN_ID": "231", "ROS_LOG_DIR": str(tmp_path / "roslog")}
    work = tmp_path / "cwd"
    work.mkdir()
    proc = subprocess.run(
        [str(path), "--help"], cwd=work, env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, f"{exe} --help: exit {proc.returncode}\n{proc.stderr[-2000:]}"
    out = proc.stdout
    assert len(out.splitlines()) >= 2, f"{exe} --help printed {out!r}"
    assert list(work.iterdir()) == [], f"{exe} --help wrote {list(work.iterdir())}"
    assert not (tmp_path / "roslog").exists(), f"{exe} --help started rclpy logging"
    if exe in PARAMETER_TABLES:
        import importlib
        import re

        module, attr = PARAMETER_TABLES[exe]
        table = getattr(importlib.import_module(module), attr)
        assert "parameters:" in out and len(table) >= 5, (exe, len(table))
        for name in table:  # each listed with its type and default, then its description
            m = re.search(rf"^  {name} \((\S+), default (.+)\)\n      \S", out, re.M)
            assert m, f"{exe} --help does not list parameter {name!r}:\n{out}"
            assert m.group(1) in ("double", "int", "string", "bool", "double[]", "string[]")


# import name -> package.xml key (rosdep key or ROS package); pip-only libraries are declared in a
# comment "also needs <pip name> (pip)" and pinned in requirements.txt (rosdep has no key for them)
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "scipy": "python3-scipy",
    "matplotlib": "python3-matplotlib",
    "serial": "python3-serial",
}
PIP_ONLY = {
    "pymavlink": "pymavlink",
    "mujoco": "mujoco",
    "rosbags": "rosbags",
    "mcap": "mcap",
    "qtm_rt": "qtm-rt",
    "imageio_ffmpeg": "imageio-ffmpeg",
}


def _imported_modules(pkg_dir: Path) -> set[str]:
    """Top-level modules the package's own sources import (function-level imports included)."""
    import sys

    names: set[str] = set()
    for py in (pkg_dir / pkg_dir.name).rglob("*.py"):
        for node in ast.walk(ast.parse(py.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n != pkg_dir.name}


PYTHON_PACKAGES = sorted(n for n, d in PACKAGES.items() if (d / "setup.py").exists())


@pytest.mark.parametrize("name", PYTHON_PACKAGES)
def test_every_runtime_import_is_declared(name):
    """`colcon build --packages-up-to`, rosdep and a relay-only install see only what
    package.xml declares: an undeclared import fails on the robot, not here (issue 30)."""
    pkg_dir = PACKAGES[name]
    xml = (pkg_dir / "package.xml").read_text()
    declared = {e.text for e in ET.fromstring(xml).iter() if e.tag.endswith("depend")}
    requirements = (REPO / "requirements.txt").read_text()
    missing = []
    for module in sorted(_imported_modules(pkg_dir)):
        if module in PIP_ONLY:
            pip_name = PIP_ONLY[module]
            if f"also needs {pip_name} (pip)" not in xml or pip_name not in requirements:
                missing.append(f"{module} (pip {pip_name}: package.xml comment + requirements)")
        elif f"optional at run time: {module} " in xml:
            pass  # imported under try/except ImportError, the package works without it
        elif ROSDEP_KEYS.get(module, module) not in declared:
            missing.append(ROSDEP_KEYS.get(module, module))
    sources = "".join(p.read_text() for p in (pkg_dir / name).rglob("*.py"))
    if 'get_package_share_directory("fpr_config")' in sources and "fpr_config" not in declared:
        missing.append("fpr_config (its share/ files are read at run time)")
    assert not missing, f"{name}/package.xml does not declare: {', '.join(missing)}"


def test_relay_declares_pyserial():
    """pymavlink opens serial ports with pyserial, imported only when a port is opened."""
    xml = (PACKAGES["fpr_mavlink_bridge"] / "package.xml").read_text()
    assert "<exec_depend>python3-serial</exec_depend>" in xml
    for req in ("requirements.txt", "requirements-relay.txt"):
        assert "pyserial==" in (REPO / req).read_text(), f"{req} does not pin pyserial"
