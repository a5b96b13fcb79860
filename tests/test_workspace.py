"""What `ros2 run` relies on: packages in the ament index, package.xml installed, executables in
lib/<pkg>/ (issue 2). Parsed from the sources so that a new package or entry point is checked
without editing this test."""

from __future__ import annotations

import ast
import os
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
    # conftest.py derives ROS_DOMAIN_ID from the pytest pid; 0 (everyone's default) is never used.
    dom = int(os.environ["ROS_DOMAIN_ID"])
    assert 10 <= dom < 210
