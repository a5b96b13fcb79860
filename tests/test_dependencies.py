"""Every run-time dependency is declared where it is needed (issue 30): `colcon build
--packages-up-to`, rosdep and a relay-only install see only what package.xml declares, so an
undeclared import fails on the robot, not on a developer's full install."""

from __future__ import annotations

import ast
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = {
    ET.parse(x).getroot().findtext("name"): x.parent for x in sorted(REPO.glob("*/package.xml"))
}


# import name -> package.xml key (rosdep key or ROS package); pip-only libraries are declared in a
# comment "also needs <pip name> (pip)" and pinned in requirements.txt (rosdep has no key for them)
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "scipy": "python3-scipy",
    "matplotlib": "python3-matplotlib",
    "serial": "python3-serial",
}
PIP_ONLY = {"pymavlink": "pymavlink", "mujoco": "mujoco", "rosbags": "rosbags", "qtm_rt": "qtm-rt"}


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
